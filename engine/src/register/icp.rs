//! Pairwise ICP: a source cloud brought onto a target cloud by Gauss–Newton steps on the
//! normal equations the `icp` kernel sums (point to plane or point to point, Tukey weights),
//! with the correspondence radius narrowed level by level (coarse to fine).

use arch3d_kernels::icp::{IcpSession, Linearisation, Metric, NormalEquations};
use arch3d_kernels::nn::Rigid34;
use arch3d_kernels::Compute;
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::scan::Cancel;
use crate::{Error, Result};

/// How ICP runs.
#[derive(Debug, Clone, PartialEq)]
pub struct IcpOptions {
    /// What is minimised.
    pub metric: Metric,
    /// Correspondence radii in mm, coarse to fine; at each level Tukey's scale is the radius.
    pub schedule_mm: Vec<f64>,
    /// Most Gauss–Newton steps per level.
    pub max_iterations: usize,
    /// The finest level ends when a step turns less than this (rad) …
    pub tolerance_rad: f64,
    /// … and moves less than this (mm).
    pub tolerance_mm: f64,
    /// A coarser level ends when a step moves the source's farthest point by less than this
    /// share of the level's radius (the next level resolves finer).
    pub coarse_tolerance: f64,
    /// The smallest share of the source's valid points matched at the end for the pair to be
    /// taken as overlapping.
    pub min_overlap: f64,
}

impl Default for IcpOptions {
    /// Point to plane over 10, 3 and 1 mm (the schedule the issue benchmarks against
    /// Open3D), 30 steps a level, the finest converged below 1e-6 rad and 1e-4 mm (a tenth
    /// of a micrometre across a 100 mm arch, under a hundredth of a view's noise), coarser
    /// ones when a step moves the
    /// points by under a hundredth of their radius, and at least a tenth of the source
    /// overlapping.
    fn default() -> Self {
        Self {
            metric: Metric::PointToPlane,
            schedule_mm: vec![10.0, 3.0, 1.0],
            max_iterations: 30,
            tolerance_rad: 1e-6,
            tolerance_mm: 1e-4,
            coarse_tolerance: 1e-2,
            min_overlap: 0.1,
        }
    }
}

/// A pair brought together.
#[derive(Debug, Clone, PartialEq)]
pub struct PairRegistration {
    /// `T_target_source`: source coordinates into the target's frame (mm).
    pub t_target_source: Isometry3<f64>,
    /// RMS residual of the matches at the end (mm): along the normals for point to plane.
    pub rms_mm: f64,
    /// Source points matched within the last radius.
    pub matches: usize,
    /// `matches` over the source's valid points.
    pub overlap: f64,
    /// Gauss–Newton steps taken, all levels.
    pub iterations: usize,
    /// Σ w JᵀJ at the end: the information of the increment (ω about `centre_mm`, then v).
    pub information: Matrix6<f64>,
    /// The rotation centre of `information`, in the target frame (mm).
    pub centre_mm: Vector3<f64>,
}

/// One step's state, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpProgress {
    /// Level (0 = coarsest).
    pub level: usize,
    /// The level's radius (mm).
    pub radius_mm: f64,
    /// Step within the level.
    pub iteration: usize,
    /// RMS residual of the matches (mm).
    pub rms_mm: f64,
    /// Matches.
    pub matches: usize,
}

/// The rigid transform as the kernels take it.
pub fn rigid34(t: &Isometry3<f64>) -> Rigid34 {
    let m = t.to_homogeneous();
    Rigid34(std::array::from_fn(|r| {
        std::array::from_fn(|c| m[(r, c)] as f32)
    }))
}

/// The centroid of the valid points (mm).
fn centroid(points: &[[f32; 4]]) -> Option<Vector3<f64>> {
    let (mut sum, mut n) = (Vector3::zeros(), 0usize);
    for p in points.iter().filter(|p| p[3] > 0.0) {
        sum += Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        n += 1;
    }
    (n > 0).then(|| sum / n as f64)
}

/// The Gauss–Newton increment of `ne`: (ω, v) solving (Σ w JᵀJ) δ = −Σ w Jᵀ r.
fn increment(ne: &NormalEquations) -> Option<Vector6<f64>> {
    let h = Matrix6::from_fn(|a, b| ne.jtj[a][b]);
    let g = Vector6::from_column_slice(&ne.jtr);
    h.cholesky().map(|c| -c.solve(&g))
}

/// The transform of increment δ = (ω, v) about `centre`: p ↦ R(ω)(p − c) + c + v.
fn increment_transform(d: &Vector6<f64>, centre: &Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
    let v = Vector3::new(d[3], d[4], d[5]);
    Isometry3::from_parts(Translation3::from(centre + v), rot) * Translation3::from(-centre)
}

/// Shells a coarse level searches: its cells a third of its radius, so that a query whose
/// nearest target is close looks at a ninth of the candidates one radius-wide cell holds.
const COARSE_SHELLS: f64 = 3.0;

/// A level's grid cell (mm): a third of its radius, never finer than the finest level's
/// (whose grid then serves every level below COARSE_SHELLS × finest).
fn level_cell(radius: f64, finest: f64) -> f32 {
    let cell = (radius / COARSE_SHELLS).max(finest) as f32;
    cell * arch3d_kernels::nn::CELL_OVER_RADIUS
}

/// The farthest valid source point, moved by `t`, from the rotation centre (mm): how far a
/// step's rotation moves a point at most, per radian.
fn reach(source: &[[f32; 4]], t: &Isometry3<f64>, centre: &Vector3<f64>) -> f64 {
    source
        .iter()
        .filter(|p| p[3] > 0.0)
        .map(|p| {
            let q = t * nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            (q.coords - centre).norm()
        })
        .fold(0.0, f64::max)
}

/// The error of a pair whose `overlap` at `radius` (mm) is under the least.
fn not_overlapping(
    overlap: f64,
    radius: f64,
    options: &IcpOptions,
    last: &NormalEquations,
) -> Error {
    Error::solve_reached(
        format!(
            "the clouds do not overlap: {:.1} % of the source lies within {radius} mm of the target after ICP (at least {:.0} % needed)",
            100.0 * overlap,
            100.0 * options.min_overlap
        ),
        format!(
            "{} matches, RMS {:.3} mm",
            last.matches,
            (last.sq / last.matches.max(1) as f64).sqrt()
        ),
    )
}

/// The fewest source points a coarse level keeps.
const MIN_COARSE_POINTS: usize = 2000;

/// Which source points a level matches, every k-th: k = radius / finest radius (a level k
/// times coarser resolves the pose k times more coarsely and needs fewer points for it), at
/// most leaving [`MIN_COARSE_POINTS`]; the finest level matches every point.
fn sample_stride(radius: f64, finest: f64, valid: usize) -> u32 {
    let by_radius = (radius / finest).floor().max(1.0) as usize;
    let by_count = (valid / MIN_COARSE_POINTS).max(1);
    by_radius.min(by_count) as u32
}

/// Registers `source` onto `target` (whose `target_normals`, one per point with w > 0 where
/// known, point to plane needs) from `init` (`T_target_source`), on `compute`. Fails when the
/// system is singular (too few matches, a degenerate overlap) or when, at the end, less than
/// `options.min_overlap` of the source overlaps the target.
pub fn register_pair(
    compute: &Compute,
    (source, target, target_normals): (&[[f32; 4]], &[[f32; 4]], &[[f32; 4]]),
    init: &Isometry3<f64>,
    options: &IcpOptions,
    (progress, cancel): (&mut dyn FnMut(IcpProgress), &Cancel),
) -> Result<PairRegistration> {
    let first = *options
        .schedule_mm
        .first()
        .ok_or_else(|| Error::Usage("ICP needs at least one correspondence radius".into()))?;
    if let Some(r) = options
        .schedule_mm
        .iter()
        .find(|r| !(**r > 0.0 && r.is_finite()))
    {
        return Err(Error::Usage(format!(
            "ICP correspondence radius {r} mm: each must be positive"
        )));
    }
    let valid = source.iter().filter(|p| p[3] > 0.0).count();
    let centre = centroid(target)
        .ok_or_else(|| Error::Usage("the target cloud has no valid point".into()))?;
    if valid == 0 {
        return Err(Error::Usage("the source cloud has no valid point".into()));
    }
    let finest = options.schedule_mm.iter().copied().fold(first, f64::min);
    let mut session = IcpSession::new(
        compute,
        (source, target, target_normals),
        level_cell(first, finest),
        first as f32,
    )?;
    let mut t = *init;
    let mut iterations = 0;
    let mut last = NormalEquations::default();
    for (level, &radius) in options.schedule_mm.iter().enumerate() {
        if level > 0 {
            session.set_radius(level_cell(radius, finest), radius as f32)?;
        }
        let last_level = level + 1 == options.schedule_mm.len();
        let reach = reach(source, &t, &centre);
        let stride = sample_stride(radius, finest, valid);
        for iteration in 0..options.max_iterations {
            cancel.check()?;
            let at = Linearisation {
                transform: rigid34(&t),
                centre: [centre.x as f32, centre.y as f32, centre.z as f32],
                tukey_mm: radius as f32,
                metric: options.metric,
                stride,
            };
            let ne = session.normal_equations(&at)?;
            iterations += 1;
            let rms = (ne.sq / ne.matches.max(1) as f64).sqrt();
            progress(IcpProgress {
                level,
                radius_mm: radius,
                iteration,
                rms_mm: rms,
                matches: ne.matches,
            });
            let d = increment(&ne).ok_or_else(|| {
                Error::solve_reached(
                    format!(
                        "ICP at {radius} mm: the matches do not determine the pose (too few, or all on one plane or line)"
                    ),
                    format!("{} matches of {valid} points", ne.matches),
                )
            })?;
            t = increment_transform(&d, &centre) * t;
            last = ne;
            let (turn, shift) = (
                Vector3::new(d[0], d[1], d[2]).norm(),
                Vector3::new(d[3], d[4], d[5]).norm(),
            );
            let done = if last_level {
                turn < options.tolerance_rad && shift < options.tolerance_mm
            } else {
                turn * reach + shift < options.coarse_tolerance * radius
            };
            if done {
                break;
            }
        }
        // A coarser level matches at least as many points as a finer one: when even this one
        // leaves less than the least overlap, the finer ones cannot reach it.
        let level_overlap = (last.matches * stride as usize) as f64 / valid as f64;
        if !last_level && level_overlap < options.min_overlap {
            return Err(not_overlapping(level_overlap, radius, options, &last));
        }
    }
    // The finest level matched every point (stride 1), so the overlap is of the whole source.
    let overlap = last.matches as f64 / valid as f64;
    let rms_mm = (last.sq / last.matches.max(1) as f64).sqrt();
    if !(overlap >= options.min_overlap) {
        return Err(not_overlapping(overlap, finest, options, &last));
    }
    Ok(PairRegistration {
        t_target_source: t,
        rms_mm,
        matches: last.matches,
        overlap,
        iterations,
        information: Matrix6::from_fn(|a, b| last.jtj[a][b]),
        centre_mm: centre,
    })
}
