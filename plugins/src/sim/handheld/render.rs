//! One frame of the handheld scanner: the laser's fan cast from its apex onto the arch (each
//! ray's first hit is a lit point; what the fan cannot reach is in its shadow), each lit point
//! the camera sees drawn as the stripe's cross-section down its image column — a Gaussian as
//! wide as the light sheet (with the enamel's subsurface blur) looks there, as bright as the
//! material's albedo and the laser's incidence, with speckle — then the sensor's shot and read
//! noise and 8-bit quantisation.

use arch3d_engine::camera::PinholeModel;
use arch3d_engine::handheld::LaserPlane;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::sim::arch::Arch;
use crate::sim::bvh::Bvh;
use crate::sim::rng::Rng;

/// The laser and the camera's exposure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserOptics {
    /// The fan's apex, camera frame, mm.
    pub apex_mm: [f64; 3],
    /// The fan's full opening, degrees.
    pub fan_deg: f64,
    /// Rays cast across the fan.
    pub rays: usize,
    /// σ of the light sheet's thickness, mm.
    pub sheet_sigma_mm: f64,
    /// Speckle contrast (σ / mean of the stripe's brightness), correlated over `speckle_px`.
    pub speckle_contrast: f64,
    /// Speckle grain along the line, pixels.
    pub speckle_px: f64,
    /// Stripe brightness on a white surface head on, as a share of full well.
    pub peak: f64,
    /// Ambient light, share of full well.
    pub ambient: f64,
    /// Full well, electrons (shot noise).
    pub full_well_e: f64,
    /// Read noise, electrons.
    pub read_noise_e: f64,
}

impl Default for LaserOptics {
    /// A 50° fan of 2,400 rays (a quarter pixel apart across the image), a 40 µm sheet, speckle
    /// of 20 % over 3 px grains, the stripe at 85 % of full well on white, 2 % ambient, a
    /// 10,000 e⁻ well with 12 e⁻ read noise.
    fn default() -> Self {
        Self {
            apex_mm: [0.0, 8.0, 0.0],
            fan_deg: 50.0,
            rays: 2400,
            sheet_sigma_mm: 0.04,
            speckle_contrast: 0.2,
            speckle_px: 3.0,
            peak: 0.85,
            ambient: 0.02,
            full_well_e: 10_000.0,
            read_noise_e: 12.0,
        }
    }
}

impl LaserOptics {
    /// The plane of the fan: through the apex, containing the camera's x axis and the ray
    /// from the apex to the optical axis at `crossing_mm`.
    pub fn plane(&self, crossing_mm: f64) -> LaserPlane {
        let apex = Point3::from(self.apex_mm);
        let towards = Point3::new(0.0, 0.0, crossing_mm) - apex;
        let normal = Vector3::x().cross(&towards);
        LaserPlane::through(&apex, &normal).expect("the fan's plane is not degenerate")
    }
}

/// A lit point the camera sees.
#[derive(Debug, Clone, Copy)]
struct LitPixel {
    u: f64,
    v: f64,
    brightness: f64,
    sigma_px: f64,
}

/// The true stripe centre (row, pixels) in each column the line crosses, or NaN.
pub type TrueCentres = Vec<f32>;

/// Renders one frame: 8-bit pixels and the true stripe centre of each column.
#[allow(clippy::too_many_arguments)]
pub fn render_frame(
    arch: &Arch,
    bvh: &Bvh,
    model: &PinholeModel,
    plane: &LaserPlane,
    optics: &LaserOptics,
    t_world_camera: &Isometry3<f64>,
    seed: u64,
    frame: u64,
) -> (Vec<u8>, TrueCentres) {
    let (w, h) = (model.width as usize, model.height as usize);
    let t_camera_world = t_world_camera.inverse();
    let apex_c = Point3::from(optics.apex_mm);
    let apex = t_world_camera * apex_c;
    let camera_centre = t_world_camera * Point3::origin();
    // The fan's in-plane axes: towards the optical axis, and the camera's x.
    let n = plane.n();
    let e1 = (Point3::new(0.0, 0.0, 20.0) - apex_c).normalize();
    let e1 = (e1 - n * n.dot(&e1)).normalize();
    let e2 = n.cross(&e1).normalize();
    let mut rng = Rng::stream(seed, &[0x1A5E, frame]);
    // Speckle: a random walk smoothed over the grain, one value a ray.
    let grain_rays = (optics.speckle_px * 4.0).max(1.0);
    let mut speckle = Vec::with_capacity(optics.rays);
    let mut s = 0.0;
    for _ in 0..optics.rays {
        s += (rng.normal() - s) / grain_rays;
        speckle.push(s);
    }
    let speckle_sd = (speckle.iter().map(|x| x * x).sum::<f64>() / optics.rays as f64)
        .sqrt()
        .max(1e-12);
    let mut lit: Vec<Option<LitPixel>> = Vec::with_capacity(optics.rays);
    let half = optics.fan_deg.to_radians() / 2.0;
    for k in 0..optics.rays {
        let theta = -half + 2.0 * half * (k as f64 + 0.5) / optics.rays as f64;
        let dir_c = e1 * theta.cos() + e2 * theta.sin();
        let dir = t_world_camera.rotation * dir_c;
        lit.push((|| {
            let hit = bvh.intersect(&apex, &dir, 1e-6, 80.0)?;
            let x = apex + dir * hit.t;
            let [a, b, c] = arch.mesh.corners(hit.triangle as usize);
            let mut normal = (b - a).cross(&(c - a)).normalize();
            if normal.dot(&dir) > 0.0 {
                normal = -normal;
            }
            let to_camera = camera_centre - x;
            let dist = to_camera.norm();
            if normal.dot(&to_camera) <= 0.0
                || bvh.occluded(&x, &(to_camera / dist), 1e-4, dist - 1e-4)
            {
                return None;
            }
            let xc = t_camera_world * x;
            let pixel = model.project(&xc)?;
            let (u, v) = (pixel.x, pixel.y);
            if !(u > -1.0 && v > -1.0 && u < w as f64 && v < h as f64) {
                return None;
            }
            let material = arch.materials[hit.triangle as usize];
            let optics_m = material.optics();
            let incidence = (-normal.dot(&dir)).max(0.0);
            let grain = 1.0 + optics.speckle_contrast * speckle[k] / speckle_sd;
            let brightness = optics.peak * optics_m.albedo * incidence * grain.max(0.0);
            // The stripe's width: the sheet's thickness carried along the surface across the
            // line, then seen by the camera (with the material's subsurface blur beside it).
            let n_c = t_camera_world.rotation * normal;
            let across = n - n_c * n_c.dot(&n);
            let k_shift = 1.0 / across.norm_squared().max(1e-6);
            let sheet_mm = optics.sheet_sigma_mm * k_shift.sqrt();
            let blur_mm = optics_m.scatter_share.sqrt() * optics_m.scatter_mm * 0.5;
            let spread = (sheet_mm * sheet_mm + blur_mm * blur_mm).sqrt();
            let step = (across.normalize()) * spread;
            let moved = model.project(&(xc + step))?;
            let sigma_px = (moved.y - v).abs().clamp(0.6, 8.0);
            Some(LitPixel {
                u,
                v,
                brightness,
                sigma_px,
            })
        })());
    }
    // Each column between two neighbouring lit points gets the stripe interpolated between
    // them; a jump of more than 3 px is an edge (the line breaks there).
    let mut light = vec![optics.ambient as f32; w * h];
    let mut truth = vec![f32::NAN; w];
    for pair in lit.windows(2) {
        let (Some(a), Some(b)) = (pair[0], pair[1]) else {
            continue;
        };
        if (a.u - b.u).abs() > 3.0 || (a.v - b.v).abs() > 3.0 {
            continue;
        }
        let (lo, hi) = if a.u <= b.u { (a, b) } else { (b, a) };
        let first = lo.u.ceil().max(0.0) as usize;
        let last = (hi.u.floor() as i64).min(w as i64 - 1);
        if last < first as i64 || (hi.u - lo.u) < 1e-9 {
            continue;
        }
        for u in first..=last as usize {
            let f = (u as f64 - lo.u) / (hi.u - lo.u);
            let v = lo.v + f * (hi.v - lo.v);
            let amp = lo.brightness + f * (hi.brightness - lo.brightness);
            let sigma = lo.sigma_px + f * (hi.sigma_px - lo.sigma_px);
            truth[u] = v as f32;
            let r0 = ((v - 4.0 * sigma).floor().max(0.0)) as usize;
            let r1 = ((v + 4.0 * sigma).ceil() as usize).min(h - 1);
            for r in r0..=r1 {
                let d = (r as f64 - v) / sigma;
                light[r * w + u] += (amp * (-0.5 * d * d).exp()) as f32;
            }
        }
    }
    (expose(&light, optics, &mut rng), truth)
}

/// The sensor's reading of `light` (shares of full well): shot and read noise, 8 bits.
pub(crate) fn expose(light: &[f32], optics: &LaserOptics, rng: &mut Rng) -> Vec<u8> {
    light
        .iter()
        .map(|l| {
            let mean = f64::from(*l) * optics.full_well_e;
            let (n1, n2) = rng.normal_pair();
            let e = mean + mean.max(0.0).sqrt() * n1 + optics.read_noise_e * n2;
            (e / optics.full_well_e * 255.0).round().clamp(0.0, 255.0) as u8
        })
        .collect()
}
