//! The library's error type: every failure a user can cause names the file and what is wrong.
use std::path::PathBuf;

/// Errors from derma's library code. The CLI prints them as one line and exits non-zero.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A mesh file is missing, unreadable or geometrically invalid.
    #[error("mesh {path}: {msg}")]
    Mesh {
        /// The mesh file (or a description when the mesh was generated).
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A data table (spectrum, height map, fixture) is malformed.
    #[error("data {name}: {msg}")]
    Data {
        /// The table's name or path.
        name: String,
        /// What is wrong.
        msg: String,
    },
    /// Embree reported an error.
    #[error("embree: {0}")]
    Embree(String),
    /// An image could not be written or read.
    #[error("image {path}: {msg}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A scene or parameter is invalid.
    #[error("{0}")]
    Invalid(String),
}

/// Result with derma's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An invalid-input error from any message (a foreign error's display).
    pub fn invalid(e: impl std::fmt::Display) -> Self {
        Error::Invalid(e.to_string())
    }
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    /// A mesh error on `path`.
    pub fn mesh(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Mesh {
            path: path.into(),
            msg: msg.into(),
        }
    }
    /// A data-table error.
    pub fn data(name: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Data {
            name: name.into(),
            msg: msg.into(),
        }
    }
    /// An image error on `path`.
    pub fn image(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Image {
            path: path.into(),
            msg: msg.into(),
        }
    }
}
