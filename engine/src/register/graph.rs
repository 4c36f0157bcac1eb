//! Every view registered together: pairwise ICP over each pair that overlaps, then one
//! refinement of all poses over the pairs' correspondences (a pose graph whose edges are
//! point-to-plane constraints, loops closed wherever views overlap), so that error does not
//! pile up from one view to the next. The anchor view keeps its pose and fixes the frame.

use arch3d_kernels::nn::{nearest_cpu, GridSpec, PointGrid};
use arch3d_kernels::Compute;
use nalgebra::{DMatrix, Isometry3, Point3, Vector3};

use super::icp::{register_pair, rigid34, IcpOptions};
use crate::calib::params::{pack_pose, step_pose, unpack_pose};
use crate::scan::Cancel;
use crate::solve::{levenberg_marquardt, LeastSquares, LmOptions, Loss};
use crate::{Error, Result};

/// One view: its points and normals in its own frame (mm; w > 0 where valid).
#[derive(Debug, Clone, Copy)]
pub struct ViewCloud<'a> {
    /// A name for messages (a file name).
    pub name: &'a str,
    /// Points.
    pub points: &'a [[f32; 4]],
    /// Normals, one per point.
    pub normals: &'a [[f32; 4]],
}

impl<'a> ViewCloud<'a> {
    /// One view per (points, normals) of `clouds`, named by `names` in the same order.
    pub fn list(
        clouds: &'a [(Vec<[f32; 4]>, Vec<[f32; 4]>)],
        names: &'a [String],
    ) -> Vec<ViewCloud<'a>> {
        clouds
            .iter()
            .zip(names)
            .map(|((points, normals), name)| ViewCloud {
                name,
                points,
                normals,
            })
            .collect()
    }
}

/// How the views are registered.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphOptions {
    /// Pairwise ICP.
    pub icp: IcpOptions,
    /// The smallest share of a pair's source within the finest radius of its target for the
    /// pair to join the graph.
    pub min_overlap: f64,
    /// The largest RMS residual (mm) of a pair that joins the graph.
    pub max_pair_rms_mm: f64,
    /// Correspondences kept per pair for the refinement.
    pub samples_per_pair: usize,
    /// The view whose pose stays as given (when there is no `prior`).
    pub anchor: usize,
    /// How well the given poses are known (a stage's readings): every view is then pulled
    /// towards its given pose by that much, and none is held, so that the whole keeps the
    /// given poses' mean placement and size instead of the anchor's alone.
    pub prior: Option<PosePrior>,
}

/// The standard deviations of the given poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePrior {
    /// Of each translation component (mm).
    pub sigma_mm: f64,
    /// Of each rotation component (rad).
    pub sigma_rad: f64,
}

impl Default for GraphOptions {
    /// ICP's defaults; pairs overlapping by a fifth or more with an RMS residual under a third
    /// of the finest radius (a pair converged onto the wrong surface leaves residuals near
    /// the radius itself); 2000 correspondences a pair (on the bunny, 500 leave the poses
    /// 0.008 mm farther from the reference, 5000 bring them 0.005 mm nearer); view 0 the
    /// anchor.
    fn default() -> Self {
        let icp = IcpOptions::default();
        let finest = icp
            .schedule_mm
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        Self {
            icp,
            min_overlap: 0.2,
            max_pair_rms_mm: finest / 3.0,
            samples_per_pair: 2000,
            anchor: 0,
            prior: None,
        }
    }
}

/// One pair tried.
#[derive(Debug, Clone, PartialEq)]
pub struct PairEdge {
    /// Index of the view moved (the source).
    pub source: usize,
    /// Index of the view it was moved onto (the target).
    pub target: usize,
    /// `T_target_source` from pairwise ICP, when it converged.
    pub t_target_source: Option<Isometry3<f64>>,
    /// RMS residual of the pair (mm), when it converged.
    pub rms_mm: Option<f64>,
    /// Share of the source matched, when it converged.
    pub overlap: Option<f64>,
    /// Why the pair was left out of the graph; `None` when it is in.
    pub rejected: Option<String>,
}

/// The result of [`register_views`].
#[derive(Debug, Clone, PartialEq)]
pub struct ViewsRegistration {
    /// `T_anchor_view` of every view (mm).
    pub poses: Vec<Isometry3<f64>>,
    /// Every pair tried, in the graph or not.
    pub edges: Vec<PairEdge>,
    /// RMS point-to-plane residual over every correspondence of the graph at the end (mm).
    pub rms_mm: f64,
    /// Solver iterations of the refinement.
    pub iterations: usize,
}

/// What [`register_views`] has done, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraphProgress {
    /// `done` of `of` pairs registered.
    Pairs {
        /// Pairs done.
        done: usize,
        /// Pairs to try.
        of: usize,
    },
    /// The joint refinement is running.
    Refining,
}

/// A correspondence of one edge: a source point and its target point with the target's normal,
/// each in its own view's frame.
#[derive(Debug, Clone, Copy)]
struct Correspondence {
    source: Vector3<f64>,
    target: Vector3<f64>,
    normal: Vector3<f64>,
}

struct Edge {
    source: usize,
    target: usize,
    t_target_source: Isometry3<f64>,
    pairs: Vec<Correspondence>,
}

/// The pose graph: poses of every view, 6 parameters each (rotation vector, translation);
/// residual n′·(T_t a − T_s b) with n′ = R_t n, per correspondence.
struct Graph<'a> {
    views: usize,
    edges: &'a [Edge],
    /// The given poses and the scales of their residuals (translation, rotation: the
    /// correspondences' noise over the prior's), when they are a prior.
    prior: Option<(&'a [Isometry3<f64>], f64, f64)>,
}

impl LeastSquares for Graph<'_> {
    fn parameter_count(&self) -> usize {
        6 * self.views
    }
    fn residual_count(&self) -> usize {
        let prior = if self.prior.is_some() {
            6 * self.views
        } else {
            0
        };
        self.edges.iter().map(|e| e.pairs.len()).sum::<usize>() + prior
    }
    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        jac.fill(0.0);
        let poses: Vec<Isometry3<f64>> = (0..self.views).map(|v| unpack_pose(x, 6 * v)).collect();
        let mut row = 0;
        for e in self.edges {
            let (ts, tt) = (&poses[e.source], &poses[e.target]);
            for c in &e.pairs {
                let a = tt * Point3::from(c.target);
                let b = ts * Point3::from(c.source);
                let n = tt.rotation * c.normal;
                r[row] = n.dot(&(a - b));
                // Left steps of T_t move a and n by ω × (·): ∂r/∂ω_t = b × n, ∂r/∂t_t = n;
                // of T_s move b: ∂r/∂ω_s = −(b × n), ∂r/∂t_s = −n.
                let bxn = b.coords.cross(&n);
                for k in 0..3 {
                    jac[(row, 6 * e.target + k)] = bxn[k];
                    jac[(row, 6 * e.target + 3 + k)] = n[k];
                    jac[(row, 6 * e.source + k)] = -bxn[k];
                    jac[(row, 6 * e.source + 3 + k)] = -n[k];
                }
                row += 1;
            }
        }
        // The prior: exp(δ)·given = pose, residual (rotation vector of δ, t − t_given), scaled
        // into the correspondences' units; a left step moves δ's rotation by ω and t by
        // ω × t + δt.
        if let Some((given, s_t, s_r)) = self.prior {
            for (v, (pose, g)) in poses.iter().zip(given).enumerate() {
                let d = (pose.rotation * g.rotation.inverse()).scaled_axis();
                let dt = pose.translation.vector - g.translation.vector;
                let t = pose.translation.vector;
                let tx = crate::calib::params::skew(&t);
                for k in 0..3 {
                    r[row + k] = s_r * d[k];
                    jac[(row + k, 6 * v + k)] = s_r;
                    r[row + 3 + k] = s_t * dt[k];
                    jac[(row + 3 + k, 6 * v + 3 + k)] = s_t;
                    for c in 0..3 {
                        jac[(row + 3 + k, 6 * v + c)] = -s_t * tx[(k, c)];
                    }
                }
                row += 6;
            }
        }
    }
    fn retract(&self, x: &[f64], d: &[f64]) -> Vec<f64> {
        let mut out = x.to_vec();
        for v in 0..self.views {
            out[6 * v..6 * v + 6].copy_from_slice(&step_pose(x, d, 6 * v));
        }
        out
    }
}

/// Up to `count` correspondences of `source` moved by `t_target_source` onto `target`, within
/// `radius` mm, where the target has a normal.
fn correspondences(
    (source, target, normals): (&[[f32; 4]], &[[f32; 4]], &[[f32; 4]]),
    t_target_source: &Isometry3<f64>,
    radius: f32,
    count: usize,
) -> Result<Vec<Correspondence>> {
    let grid = PointGrid::build(target, GridSpec::for_points(target, radius)?);
    let valid = source.iter().filter(|p| p[3] > 0.0).count();
    let stride = (valid / count.max(1)).max(1);
    let matches = nearest_cpu(&grid, source, &rigid34(t_target_source), stride, 1);
    let v = |p: [f32; 4]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    Ok(matches
        .iter()
        .enumerate()
        .filter_map(|(i, m)| {
            let m = (*m)?;
            let n = normals[m.index as usize];
            (n[3] > 0.0).then(|| Correspondence {
                source: v(source[i]),
                target: v(target[m.index as usize]),
                normal: v(n),
            })
        })
        .collect())
}

/// Registers every view together from `initial` (`T_anchor_view` each, for example the stage's
/// placements), on `compute`: pairwise ICP over every pair whose bounding boxes, as placed,
/// come within the coarsest radius of each other, pairs that do not overlap or fit left out
/// (and reported),
/// then a joint refinement over all pairs kept with the anchor fixed. Fails, naming it, when a
/// view overlaps no other.
pub fn register_views(
    compute: &Compute,
    views: &[ViewCloud],
    initial: &[Isometry3<f64>],
    options: &GraphOptions,
    (progress, cancel): (&mut dyn FnMut(GraphProgress), &Cancel),
) -> Result<ViewsRegistration> {
    if views.len() < 2 || initial.len() != views.len() {
        return Err(Error::Usage(format!(
            "{} and {} initial poses: registering views needs at least two, one pose each",
            crate::words::count(views.len(), "view"),
            initial.len()
        )));
    }
    if options.anchor >= views.len() {
        return Err(Error::Usage(format!(
            "anchor view {} of {}",
            options.anchor,
            views.len()
        )));
    }
    let finest = options
        .icp
        .schedule_mm
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let pairs: Vec<(usize, usize)> = (0..views.len())
        .flat_map(|t| (t + 1..views.len()).map(move |s| (s, t)))
        .collect();
    let coarsest = options.icp.schedule_mm.iter().copied().fold(0.0, f64::max);
    let boxes: Vec<([f64; 3], [f64; 3])> = views
        .iter()
        .zip(initial)
        .map(|(v, t)| bounds(v.points, t, coarsest))
        .collect();
    // ICP gives up on a pair as soon as it overlaps less than the graph would keep.
    let icp_options = IcpOptions {
        min_overlap: options.min_overlap.max(options.icp.min_overlap),
        ..options.icp.clone()
    };
    let mut edges = Vec::new();
    let mut graph_edges = Vec::new();
    for (k, &(s, t)) in pairs.iter().enumerate() {
        cancel.check()?;
        progress(GraphProgress::Pairs {
            done: k,
            of: pairs.len(),
        });
        if !overlap(&boxes[s], &boxes[t]) {
            edges.push(PairEdge {
                source: s,
                target: t,
                t_target_source: None,
                rms_mm: None,
                overlap: None,
                rejected: Some(format!(
                    "the views' bounds, placed as given, lie over {coarsest} mm apart"
                )),
            });
            continue;
        }
        let init = initial[t].inverse() * initial[s];
        let (src, dst) = (&views[s], &views[t]);
        let icp = register_pair(
            compute,
            (src.points, dst.points, dst.normals),
            &init,
            &icp_options,
            (&mut |_| {}, cancel),
        );
        let mut edge = PairEdge {
            source: s,
            target: t,
            t_target_source: None,
            rms_mm: None,
            overlap: None,
            rejected: None,
        };
        match icp {
            Err(Error::Cancelled) => return Err(Error::Cancelled),
            Err(e) => edge.rejected = Some(e.to_string()),
            Ok(reg) => {
                edge.t_target_source = Some(reg.t_target_source);
                edge.rms_mm = Some(reg.rms_mm);
                edge.overlap = Some(reg.overlap);
                if reg.overlap < options.min_overlap {
                    edge.rejected = Some(format!(
                        "overlap {:.1} % under {:.0} %",
                        100.0 * reg.overlap,
                        100.0 * options.min_overlap
                    ));
                } else if reg.rms_mm > options.max_pair_rms_mm {
                    edge.rejected = Some(format!(
                        "RMS residual {:.3} mm over {:.3} mm",
                        reg.rms_mm, options.max_pair_rms_mm
                    ));
                } else {
                    graph_edges.push(Edge {
                        source: s,
                        target: t,
                        t_target_source: reg.t_target_source,
                        pairs: correspondences(
                            (src.points, dst.points, dst.normals),
                            &reg.t_target_source,
                            finest as f32,
                            options.samples_per_pair,
                        )?,
                    });
                }
            }
        }
        edges.push(edge);
    }
    progress(GraphProgress::Pairs {
        done: pairs.len(),
        of: pairs.len(),
    });
    check_connected(views, &graph_edges, options.anchor)?;
    progress(GraphProgress::Refining);
    cancel.check()?;
    // The correspondences' noise: the median kept pair's RMS residual.
    let mut pair_rms: Vec<f64> = edges
        .iter()
        .filter(|e| e.rejected.is_none())
        .filter_map(|e| e.rms_mm)
        .collect();
    pair_rms.sort_by(f64::total_cmp);
    let noise = pair_rms.get(pair_rms.len() / 2).copied().unwrap_or(finest);
    let graph = Graph {
        views: views.len(),
        edges: &graph_edges,
        prior: options
            .prior
            .map(|p| (initial, noise / p.sigma_mm, noise / p.sigma_rad)),
    };
    // With a prior the given poses are near the optimum; without, chain the pairs from the
    // anchor.
    let start = if options.prior.is_some() {
        initial.to_vec()
    } else {
        initial_from_edges(initial, &graph_edges, options.anchor)
    };
    let x0: Vec<f64> = start.iter().flat_map(pack_pose).collect();
    let mut lm = LmOptions::new(graph.parameter_count());
    lm.relative_tolerance = 1e-12;
    // Correspondences beyond the finest radius are outliers (a sliver the pair did not share).
    lm.loss = Loss::Huber {
        delta: finest / 3.0,
    };
    if options.prior.is_none() {
        for k in 0..6 {
            let i = 6 * options.anchor + k;
            lm.bounds[i] = (x0[i], x0[i]);
        }
    }
    let rep = levenberg_marquardt(&graph, &x0, &lm)?;
    let correspondences = graph.residual_count() - graph.prior.map_or(0, |_| 6 * views.len());
    let sum_sq: f64 = rep.residuals[..correspondences].iter().map(|r| r * r).sum();
    let n = correspondences.max(1) as f64;
    Ok(ViewsRegistration {
        poses: (0..views.len())
            .map(|v| unpack_pose(&rep.x, 6 * v))
            .collect(),
        edges,
        rms_mm: (sum_sq / n).sqrt(),
        iterations: rep.iterations,
    })
}

/// The bounding box of the valid `points` moved by `t`, grown by `margin` (mm).
fn bounds(points: &[[f32; 4]], t: &Isometry3<f64>, margin: f64) -> ([f64; 3], [f64; 3]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in points.iter().filter(|p| p[3] > 0.0) {
        let q = t * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        for k in 0..3 {
            lo[k] = lo[k].min(q[k] - margin);
            hi[k] = hi[k].max(q[k] + margin);
        }
    }
    (lo, hi)
}

/// Whether two boxes intersect.
fn overlap(a: &([f64; 3], [f64; 3]), b: &([f64; 3], [f64; 3])) -> bool {
    (0..3).all(|k| a.0[k] <= b.1[k] && b.0[k] <= a.1[k])
}

/// An error naming the first view that no kept pair joins to the anchor.
fn check_connected(views: &[ViewCloud], edges: &[Edge], anchor: usize) -> Result<()> {
    let mut reached = vec![false; views.len()];
    reached[anchor] = true;
    let mut changed = true;
    while changed {
        changed = false;
        for e in edges {
            if reached[e.source] != reached[e.target] {
                reached[e.source] = true;
                reached[e.target] = true;
                changed = true;
            }
        }
    }
    match reached.iter().position(|r| !r) {
        None => Ok(()),
        Some(v) => Err(Error::solve(format!(
            "{}: overlaps no view joined to {} (every pair with it was rejected: do the views overlap?)",
            views[v].name, views[anchor].name
        ))),
    }
}

/// Starting poses for the refinement: each view reached from the anchor through the kept pairs
/// (breadth first, by pairwise ICP's result), so that the refinement starts near the optimum
/// however far the given poses were. Every view is reached ([`check_connected`] has run).
fn initial_from_edges(
    initial: &[Isometry3<f64>],
    edges: &[Edge],
    anchor: usize,
) -> Vec<Isometry3<f64>> {
    let mut pose: Vec<Option<Isometry3<f64>>> = vec![None; initial.len()];
    pose[anchor] = Some(initial[anchor]);
    let mut queue = std::collections::VecDeque::from([anchor]);
    while let Some(v) = queue.pop_front() {
        for e in edges {
            let (next, t_anchor_next) = match (e.target == v, e.source == v) {
                (true, _) if pose[e.source].is_none() => {
                    (e.source, pose[v].map(|p| p * e.t_target_source))
                }
                (_, true) if pose[e.target].is_none() => {
                    (e.target, pose[v].map(|p| p * e.t_target_source.inverse()))
                }
                _ => continue,
            };
            pose[next] = t_anchor_next;
            queue.push_back(next);
        }
    }
    pose.iter()
        .zip(initial)
        .map(|(p, i)| p.unwrap_or(*i))
        .collect()
}
