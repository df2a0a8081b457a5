//! Subcommands of the `unipose9d` binary, one module each.

pub mod batch;
pub mod bench;
pub mod convert;
pub mod estimate;
pub mod eval;
pub mod golden;
pub mod info;
pub mod kernels;
pub mod solve;
pub mod synth;
pub mod weights;
