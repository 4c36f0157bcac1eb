//! The Arch3D scheme (Gray code + 8-step phase shift) on frames rendered analytically for a known
//! plane and a known sphere, with lens distortion in both devices and projector shadows.

use arch3d_engine::camera::PinholeModel;
use arch3d_engine::capture::{CameraFrames, CaptureManifest, FrameStack};
use arch3d_engine::image::Pixels;
use arch3d_engine::kernels::Compute;
use arch3d_engine::patterns::{Axes, Codec, DecodeParams};
use arch3d_engine::reconstruct::Reconstructor;
use arch3d_engine::rig::{Rig, RigDevice};
use arch3d_tests::Lcg;
use nalgebra::{Isometry3, Point3, Vector3};

const CAM: (u32, u32) = (640, 480);
const PROJ: (u32, u32) = (800, 600);

fn rig() -> Rig {
    let camera = PinholeModel {
        width: CAM.0,
        height: CAM.1,
        fx: 900.0,
        fy: 900.0,
        cx: 321.5,
        cy: 238.0,
        dist: [-0.08, 0.05, 2e-4, -1e-4, 0.0],
    };
    let projector = PinholeModel {
        width: PROJ.0,
        height: PROJ.1,
        fx: 1100.0,
        fy: 1100.0,
        cx: 400.0,
        cy: 560.0,
        dist: [-0.03, 0.0, 0.0, 0.0, 0.0],
    };
    // Projector 90 mm to the right of the camera, turned 12° towards it.
    let t_scanner_proj = Isometry3::new(
        Vector3::new(90.0, 5.0, 0.0),
        Vector3::new(0.01, -12f64.to_radians(), 0.0),
    );
    Rig {
        cameras: vec![RigDevice {
            name: "cam0".into(),
            model: camera,
            t_scanner_device: Isometry3::identity(),
        }],
        projector: Some(RigDevice {
            name: "proj".into(),
            model: projector,
            t_scanner_device: t_scanner_proj,
        }),
        length_unit: "mm".into(),
        handheld: None,
    }
}

/// A surface: the first hit of a camera ray, and whether the projector lights that point.
trait Surface {
    fn hit(&self, dir: &Vector3<f64>) -> Option<Point3<f64>>;
    fn lit(&self, p: &Point3<f64>, proj_centre: &Point3<f64>) -> bool;
    fn distance(&self, p: &Point3<f64>) -> f64;
}

struct Plane {
    normal: Vector3<f64>,
    offset: f64,
}
impl Surface for Plane {
    fn hit(&self, dir: &Vector3<f64>) -> Option<Point3<f64>> {
        let t = self.offset / self.normal.dot(dir);
        (t > 0.0).then(|| Point3::from(dir * t))
    }
    fn lit(&self, _: &Point3<f64>, _: &Point3<f64>) -> bool {
        true
    }
    fn distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset
    }
}

struct Sphere {
    centre: Point3<f64>,
    radius: f64,
}
impl Surface for Sphere {
    fn hit(&self, dir: &Vector3<f64>) -> Option<Point3<f64>> {
        let d = dir.normalize();
        let b = d.dot(&self.centre.coords);
        let disc = b * b - (self.centre.coords.norm_squared() - self.radius * self.radius);
        (disc >= 0.0).then(|| Point3::from(d * (b - disc.sqrt())))
    }
    fn lit(&self, p: &Point3<f64>, proj_centre: &Point3<f64>) -> bool {
        (p - self.centre).dot(&(proj_centre - p)) > 0.0
    }
    fn distance(&self, p: &Point3<f64>) -> f64 {
        (p - self.centre).norm() - self.radius
    }
}

/// 16-bit frames (so that quantisation is negligible) of `codec` on `surface`; `noise_dn` is the
/// standard deviation of Gaussian noise in 8-bit levels.
fn render(rig: &Rig, codec: &Codec, surface: &dyn Surface, noise_dn: f64, seed: u64) -> FrameStack {
    let cam = &rig.cameras[0].model;
    let t_proj_cam = rig.t_proj_cam(0).expect("projector");
    let projector = rig.projector.as_ref().expect("projector");
    let proj_centre = Point3::from(projector.t_scanner_device.translation.vector);
    let n = codec.frame_count(PROJ.0, PROJ.1);
    let frames: Vec<_> = (0..n)
        .map(|i| codec.frame(i, PROJ.0, PROJ.1).expect("frame"))
        .collect();
    let mut rng = Lcg(seed);
    let mut samples = vec![0u16; (CAM.0 * CAM.1 * n) as usize];
    let pixels = (CAM.0 * CAM.1) as usize;
    for v in 0..CAM.1 {
        for u in 0..CAM.0 {
            let ray = cam.undistort_pixel(nalgebra::Point2::new(f64::from(u), f64::from(v)));
            let hit = surface.hit(&Vector3::new(ray.x, ray.y, 1.0));
            let proj_px = hit
                .filter(|p| surface.lit(p, &proj_centre))
                .and_then(|p| projector.model.project(&(t_proj_cam * p)));
            for (f, frame) in frames.iter().enumerate() {
                let light = match proj_px {
                    Some(q)
                        if q.x > -0.5
                            && q.y > -0.5
                            && q.x < f64::from(PROJ.0) - 0.5
                            && q.y < f64::from(PROJ.1) - 0.5 =>
                    {
                        frame.intensity(q.x, q.y)
                    }
                    _ => 0.0,
                };
                let level = 12.0 + 200.0 * light + noise_dn * rng.gauss();
                samples[f * pixels + (v * CAM.0 + u) as usize] =
                    (level / 255.0 * 65535.0).clamp(0.0, 65535.0).round() as u16;
            }
        }
    }
    FrameStack {
        width: CAM.0,
        height: CAM.1,
        frames: n,
        bit_depth: 16,
        samples: Pixels::U16(samples),
    }
}

fn trueness(surface: &dyn Surface, noise_dn: f64) -> (f64, usize) {
    let rig = rig();
    let codec = Codec::GrayPhase {
        axes: Axes::Columns,
        period: 16,
        steps: 8,
    };
    let stack = render(&rig, &codec, surface, noise_dn, 7);
    let manifest = CaptureManifest {
        path: "synthetic".into(),
        codec,
        projector_size: PROJ,
        bit_depth: 16,
        cameras: vec![CameraFrames {
            name: "cam0".into(),
            files: Vec::new(),
        }],
        decode: DecodeParams::default(),
        view_pose: None,
        filters: Default::default(),
    };
    let (points, _, _) = Reconstructor::new(Compute::cpu())
        .expect("cpu path")
        .reconstruct_camera(&rig, 0, &stack, &manifest)
        .expect("reconstruct");
    let sq: f64 = points
        .iter()
        .map(|p| {
            surface
                .distance(&Point3::new(
                    f64::from(p.position[0]),
                    f64::from(p.position[1]),
                    f64::from(p.position[2]),
                ))
                .powi(2)
        })
        .sum();
    ((sq / points.len() as f64).sqrt(), points.len())
}

fn plane() -> Plane {
    let normal = Vector3::new(0.15, -0.1, -1.0).normalize();
    Plane {
        normal,
        offset: normal.dot(&Vector3::new(0.0, 0.0, 320.0)),
    }
}

fn sphere() -> Sphere {
    Sphere {
        centre: Point3::new(8.0, -4.0, 300.0),
        radius: 45.0,
    }
}

#[test]
fn gray_phase_is_exact_without_noise() {
    for (name, surface, min_points) in [
        ("plane", &plane() as &dyn Surface, 150_000),
        ("sphere", &sphere(), 40_000),
    ] {
        let (rms, n) = trueness(surface, 0.0);
        eprintln!("Arch3D Gray + 8-step, no noise, {name}: {n} points, RMS distance to the truth {:.5} mm", rms);
        assert!(n >= min_points, "{name}: {n} points");
        assert!(rms <= 0.01, "{name}: RMS {rms} mm");
    }
}

#[test]
fn gray_phase_error_with_noise_is_as_stated() {
    // 2 levels of noise on a fringe of amplitude A = 100 levels: the phase noise of N = 8 steps is
    // σ/(A·√(N/2)) = 0.01 rad, 0.025 projector px at a 16 px period, about 25 µm of depth at
    // this rig's 320 mm and 90 mm baseline (measured: 28 µm on the plane, 14 µm on the sphere).
    for (name, surface) in [("plane", &plane() as &dyn Surface), ("sphere", &sphere())] {
        let (rms, n) = trueness(surface, 2.0);
        eprintln!("Arch3D Gray + 8-step, σ = 2 levels, {name}: {n} points, RMS distance to the truth {:.4} mm", rms);
        assert!(rms <= 0.04, "{name}: RMS {rms} mm");
    }
}
