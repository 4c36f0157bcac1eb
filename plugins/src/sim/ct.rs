//! The CT tooth surface of a simulated arch, as a CBCT segmentation gives it: the crowns only
//! (the enamel a threshold separates from soft tissue), sampled on the CT's voxel grid seen
//! along the teeth's long axes, blurred by the scanner's point spread (the partial-volume
//! effect rounds fissures and cusps), with noise, and in the CT's own frame — the arch moved by
//! a rigid transform the registration must find.

use arch3d_engine::mesh::TriangleMesh;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::arch::{Arch, Material};
use super::bvh::Bvh;
use super::rng::Rng;

/// How the CT surface is made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CtSurfaceConfig {
    /// Voxel size (mm): a dental CBCT's 0.2–0.4 mm.
    pub voxel_mm: f64,
    /// The point spread as a Gaussian's σ (mm).
    pub blur_mm: f64,
    /// Noise of the segmented surface, along the tooth axis (σ, mm).
    pub noise_mm: f64,
    /// Largest rotation of the CT frame from the arch frame (rad).
    pub max_rotation_rad: f64,
    /// Largest translation of the CT frame from the arch frame, each axis (mm).
    pub max_translation_mm: f64,
}

impl Default for CtSurfaceConfig {
    /// A 0.3 mm CBCT with a 0.25 mm point spread and 0.05 mm of surface noise, the patient
    /// turned up to 15° and moved up to 30 mm in the scanner.
    fn default() -> Self {
        Self {
            voxel_mm: 0.3,
            blur_mm: 0.25,
            noise_mm: 0.05,
            max_rotation_rad: 15f64.to_radians(),
            max_translation_mm: 30.0,
        }
    }
}

/// A CT tooth surface and the truth behind it.
#[derive(Debug, Clone)]
pub struct CtSurface {
    /// The crowns' surface in the CT frame (mm).
    pub mesh: TriangleMesh,
    /// `T_ct_arch`: arch coordinates into the CT frame (the truth the registration finds).
    pub t_ct_arch: Isometry3<f64>,
}

/// The CT surface of `arch` (whose crowns point to +z, or to −z when `crowns_up` is false)
/// with `config`, the transform and noise drawn from `seed`.
pub fn ct_surface(arch: &Arch, crowns_up: bool, config: &CtSurfaceConfig, seed: u64) -> CtSurface {
    let mut rng = Rng::stream(seed, &[0xC7]);
    let bvh = Bvh::new(&arch.mesh);
    let (lo, hi) = arch.mesh.vertices.iter().fold(
        (
            Point3::from([f64::INFINITY; 3]),
            Point3::from([f64::NEG_INFINITY; 3]),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    );
    let v = config.voxel_mm;
    let nx = ((hi.x - lo.x) / v) as usize + 1;
    let ny = ((hi.y - lo.y) / v) as usize + 1;
    let (z_from, dir) = if crowns_up {
        (hi.z + 1.0, Vector3::new(0.0, 0.0, -1.0))
    } else {
        (lo.z - 1.0, Vector3::new(0.0, 0.0, 1.0))
    };
    let reach = hi.z - lo.z + 2.0;
    // Heights seen along the axis, enamel only (None elsewhere).
    let heights: Vec<Option<f64>> = (0..nx * ny)
        .map(|k| {
            let (i, j) = (k % nx, k / nx);
            let origin = Point3::new(lo.x + i as f64 * v, lo.y + j as f64 * v, z_from);
            let hit = bvh.intersect(&origin, &dir, 0.0, reach)?;
            (arch.materials[hit.triangle as usize] == Material::Enamel)
                .then_some(origin.z + dir.z * hit.t)
        })
        .collect();
    // The point spread over the enamel voxels around (a 5 × 5 Gaussian), then noise.
    let sigma = config.blur_mm / v;
    let radius = (2.0 * sigma).ceil() as isize;
    let mut blurred = vec![None; heights.len()];
    for j in 0..ny as isize {
        for i in 0..nx as isize {
            if heights[(j as usize) * nx + i as usize].is_none() {
                continue;
            }
            let (mut sum, mut weight) = (0.0, 0.0);
            for dj in -radius..=radius {
                for di in -radius..=radius {
                    let (a, b) = (i + di, j + dj);
                    if a < 0 || b < 0 || a >= nx as isize || b >= ny as isize {
                        continue;
                    }
                    if let Some(h) = heights[b as usize * nx + a as usize] {
                        // No spread (σ = 0): the voxel alone.
                        let r2 = (di * di + dj * dj) as f64;
                        let w = if sigma > 0.0 {
                            (-r2 / (2.0 * sigma * sigma)).exp()
                        } else {
                            f64::from(u8::from(r2 == 0.0))
                        };
                        sum += w * h;
                        weight += w;
                    }
                }
            }
            blurred[j as usize * nx + i as usize] =
                Some(sum / weight + config.noise_mm * rng.normal());
        }
    }
    // The surface: two triangles a cell whose four corners are enamel.
    let mut index = vec![u32::MAX; blurred.len()];
    let mut mesh = TriangleMesh::default();
    for (k, h) in blurred.iter().enumerate() {
        if let Some(z) = h {
            index[k] = mesh.vertices.len() as u32;
            mesh.vertices.push(Point3::new(
                lo.x + (k % nx) as f64 * v,
                lo.y + (k / nx) as f64 * v,
                *z,
            ));
        }
    }
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let q = [
                j * nx + i,
                j * nx + i + 1,
                (j + 1) * nx + i + 1,
                (j + 1) * nx + i,
            ]
            .map(|k| index[k]);
            if q.contains(&u32::MAX) {
                continue;
            }
            if crowns_up {
                mesh.triangles.push([q[0], q[1], q[2]]);
                mesh.triangles.push([q[0], q[2], q[3]]);
            } else {
                mesh.triangles.push([q[0], q[2], q[1]]);
                mesh.triangles.push([q[0], q[3], q[2]]);
            }
        }
    }
    let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal())
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::z);
    let angle = config.max_rotation_rad * rng.uniform();
    let m = config.max_translation_mm;
    let t_ct_arch = Isometry3::new(
        Vector3::new(rng.range(-m, m), rng.range(-m, m), rng.range(-m, m)),
        axis * angle,
    );
    for p in &mut mesh.vertices {
        *p = t_ct_arch * *p;
    }
    CtSurface { mesh, t_ct_arch }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::arch::{generate, ArchParams, Jaw};
    use arch3d_engine::kernels::Compute;
    use arch3d_engine::register::{register_ct_surface, CoarseStart, LandmarkPair};
    use arch3d_engine::scan::Cancel;

    /// The RMS distance between the CT vertices carried by the estimate and by the truth.
    fn error_rms(ct: &CtSurface, t_arch_ct: &Isometry3<f64>) -> f64 {
        let truth = ct.t_ct_arch.inverse();
        let sq: f64 = ct
            .mesh
            .vertices
            .iter()
            .map(|p| (t_arch_ct * p - truth * p).norm_squared())
            .sum();
        (sq / ct.mesh.vertices.len() as f64).sqrt()
    }

    /// On simulated arches (both jaws) the CT surface is registered onto the arch's surface
    /// (standing in for the scan: the scan's own error is 10 µm, a fifth of the CT's noise)
    /// to better than 0.1 mm RMS over the CT's vertices, from landmarks picked 0.5 mm off and
    /// from shape alone.
    #[test]
    fn ct_surfaces_register_to_a_tenth_of_a_millimetre() {
        let compute = Compute::cpu();
        for (jaw, seed) in [(Jaw::Lower, 3u64), (Jaw::Upper, 8)] {
            let arch = generate(&ArchParams {
                grid_mm: 0.2,
                ..ArchParams::new(jaw, seed)
            });
            let ct = ct_surface(&arch, jaw == Jaw::Lower, &CtSurfaceConfig::default(), seed);
            assert!(
                ct.mesh.triangles.len() > 10_000,
                "{}",
                ct.mesh.triangles.len()
            );
            let mut rng = Rng::new(seed);
            let pairs: Vec<LandmarkPair> = arch
                .teeth
                .iter()
                .step_by(3)
                .map(|t| {
                    let p = Point3::from(t.centre_mm);
                    let mut picked = |q: Point3<f64>| {
                        (q + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.3)
                            .coords
                            .into()
                    };
                    LandmarkPair {
                        ct_mm: picked(ct.t_ct_arch * p),
                        scan_mm: picked(p),
                    }
                })
                .collect();
            for start in [CoarseStart::Landmarks(&pairs), CoarseStart::Shape] {
                let r = register_ct_surface(
                    &compute,
                    &ct.mesh,
                    &arch.mesh,
                    start,
                    (&mut |_| {}, &Cancel::new()),
                )
                .expect("registered");
                let e = error_rms(&ct, &r.t_arch_ct);
                assert!(e < 0.1, "{jaw:?} {start:?}: {e} mm, residual {}", r.rms_mm);
                assert!(r.overlap > 0.9, "{}", r.overlap);
            }
        }
    }
}
