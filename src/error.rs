//! The library's one error type. Every fallible public function returns [`Result`].
//!
//! Errors about user input name the file (or the in-memory buffer) and what is wrong with it, so
//! that a robotics caller can log them as they are. Variants are grouped by the stage that raises
//! them; add new variants at the end of a group rather than overloading an existing one.

use std::path::PathBuf;

/// Result alias used across the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in unipose9d.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    // ---------------------------------------------------------------- files and formats
    /// A file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its contents are not what was expected (corrupt image, bad JSON, …).
    #[error("{}: {message}", path.display())]
    BadFile { path: PathBuf, message: String },

    // ---------------------------------------------------------------- input values
    /// An input value (from a file or from code) is invalid; `what` names the input.
    #[error("invalid {what}: {message}")]
    InvalidInput { what: String, message: String },
    /// Fewer usable items than the algorithm needs (valid depth points, pairs, …).
    #[error("too few {what}: {found} found, {needed} needed")]
    TooFew {
        what: &'static str,
        found: usize,
        needed: usize,
    },
    /// A NaN or infinity where a finite number is required.
    #[error("non-finite value in {what} at index {index}")]
    NonFinite { what: String, index: usize },
    /// Two inputs that must agree in length or shape do not.
    #[error("shape mismatch: {message}")]
    ShapeMismatch { message: String },
    /// A value that is valid but implausible for the rest of the input (a principal point far
    /// outside the image, an absurd focal length, a median depth of a fraction of a millimetre);
    /// `what` names the input. The command-line tool accepts it with `--force`.
    #[error("implausible {what}: {message}")]
    Implausible { what: String, message: String },

    // ---------------------------------------------------------------- geometry
    /// Every candidate is degenerate (e.g. all NOCS pair differences vanish).
    #[error("degenerate input: {message}")]
    Degenerate { message: String },

    // ---------------------------------------------------------------- weights and model
    /// A weights file is missing tensors, has unexpected ones or tensors of the wrong shape.
    /// `problems` lists every problem found, one per line.
    #[error("{}: incompatible weights:\n{}", path.display(), problems.join("\n"))]
    IncompatibleWeights {
        path: PathBuf,
        problems: Vec<String>,
    },
    /// A weights or checkpoint file could not be interpreted.
    #[error("{}: bad weights file: {message}", path.display())]
    BadWeights { path: PathBuf, message: String },
    /// An error from the candle tensor library.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),

    // ---------------------------------------------------------------- configuration
    /// A configuration value is out of range or inconsistent.
    #[error("invalid config: {message}")]
    Config { message: String },
}

impl Error {
    /// Shorthand for [`Error::InvalidInput`].
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::InvalidInput {
            what: what.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::BadFile`].
    pub fn bad_file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::BadFile {
            path: path.into(),
            message: message.into(),
        }
    }

    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
