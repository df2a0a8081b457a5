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
    /// A tensor computation failed (the backend's message; its error type stays private).
    #[error(transparent)]
    Tensor(TensorError),
    /// The network could not be built from a weights file that passed the name and shape checks.
    #[error("{}: cannot build the network: {source}", path.display())]
    NetworkBuild {
        path: PathBuf,
        #[source]
        source: TensorError,
    },

    // ---------------------------------------------------------------- configuration
    /// A configuration value is out of range or inconsistent.
    #[error("invalid config: {message}")]
    Config { message: String },

    // ---------------------------------------------------------------- batched stages
    /// A stage run once for all objects of a call failed; every object of the call carries it.
    #[error("{stage} failed for all objects of the call: {source}")]
    Shared {
        stage: &'static str,
        #[source]
        source: std::sync::Arc<Error>,
    },
}

/// An error of the tensor backend, wrapped so that the backend's type is not part of the API.
/// Its message is the backend's; `source()` goes on down the backend's chain.
#[derive(Debug)]
pub struct TensorError(candle_core::Error);

impl std::fmt::Display for TensorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for TensorError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

impl From<candle_core::Error> for TensorError {
    fn from(e: candle_core::Error) -> Self {
        TensorError(e)
    }
}

impl From<candle_core::Error> for Error {
    fn from(e: candle_core::Error) -> Self {
        Error::Tensor(TensorError(e))
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn backend_errors_keep_their_message_and_chain() {
        let e: Error = candle_core::Error::Msg("shape [2, 3] vs [4]".into()).into();
        assert!(matches!(e, Error::Tensor(_)));
        assert_eq!(e.to_string(), "shape [2, 3] vs [4]");
        let built = Error::NetworkBuild {
            path: "w.safetensors".into(),
            source: candle_core::Error::Msg("missing tensor".into()).into(),
        };
        assert_eq!(
            built.source().map(|s| s.to_string()).as_deref(),
            Some("missing tensor")
        );
        let shared = Error::Shared {
            stage: "the batched sampler",
            source: std::sync::Arc::new(Error::invalid("noise", "NaN")),
        };
        assert!(shared.to_string().contains("invalid noise: NaN"));
        assert_eq!(
            shared.source().map(|s| s.to_string()).as_deref(),
            Some("invalid noise: NaN")
        );
    }
}
