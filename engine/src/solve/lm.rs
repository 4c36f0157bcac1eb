//! Levenberg–Marquardt with Clarabel QP steps.
//!
//! Each iteration minimises the damped Gauss–Newton model
//! ½ δᵀ(JᵀWJ + λ·diag(JᵀWJ))δ + (JᵀWr)ᵀδ subject to the parameter bounds and a box on the step,
//! where W holds the robust-loss weights (iteratively reweighted). A step is taken when it lowers
//! the robust cost; λ shrinks after a success and grows after a failure.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};

/// A least-squares problem: residuals r(x) and their Jacobian.
pub trait LeastSquares {
    /// Number of parameters.
    fn parameter_count(&self) -> usize;
    /// Number of residuals.
    fn residual_count(&self) -> usize;
    /// Residuals at `x` into `r`, and their Jacobian with respect to the step δ of
    /// [`LeastSquares::retract`] at δ = 0 into `jac` (residual_count × parameter_count).
    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>);
    /// The parameters after a step δ (plain addition unless a parameter lives on a manifold,
    /// such as a rotation).
    fn retract(&self, x: &[f64], delta: &[f64]) -> Vec<f64> {
        x.iter().zip(delta).map(|(a, b)| a + b).collect()
    }
    /// Residuals per observation (2 for an image point): the robust loss acts on their norm.
    fn residuals_per_observation(&self) -> usize {
        1
    }
}

/// Fills `jac` with the central-difference Jacobian of `residuals` at `x`, step `h` per
/// parameter (for models too tangled to differentiate by hand, such as a closed linkage).
pub fn numeric_jacobian(
    residuals: &dyn Fn(&[f64], &mut [f64]),
    x: &[f64],
    h: f64,
    jac: &mut DMatrix<f64>,
) {
    let m = jac.nrows();
    let (mut plus, mut minus) = (vec![0.0; m], vec![0.0; m]);
    let mut xs = x.to_vec();
    for j in 0..x.len() {
        xs[j] = x[j] + h;
        residuals(&xs, &mut plus);
        xs[j] = x[j] - h;
        residuals(&xs, &mut minus);
        xs[j] = x[j];
        for i in 0..m {
            jac[(i, j)] = (plus[i] - minus[i]) / (2.0 * h);
        }
    }
}

/// A problem given by its residual function alone, its Jacobian by [`numeric_jacobian`] (for
/// small fits whose derivatives are not worth writing out).
pub struct NumericProblem<F> {
    /// Number of parameters.
    pub parameters: usize,
    /// Number of residuals.
    pub residuals: usize,
    /// Residuals per observation (see [`LeastSquares::residuals_per_observation`]).
    pub per_observation: usize,
    /// Central-difference step per parameter.
    pub step: f64,
    /// The residuals at `x` into `r`.
    pub f: F,
}

impl<F: Fn(&[f64], &mut [f64])> LeastSquares for NumericProblem<F> {
    fn parameter_count(&self) -> usize {
        self.parameters
    }
    fn residual_count(&self) -> usize {
        self.residuals
    }
    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        (self.f)(x, r);
        numeric_jacobian(&self.f, x, self.step, jac);
    }
    fn residuals_per_observation(&self) -> usize {
        self.per_observation
    }
}

/// The loss applied to each observation's residual norm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    /// Plain least squares.
    Squared,
    /// Huber: quadratic up to `delta`, linear beyond (for bad corners).
    Huber {
        /// The norm at which the loss turns linear.
        delta: f64,
    },
}

/// Settings of [`levenberg_marquardt`].
#[derive(Debug, Clone, PartialEq)]
pub struct LmOptions {
    /// Largest number of iterations.
    pub max_iterations: usize,
    /// Stop when the cost falls by less than this share.
    pub relative_tolerance: f64,
    /// Starting damping.
    pub initial_lambda: f64,
    /// Lower and upper bound per parameter (±∞ for none; equal bounds fix a parameter).
    pub bounds: Vec<(f64, f64)>,
    /// Largest |δᵢ| per parameter in one step.
    pub step_bound: Vec<f64>,
    /// Robust loss.
    pub loss: Loss,
}

impl LmOptions {
    /// Defaults for `n` parameters: no bounds, steps up to 1e6, plain least squares.
    pub fn new(n: usize) -> Self {
        Self {
            max_iterations: 200,
            relative_tolerance: 1e-14,
            initial_lambda: 1e-3,
            bounds: vec![(f64::NEG_INFINITY, f64::INFINITY); n],
            step_bound: vec![1e6; n],
            loss: Loss::Squared,
        }
    }
}

/// The result of [`levenberg_marquardt`].
#[derive(Debug, Clone, PartialEq)]
pub struct LmReport {
    /// Parameters at the optimum.
    pub x: Vec<f64>,
    /// Residuals at the optimum.
    pub residuals: Vec<f64>,
    /// Σ r² at the optimum (without the robust weights).
    pub sum_squares: f64,
    /// Iterations taken.
    pub iterations: usize,
    /// Whether the relative tolerance was reached.
    pub converged: bool,
    /// Standard deviation of every parameter from σ²(JᵀJ)⁻¹ over the free parameters, with
    /// σ² = Σr² / (residuals − free parameters); zero for fixed ones.
    pub std_dev: Vec<f64>,
}

fn weights(problem: &dyn LeastSquares, r: &[f64], loss: Loss) -> Vec<f64> {
    let k = problem.residuals_per_observation().max(1);
    let mut w = vec![1.0; r.len()];
    if let Loss::Huber { delta } = loss {
        for (chunk, wc) in r.chunks(k).zip(w.chunks_mut(k)) {
            let norm = chunk.iter().map(|v| v * v).sum::<f64>().sqrt();
            let weight = if norm <= delta { 1.0 } else { delta / norm };
            wc.fill(weight);
        }
    }
    w
}

fn robust_cost(problem: &dyn LeastSquares, r: &[f64], loss: Loss) -> f64 {
    let k = problem.residuals_per_observation().max(1);
    r.chunks(k)
        .map(|c| {
            let s = c.iter().map(|v| v * v).sum::<f64>();
            match loss {
                Loss::Squared => s,
                Loss::Huber { delta } => {
                    let n = s.sqrt();
                    if n <= delta {
                        s
                    } else {
                        2.0 * delta * n - delta * delta
                    }
                }
            }
        })
        .sum()
}

/// Solves one damped step min ½δᵀHδ + gᵀδ, lower ≤ δ ≤ upper, over the free parameters.
///
/// The unconstrained minimiser (a Cholesky solve) is the answer when it is inside the box.
/// Otherwise Clarabel solves the QP with the bounds that the previous solution broke (far-away
/// bounds only harm the interior-point scaling), adding broken bounds until none is, in
/// variables scaled to unit curvature; the result is then polished on its active set.
fn qp_step(h: &DMatrix<f64>, g: &DVector<f64>, lower: &[f64], upper: &[f64]) -> Result<Vec<f64>> {
    let n = g.len();
    let inside = |d: &[f64], j: usize| d[j] >= lower[j] && d[j] <= upper[j];
    let mut d: Vec<f64> = match h.clone().cholesky() {
        Some(ch) => ch.solve(&(-g)).iter().copied().collect(),
        None => vec![f64::INFINITY; n],
    };
    if (0..n).all(|j| inside(&d, j)) {
        return Ok(d);
    }
    let scale: Vec<f64> = (0..n).map(|j| 1.0 / h[(j, j)].max(1e-300).sqrt()).collect();
    let hs = DMatrix::from_fn(n, n, |i, j| h[(i, j)] * scale[i] * scale[j]);
    let gs = DVector::from_fn(n, |i, _| g[i] * scale[i]);
    let mut active = vec![false; n];
    for _ in 0..=n {
        let mut any_new = false;
        for j in 0..n {
            if !inside(&d, j) && !active[j] {
                active[j] = true;
                any_new = true;
            }
        }
        if !any_new {
            break;
        }
        let bound = |b: &[f64], j: usize| if active[j] { b[j] / scale[j] } else { f64::NAN };
        let ls: Vec<f64> = (0..n).map(|j| bound(lower, j)).collect();
        let us: Vec<f64> = (0..n).map(|j| bound(upper, j)).collect();
        let z = clarabel_qp(&hs, &gs, &ls, &us)?;
        d = z.iter().zip(&scale).map(|(z, s)| z * s).collect();
    }
    let d: Vec<f64> = d
        .iter()
        .enumerate()
        .map(|(j, v)| v.clamp(lower[j], upper[j]))
        .collect();
    Ok(polish(h, g, lower, upper, d))
}

/// Refines an interior-point solution: the variables it put on a bound are set exactly there,
/// and the rest solve the reduced system exactly (kept only if they stay inside the box).
fn polish(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lower: &[f64],
    upper: &[f64],
    mut d: Vec<f64>,
) -> Vec<f64> {
    let n = d.len();
    let tol = |j: usize| 1e-7 * (upper[j] - lower[j]).abs().min(1.0).max(1e-12);
    let mut on_bound = vec![false; n];
    for j in 0..n {
        if (d[j] - lower[j]).abs() <= tol(j) {
            d[j] = lower[j];
            on_bound[j] = true;
        } else if (upper[j] - d[j]).abs() <= tol(j) {
            d[j] = upper[j];
            on_bound[j] = true;
        }
    }
    let inner: Vec<usize> = (0..n).filter(|&j| !on_bound[j]).collect();
    if inner.is_empty() {
        return d;
    }
    let hr = DMatrix::from_fn(inner.len(), inner.len(), |a, b| h[(inner[a], inner[b])]);
    let rhs = DVector::from_fn(inner.len(), |a, _| {
        let i = inner[a];
        -g[i]
            - (0..n)
                .filter(|&j| on_bound[j])
                .map(|j| h[(i, j)] * d[j])
                .sum::<f64>()
    });
    let Some(sol) = hr.cholesky().map(|c| c.solve(&rhs)) else {
        return d;
    };
    if inner
        .iter()
        .enumerate()
        .any(|(a, &i)| sol[a] < lower[i] || sol[a] > upper[i])
    {
        return d;
    }
    for (a, &i) in inner.iter().enumerate() {
        d[i] = sol[a];
    }
    d
}

/// The box-constrained QP through Clarabel; NaN bounds are left out.
fn clarabel_qp(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lower: &[f64],
    upper: &[f64],
) -> Result<Vec<f64>> {
    let n = g.len();
    let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            let v = h[(i, j)];
            if v != 0.0 {
                pi.push(i);
                pj.push(j);
                pv.push(v);
            }
        }
    }
    let p = CscMatrix::new_from_triplets(n, n, pi, pj, pv);
    // Box rows: δ ≤ upper and −δ ≤ −lower, each as A δ + s = b with s ≥ 0.
    let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for j in 0..n {
        if upper[j].is_finite() {
            ai.push(b.len());
            aj.push(j);
            av.push(1.0);
            b.push(upper[j]);
        }
        if lower[j].is_finite() {
            ai.push(b.len());
            aj.push(j);
            av.push(-1.0);
            b.push(-lower[j]);
        }
    }
    let m = b.len();
    let a = CscMatrix::new_from_triplets(m, n, ai, aj, av);
    let cones = [SupportedConeT::NonnegativeConeT(m)];
    let settings = DefaultSettings {
        verbose: false,
        max_iter: 200,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, g.as_slice(), &a, &b, &cones, settings)
        .map_err(|e| Error::solve(format!("step QP could not be set up: {e}")))?;
    solver.solve();
    // A step that stalled short of the tolerances is still a descent candidate: the caller
    // accepts it only if it lowers the cost, after clamping it into the box.
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved | SolverStatus::InsufficientProgress
            if solver.solution.x.iter().all(|v| v.is_finite()) =>
        {
            Ok(solver.solution.x.clone())
        }
        s => Err(Error::solve(format!("step QP not solved: {s:?}"))),
    }
}

/// Minimises Σ loss(‖rᵢ(x)‖) from `x0` within the bounds of `options`.
pub fn levenberg_marquardt(
    problem: &dyn LeastSquares,
    x0: &[f64],
    options: &LmOptions,
) -> Result<LmReport> {
    let n = problem.parameter_count();
    let m = problem.residual_count();
    if x0.len() != n || options.bounds.len() != n || options.step_bound.len() != n {
        return Err(Error::Internal(format!(
            "solver given {} parameters for a problem of {n}",
            x0.len()
        )));
    }
    if let Some(i) =
        (0..n).find(|&i| !(options.bounds[i].0 <= x0[i] && x0[i] <= options.bounds[i].1))
    {
        return Err(Error::Internal(format!(
            "start value of parameter {i} ({}) outside its bounds {:?}",
            x0[i], options.bounds[i]
        )));
    }
    let free: Vec<usize> = (0..n)
        .filter(|&i| options.bounds[i].0 < options.bounds[i].1)
        .collect();
    let mut x = x0.to_vec();
    let mut r = vec![0.0; m];
    let mut jac = DMatrix::zeros(m, n);
    problem.evaluate(&x, &mut r, &mut jac);
    if r.iter().any(|v| !v.is_finite()) {
        return Err(Error::solve("residuals are not finite at the start"));
    }
    let mut cost = robust_cost(problem, &r, options.loss);
    let mut lambda = options.initial_lambda;
    let mut converged = false;
    let mut iterations = 0;
    let mut r_try = vec![0.0; m];
    let mut jac_try = DMatrix::zeros(m, n);
    while iterations < options.max_iterations {
        iterations += 1;
        let w = weights(problem, &r, options.loss);
        let jf = DMatrix::from_fn(m, free.len(), |i, k| jac[(i, free[k])] * w[i].sqrt());
        let rw = DVector::from_iterator(m, r.iter().zip(&w).map(|(a, b)| a * b.sqrt()));
        let jtj = jf.transpose() * &jf;
        let g = jf.transpose() * rw;
        let mut stepped = false;
        for _ in 0..30 {
            let mut h = jtj.clone();
            for k in 0..free.len() {
                h[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let lower: Vec<f64> = free
                .iter()
                .map(|&i| (options.bounds[i].0 - x[i]).max(-options.step_bound[i]))
                .collect();
            let upper: Vec<f64> = free
                .iter()
                .map(|&i| (options.bounds[i].1 - x[i]).min(options.step_bound[i]))
                .collect();
            let step = qp_step(&h, &g, &lower, &upper)?;
            let mut delta = vec![0.0; n];
            for (k, &i) in free.iter().enumerate() {
                delta[i] = step[k];
            }
            let x_try = problem.retract(&x, &delta);
            problem.evaluate(&x_try, &mut r_try, &mut jac_try);
            let cost_try = robust_cost(problem, &r_try, options.loss);
            if cost_try.is_finite() && cost_try < cost {
                let gain = (cost - cost_try) / cost.max(f64::MIN_POSITIVE);
                x = x_try;
                std::mem::swap(&mut r, &mut r_try);
                std::mem::swap(&mut jac, &mut jac_try);
                cost = cost_try;
                lambda = (lambda / 3.0).max(1e-12);
                stepped = true;
                if gain < options.relative_tolerance {
                    converged = true;
                }
                break;
            }
            lambda *= 4.0;
        }
        if !stepped {
            // No step lowers the cost any more: a minimum to the precision of the arithmetic.
            converged = true;
        }
        if converged {
            break;
        }
    }
    let sum_squares: f64 = r.iter().map(|v| v * v).sum();
    let jf = DMatrix::from_fn(m, free.len(), |i, k| jac[(i, free[k])]);
    let dof = m.saturating_sub(free.len()).max(1) as f64;
    let sigma2 = sum_squares / dof;
    let mut std_dev = vec![0.0; n];
    if let Some(inv) = (jf.transpose() * &jf).try_inverse() {
        for (k, &i) in free.iter().enumerate() {
            std_dev[i] = (sigma2 * inv[(k, k)]).max(0.0).sqrt();
        }
    }
    Ok(LmReport {
        x,
        residuals: r,
        sum_squares,
        iterations,
        converged,
        std_dev,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock as least squares: r = (10(y − x²), 1 − x).
    struct Rosenbrock;
    impl LeastSquares for Rosenbrock {
        fn parameter_count(&self) -> usize {
            2
        }
        fn residual_count(&self) -> usize {
            2
        }
        fn evaluate(&self, x: &[f64], r: &mut [f64], j: &mut DMatrix<f64>) {
            r[0] = 10.0 * (x[1] - x[0] * x[0]);
            r[1] = 1.0 - x[0];
            j[(0, 0)] = -20.0 * x[0];
            j[(0, 1)] = 10.0;
            j[(1, 0)] = -1.0;
            j[(1, 1)] = 0.0;
        }
    }

    #[test]
    fn box_qp_step_is_exact_on_its_active_set() {
        let h = DMatrix::from_row_slice(2, 2, &[101.0, -100.0, -100.0, 100.0]);
        let g = DVector::from_vec(vec![-0.248, -0.252]);
        // The Rosenbrock model at (0.5, 0.2475) with x held at its bound 0.5: Clarabel alone
        // reaches the interior-point tolerance; the step is exact on the active set, also with
        // the far bounds (±1e6) that once spoiled the interior-point scaling.
        let x = clarabel_qp(&h, &g, &[-2.5, -10.0], &[0.0, 10.0]).unwrap();
        assert!(x[0].abs() < 1e-6 && (x[1] - 0.00252).abs() < 1e-6, "{x:?}");
        let step = qp_step(&h, &g, &[-2.5, -1e6], &[0.0, 1e6]).unwrap();
        assert_eq!(step[0], 0.0, "{step:?}");
        assert!((step[1] - 0.00252).abs() < 1e-12, "{step:?}");
    }

    #[test]
    fn finds_the_rosenbrock_minimum() {
        let rep = levenberg_marquardt(&Rosenbrock, &[-1.2, 1.0], &LmOptions::new(2)).unwrap();
        assert!(
            (rep.x[0] - 1.0).abs() < 1e-8 && (rep.x[1] - 1.0).abs() < 1e-8,
            "{:?}",
            rep.x
        );
    }

    #[test]
    fn bounds_hold_exactly() {
        let mut o = LmOptions::new(2);
        o.bounds[0] = (-2.0, 0.5);
        let rep = levenberg_marquardt(&Rosenbrock, &[-1.2, 1.0], &o).unwrap();
        assert!(rep.x[0] <= 0.5, "{:?}", rep.x);
        // On the bound x = 0.5 the best y is 0.25.
        assert!(
            (rep.x[0] - 0.5).abs() < 1e-7 && (rep.x[1] - 0.25).abs() < 1e-6,
            "{:?}",
            rep.x
        );
    }

    #[test]
    fn fixed_parameters_do_not_move() {
        let mut o = LmOptions::new(2);
        o.bounds[1] = (1.0, 1.0);
        let rep = levenberg_marquardt(&Rosenbrock, &[0.5, 1.0], &o).unwrap();
        assert_eq!(rep.x[1], 1.0);
        assert!((rep.x[0] - 1.0).abs() < 1e-6, "{:?}", rep.x);
    }
}
