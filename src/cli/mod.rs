//! Subcommands of the `unipose9d` binary, one module each.

pub mod eval;
pub mod convert;
pub mod golden;
pub mod info;
pub mod synth;
