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
    /// A solver did not reach a result to trust: it did not converge, or the data do not
    /// determine the unknowns. `reached` says how far it got, when it got anywhere.
    #[error("{problem}{}", reached.as_ref().map(|r| format!(" (reached {r})")).unwrap_or_default())]
    Solve {
        /// What could not be solved, and why.
        problem: String,
        /// What the solver reached (a cost, an RMS, an iteration count).
        reached: Option<String>,
    },
    /// A device (projector, camera, stage, robot) failed or answered out of turn.
    #[error("device: {0}")]
    Device(String),
    /// The caller cancelled a pipeline (through its [`crate::scan::Cancel`]).
    #[error("cancelled")]
    Cancelled,
    /// A bug: a state the program should never reach.
    #[error("internal error (a bug; please report it): {0}")]
    Internal(String),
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

    /// An [`Error::Solve`] that reached nothing worth reporting.
    pub fn solve(problem: impl Into<String>) -> Self {
        Self::Solve {
            problem: problem.into(),
            reached: None,
        }
    }

    /// An [`Error::Solve`] that reached `reached`.
    pub fn solve_reached(problem: impl Into<String>, reached: impl Into<String>) -> Self {
        Self::Solve {
            problem: problem.into(),
            reached: Some(reached.into()),
        }
    }

    /// The process exit code of this error's class (the README's table): 2 usage (as clap's
    /// own), 3 bad input data, 4 compute device, 5 solver, 6 internal, 7 hardware device, 130
    /// cancelled.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_) | Self::Kernel(arch3d_kernels::Error::BadComputeMode(_)) => 2,
            // What a kernel is handed comes from the data (frames, plans from a manifest).
            Self::Io { .. }
            | Self::Invalid { .. }
            | Self::Kernel(arch3d_kernels::Error::Input(_)) => 3,
            Self::Kernel(_) => 4,
            Self::Solve { .. } => 5,
            Self::Internal(_) => 6,
            Self::Device(_) => 7,
            // As a shell reports a process interrupted by SIGINT.
            Self::Cancelled => 130,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_class_has_its_exit_code() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let cases = [
            (Error::Usage("--views 0".into()), 2),
            (
                arch3d_kernels::Error::BadComputeMode("tpu".into()).into(),
                2,
            ),
            (Error::io("a.png", io), 3),
            (Error::invalid("rig.json", "cameras[0].fx", "not finite"), 3),
            (
                arch3d_kernels::Error::Input("17 Gray bits".into()).into(),
                3,
            ),
            (arch3d_kernels::Error::NoAdapter.into(), 4),
            (arch3d_kernels::Error::Device("lost".into()).into(), 4),
            (Error::solve("fewer than 3 views"), 5),
            (Error::solve_reached("diverged", "40 iterations"), 5),
            (Error::Internal("frame 9 of 8".into()), 6),
            (Error::Device("stage timed out".into()), 7),
            (Error::Cancelled, 130),
        ];
        for (e, code) in cases {
            assert_eq!(e.exit_code(), code, "{e}");
        }
        assert_eq!(
            Error::solve_reached("calibration diverged", "40 iterations").to_string(),
            "calibration diverged (reached 40 iterations)"
        );
    }
}
