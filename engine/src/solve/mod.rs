//! Bounded nonlinear least squares: Levenberg–Marquardt where every step is a convex QP solved by
//! Clarabel, so that parameter bounds and step bounds hold exactly. One reusable piece for the
//! camera, stereo, projector, stage, hand–eye and robot problems.

mod lm;

pub use lm::{levenberg_marquardt, LeastSquares, LmOptions, LmReport, Loss};
