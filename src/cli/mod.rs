//! Subcommands of the `unipose9d` binary, one module each.

pub mod eval;
pub mod info;
pub mod synth;
