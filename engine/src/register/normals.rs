//! Normals of an unstructured cloud: the direction of least spread of each point's neighbours
//! within a radius (principal component analysis), for point-to-plane ICP on clouds that carry
//! none (range scans from other scanners).

use arch3d_kernels::nn::{GridSpec, PointGrid};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::Result;

/// The fewest neighbours (the point included) that fix a plane with some redundancy.
pub const MIN_NORMAL_NEIGHBOURS: usize = 6;

/// Per point (valid where w > 0), the unit normal of its neighbours within `radius_mm`,
/// turned towards `viewpoint` (a scanner position in the cloud's frame) when given; w = 0
/// where fewer than [`MIN_NORMAL_NEIGHBOURS`] lie within the radius or they lie on a line.
pub fn estimate_normals(
    points: &[[f32; 4]],
    radius_mm: f32,
    viewpoint: Option<[f32; 3]>,
    threads: usize,
) -> Result<Vec<[f32; 4]>> {
    let grid = PointGrid::build(points, GridSpec::for_points(points, radius_mm)?);
    let r2 = radius_mm * radius_mm;
    Ok(arch3d_kernels::par::map(points, threads, |p| {
        if p[3] <= 0.0 {
            return [0.0; 4];
        }
        let c = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let (mut n, mut sum, mut outer) = (0usize, Vector3::zeros(), Matrix3::zeros());
        grid.for_each_candidate([p[0], p[1], p[2]], |t, d2| {
            if d2 <= r2 {
                let q = points[t as usize];
                // About the point itself: the sums stay small where coordinates are large.
                let d = Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2])) - c;
                n += 1;
                sum += d;
                outer += d * d.transpose();
            }
        });
        if n < MIN_NORMAL_NEIGHBOURS {
            return [0.0; 4];
        }
        let mean = sum / n as f64;
        let cov = outer / n as f64 - mean * mean.transpose();
        let eig = SymmetricEigen::new(cov);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        // A line (two eigenvalues near zero) has no plane.
        if eig.eigenvalues[order[1]] <= 1e-6 * eig.eigenvalues[order[2]].max(1e-30) {
            return [0.0; 4];
        }
        let mut normal = eig.eigenvectors.column(order[0]).into_owned();
        if let Some(v) = viewpoint {
            let to_view = Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])) - c;
            if normal.dot(&to_view) < 0.0 {
                normal = -normal;
            }
        }
        [normal.x as f32, normal.y as f32, normal.z as f32, 1.0]
    }))
}
