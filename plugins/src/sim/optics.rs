//! Image formation. For a fixed pose of the head, every camera sub-pixel ray is cast once
//! against the scene ([`CameraGeometry`]): where it lands on the projector's image, how much of
//! the projector's light reaches the camera from there (shadows, incidence, fall-off, specular
//! lobe, translucency), and the depth that sets the blur. Each shown frame is then imaged
//! cheaply ([`render`]): the projector frame blurred by its defocus and by the subsurface
//! scattering, sampled at the rays' projector coordinates, blurred by the camera's defocus,
//! vignetted, turned into electrons with shot and read noise, passed through the response curve
//! and quantised.

use arch3d_engine::camera::PinholeModel;
use arch3d_engine::image::{GrayImage, Pixels};
use arch3d_engine::mesh::TriangleMesh;
use nalgebra::{Isometry3, Point2, Point3, Vector3};

use super::arch::Material;
use super::blur::{box_gaussian_taps, gaussian_taps, par_rows, separable};
use super::bvh::{Bvh, Hit};
use super::effects::Effects;
use super::fan::FanRay;
use super::rng::Rng;

/// The scene: a mesh, its materials and its ray-casting hierarchy, in the `arch` frame.
pub struct Scene {
    /// The surface.
    pub mesh: TriangleMesh,
    /// Material of each triangle.
    pub materials: Vec<Material>,
    bvh: Bvh,
}

impl Scene {
    /// Indexes `mesh` (one material per triangle, or one for all when `materials` is short).
    pub fn new(mesh: TriangleMesh, materials: Vec<Material>) -> Self {
        let bvh = Bvh::new(&mesh);
        Self {
            mesh,
            materials,
            bvh,
        }
    }

    fn material(&self, triangle: usize) -> Material {
        self.materials
            .get(triangle)
            .or(self.materials.first())
            .copied()
            .unwrap_or(Material::Base)
    }
}

/// A device of the rig placed in the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedDevice {
    /// Its lens model (with the distortion the simulation uses).
    pub model: PinholeModel,
    /// `T_arch_device`.
    pub t_arch_device: Isometry3<f64>,
    /// Distance to the plane in focus, mm.
    pub focus_mm: f64,
}

/// One camera sub-pixel ray's view of the projector.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Sample {
    /// Projector pixel coordinates where the ray's surface point is lit from.
    px: f32,
    py: f32,
    /// Weight of the directly reflected projector light (diffuse + specular), in units of
    /// "white Lambertian patch facing the projector at focus"; 0 when shadowed.
    direct: f32,
    /// Weight of the light that scatters under the surface before it leaves.
    scatter: f32,
}

/// What every sub-pixel ray of one camera sees at one head pose.
pub struct CameraGeometry {
    width: usize,
    height: usize,
    rays_per_pixel: usize,
    samples: Vec<Sample>,
    /// Ambient light reflected into each pixel (same unit as the weights).
    ambient: Vec<f32>,
    /// Projector defocus of each pixel as a 0..1 blend between the view's least and greatest.
    projector_blend: Vec<f32>,
    /// Camera defocus σ of each pixel, px.
    camera_sigma: Vec<f32>,
    /// Vignetting gain of each pixel.
    vignette: Vec<f32>,
    /// Mean projector coordinates of the pixel's rays when all of them are lit (NaN otherwise).
    pub true_projector: Vec<[f32; 2]>,
    /// Triangles that this camera sees lit by the projector.
    pub seen_triangles: Vec<u32>,
    /// Of those, the ones lit within the grazing limit
    /// ([`arch3d_engine::reconstruct::GRAZING_LIMIT_COSINE`]).
    pub measurable_triangles: Vec<u32>,
    /// Least and greatest projector blur σ over the lit rays, projector px.
    pub projector_sigma_range: (f64, f64),
}

impl CameraGeometry {
    /// Sub-pixel rays.
    pub fn rays(&self) -> usize {
        self.samples.len()
    }

    /// Sub-pixel rays whose view of the projector differs from `other`'s (all of them when the
    /// two are of different cameras).
    pub fn differing_rays(&self, other: &CameraGeometry) -> usize {
        if self.samples.len() != other.samples.len() {
            return self.samples.len().max(other.samples.len());
        }
        self.samples
            .iter()
            .zip(&other.samples)
            .filter(|(a, b)| a != b)
            .count()
    }
}

/// Image rows whose rays are cast together: bounds the memory of the rays in flight (about
/// 200 bytes per sub-pixel ray, so ~65 MB for 64 rows of 1280 pixels at 2×2).
const BAND_ROWS: usize = 64;

/// How far a shadow ray starts off the surface along its normal, so that it does not meet the
/// triangle it leaves, mm.
const SHADOW_LIFT_MM: f64 = 1e-4;

/// Where a camera ray's surface point is lit from, before the shadow test.
#[derive(Debug, Clone, Copy)]
struct LightPath {
    /// Projector pixel coordinates of the point.
    proj: Point2<f64>,
    /// Depth of the point in the projector frame, mm.
    depth_mm: f64,
    /// Cosine of the incidence of the projector's light.
    cos_in: f64,
    /// The surface's unit normal there.
    normal: Vector3<f64>,
    /// From just off the point to the projector's centre (its direction: towards the light).
    shadow: FanRay,
}

/// The projector's view of the surface point where `ray` hit: `None` when the point faces away
/// from the camera or the projector, or lies outside the projector's image.
fn light_path(
    scene: &Scene,
    ray: &FanRay,
    hit: &Hit,
    projector: &PlacedDevice,
    t_proj_arch: &Isometry3<f64>,
) -> Option<LightPath> {
    let p = ray.origin + ray.dir * hit.t;
    let normal = scene.mesh.normal(hit.triangle as usize);
    if normal.dot(&-ray.dir) <= 0.0 {
        return None;
    }
    let q = t_proj_arch * p;
    let proj = projector.model.project(&q)?;
    let (pw, ph) = (projector.model.width as f64, projector.model.height as f64);
    if !(-0.5..pw - 0.5).contains(&proj.x) || !(-0.5..ph - 0.5).contains(&proj.y) {
        return None;
    }
    let to_proj = Point3::from(projector.t_arch_device.translation.vector) - p;
    let dist = to_proj.norm();
    let light = to_proj / dist;
    let cos_in = normal.dot(&light);
    if cos_in <= 0.0 {
        return None;
    }
    Some(LightPath {
        proj,
        depth_mm: q.z,
        cos_in,
        normal,
        shadow: FanRay {
            origin: p + normal * SHADOW_LIFT_MM,
            dir: light,
            t_min: 1e-5,
            t_max: dist,
        },
    })
}

/// How [`camera_geometry`] casts its rays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Casting {
    /// Every camera's rays and every shadow ray together, as fans through the camera's and the
    /// projector's centres ([`super::fan`]).
    #[default]
    Fans,
    /// One ray at a time through the hierarchy: the reference the fans are checked and timed
    /// against (`arch3d bench sim-cast`).
    Traversal,
}

/// Casts every sub-pixel ray of `camera` with the projector at `projector`, band by band;
/// once `cancel` is raised the bands left are not cast and the geometry is incomplete (the
/// caller discards it).
pub fn camera_geometry(
    scene: &Scene,
    camera: &PlacedDevice,
    projector: &PlacedDevice,
    effects: &Effects,
    (casting, threads): (Casting, usize),
    cancel: &arch3d_engine::scan::Cancel,
) -> CameraGeometry {
    let (w, h) = (camera.model.width as usize, camera.model.height as usize);
    let ss = effects.supersampling.max(1) as usize;
    let rays = ss * ss;
    let t_proj_arch = projector.t_arch_device.inverse();
    let t_cam_arch = camera.t_arch_device.inverse();
    let cam_origin = Point3::from(camera.t_arch_device.translation.vector);
    // Every camera ray starts at the camera's centre; every shadow ray stays within its lift
    // of the line from the projector's centre through its start.
    let (camera_view, projector_view) = match casting {
        Casting::Fans => (
            scene.bvh.fan_view(&t_cam_arch, 0.0),
            scene.bvh.fan_view(&t_proj_arch, 2.0 * SHADOW_LIFT_MM),
        ),
        Casting::Traversal => (None, None),
    };
    // Per pixel: (samples, ambient, projector sigma of the centre, camera sigma, truth, seen).
    struct Row {
        samples: Vec<Sample>,
        ambient: Vec<f32>,
        proj_sigma: Vec<f32>,
        cam_sigma: Vec<f32>,
        truth: Vec<[f32; 2]>,
        seen: Vec<u32>,
        measurable: Vec<u32>,
    }
    // One band's rays (pixel by pixel, row-major), their hits, light paths and shadows.
    struct Band {
        rays: Vec<FanRay>,
        hits: Vec<Option<Hit>>,
        paths: Vec<Option<LightPath>>,
        shadowed: Vec<bool>,
    }
    let cast_band = |y0: usize, y1: usize| -> Band {
        let mut band_rays = vec![
            FanRay {
                origin: cam_origin,
                dir: Vector3::z(),
                t_min: 1e-6,
                t_max: 1e5,
            };
            (y1 - y0) * w * rays
        ];
        par_rows(&mut band_rays, w * rays, threads, |first, part| {
            for (i, r) in part.iter_mut().enumerate() {
                let (y, x, k) = (y0 + first + i / (w * rays), i / rays % w, i % rays);
                let pixel = Point2::new(
                    x as f64 + ((k % ss) as f64 + 0.5) / ss as f64 - 0.5,
                    y as f64 + ((k / ss) as f64 + 0.5) / ss as f64 - 0.5,
                );
                let n = camera.model.undistort_pixel(pixel);
                r.dir = (camera.t_arch_device.rotation * Vector3::new(n.x, n.y, 1.0)).normalize();
            }
        });
        let hits = scene
            .bvh
            .first_hits(camera_view.as_ref(), &band_rays, threads);
        let pairs: Vec<(&FanRay, &Option<Hit>)> = band_rays.iter().zip(&hits).collect();
        let paths = arch3d_engine::kernels::par::map(&pairs, threads, |(ray, hit)| {
            hit.and_then(|hit| light_path(scene, ray, &hit, projector, &t_proj_arch))
        });
        let shadow_rays: Vec<FanRay> = paths.iter().flatten().map(|p| p.shadow).collect();
        let mut shadow = scene
            .bvh
            .occlusions(projector_view.as_ref(), &shadow_rays, threads)
            .into_iter();
        let shadowed = paths
            .iter()
            .map(|p| p.is_some() && shadow.next().unwrap_or(true))
            .collect();
        Band {
            rays: band_rays,
            hits,
            paths,
            shadowed,
        }
    };
    let row_of = |band: &Band, row_in_band: usize| -> Row {
        let mut row = Row {
            samples: Vec::with_capacity(w * rays),
            ambient: Vec::with_capacity(w),
            proj_sigma: Vec::with_capacity(w),
            cam_sigma: Vec::with_capacity(w),
            truth: Vec::with_capacity(w),
            seen: Vec::new(),
            measurable: Vec::new(),
        };
        for x in 0..w {
            let (mut ambient, mut lit, mut sum_p, mut depth, mut hits, mut psig) =
                (0.0, 0, [0.0f64; 2], 0.0, 0, 0.0);
            for k in 0..rays {
                let i = (row_in_band * w + x) * rays + k;
                let (ray, path) = (&band.rays[i], band.paths[i]);
                let Some(hit) = band.hits[i] else {
                    row.samples.push(Sample::default());
                    continue;
                };
                let optics = scene.material(hit.triangle as usize).optics();
                hits += 1;
                depth += hit.t * (t_cam_arch.rotation * ray.dir).z;
                ambient += effects.ambient * optics.albedo;
                match path.filter(|_| !band.shadowed[i]) {
                    Some(path) => {
                        let light = path.shadow.dir;
                        let falloff = (projector.focus_mm / path.depth_mm).powi(2);
                        let halfway = (light - ray.dir).normalize();
                        let spec = effects.specular
                            * optics.specular
                            * path.normal.dot(&halfway).max(0.0).powf(optics.shininess);
                        let share = if effects.subsurface > 0.0 {
                            optics.scatter_share
                        } else {
                            0.0
                        };
                        let diffuse = optics.albedo * path.cos_in;
                        if path.cos_in
                            >= f64::from(arch3d_engine::reconstruct::GRAZING_LIMIT_COSINE)
                        {
                            row.measurable.push(hit.triangle);
                        }
                        lit += 1;
                        sum_p[0] += path.proj.x;
                        sum_p[1] += path.proj.y;
                        psig += effects.projector_blur_px
                            + effects.projector_blur_px_per_mm
                                * (path.depth_mm - projector.focus_mm).abs();
                        row.seen.push(hit.triangle);
                        row.samples.push(Sample {
                            px: path.proj.x as f32,
                            py: path.proj.y as f32,
                            direct: (falloff * (diffuse * (1.0 - share) + spec)) as f32,
                            scatter: (falloff * diffuse * share) as f32,
                        });
                    }
                    None => row.samples.push(Sample::default()),
                }
            }
            row.ambient.push((ambient / rays as f64) as f32);
            row.proj_sigma.push(if lit > 0 {
                (psig / lit as f64) as f32
            } else {
                f32::NAN
            });
            let z = if hits > 0 {
                depth / hits as f64
            } else {
                camera.focus_mm
            };
            row.cam_sigma.push(
                (effects.camera_blur_px
                    + effects.camera_blur_px_per_mm * (z - camera.focus_mm).abs())
                    as f32,
            );
            row.truth.push(if lit == rays {
                [
                    (sum_p[0] / lit as f64) as f32,
                    (sum_p[1] / lit as f64) as f32,
                ]
            } else {
                [f32::NAN; 2]
            });
        }
        row.seen.sort_unstable();
        row.seen.dedup();
        row.measurable.sort_unstable();
        row.measurable.dedup();
        row
    };
    let mut rows: Vec<Option<Row>> = (0..h).map(|_| None).collect();
    for y0 in (0..h).step_by(BAND_ROWS) {
        if cancel.is_cancelled() {
            break;
        }
        let y1 = (y0 + BAND_ROWS).min(h);
        let band = cast_band(y0, y1);
        par_rows(&mut rows[y0..y1], 1, threads, |first, part| {
            for (k, r) in part.iter_mut().enumerate() {
                *r = Some(row_of(&band, first + k));
            }
        });
    }
    let mut g = CameraGeometry {
        width: w,
        height: h,
        rays_per_pixel: rays,
        samples: Vec::with_capacity(w * h * rays),
        ambient: Vec::with_capacity(w * h),
        projector_blend: Vec::with_capacity(w * h),
        camera_sigma: Vec::with_capacity(w * h),
        vignette: Vec::with_capacity(w * h),
        true_projector: Vec::with_capacity(w * h),
        seen_triangles: Vec::new(),
        measurable_triangles: Vec::new(),
        projector_sigma_range: (0.0, 0.0),
    };
    let mut proj_sigma = Vec::with_capacity(w * h);
    for r in rows.into_iter().flatten() {
        g.samples.extend(r.samples);
        g.ambient.extend(r.ambient);
        proj_sigma.extend(r.proj_sigma);
        g.camera_sigma.extend(r.cam_sigma);
        g.true_projector.extend(r.truth);
        g.seen_triangles.extend(r.seen);
        g.measurable_triangles.extend(r.measurable);
    }
    g.seen_triangles.sort_unstable();
    g.seen_triangles.dedup();
    g.measurable_triangles.sort_unstable();
    g.measurable_triangles.dedup();
    let finite = proj_sigma.iter().filter(|s| s.is_finite());
    let lo = finite.clone().fold(f32::INFINITY, |a, &b| a.min(b));
    let hi = finite.fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 0.0) };
    g.projector_sigma_range = (f64::from(lo), f64::from(hi));
    g.projector_blend = proj_sigma
        .iter()
        .map(|s| {
            if s.is_finite() && hi > lo {
                (s - lo) / (hi - lo)
            } else {
                0.0
            }
        })
        .collect();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let corner2 = cx * cx + cy * cy;
    for y in 0..h {
        for x in 0..w {
            let r2 = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)) / corner2;
            g.vignette.push((1.0 - effects.vignetting * r2) as f32);
        }
    }
    g
}

/// A shown projector frame, blurred for this view: at the least and the greatest defocus, and
/// with the subsurface blur on top.
pub struct ProjectorPlanes {
    width: usize,
    height: usize,
    sharp: Vec<f32>,
    soft: Vec<f32>,
    scatter: Vec<f32>,
}

/// Blurs the 8-bit frame `pixels` for a view whose projector blur spans `sigma_range` px.
/// `scatter_px` is the subsurface σ in projector pixels.
pub fn projector_planes(
    pixels: &[u8],
    size: (u32, u32),
    effects: &Effects,
    sigma_range: (f64, f64),
    scatter_px: f64,
    threads: usize,
) -> ProjectorPlanes {
    let (w, h) = (size.0 as usize, size.1 as usize);
    let black = effects.projector_black as f32;
    let linear: Vec<f32> = pixels
        .iter()
        .map(|&v| black + (1.0 - black) * f32::from(v) / 255.0)
        .collect();
    let sharp = separable(&linear, w, h, &box_gaussian_taps(sigma_range.0), threads);
    let soft = if sigma_range.1 - sigma_range.0 > 0.02 {
        separable(&linear, w, h, &box_gaussian_taps(sigma_range.1), threads)
    } else {
        sharp.clone()
    };
    let mid = (sigma_range.0 + sigma_range.1) / 2.0;
    let scatter = if scatter_px > 0.0 {
        separable(
            &linear,
            w,
            h,
            &box_gaussian_taps((mid * mid + scatter_px * scatter_px).sqrt()),
            threads,
        )
    } else {
        sharp.clone()
    };
    ProjectorPlanes {
        width: w,
        height: h,
        sharp,
        soft,
        scatter,
    }
}

impl ProjectorPlanes {
    /// Bilinear samples of the three planes at projector pixel (x, y).
    #[inline]
    fn sample(&self, x: f32, y: f32) -> (f32, f32, f32) {
        let xf = x.clamp(0.0, (self.width - 1) as f32);
        let yf = y.clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (xf.floor() as usize, yf.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (xf - x0 as f32, yf - y0 as f32);
        let idx = [
            y0 * self.width + x0,
            y0 * self.width + x1,
            y1 * self.width + x0,
            y1 * self.width + x1,
        ];
        let wts = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let mut out = (0.0, 0.0, 0.0);
        for (i, wt) in idx.iter().zip(wts) {
            out.0 += wt * self.sharp[*i];
            out.1 += wt * self.soft[*i];
            out.2 += wt * self.scatter[*i];
        }
        out
    }
}

/// Light reaching each pixel of the camera with `planes` shown, before the camera's blur (the
/// unit: a white Lambertian patch facing the projector at focus = 1).
pub fn irradiance(g: &CameraGeometry, planes: &ProjectorPlanes, threads: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; g.width * g.height];
    let rays = g.rays_per_pixel;
    par_rows(&mut out, g.width, threads, |first, band| {
        for (k, o) in band.iter_mut().enumerate() {
            let p = first * g.width + k;
            let blend = g.projector_blend[p];
            let mut acc = 0.0;
            for s in &g.samples[p * rays..(p + 1) * rays] {
                if s.direct == 0.0 && s.scatter == 0.0 {
                    continue;
                }
                let (sharp, soft, scatter) = planes.sample(s.px, s.py);
                acc += s.direct * (sharp + blend * (soft - sharp)) + s.scatter * scatter;
            }
            *o = g.ambient[p] + acc / rays as f32;
        }
    });
    out
}

/// Coarse cells of the response's lookup, over the full-well share 0..1.
const RESPONSE_CELLS: usize = 4096;

/// The camera's response, `round(share^(1/γ) · max_dn)` of the full-well share, found among the
/// shares where each level begins instead of by a power per pixel and frame (the same levels
/// but at the boundaries themselves, where the power's rounding may differ by one ulp).
struct Response {
    /// `starts[d]`: the share from which level `d + 1` is read, `((d + ½) / max_dn)^γ`.
    starts: Vec<f64>,
    /// `first[k]`: the levels that begin below the share `k / RESPONSE_CELLS`.
    first: Vec<u32>,
}

impl Response {
    fn new(gamma: f64, max_dn: u32) -> Self {
        let starts: Vec<f64> = (0..max_dn)
            .map(|d| ((f64::from(d) + 0.5) / f64::from(max_dn)).powf(gamma))
            .collect();
        let first = (0..=RESPONSE_CELLS + 1)
            .map(|k| {
                let share = k as f64 / RESPONSE_CELLS as f64;
                starts.partition_point(|&s| s < share) as u32
            })
            .collect();
        Self { starts, first }
    }

    /// The level of `share` (clamped to 0..1).
    fn level(&self, share: f64) -> u16 {
        let share = share.clamp(0.0, 1.0);
        let k = ((share * RESPONSE_CELLS as f64) as usize).min(RESPONSE_CELLS);
        let (lo, hi) = (self.first[k] as usize, self.first[k + 1] as usize);
        (lo + self.starts[lo..hi].partition_point(|&s| s <= share)) as u16
    }
}

/// The camera's frame of `light` (from [`irradiance`]): depth-dependent defocus, vignetting,
/// electrons with shot and read noise, response curve and quantisation. `stream` seeds the
/// noise of this frame.
pub fn expose(
    g: &CameraGeometry,
    light: &[f32],
    effects: &Effects,
    stream: &[u64],
    seed: u64,
    threads: usize,
) -> GrayImage {
    let (w, h) = (g.width, g.height);
    let lo = g.camera_sigma.iter().fold(f32::INFINITY, |a, &b| a.min(b));
    let hi = g.camera_sigma.iter().fold(0.0f32, |a, &b| a.max(b));
    let sharp = separable(light, w, h, &gaussian_taps(f64::from(lo)), threads);
    let soft = if hi - lo > 0.02 {
        separable(light, w, h, &gaussian_taps(f64::from(hi)), threads)
    } else {
        sharp.clone()
    };
    let max_dn = ((1u64 << effects.bits) - 1) as f64;
    let full_well = effects.full_well_e;
    let electrons_per_unit = effects.exposure * full_well;
    let response = Response::new(effects.gamma, max_dn as u32);
    let mut out = vec![0u16; w * h];
    par_rows(&mut out, w, threads, |first, band| {
        for (k, row) in band.chunks_mut(w).enumerate() {
            let y = first + k;
            let mut rng = Rng::stream(seed, &[stream, &[y as u64]].concat());
            for (x, o) in row.iter_mut().enumerate() {
                let p = y * w + x;
                let blend = if hi > lo {
                    (g.camera_sigma[p] - lo) / (hi - lo)
                } else {
                    0.0
                };
                let l = sharp[p] + blend * (soft[p] - sharp[p]);
                let mean = f64::from(l * g.vignette[p]) * electrons_per_unit;
                let mut e = mean;
                if effects.shot_noise || effects.read_noise_e > 0.0 {
                    let (n1, n2) = rng.normal_pair();
                    if effects.shot_noise {
                        e += mean.max(0.0).sqrt() * n1;
                    }
                    e += effects.read_noise_e * n2;
                }
                *o = response.level(e / full_well);
            }
        }
    });
    GrayImage {
        width: w as u32,
        height: h as u32,
        pixels: if effects.bits == 8 {
            Pixels::U8(out.iter().map(|&v| v as u8).collect())
        } else {
            Pixels::U16(out)
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lookup reads the level the power would, for 8-, 10- and 16-bit cameras over shares
    /// drawn at random and at every level's boundary ± 1e-12.
    #[test]
    fn the_response_lookup_reads_the_levels_of_the_power_law() {
        for (bits, gamma) in [(8u32, 2.2), (10, 1.5), (16, 1.0), (10, 2.2)] {
            let max_dn = (1u32 << bits) - 1;
            let response = Response::new(gamma, max_dn);
            let by_power =
                |s: f64| (s.clamp(0.0, 1.0).powf(1.0 / gamma) * f64::from(max_dn)).round() as u16;
            let mut rng = Rng::stream(5, &[u64::from(bits)]);
            let mut shares: Vec<f64> = (0..200_000).map(|_| rng.uniform()).collect();
            shares.extend([-0.5, 0.0, 1.0, 1.5]);
            for d in 0..max_dn {
                let s = ((f64::from(d) + 0.5) / f64::from(max_dn)).powf(gamma);
                shares.extend([s - 1e-12, s + 1e-12]);
            }
            for s in shares {
                assert_eq!(response.level(s), by_power(s), "{bits} bits, share {s}");
            }
        }
    }
}
