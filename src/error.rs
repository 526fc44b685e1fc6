//! One error type for the library, so the binary can print any failure the same way
//! and callers can still match on what went wrong.

use std::path::PathBuf;

/// Everything that can go wrong in odah. Each variant names the file, element or
/// parameter involved, because the user has to find and fix it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file was read but its content is not what the format requires.
    #[error("{path}: {msg}")]
    Format {
        /// The file involved.
        path: PathBuf,
        /// What was found and what was expected (with line / element where known).
        msg: String,
    },
    /// Parameters given by the user are inconsistent or out of range.
    #[error("invalid input: {0}")]
    Invalid(String),
    /// The Vulkan driver or device failed, or none is available.
    #[error("Vulkan: {0}")]
    Gpu(String),
}

/// Result alias used throughout the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Wraps an I/O error with the path it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// A format error in `path`.
    pub fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            msg: msg.into(),
        }
    }
}
