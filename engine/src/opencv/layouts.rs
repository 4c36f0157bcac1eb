//! Projector–camera import: where each tool keeps its intrinsics, distortion, extrinsics and
//! image sizes ([`ProcamLayout`]), and the import into a [`Rig`].

use nalgebra::{Isometry3, Matrix3, Vector3};

use super::FileStorage;
use crate::camera::PinholeModel;
use crate::error::{Error, Result};
use crate::rig::{isometry_from, Rig, RigDevice};

/// Where an image size comes from in a FileStorage file.
#[derive(Debug, Clone, Copy)]
pub enum SizeKeys {
    /// Two scalar keys: width, height.
    WidthHeight(&'static str, &'static str),
    /// One key holding [rows, cols].
    RowsCols(&'static str),
    /// Not in the file: the caller must give it.
    Absent,
}

/// The keys under which a tool stores a one-camera, one-projector calibration, with
/// `P_proj = R P_cam + T`.
#[derive(Debug, Clone, Copy)]
pub struct ProcamLayout {
    /// A short name (`slstudio`, `procam`).
    pub name: &'static str,
    /// Camera matrix key.
    pub camera_matrix: &'static str,
    /// Camera distortion key.
    pub camera_dist: &'static str,
    /// Projector matrix key.
    pub projector_matrix: &'static str,
    /// Projector distortion key.
    pub projector_dist: &'static str,
    /// Rotation of `T_proj_cam`.
    pub rotation: &'static str,
    /// Translation of `T_proj_cam`.
    pub translation: &'static str,
    /// Camera image size.
    pub camera_size: SizeKeys,
    /// Projector size.
    pub projector_size: SizeKeys,
}

/// SLStudio's `calibration.xml`.
pub const SLSTUDIO: ProcamLayout = ProcamLayout {
    name: "slstudio",
    camera_matrix: "Kc",
    camera_dist: "kc",
    projector_matrix: "Kp",
    projector_dist: "kp",
    rotation: "Rp",
    translation: "Tp",
    camera_size: SizeKeys::WidthHeight("frameWidth", "frameHeight"),
    projector_size: SizeKeys::WidthHeight("screenResX", "screenResY"),
};

/// kamino410/procam-calibration's `calibration_result.xml` (its `roration` spelling included).
pub const PROCAM: ProcamLayout = ProcamLayout {
    name: "procam",
    camera_matrix: "cam_int",
    camera_dist: "cam_dist",
    projector_matrix: "proj_int",
    projector_dist: "proj_dist",
    rotation: "roration",
    translation: "translation",
    camera_size: SizeKeys::RowsCols("img_shape"),
    projector_size: SizeKeys::Absent,
};

/// Every known layout, for `--layout` and auto-detection.
pub const LAYOUTS: [ProcamLayout; 2] = [SLSTUDIO, PROCAM];

impl ProcamLayout {
    fn keys(&self) -> Vec<&'static str> {
        let mut k = vec![
            self.camera_matrix,
            self.camera_dist,
            self.projector_matrix,
            self.projector_dist,
            self.rotation,
            self.translation,
        ];
        for s in [self.camera_size, self.projector_size] {
            match s {
                SizeKeys::WidthHeight(w, h) => k.extend([w, h]),
                SizeKeys::RowsCols(r) => k.push(r),
                SizeKeys::Absent => {}
            }
        }
        k
    }

    /// The layout by name.
    pub fn by_name(name: &str) -> Option<Self> {
        LAYOUTS.into_iter().find(|l| l.name == name)
    }
}

/// Sizes that a file may lack, given by the user.
#[derive(Debug, Clone, Copy, Default)]
pub struct SizeOverrides {
    /// Camera image (width, height).
    pub camera: Option<(u32, u32)>,
    /// Projector (width, height).
    pub projector: Option<(u32, u32)>,
}

/// Picks the layout whose keys are all in the file; when none fits, an error naming the first
/// missing key of the closest layout.
pub fn detect_layout(fs: &FileStorage) -> Result<ProcamLayout> {
    let missing = |l: &ProcamLayout| {
        l.keys()
            .into_iter()
            .filter(|k| fs.root.get(k).is_none())
            .collect::<Vec<_>>()
    };
    let best = LAYOUTS
        .iter()
        .min_by_key(|l| missing(l).len())
        .copied()
        .unwrap_or(SLSTUDIO);
    match missing(&best).first() {
        None => Ok(best),
        Some(k) => Err(Error::invalid(
            &fs.path,
            *k,
            format!("missing (closest known layout: {})", best.name),
        )),
    }
}

fn size(
    fs: &FileStorage,
    keys: SizeKeys,
    given: Option<(u32, u32)>,
    what: &str,
) -> Result<(u32, u32)> {
    let as_size = |key: &str, v: f64| -> Result<u32> {
        if v >= 1.0 && v.fract() == 0.0 && v < 1e6 {
            Ok(v as u32)
        } else {
            Err(Error::invalid(
                &fs.path,
                key,
                format!("not an image size: {v}"),
            ))
        }
    };
    let (key, stored) = match keys {
        SizeKeys::WidthHeight(w, h) => (
            w,
            (
                as_size(w, fs.numbers(w, 1)?[0])?,
                as_size(h, fs.numbers(h, 1)?[0])?,
            ),
        ),
        SizeKeys::RowsCols(k) => {
            let v = fs.numbers(k, 2)?;
            (k, (as_size(k, v[1])?, as_size(k, v[0])?))
        }
        SizeKeys::Absent => {
            return given.ok_or_else(|| {
                Error::invalid(
                    &fs.path,
                    format!("{what} size"),
                    format!("not stored in this file: give it with --{what}-size WIDTHxHEIGHT"),
                )
            })
        }
    };
    // A size the file stores is the calibration's: another one given is a mistake, not an
    // override.
    match given {
        Some(g) if g != stored => Err(Error::invalid(
            &fs.path,
            key,
            format!(
                "the file stores a {what} of {}x{}, but {}x{} was given (--{what}-size is for files that lack it)",
                stored.0, stored.1, g.0, g.1
            ),
        )),
        _ => Ok(stored),
    }
}

/// Builds a one-camera rig (scanner frame = camera frame) from a FileStorage calibration.
pub fn import_procam(
    fs: &FileStorage,
    layout: &ProcamLayout,
    sizes: SizeOverrides,
    length_unit: &str,
) -> Result<Rig> {
    let (cw, ch) = size(fs, layout.camera_size, sizes.camera, "camera")?;
    let (pw, ph) = size(fs, layout.projector_size, sizes.projector, "projector")?;
    let model = |m: &str, d: &str, w: u32, h: u32| -> Result<PinholeModel> {
        let (fx, fy, cx, cy) = fs.camera_matrix(m)?;
        if !(fx > 0.0 && fy > 0.0 && fx.is_finite() && fy.is_finite()) {
            return Err(Error::invalid(
                &fs.path,
                m,
                format!("focal lengths fx {fx}, fy {fy} must be positive"),
            ));
        }
        Ok(PinholeModel {
            width: w,
            height: h,
            fx,
            fy,
            cx,
            cy,
            dist: fs.distortion(d)?,
        })
    };
    let r = fs.numbers(layout.rotation, 9)?;
    let t = fs.numbers(layout.translation, 3)?;
    let t_proj_cam: Isometry3<f64> =
        isometry_from(Matrix3::from_row_slice(&r), Vector3::new(t[0], t[1], t[2]))
            .map_err(|m| Error::invalid(&fs.path, layout.rotation, m))?;
    Ok(Rig {
        cameras: vec![RigDevice {
            name: "cam0".into(),
            model: model(layout.camera_matrix, layout.camera_dist, cw, ch)?,
            t_scanner_device: Isometry3::identity(),
        }],
        projector: Some(RigDevice {
            name: "proj".into(),
            model: model(layout.projector_matrix, layout.projector_dist, pw, ph)?,
            t_scanner_device: t_proj_cam.inverse(),
        }),
        length_unit: length_unit.to_string(),
        handheld: None,
    })
}
