//! Virtual rigs: one projector looking straight down the optical head's axis and N cameras on a
//! ring around it, each tilted towards the focus point, as in Arch3D (two cameras, one on each
//! side of the teeth).

use arch3d_engine::camera::PinholeModel;
use arch3d_engine::rig::{Rig, RigDevice};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

/// A named rig preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// A modern rig: 1280×800 projector, 1280×1024 cameras.
    Modern,
    /// The Arch3D paper's devices: 800×600 projector, 352×288 cameras.
    Arch3dPaper,
}

impl Preset {
    /// Every preset, for messages.
    pub const ALL: [(&'static str, Preset); 2] = [
        ("modern", Preset::Modern),
        ("arch3d-paper", Preset::Arch3dPaper),
    ];
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Preset::ALL
            .iter()
            .find(|(n, _)| *n == s)
            .map(|(_, p)| *p)
            .ok_or_else(|| {
                format!(
                    "unknown preset '{s}' (known: {})",
                    Preset::ALL.map(|(n, _)| n).join(", ")
                )
            })
    }
}

/// Geometry of a virtual rig, in the optical head's frame `head` (origin at the projector's
/// centre of projection, z along its optical axis towards the teeth, x along the cameras'
/// baseline).
#[derive(Debug, Clone, PartialEq)]
pub struct RigGeometry {
    /// Projector and cameras with their poses; the scanner frame is the first camera's.
    pub rig: Rig,
    /// `T_head_scanner`.
    pub t_head_scanner: Isometry3<f64>,
    /// Distance from the projector to the plane in focus, mm.
    pub focus_mm: f64,
}

/// Builds a preset's rig with `cameras` cameras (at least 1).
pub fn preset_rig(preset: Preset, cameras: usize) -> RigGeometry {
    let (proj_size, cam_size) = match preset {
        Preset::Modern => ((1280, 800), (1280, 1024)),
        Preset::Arch3dPaper => ((800, 600), (352, 288)),
    };
    let focus_mm = 50.0;
    // Fields of view at the focus plane: the projector lights 26.7 mm × 16.7 mm (modern) and
    // each camera sees about 22 mm across.
    let proj_field_mm = 26.7;
    let cam_field_mm = 22.0;
    let baseline_half_mm = 22.0;
    let proj_f = proj_size.0 as f64 * focus_mm / proj_field_mm;
    let cam_distance = (baseline_half_mm * baseline_half_mm + focus_mm * focus_mm).sqrt();
    let cam_f = cam_size.0 as f64 * cam_distance / cam_field_mm;
    let model = |size: (u32, u32), f: f64, dist: [f64; 5]| PinholeModel {
        width: size.0,
        height: size.1,
        fx: f,
        fy: f,
        cx: (size.0 as f64 - 1.0) / 2.0,
        cy: (size.1 as f64 - 1.0) / 2.0,
        dist,
    };
    let projector = model(proj_size, proj_f, [-0.02, 0.0, 0.0, 0.0, 0.0]);
    let focus_point = Point3::new(0.0, 0.0, focus_mm);
    let mut devices = Vec::new();
    for k in 0..cameras.max(1) {
        // Cameras on a ring: k = 0 at −x, k = 1 at +x, more in between.
        let angle = std::f64::consts::PI * (1.0 + 2.0 * k as f64 / cameras.max(2) as f64);
        let centre = Point3::new(
            baseline_half_mm * angle.cos(),
            baseline_half_mm * angle.sin(),
            0.0,
        );
        let z = (focus_point - centre).normalize();
        // Keep each camera's image rows roughly along the head's y axis.
        let x = Vector3::y().cross(&z).normalize();
        let y = z.cross(&x);
        let rotation =
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
                nalgebra::Matrix3::from_columns(&[x, y, z]),
            ));
        let t_head_cam = Isometry3::from_parts(centre.coords.into(), rotation);
        devices.push((
            format!("cam{k}"),
            model(cam_size, cam_f, [-0.05, 0.02, 0.0, 0.0, 0.0]),
            t_head_cam,
        ));
    }
    let t_head_scanner = devices[0].2;
    let t_scanner_head = t_head_scanner.inverse();
    let rig = Rig {
        cameras: devices
            .into_iter()
            .map(|(name, model, t_head_cam)| RigDevice {
                name,
                model,
                t_scanner_device: t_scanner_head * t_head_cam,
            })
            .collect(),
        projector: Some(RigDevice {
            name: "proj".into(),
            model: projector,
            t_scanner_device: t_scanner_head,
        }),
        length_unit: "mm".into(),
        handheld: None,
    };
    RigGeometry {
        rig,
        t_head_scanner,
        focus_mm,
    }
}
