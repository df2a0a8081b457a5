//! Subcommands of the `unipose9d` binary, one module each.

/// `println!` that returns a [`stdout::StdoutError`] from the enclosing function instead of
/// panicking when standard output cannot be written (closed pipe, full disk).
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*).map_err($crate::cli::stdout::StdoutError)?
    }};
}

pub mod batch;
pub mod bench;
pub mod calibrate;
pub mod convert;
pub mod estimate;
pub mod eval;
pub mod golden;
pub mod info;
pub mod kernels;
pub mod solve;
pub mod stdout;
pub mod synth;
pub mod weights;
