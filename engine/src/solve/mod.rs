//! Bounded nonlinear least squares: Levenberg–Marquardt where every step is a convex QP solved by
//! Clarabel, so that parameter bounds and step bounds hold exactly. One reusable piece for the
//! camera, stereo, projector, stage, hand–eye and robot problems; and the null vector of a
//! homogeneous linear system, which starts several of them.

mod lm;

pub use lm::{
    levenberg_marquardt, numeric_jacobian, LeastSquares, LmOptions, LmReport, Loss, NumericProblem,
};

/// The unit vector x that minimises |A x| (the eigenvector of AᵀA with the least eigenvalue):
/// the null vector of a homogeneous linear system such as a DLT or a hand–eye Kronecker system.
pub fn null_vector(a: &nalgebra::DMatrix<f64>) -> nalgebra::DVector<f64> {
    let eig = (a.transpose() * a).symmetric_eigen();
    let least = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))
        .map_or(0, |(i, _)| i);
    eig.eigenvectors.column(least).into_owned()
}
