//! Trueness of a reconstruction against a reference mesh, as ISO 12836 / ISO 20896 studies
//! report it: the signed distance of every measured point to the reference surface (positive
//! outside, along the surface normal), its RMS, mean absolute value, percentiles and the shares
//! within ±25, 50 and 100 µm; the share of the reference surface that the points cover; and,
//! optionally, all of it after a best-fit (point-to-plane ICP) alignment.

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::formats::{PoseJson, Versioned};

use crate::mesh::TriangleMesh;

/// Closest point of triangle (a, b, c) to p (Ericson, Real-Time Collision Detection 5.1.5).
pub fn closest_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// A uniform grid of items (triangles or points) by their bounding boxes, stored sparsely: a
/// surface occupies a vanishing share of its bounding volume's cells.
struct Grid {
    origin: Point3<f64>,
    cell: f64,
    dims: [usize; 3],
    cells: crate::cellhash::FastMap<usize, Vec<u32>>,
}

impl Grid {
    fn new(boxes: &[(Point3<f64>, Point3<f64>)], cell: f64) -> Self {
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        for (a, b) in boxes {
            lo = lo.inf(a);
            hi = hi.sup(b);
        }
        let ext = hi - lo;
        let cell = cell.max(ext.max() / 4096.0).max(1e-9);
        let dims = [0, 1, 2].map(|k| ((ext[k] / cell).floor() as usize + 1).max(1));
        let mut g = Self {
            origin: lo,
            cell,
            dims,
            cells: Default::default(),
        };
        for (i, (a, b)) in boxes.iter().enumerate() {
            let (ia, ib) = (g.index(a), g.index(b));
            for z in ia[2]..=ib[2] {
                for y in ia[1]..=ib[1] {
                    for x in ia[0]..=ib[0] {
                        let k = g.flat([x, y, z]);
                        g.cells.entry(k).or_default().push(i as u32);
                    }
                }
            }
        }
        g
    }
    fn index(&self, p: &Point3<f64>) -> [usize; 3] {
        [0, 1, 2].map(|k| {
            (((p[k] - self.origin[k]) / self.cell).floor().max(0.0) as usize).min(self.dims[k] - 1)
        })
    }
    fn flat(&self, i: [usize; 3]) -> usize {
        (i[2] * self.dims[1] + i[1]) * self.dims[0] + i[0]
    }
    /// Visits the items of the cells within `ring` cells of p's cell (Chebyshev shell `ring`),
    /// in z, y, x order; only the shell's own cells are visited (6·(2r+1)² of them, not the
    /// (2r+1)³ of the block).
    fn shell(&self, p: &Point3<f64>, ring: usize, mut f: impl FnMut(u32)) {
        let c = self.index(p);
        let r = ring as isize;
        let in_grid = |k: usize, q: isize| q >= 0 && q < self.dims[k] as isize;
        for dz in -r..=r {
            let z = c[2] as isize + dz;
            if !in_grid(2, z) {
                continue;
            }
            for dy in -r..=r {
                let y = c[1] as isize + dy;
                if !in_grid(1, y) {
                    continue;
                }
                // Inside the shell's z and y faces every x is on the shell; elsewhere only the
                // two x faces are.
                let full = dz.abs() == r || dy.abs() == r;
                let step = if full || r == 0 { 1 } else { 2 * r as usize };
                for dx in (-r..=r).step_by(step) {
                    let x = c[0] as isize + dx;
                    if !in_grid(0, x) {
                        continue;
                    }
                    if let Some(items) = self
                        .cells
                        .get(&self.flat([x as usize, y as usize, z as usize]))
                    {
                        for &i in items {
                            f(i);
                        }
                    }
                }
            }
        }
    }

    /// A lower bound on the distance from `p` to anything in a cell beyond `ring` shells of
    /// p's cell: along some axis such a cell lies `ring` cells past p's own, on top of how far
    /// p lies outside the grid along each axis.
    fn beyond(&self, p: &Point3<f64>, ring: usize) -> f64 {
        let gap: [f64; 3] = [0, 1, 2].map(|k| {
            let lo = self.origin[k];
            let hi = lo + self.dims[k] as f64 * self.cell;
            (lo - p[k]).max(p[k] - hi).max(0.0)
        });
        let all: f64 = gap.iter().map(|g| g * g).sum();
        (0..3)
            .map(|k| all - gap[k] * gap[k] + (gap[k] + ring as f64 * self.cell).powi(2))
            .fold(f64::INFINITY, f64::min)
            .sqrt()
    }

    fn max_ring(&self) -> usize {
        self.dims.iter().copied().max().unwrap_or(1)
    }
}

/// Fine-grid shells searched before a query falls back to the coarse grid.
const FINE_RINGS: usize = 6;

/// The reference surface with its search grids: a fine one for points near the surface and a
/// coarse one (16× the cell) for outliers, whose search on the fine grid would visit a great
/// many empty cells.
pub struct Reference<'a> {
    mesh: &'a TriangleMesh,
    grid: Grid,
    coarse: Grid,
}

impl<'a> Reference<'a> {
    /// Indexes `mesh` for closest-point queries.
    pub fn new(mesh: &'a TriangleMesh) -> Self {
        let boxes: Vec<_> = (0..mesh.triangles.len())
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                (a.inf(&b).inf(&c), a.sup(&b).sup(&c))
            })
            .collect();
        let mean_edge = (0..mesh.triangles.len())
            .map(|t| mesh.area(t).sqrt())
            .sum::<f64>()
            / mesh.triangles.len().max(1) as f64;
        Self {
            mesh,
            grid: Grid::new(&boxes, 2.0 * mean_edge),
            coarse: Grid::new(&boxes, 32.0 * mean_edge),
        }
    }

    /// The nearest item of `grid` to `p` found within `max_ring` shells, if it is provably the
    /// nearest.
    fn search(
        &self,
        grid: &Grid,
        p: &Point3<f64>,
        max_ring: usize,
    ) -> Option<(f64, Point3<f64>, usize)> {
        let mut best: Option<(f64, Point3<f64>, usize)> = None;
        for ring in 0..=max_ring.min(grid.max_ring()) {
            grid.shell(p, ring, |t| {
                let [a, b, c] = self.mesh.corners(t as usize);
                let q = closest_on_triangle(p, &a, &b, &c);
                let d = (p - q).norm();
                if best.is_none_or(|(bd, _, _)| d < bd) {
                    best = Some((d, q, t as usize));
                }
            });
            // Everything beyond this shell is at least `beyond` away.
            if best.is_some_and(|(d, _, _)| d <= grid.beyond(p, ring)) {
                return best;
            }
        }
        // The whole grid was searched: the best found is the nearest.
        if max_ring >= grid.max_ring() {
            best
        } else {
            None
        }
    }

    /// Signed distance of p to the surface (positive on the side the normals face), the closest
    /// point and its triangle.
    pub fn closest(&self, p: &Point3<f64>) -> Option<(f64, Point3<f64>, usize)> {
        let (d, q, t) = self
            .search(&self.grid, p, FINE_RINGS)
            .or_else(|| self.search(&self.coarse, p, usize::MAX))?;
        let sign = if (p - q).dot(&self.mesh.normal(t)) < 0.0 {
            -1.0
        } else {
            1.0
        };
        Some((sign * d, q, t))
    }
}

/// Settings of [`trueness`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruenessOptions {
    /// Align the points to the reference first (point-to-plane ICP).
    pub best_fit: bool,
    /// A reference sample counts as covered when a point lies within this distance, mm.
    pub coverage_radius_mm: f64,
    /// Reference samples per mm² for the coverage estimate.
    pub coverage_density_per_mm2: f64,
}

impl Default for TruenessOptions {
    fn default() -> Self {
        Self {
            best_fit: false,
            coverage_radius_mm: 0.1,
            coverage_density_per_mm2: 25.0,
        }
    }
}

/// The figures of a trueness comparison (distances in mm).
#[derive(Debug, Clone, PartialEq)]
pub struct TruenessReport {
    /// Points compared.
    pub points: usize,
    /// RMS of the signed distances.
    pub rms_mm: f64,
    /// Mean of the absolute distances.
    pub mean_abs_mm: f64,
    /// Mean of the signed distances (a bias).
    pub mean_signed_mm: f64,
    /// Percentiles 50, 90, 95, 99 of the absolute distances.
    pub abs_percentiles_mm: [f64; 4],
    /// Shares of points within ±25, ±50 and ±100 µm.
    pub within: [f64; 3],
    /// Share of the reference surface area with a point within the coverage radius.
    pub coverage: f64,
    /// The alignment applied (identity without best fit): `T_reference_points`.
    pub alignment: Isometry3<f64>,
}

impl TruenessReport {
    /// The report as its file (`arch3d-trueness/1`).
    pub fn to_file(&self) -> TruenessFile {
        let [p50, p90, p95, p99] = self.abs_percentiles_mm;
        let [um25, um50, um100] = self.within;
        TruenessFile {
            format: TruenessFile::FORMAT.into(),
            points: self.points,
            rms_mm: self.rms_mm,
            mean_abs_mm: self.mean_abs_mm,
            mean_signed_mm: self.mean_signed_mm,
            abs_percentiles_mm: Percentiles { p50, p90, p95, p99 },
            within: Within { um25, um50, um100 },
            coverage: self.coverage,
            alignment: PoseJson::of(&self.alignment),
        }
    }

    /// Why a best fit onto `reference` is not to be trusted, or `None`: one that leaves an RMS
    /// above a hundredth of the reference's size has not found the surface (ICP converges to
    /// the nearest minimum from wherever the cloud starts).
    pub fn doubtful_fit(&self, reference: &TriangleMesh) -> Option<String> {
        let (lo, hi) = reference.vertices.iter().fold(
            (
                Point3::from([f64::INFINITY; 3]),
                Point3::from([f64::NEG_INFINITY; 3]),
            ),
            |(lo, hi), v| (lo.inf(v), hi.sup(v)),
        );
        let size = (hi - lo).norm();
        (!(self.rms_mm <= 0.01 * size)).then(|| {
            format!(
                "after the best fit the RMS is {:.3} mm, more than 1 % of the reference's {size:.1} mm: \
                 the fit has likely not found the surface; start the cloud near the reference (or fit without --best-fit)",
                self.rms_mm
            )
        })
    }

    /// A short human summary: distances in µm below a millimetre, in mm above.
    pub fn summary(&self) -> String {
        format!(
            "{} points: RMS {}, mean |d| {}, bias {}, p90 {}; within ±25/50/100 µm: {:.1} / {:.1} / {:.1} %; reference covered {:.1} %",
            self.points,
            length(self.rms_mm, false),
            length(self.mean_abs_mm, false),
            length(self.mean_signed_mm, true),
            length(self.abs_percentiles_mm[1], false),
            100.0 * self.within[0],
            100.0 * self.within[1],
            100.0 * self.within[2],
            100.0 * self.coverage
        )
    }
}

/// `mm` for a person: µm to 0.1 below a millimetre, mm to 0.001 above; with `signed` a sign
/// always.
fn length(mm: f64, signed: bool) -> String {
    match (mm.abs() < 1.0, signed) {
        (true, false) => format!("{:.1} µm", 1e3 * mm),
        (true, true) => format!("{:+.1} µm", 1e3 * mm),
        (false, false) => format!("{mm:.3} mm"),
        (false, true) => format!("{mm:+.3} mm"),
    }
}

/// `arch3d-trueness/1`: a [`TruenessReport`] as written to disk (distances in mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruenessFile {
    /// `arch3d-trueness/1`.
    pub format: String,
    /// Points compared.
    pub points: usize,
    /// RMS of the signed distances.
    pub rms_mm: f64,
    /// Mean of the absolute distances.
    pub mean_abs_mm: f64,
    /// Mean of the signed distances (a bias).
    pub mean_signed_mm: f64,
    /// Percentiles of the absolute distances.
    pub abs_percentiles_mm: Percentiles,
    /// Shares of points within ±25, ±50 and ±100 µm.
    pub within: Within,
    /// Share of the reference surface area with a point within the coverage radius.
    pub coverage: f64,
    /// The alignment applied, `T_reference_points` (identity without best fit).
    pub alignment: PoseJson,
}

impl Versioned for TruenessFile {
    const FORMAT: &'static str = "arch3d-trueness/1";
}

/// Percentiles 50, 90, 95 and 99 of absolute distances, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Percentiles {
    pub p50: f64,
    pub p90: f64,
    pub p95: f64,
    pub p99: f64,
}

/// Shares of points within ±25, ±50 and ±100 µm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Within {
    /// Within ±25 µm.
    #[serde(rename = "25um")]
    pub um25: f64,
    /// Within ±50 µm.
    #[serde(rename = "50um")]
    pub um50: f64,
    /// Within ±100 µm.
    #[serde(rename = "100um")]
    pub um100: f64,
}

/// Point-to-plane ICP of `points` onto the reference: `T_reference_points`.
fn best_fit(reference: &Reference, points: &[Point3<f64>]) -> Isometry3<f64> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut t = Isometry3::identity();
    for _ in 0..50 {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let matches: Vec<_> = arch3d_kernels::par::map(points, threads, |p| {
            let q = t * p;
            reference
                .closest(&q)
                .map(|(d, c, tri)| (q, c, reference.mesh.normal(tri), d.abs()))
        })
        .into_iter()
        .flatten()
        .collect();
        // Trim the worst tenth: outliers and points beyond the reference's border.
        let mut ds: Vec<f64> = matches.iter().map(|m| m.3).collect();
        ds.sort_by(f64::total_cmp);
        let cut = ds.get(ds.len() * 9 / 10).copied().unwrap_or(f64::INFINITY);
        for (q, c, n, d) in matches {
            if d > cut {
                continue;
            }
            let j = Vector6::new(
                q.coords.cross(&n).x,
                q.coords.cross(&n).y,
                q.coords.cross(&n).z,
                n.x,
                n.y,
                n.z,
            );
            let r = (q - c).dot(&n);
            h += j * j.transpose();
            g += j * r;
        }
        let Some(step) = h.cholesky().map(|ch| ch.solve(&(-g))) else {
            break;
        };
        let dt = Isometry3::from_parts(
            Translation3::new(step[3], step[4], step[5]),
            UnitQuaternion::from_scaled_axis(Vector3::new(step[0], step[1], step[2])),
        );
        t = dt * t;
        if step.norm() < 1e-10 {
            break;
        }
    }
    t
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Points the best fit uses at most.
const BEST_FIT_POINTS: usize = 100_000;

/// Compares `points` with the reference `mesh`; coverage is of the whole reference.
pub fn trueness(
    points: &[Point3<f64>],
    mesh: &TriangleMesh,
    options: &TruenessOptions,
) -> TruenessReport {
    trueness_with_coverage(points, mesh, None, options)
}

/// Compares `points` with the reference `mesh`; coverage is measured over `coverage_of` (the
/// part of the reference a scan could see, for example) instead of the whole reference.
pub fn trueness_with_coverage(
    points: &[Point3<f64>],
    mesh: &TriangleMesh,
    coverage_of: Option<&TriangleMesh>,
    options: &TruenessOptions,
) -> TruenessReport {
    let reference = Reference::new(mesh);
    let alignment = if options.best_fit {
        // An evenly strided subset fits as well as the whole cloud, at a fraction of the cost.
        let stride = points.len().div_ceil(BEST_FIT_POINTS).max(1);
        let subset: Vec<Point3<f64>> = points.iter().step_by(stride).copied().collect();
        best_fit(&reference, &subset)
    } else {
        Isometry3::identity()
    };
    let aligned: Vec<Point3<f64>> = points.iter().map(|p| alignment * p).collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let d: Vec<f64> =
        arch3d_kernels::par::map(&aligned, threads, |p| reference.closest(p).map(|c| c.0))
            .into_iter()
            .flatten()
            .collect();
    let n = d.len().max(1) as f64;
    let mut abs: Vec<f64> = d.iter().map(|v| v.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let share = |lim: f64| abs.iter().filter(|v| **v <= lim).count() as f64 / n;
    let target = coverage_of.unwrap_or(mesh);
    let covered_share = coverage(&aligned, target, options);
    TruenessReport {
        points: d.len(),
        rms_mm: (d.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        mean_abs_mm: abs.iter().sum::<f64>() / n,
        mean_signed_mm: d.iter().sum::<f64>() / n,
        abs_percentiles_mm: [
            percentile(&abs, 0.5),
            percentile(&abs, 0.9),
            percentile(&abs, 0.95),
            percentile(&abs, 0.99),
        ],
        within: [share(0.025), share(0.05), share(0.1)],
        coverage: covered_share,
        alignment,
    }
}

/// The densest coverage lattice of one triangle: 64 samples a side (2,080 samples).
const MAX_LATTICE: usize = 64;

/// The share of `target`'s area within `options.coverage_radius_mm` of some point: the surface
/// is sampled at `options.coverage_density_per_mm2`, each sample standing for its area.
pub fn coverage(points: &[Point3<f64>], target: &TriangleMesh, options: &TruenessOptions) -> f64 {
    let aligned = points;
    // Coverage: area-weighted samples of the reference, each covered when a point is near.
    let boxes: Vec<_> = aligned.iter().map(|p| (*p, *p)).collect();
    let cloud = Grid::new(&boxes, options.coverage_radius_mm.max(1e-6));
    let triangles: Vec<usize> = (0..target.triangles.len()).collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    // (covered, total) area of each triangle's samples.
    let areas = arch3d_kernels::par::map(&triangles, threads, |&t| {
        let [a, b, c] = target.corners(t);
        let area = target.area(t);
        // At most MAX_LATTICE² / 2 samples a triangle, so that the cost grows with the
        // triangles and not with their area (a reference of a few huge triangles).
        let k = ((area * options.coverage_density_per_mm2).sqrt().ceil() as usize)
            .clamp(1, MAX_LATTICE);
        let w = area / (k * (k + 1) / 2) as f64;
        let mut covered = 0.0;
        // A k×k barycentric lattice of sample points, each standing for area / k².
        for i in 0..k {
            for j in 0..k - i {
                let (u, v) = (
                    (i as f64 + 1.0 / 3.0) / k as f64,
                    (j as f64 + 1.0 / 3.0) / k as f64,
                );
                let s = a + (b - a) * u + (c - a) * v;
                let mut hit = false;
                cloud.shell(&s, 0, |i| {
                    hit |= (aligned[i as usize] - s).norm() <= options.coverage_radius_mm
                });
                if !hit {
                    cloud.shell(&s, 1, |i| {
                        hit |= (aligned[i as usize] - s).norm() <= options.coverage_radius_mm
                    });
                }
                if hit {
                    covered += w;
                }
            }
        }
        (covered, w * (k * (k + 1) / 2) as f64)
    });
    let (covered, total) = areas
        .iter()
        .fold((0.0, 0.0), |(c, t), (dc, dt)| (c + dc, t + dt));
    if total > 0.0 {
        covered / total
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bumpy 20 × 20 mm sheet of 800 triangles.
    fn sheet() -> TriangleMesh {
        TriangleMesh::height_field((21, 21), 1.0, [0.0, 0.0], |x, y| {
            0.3 * (x / 3.0).sin() * (y / 4.0).cos()
        })
    }

    /// The nearest point by visiting every triangle.
    fn brute_force(m: &TriangleMesh, p: &Point3<f64>) -> f64 {
        (0..m.triangles.len())
            .map(|t| {
                let [a, b, c] = m.corners(t);
                (p - closest_on_triangle(p, &a, &b, &c)).norm()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Near and far points alike get the exact nearest distance (the far ones, outside the
    /// grids, by the bound that counts how far outside they are).
    #[test]
    fn closest_is_exact_near_and_far() {
        let m = sheet();
        let r = Reference::new(&m);
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for scale in [1.0, 30.0, 1e4] {
            for _ in 0..200 {
                let p = Point3::new(
                    10.0 + scale * (next() - 0.5),
                    10.0 + scale * (next() - 0.5),
                    scale * (next() - 0.5),
                );
                let (d, _, _) = r.closest(&p).expect("a nearest triangle");
                let want = brute_force(&m, &p);
                assert!(
                    (d.abs() - want).abs() <= 1e-9 * want.max(1.0),
                    "{p:?}: {d} vs {want}"
                );
            }
        }
    }

    /// One triangle of half a square metre is sampled at most 2,080 times, not 25 per mm², and
    /// its covered share stays area-weighted.
    #[test]
    fn coverage_of_a_huge_triangle_is_bounded_and_area_weighted() {
        let mut m = TriangleMesh::default();
        m.vertices = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1000.0, 0.0, 0.0),
            Point3::new(0.0, 1000.0, 0.0),
        ];
        m.triangles = vec![[0, 1, 2]];
        // Points on a 1-mm grid over the half x < 500 of the triangle.
        let mut points = Vec::new();
        for i in 0..500 {
            for j in 0..1000 - i {
                points.push(Point3::new(i as f64 + 0.5, j as f64 + 0.5, 0.0));
            }
        }
        let options = TruenessOptions {
            coverage_radius_mm: 8.0,
            ..TruenessOptions::default()
        };
        let share = coverage(&points, &m, &options);
        // The half x < 500 of the triangle holds 3/4 of its area.
        assert!((share - 0.75).abs() < 0.03, "coverage {share}");
    }
}
