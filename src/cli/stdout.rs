//! Standard output that fails cleanly: [`outln!`](crate::cli) writes a line and returns a
//! [`StdoutError`] instead of panicking as `println!` does when stdout is a closed pipe or a full
//! disk; [`finish`] turns the command's result into the exit status: 0 on success, 141 without a
//! message on a closed pipe (`… | head`, as a process killed by SIGPIPE reports), 1 with the
//! error chain otherwise.

use std::process::ExitCode;

/// A failed write to standard output.
#[derive(Debug)]
pub struct StdoutError(pub std::io::Error);

impl std::fmt::Display for StdoutError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot write to standard output: {}", self.0)
    }
}

impl std::error::Error for StdoutError {}

/// The exit status of a command's result (module docs).
pub fn finish(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let pipe = e.chain().any(|c| {
                c.downcast_ref::<StdoutError>()
                    .is_some_and(|s| s.0.kind() == std::io::ErrorKind::BrokenPipe)
            });
            if pipe {
                return ExitCode::from(141);
            }
            eprintln!("Error: {e:?}");
            ExitCode::FAILURE
        }
    }
}
