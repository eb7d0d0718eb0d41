//! The one error type of the formats crate: which file, where in it, and what was expected.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a file a problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// A byte offset from the start of the file.
    Byte(u64),
    /// A 1-based line number (text formats and headers).
    Line(usize),
    /// The problem concerns the file as a whole.
    File,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Byte(offset) => write!(f, "byte {offset}"),
            Location::Line(line) => write!(f, "line {line}"),
            Location::File => write!(f, "file"),
        }
    }
}

/// Every failure of a reader or writer in this crate.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    /// The operating system refused a read, write or rename. Its message is part of this
    /// one (not a separate source), so a printed chain says it once.
    #[error("{path}: {cause}")]
    Io {
        /// The file being read or written.
        path: PathBuf,
        /// What the operating system said.
        cause: std::io::Error,
    },
    /// The file's contents are not what its format requires.
    #[error("{path}: at {location}: {message}")]
    Invalid {
        /// The file being read.
        path: PathBuf,
        /// Where in the file.
        location: Location,
        /// What was expected and what was found.
        message: String,
    },
    /// The data cannot be expressed in the requested format or operation.
    #[error("{path}: {message}")]
    Unsupported {
        /// The file concerned.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

impl FormatError {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        FormatError::Io {
            path: path.to_path_buf(),
            cause: source,
        }
    }

    /// Invalid contents of `path` at `location`.
    pub fn invalid(path: &Path, location: Location, message: impl Into<String>) -> Self {
        FormatError::Invalid {
            path: path.to_path_buf(),
            location,
            message: message.into(),
        }
    }

    /// An operation `path` cannot support.
    pub fn unsupported(path: &Path, message: impl Into<String>) -> Self {
        FormatError::Unsupported {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Result alias of the formats crate.
pub type Result<T, E = FormatError> = std::result::Result<T, E>;
