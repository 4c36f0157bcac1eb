//! CT-to-scan registration: the tooth surface segmented from the patient's CT (a mesh in the
//! CT frame) brought onto the scanned arch, so that a plan made on the CT can be carried into
//! the scanner's frame. A coarse start from three or more picked landmark pairs (a rigid
//! least-squares fit) or from shape alone (centroids and principal axes, each of the four
//! proper axis orders tried), then point-to-plane ICP against the scan's vertex normals.

use std::path::Path;

use arch3d_kernels::Compute;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::icp::{register_pair, IcpOptions, IcpProgress};
use crate::formats::{self, Versioned};
use crate::mesh::TriangleMesh;
use crate::scan::Cancel;
use crate::{Error, Result};

/// A point picked on both surfaces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LandmarkPair {
    /// On the CT surface, CT frame (mm).
    pub ct_mm: [f64; 3],
    /// On the scan, arch frame (mm).
    pub scan_mm: [f64; 3],
}

/// `arch3d-landmarks/1`: landmark pairs for the coarse start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarksFile {
    /// `arch3d-landmarks/1`.
    pub format: String,
    /// Three or more pairs, not all on a line.
    pub pairs: Vec<LandmarkPair>,
}

impl Versioned for LandmarksFile {
    const FORMAT: &'static str = "arch3d-landmarks/1";
}

impl LandmarksFile {
    /// Reads the file at `path`; refuses fewer than three pairs or a non-finite coordinate,
    /// naming the field.
    pub fn load(path: &Path) -> Result<Self> {
        let file: Self = formats::read(path)?;
        if file.pairs.len() < 3 {
            return Err(Error::invalid(
                path,
                "pairs",
                format!("{} pairs: at least 3 are needed", file.pairs.len()),
            ));
        }
        for (i, p) in file.pairs.iter().enumerate() {
            if p.ct_mm.iter().chain(&p.scan_mm).any(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    path,
                    format!("pairs[{i}]"),
                    "a coordinate is not a finite number",
                ));
            }
        }
        Ok(file)
    }
}

/// How the registration starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CoarseStart<'a> {
    /// From picked landmark pairs.
    Landmarks(&'a [LandmarkPair]),
    /// From the surfaces' shapes alone.
    Shape,
}

/// The CT surface on the scan.
#[derive(Debug, Clone, PartialEq)]
pub struct CtRegistration {
    /// `T_arch_ct`: CT coordinates into the scan's (arch) frame.
    pub t_arch_ct: Isometry3<f64>,
    /// RMS residual of the CT vertices matched at the end, along the scan's normals (mm).
    pub rms_mm: f64,
    /// Share of the CT vertices matched at the end.
    pub overlap: f64,
    /// RMS distance between the landmark pairs after the coarse fit (mm), for a landmark start.
    pub landmark_rms_mm: Option<f64>,
}

/// The rigid transform T minimising Σ |T·src − dst|² (Kabsch with the reflection removed),
/// or None for fewer than three pairs or pairs on a line.
pub fn rigid_fit(src: &[Point3<f64>], dst: &[Point3<f64>]) -> Option<Isometry3<f64>> {
    if src.len() < 3 || src.len() != dst.len() {
        return None;
    }
    let n = src.len() as f64;
    let cs = src.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let cd = dst.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let h: Matrix3<f64> = src
        .iter()
        .zip(dst)
        .map(|(s, d)| (s.coords - cs) * (d.coords - cd).transpose())
        .sum();
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut s = svd.singular_values;
    s.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if s[1] <= 1e-9 * s[0].max(1e-300) {
        return None;
    }
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = Rotation3::from_matrix_unchecked(v_t.transpose() * d * u.transpose());
    let q = UnitQuaternion::from_rotation_matrix(&r);
    Some(Isometry3::from_parts(Translation3::from(cd - q * cs), q))
}

fn centroid_and_axes(points: &[Point3<f64>]) -> (Vector3<f64>, Matrix3<f64>) {
    let n = points.len().max(1) as f64;
    let c = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let cov: Matrix3<f64> = points
        .iter()
        .map(|p| (p.coords - c) * (p.coords - c).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let mut axes = Matrix3::from_columns(&order.map(|k| eig.eigenvectors.column(k).into_owned()));
    if axes.determinant() < 0.0 {
        axes.set_column(2, &-axes.column(2));
    }
    (c, axes)
}

/// The four rigid maps of the CT's principal frame onto the scan's (the axes' signs flipped in
/// pairs, keeping a rotation).
fn shape_starts(ct: &[Point3<f64>], scan: &[Point3<f64>]) -> Vec<Isometry3<f64>> {
    let (cc, ac) = centroid_and_axes(ct);
    let (cs, as_) = centroid_and_axes(scan);
    [
        [1.0, 1.0, 1.0],
        [-1.0, -1.0, 1.0],
        [-1.0, 1.0, -1.0],
        [1.0, -1.0, -1.0],
    ]
    .iter()
    .map(|flip| {
        let f = Matrix3::from_diagonal(&Vector3::from(*flip));
        let r = Rotation3::from_matrix_unchecked(as_ * f * ac.transpose());
        let q = UnitQuaternion::from_rotation_matrix(&r);
        Isometry3::from_parts(Translation3::from(cs - q * cc), q)
    })
    .collect()
}

/// About how many scan vertices the coarse search from shape alone matches against.
const COARSE_TARGET_POINTS: usize = 20_000;
/// About how many scan vertices the fine ICP matches against.
const FINE_TARGET_POINTS: usize = 400_000;

fn cloud(points: &[Point3<f64>]) -> Vec<[f32; 4]> {
    points
        .iter()
        .map(|p| [p.x as f32, p.y as f32, p.z as f32, 1.0])
        .collect()
}

/// Registers the CT tooth surface `ct` onto the scanned arch `scan` on `compute`.
pub fn register_ct_surface(
    compute: &Compute,
    ct: &TriangleMesh,
    scan: &TriangleMesh,
    start: CoarseStart<'_>,
    (progress, cancel): (&mut dyn FnMut(IcpProgress), &Cancel),
) -> Result<CtRegistration> {
    if ct.vertices.len() < 3 || scan.vertices.len() < 3 || scan.triangles.is_empty() {
        return Err(Error::Usage(
            "CT-to-scan registration needs a CT surface and a scanned mesh with triangles".into(),
        ));
    }
    let source = cloud(&ct.vertices);
    let target = cloud(&scan.vertices);
    let normals: Vec<[f32; 4]> = scan
        .vertex_normals()
        .iter()
        .map(|n| {
            let known = if n.norm() > 0.5 { 1.0 } else { 0.0 };
            [n.x as f32, n.y as f32, n.z as f32, known]
        })
        .collect();
    let (starts, landmark_rms_mm) = match start {
        CoarseStart::Landmarks(pairs) => {
            let src: Vec<Point3<f64>> = pairs.iter().map(|p| Point3::from(p.ct_mm)).collect();
            let dst: Vec<Point3<f64>> = pairs.iter().map(|p| Point3::from(p.scan_mm)).collect();
            let t = rigid_fit(&src, &dst).ok_or_else(|| {
                Error::Usage("the landmarks are fewer than three or lie on a line".into())
            })?;
            let rms = (src
                .iter()
                .zip(&dst)
                .map(|(s, d)| (t * s - d).norm_squared())
                .sum::<f64>()
                / src.len() as f64)
                .sqrt();
            (vec![t], Some(rms))
        }
        CoarseStart::Shape => (shape_starts(&ct.vertices, &scan.vertices), None),
    };
    // From landmarks (picked to a fraction of a millimetre) ICP starts at 2 mm; from shape it
    // starts wider and each start is first brought in coarsely, the best kept.
    let fine = IcpOptions {
        schedule_mm: vec![2.0, 0.8, 0.4],
        ..IcpOptions::default()
    };
    let mut best: Option<Isometry3<f64>> = None;
    if starts.len() == 1 {
        best = Some(starts[0]);
    } else {
        let coarse = IcpOptions {
            schedule_mm: vec![10.0, 4.0],
            min_overlap: 0.0,
            ..IcpOptions::default()
        };
        // Coarse matching over 10 mm radii against the full scan would search thousands of
        // points per match: every k-th scan vertex (about 20 000) is plenty to find the pose.
        let stride = (target.len() / COARSE_TARGET_POINTS).max(1);
        let coarse_target: Vec<[f32; 4]> = target.iter().step_by(stride).copied().collect();
        let coarse_normals: Vec<[f32; 4]> = normals.iter().step_by(stride).copied().collect();
        let mut best_score = f64::NEG_INFINITY;
        for s in &starts {
            let Ok(r) = register_pair(
                compute,
                (&source, &coarse_target, &coarse_normals),
                s,
                &coarse,
                (&mut |_| {}, cancel),
            ) else {
                continue;
            };
            // More of the CT matched, then a smaller residual.
            let score = r.overlap - r.rms_mm / 100.0;
            if score > best_score {
                best_score = score;
                best = Some(r.t_target_source);
            }
        }
    }
    let init = best.ok_or_else(|| Error::solve("CT-to-scan registration: no start converged"))?;
    // A fused scan holds millions of vertices 50 µm apart; the CT's are 300 µm apart, and
    // every k-th scan vertex (about 400 000) still puts several under each.
    let stride = (target.len() / FINE_TARGET_POINTS).max(1);
    let fine_target: Vec<[f32; 4]> = target.iter().step_by(stride).copied().collect();
    let fine_normals: Vec<[f32; 4]> = normals.iter().step_by(stride).copied().collect();
    let r = register_pair(
        compute,
        (&source, &fine_target, &fine_normals),
        &init,
        &fine,
        (progress, cancel),
    )?;
    Ok(CtRegistration {
        t_arch_ct: r.t_target_source,
        rms_mm: r.rms_mm,
        overlap: r.overlap,
        landmark_rms_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Kabsch finds a known transform from four exact pairs to 1e-12 and refuses three points
    /// on a line.
    #[test]
    fn rigid_fit_recovers_a_transform() {
        let t = Isometry3::new(Vector3::new(3.0, -2.0, 7.0), Vector3::new(0.3, -0.2, 0.5));
        let src = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(10.0, 0.0, 1.0),
            Point3::new(0.0, 8.0, -2.0),
            Point3::new(4.0, 4.0, 5.0),
        ];
        let dst: Vec<_> = src.iter().map(|p| t * p).collect();
        let fit = rigid_fit(&src, &dst).expect("fit");
        assert!((fit.to_homogeneous() - t.to_homogeneous()).abs().max() < 1e-12);
        let line = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 1.0),
            Point3::new(2.0, 2.0, 2.0),
        ];
        assert!(rigid_fit(&line, &line).is_none());
    }
}
