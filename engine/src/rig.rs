//! A rig: N cameras and one projector (an inverse camera) with their poses in the scanner frame,
//! stored as `arch3d-rig/1` JSON (see docs/formats.md).

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

use crate::camera::PinholeModel;
use crate::error::{Error, Result};
use crate::fsutil;
use crate::json_fields::{self, Fields};

/// The pose type of rig devices (`T_scanner_device`).
pub type Isometry = Isometry3<f64>;

/// The format tag of a rig file.
pub const RIG_FORMAT: &str = "arch3d-rig/1";

/// One camera or the projector of a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RigDevice {
    /// Frame name (`cam0`, `cam1`, `proj`).
    pub name: String,
    /// Intrinsics and distortion.
    pub model: PinholeModel,
    /// Pose: maps this device's coordinates into the scanner frame.
    pub t_scanner_device: Isometry3<f64>,
}

/// Cameras and projector of a structured-light scanner.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The cameras; the scanner frame is the first camera's unless its pose says otherwise.
    pub cameras: Vec<RigDevice>,
    /// The projector; `None` for a rig of cameras only (a camera calibration).
    pub projector: Option<RigDevice>,
    /// Length unit of every translation (normally "mm").
    pub length_unit: String,
}

impl Rig {
    /// `T_proj_cam` for camera `index`: maps that camera's coordinates into the projector frame
    /// (`None` without a projector).
    pub fn t_proj_cam(&self, index: usize) -> Option<Isometry3<f64>> {
        let proj = self.projector.as_ref()?;
        Some(proj.t_scanner_device.inverse() * self.cameras[index].t_scanner_device)
    }

    /// Reads and validates an `arch3d-rig/1` file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            crate::fsutil::read_to_string_limited(path, crate::fsutil::limits::DESCRIPTION_BYTES)?;
        Self::from_json_text(path, &text)
    }

    /// Parses and validates rig JSON; `path` only names the source in errors.
    pub fn from_json_text(path: &Path, text: &str) -> Result<Self> {
        let doc = json_fields::parse(path, text)?;
        let root = Fields::root(path, &doc)?;
        root.expect_format(RIG_FORMAT)?;
        let length_unit = root.str("length_unit")?.to_string();
        let cams = root
            .get("cameras")?
            .as_array()
            .ok_or_else(|| root.error("cameras", "expected an array"))?;
        if cams.is_empty() {
            return Err(root.error("cameras", "a rig needs at least one camera"));
        }
        let names: Vec<String> = (0..cams.len()).map(|i| format!("cameras[{i}]")).collect();
        let mut cameras = Vec::with_capacity(cams.len());
        for (v, at) in cams.iter().zip(&names) {
            let Value::Object(map) = v else {
                return Err(Error::invalid(path, at.clone(), "expected an object"));
            };
            cameras.push(read_device(Fields { path, at, map })?);
        }
        let projector = match root.map.get("projector") {
            None | Some(Value::Null) => None,
            Some(_) => Some(read_device(root.object("projector", "projector")?)?),
        };
        Ok(Self {
            cameras,
            projector,
            length_unit,
        })
    }

    /// The rig as `arch3d-rig/1` JSON.
    pub fn to_json(&self) -> Value {
        json!({
            "format": RIG_FORMAT,
            "length_unit": self.length_unit,
            "cameras": self.cameras.iter().map(device_json).collect::<Vec<_>>(),
            "projector": self.projector.as_ref().map(device_json),
        })
    }

    /// Writes the rig atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        fsutil::write_json(path, &self.to_json())
    }
}

fn device_json(d: &RigDevice) -> Value {
    let m = &d.model;
    let r = d.t_scanner_device.rotation.to_rotation_matrix();
    let r = r.matrix();
    let t = d.t_scanner_device.translation.vector;
    json!({
        "name": d.name,
        "model": {
            "width": m.width, "height": m.height,
            "fx": m.fx, "fy": m.fy, "cx": m.cx, "cy": m.cy,
            "dist": m.dist,
        },
        "T_scanner_device": {
            "rotation": [[r[(0,0)], r[(0,1)], r[(0,2)]], [r[(1,0)], r[(1,1)], r[(1,2)]], [r[(2,0)], r[(2,1)], r[(2,2)]]],
            "translation": [t.x, t.y, t.z],
        },
    })
}

fn read_device(f: Fields) -> Result<RigDevice> {
    let name = f.str("name")?.to_string();
    let model_at = f.name("model");
    let m = f.object("model", &model_at)?;
    let model = PinholeModel {
        width: m.u32("width")?,
        height: m.u32("height")?,
        fx: m.f64("fx")?,
        fy: m.f64("fy")?,
        cx: m.f64("cx")?,
        cy: m.f64("cy")?,
        dist: m.f64_array::<5>("dist")?,
    };
    validate_model(&m, &model)?;
    let pose_at = f.name("T_scanner_device");
    let p = f.object("T_scanner_device", &pose_at)?;
    let rows = p
        .get("rotation")?
        .as_array()
        .ok_or_else(|| p.error("rotation", "expected 3 rows"))?;
    if rows.len() != 3 {
        return Err(p.error("rotation", "expected 3 rows of 3 numbers"));
    }
    let mut r = Matrix3::zeros();
    for (i, row) in rows.iter().enumerate() {
        let cols = row
            .as_array()
            .filter(|c| c.len() == 3)
            .ok_or_else(|| p.error("rotation", format!("row {i} is not 3 numbers")))?;
        for (j, v) in cols.iter().enumerate() {
            r[(i, j)] = json_fields::number(p.path, &format!("{}.rotation[{i}][{j}]", pose_at), v)?;
        }
    }
    let t = p.f64_array::<3>("translation")?;
    let pose = isometry_from(r, Vector3::from(t)).map_err(|msg| p.error("rotation", msg))?;
    Ok(RigDevice {
        name,
        model,
        t_scanner_device: pose,
    })
}

fn validate_model(m: &Fields, model: &PinholeModel) -> Result<()> {
    if model.width == 0 || model.height == 0 {
        return Err(m.error("width", "image size must be positive"));
    }
    for (key, v) in [("fx", model.fx), ("fy", model.fy)] {
        if v <= 0.0 {
            return Err(m.error(key, format!("focal length must be positive, found {v}")));
        }
    }
    Ok(())
}

/// An isometry from a rotation matrix that must be orthonormal with determinant +1 (to 1e-6).
pub fn isometry_from(
    r: Matrix3<f64>,
    t: Vector3<f64>,
) -> std::result::Result<Isometry3<f64>, String> {
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if !(err < 1e-6) || !(r.determinant() > 0.0) {
        return Err(format!(
            "not a rotation (|RᵀR − I| = {err:.2e}, det = {:.6})",
            r.determinant()
        ));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::from(t), rot))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Rig {
        let model = PinholeModel {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 501.0,
            cx: 320.0,
            cy: 240.0,
            dist: [0.1, -0.01, 0.0, 0.0, 0.0],
        };
        let proj_pose =
            Isometry3::new(Vector3::new(100.0, 0.0, 5.0), Vector3::new(0.0, -0.2, 0.01));
        Rig {
            cameras: vec![RigDevice {
                name: "cam0".into(),
                model,
                t_scanner_device: Isometry3::identity(),
            }],
            projector: Some(RigDevice {
                name: "proj".into(),
                model,
                t_scanner_device: proj_pose,
            }),
            length_unit: "mm".into(),
        }
    }

    #[test]
    fn round_trips_through_json() {
        let rig = sample();
        let text = serde_json::to_string(&rig.to_json()).unwrap();
        let back = Rig::from_json_text(Path::new("rig.json"), &text).unwrap();
        assert_eq!(back.cameras[0].model, rig.cameras[0].model);
        let d = back.t_proj_cam(0).unwrap().inverse() * rig.t_proj_cam(0).unwrap();
        assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-12);
    }

    #[test]
    fn nan_is_named_by_field() {
        let text = serde_json::to_string_pretty(&sample().to_json())
            .unwrap()
            .replace("\"fy\": 501.0", "\"fy\": NaN");
        let err = Rig::from_json_text(Path::new("bad.json"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("bad.json") && err.contains("cameras[0].model.fy") && err.contains("NaN"),
            "{err}"
        );
    }

    #[test]
    fn unknown_version_is_refused() {
        let text = serde_json::to_string(&sample().to_json())
            .unwrap()
            .replace("arch3d-rig/1", "arch3d-rig/9");
        let err = Rig::from_json_text(Path::new("r.json"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("format") && err.contains("arch3d-rig/9"),
            "{err}"
        );
    }
}
