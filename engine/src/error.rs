//! The engine's error type: every variant that comes from outside names the file and the field.

use std::path::PathBuf;

/// What can go wrong in the engine.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A file was read but its content is wrong; `field` says where.
    #[error("{path}: {field}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field, key or element that is wrong (for example `cameras[0].fx`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// Arguments that do not fit together (not tied to one file).
    #[error("{0}")]
    Usage(String),
    /// A device (projector, camera, stage, robot) failed or answered out of turn.
    #[error("device: {0}")]
    Device(String),
    /// A kernel failed.
    #[error(transparent)]
    Kernel(#[from] arch3d_kernels::Error),
}

impl Error {
    /// An [`Error::Invalid`] for `path` and `field`.
    pub fn invalid(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            path: path.into(),
            field: field.into(),
            message: message.into(),
        }
    }

    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

/// The engine's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
