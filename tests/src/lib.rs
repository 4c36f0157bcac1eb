//! Helpers for arch3d's end-to-end tests: where the shared data lives, range images of clouds
//! keyed by camera pixel, and the comparison metrics the tests assert on.

pub mod board;
pub mod bunny;

use std::path::PathBuf;

use arch3d_engine::kernels::{Compute, ComputeMode};
use arch3d_engine::ply::{self, CloudPoint};
use nalgebra::Vector3;

/// The shared data root: `ARCH3D_SHARED`, else `../shared` beside the repository.
pub fn shared_root() -> PathBuf {
    std::env::var_os("ARCH3D_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")))
}

/// A file under the shared data root.
pub fn shared(rel: &str) -> PathBuf {
    shared_root().join(rel)
}

/// A file in this crate's `data/` folder (manifests that point into the shared data).
pub fn manifest(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/data")).join(name)
}

/// True when CI demands a GPU (`ARCH3D_GPU_TESTS=require`): a missing adapter must fail.
pub fn gpu_required() -> bool {
    std::env::var("ARCH3D_GPU_TESTS").is_ok_and(|v| v == "require")
}

/// The GPU path, or `None` (test skipped) when there is no adapter and none is required.
/// Panics when `ARCH3D_GPU_TESTS=require` and no adapter exists.
pub fn gpu_or_skip(test: &str) -> Option<Compute> {
    match Compute::select(ComputeMode::Gpu) {
        Ok(c) => Some(c),
        Err(e) if gpu_required() => panic!("{test}: ARCH3D_GPU_TESTS=require but no GPU: {e}"),
        Err(e) => {
            eprintln!("{test}: skipped, no GPU adapter ({e})");
            None
        }
    }
}

/// Points keyed by camera pixel.
pub struct RangeImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Point at each pixel, row-major.
    pub points: Vec<Option<Vector3<f64>>>,
    /// Unit normal at each pixel, where known.
    pub normals: Vec<Option<Vector3<f64>>>,
}

impl RangeImage {
    /// An empty image.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            points: vec![None; width * height],
            normals: vec![None; width * height],
        }
    }

    /// From reconstructed points.
    pub fn from_cloud(width: usize, height: usize, cloud: &[CloudPoint]) -> Self {
        let mut img = Self::new(width, height);
        for p in cloud {
            let i = p.v as usize * width + p.u as usize;
            img.points[i] = Some(Vector3::new(
                f64::from(p.position[0]),
                f64::from(p.position[1]),
                f64::from(p.position[2]),
            ));
            let n = Vector3::new(
                f64::from(p.normal[0]),
                f64::from(p.normal[1]),
                f64::from(p.normal[2]),
            );
            img.normals[i] = (n.norm() > 0.5).then_some(n);
        }
        img
    }

    /// From a PLY file with x y z u v.
    pub fn from_ply(width: usize, height: usize, path: &std::path::Path) -> Self {
        let v = ply::read_vertices(path).expect("reference PLY reads");
        let col = |n: &str| {
            v.column(n)
                .unwrap_or_else(|| panic!("{}: no property {n}", path.display()))
        };
        let (x, y, z, u, vv) = (col("x"), col("y"), col("z"), col("u"), col("v"));
        let mut img = Self::new(width, height);
        for r in &v.rows {
            let i = r[vv] as usize * width + r[u] as usize;
            img.points[i] = Some(Vector3::new(r[x], r[y], r[z]));
        }
        img
    }

    /// Number of pixels with a point.
    pub fn count(&self) -> usize {
        self.points.iter().filter(|p| p.is_some()).count()
    }

    /// RMS distance of the points of a `k`×`k` neighbourhood to their least-squares plane, or
    /// `None` when fewer than six of its pixels have points.
    pub fn local_plane_rms(&self, index: usize, k: usize) -> Option<f64> {
        let (x0, y0) = ((index % self.width) as i64, (index / self.width) as i64);
        let h = (k / 2) as i64;
        let mut pts = Vec::with_capacity(k * k);
        for dy in -h..=h {
            for dx in -h..=h {
                let (x, y) = (x0 + dx, y0 + dy);
                if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
                    continue;
                }
                if let Some(p) = self.points[y as usize * self.width + x as usize] {
                    pts.push(p);
                }
            }
        }
        // Six points leave three degrees of freedom for the residual (SLStudio's reference is
        // sparse: about one point per stripe edge and row).
        if pts.len() < 6 {
            return None;
        }
        Some(plane_fit(&pts).1)
    }
}

/// Least-squares plane through points: (unit normal, RMS residual).
pub fn plane_fit(pts: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let n = pts.len() as f64;
    let mean = pts.iter().sum::<Vector3<f64>>() / n;
    // The normal is the direction of least spread: the null vector of the centred points.
    let centred = nalgebra::DMatrix::from_fn(pts.len(), 3, |i, k| pts[i][k] - mean[k]);
    let normal = Vector3::from_column_slice(arch3d_engine::solve::null_vector(&centred).as_slice());
    let rms = (pts
        .iter()
        .map(|p| (p - mean).dot(&normal).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    (normal, rms)
}

/// Quantile `q` (0..=1) of a list.
pub fn quantile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    if values.is_empty() {
        return f64::NAN;
    }
    values[((values.len() - 1) as f64 * q).round() as usize]
}

/// A small deterministic random generator for synthetic test data (64-bit LCG, Knuth's MMIX
/// constants); no statistical quality is claimed beyond what noise images need.
pub struct Lcg(pub u64);

impl Lcg {
    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn gauss(&mut self) -> f64 {
        (-2.0 * self.uniform().ln()).sqrt() * (std::f64::consts::TAU * self.uniform()).cos()
    }
}
