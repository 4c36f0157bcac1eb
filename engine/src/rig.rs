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
    /// A handheld laser scanner's laser plane and attitude sensor (Tele-3D); `None` for a
    /// structured-light rig.
    pub handheld: Option<HandheldMount>,
}

/// What a handheld laser-plane scanner's rig adds: the plane its laser lights, seen by the
/// first camera, and where its attitude sensor sits (Tele-3D Eq. 5's `R_T_C`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandheldMount {
    /// The laser plane in the first camera's frame.
    pub laser_plane: crate::handheld::LaserPlane,
    /// `R_T_C`'s rotation: camera axes into the attitude sensor's; `None` until calibrated
    /// (`arch3d calibrate imu`).
    pub r_sensor_camera: Option<UnitQuaternion<f64>>,
    /// The sensor's centre in the camera frame, mm (`R_T_C`'s translation, from the scanner's
    /// drawing: a sensor that measures rotation cannot find it). The accelerometer moves with
    /// it, and a turn of the hand swings the camera about it.
    pub sensor_offset_mm: [f64; 3],
    /// The magnetometer's hard- and soft-iron correction; `None` until calibrated (`arch3d
    /// calibrate imu`): the readings are then used as they come.
    pub magnetometer: Option<crate::attitude::magnetometer::MagnetometerCalibration>,
    /// The accelerometer's scale and bias; `None` until calibrated (`arch3d calibrate imu`).
    pub accelerometer: Option<crate::attitude::accelerometer::AccelerometerCalibration>,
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
        let handheld = match root.map.get("handheld") {
            None | Some(Value::Null) => None,
            Some(_) => Some(read_handheld(root.object("handheld", "handheld")?)?),
        };
        Ok(Self {
            cameras,
            projector,
            length_unit,
            handheld,
        })
    }

    /// The rig as `arch3d-rig/1` JSON.
    pub fn to_json(&self) -> Value {
        json!({
            "format": RIG_FORMAT,
            "length_unit": self.length_unit,
            "cameras": self.cameras.iter().map(device_json).collect::<Vec<_>>(),
            "projector": self.projector.as_ref().map(device_json),
            "handheld": self.handheld.as_ref().map(handheld_json),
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
            "rotation": rotation_rows(r),
            "translation": [t.x, t.y, t.z],
        },
    })
}

fn rotation_rows(r: &Matrix3<f64>) -> Value {
    json!([
        [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
        [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
        [r[(2, 0)], r[(2, 1)], r[(2, 2)]]
    ])
}

fn handheld_json(h: &HandheldMount) -> Value {
    json!({
        "laser_plane": { "normal": h.laser_plane.normal, "offset_mm": h.laser_plane.offset_mm },
        "R_sensor_camera": h.r_sensor_camera.map(|q| rotation_rows(q.to_rotation_matrix().matrix())),
        "sensor_offset_mm": h.sensor_offset_mm,
        "magnetometer": h.magnetometer.map(|m| json!({
            "hard_iron_ut": m.hard_iron_ut,
            "soft_iron": rotation_rows(&m.matrix()),
        })),
        "accelerometer": h.accelerometer.map(|a| json!({ "scale": a.scale, "bias": a.bias })),
    })
}

/// A 3 × 3 matrix under `key` of `f`, row after row.
fn read_rows(f: &Fields, key: &str) -> Result<Matrix3<f64>> {
    let at = f.name(key);
    let rows = f
        .get(key)?
        .as_array()
        .filter(|rows| rows.len() == 3)
        .ok_or_else(|| f.error(key, "expected 3 rows of 3 numbers"))?;
    let mut r = Matrix3::zeros();
    for (i, row) in rows.iter().enumerate() {
        let cols = row
            .as_array()
            .filter(|c| c.len() == 3)
            .ok_or_else(|| f.error(key, format!("row {i} is not 3 numbers")))?;
        for (j, v) in cols.iter().enumerate() {
            r[(i, j)] = json_fields::number(f.path, &format!("{at}[{i}][{j}]"), v)?;
        }
    }
    Ok(r)
}

/// A 3 × 3 rotation under `key` of `f`, refused unless orthonormal with determinant +1.
fn read_rotation(f: &Fields, key: &str) -> Result<UnitQuaternion<f64>> {
    let pose =
        isometry_from(read_rows(f, key)?, Vector3::zeros()).map_err(|msg| f.error(key, msg))?;
    Ok(pose.rotation)
}

/// `read(f, key)`, or `None` where `key` is absent or `null` (a calibration not yet made).
fn optional<T>(
    f: &Fields,
    key: &str,
    read: impl FnOnce(&Fields, &str) -> Result<T>,
) -> Result<Option<T>> {
    match f.map.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(_) => read(f, key).map(Some),
    }
}

fn read_magnetometer(
    f: &Fields,
    key: &str,
) -> Result<crate::attitude::magnetometer::MagnetometerCalibration> {
    let at = f.name(key);
    let m = f.object(key, &at)?;
    let hard_iron_ut = m.f64_array::<3>("hard_iron_ut")?;
    let soft = read_rows(&m, "soft_iron")?;
    if !((soft - soft.transpose()).norm() < 1e-6 * soft.norm() && soft.determinant() > 0.0) {
        return Err(m.error(
            "soft_iron",
            "a symmetric matrix with a positive determinant (what calibrate imu writes)",
        ));
    }
    Ok(crate::attitude::magnetometer::MagnetometerCalibration {
        hard_iron_ut,
        soft_iron_row_major: std::array::from_fn(|k| soft[(k / 3, k % 3)]),
    })
}

fn read_accelerometer(
    f: &Fields,
    key: &str,
) -> Result<crate::attitude::accelerometer::AccelerometerCalibration> {
    let at = f.name(key);
    let a = f.object(key, &at)?;
    let scale = a.f64_array::<3>("scale")?;
    if !scale.iter().all(|s| *s > 0.5 && *s < 2.0) {
        return Err(a.error("scale", "each axis's scale within 0.5..2"));
    }
    Ok(crate::attitude::accelerometer::AccelerometerCalibration {
        scale,
        bias: a.f64_array::<3>("bias")?,
    })
}

fn read_handheld(f: Fields) -> Result<HandheldMount> {
    let plane_at = f.name("laser_plane");
    let p = f.object("laser_plane", &plane_at)?;
    let normal = Vector3::from(p.f64_array::<3>("normal")?);
    let offset_mm = p.f64("offset_mm")?;
    if !((normal.norm() - 1.0).abs() < 1e-6) {
        return Err(p.error(
            "normal",
            format!("a unit normal, found length {:.6}", normal.norm()),
        ));
    }
    if !offset_mm.is_finite() {
        return Err(p.error("offset_mm", "not a finite number"));
    }
    let r_sensor_camera = optional(&f, "R_sensor_camera", read_rotation)?;
    let sensor_offset_mm = f.f64_array::<3>("sensor_offset_mm")?;
    let magnetometer = optional(&f, "magnetometer", read_magnetometer)?;
    let accelerometer = optional(&f, "accelerometer", read_accelerometer)?;
    Ok(HandheldMount {
        laser_plane: crate::handheld::LaserPlane {
            normal: normal.into(),
            offset_mm,
        },
        r_sensor_camera,
        sensor_offset_mm,
        magnetometer,
        accelerometer,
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
    let r = read_rows(&p, "rotation")?;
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
            handheld: None,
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
    fn a_handheld_mount_round_trips_and_a_bad_plane_is_named() {
        let mut rig = sample();
        let plane = crate::handheld::LaserPlane::through(
            &nalgebra::Point3::new(0.0, 8.0, 0.0),
            &Vector3::new(0.0, -20.0, -8.0),
        )
        .unwrap();
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.1, -0.2, 1.5));
        rig.handheld = Some(HandheldMount {
            laser_plane: plane,
            r_sensor_camera: Some(r),
            sensor_offset_mm: [0.0, 30.0, -10.0],
            magnetometer: Some(crate::attitude::magnetometer::MagnetometerCalibration {
                hard_iron_ut: [3.0, -4.0, 5.0],
                soft_iron_row_major: [1.02, 0.01, 0.0, 0.01, 0.98, 0.02, 0.0, 0.02, 1.0],
            }),
            accelerometer: Some(crate::attitude::accelerometer::AccelerometerCalibration {
                scale: [1.001, 0.998, 1.003],
                bias: [0.002, -0.001, 0.0005],
            }),
        });
        let text = serde_json::to_string(&rig.to_json()).unwrap();
        let back = Rig::from_json_text(Path::new("rig.json"), &text).unwrap();
        let h = back.handheld.unwrap();
        assert!(h.laser_plane.angle_to(&plane) < 1e-12);
        assert!((h.laser_plane.offset_mm - plane.offset_mm).abs() < 1e-12);
        assert!(h.r_sensor_camera.unwrap().angle_to(&r) < 1e-9);
        assert_eq!(h.sensor_offset_mm, [0.0, 30.0, -10.0]);
        assert_eq!(h.magnetometer, rig.handheld.as_ref().unwrap().magnetometer);
        assert_eq!(
            h.accelerometer,
            rig.handheld.as_ref().unwrap().accelerometer
        );
        let mut doc = rig.to_json();
        doc["handheld"]["magnetometer"]["soft_iron"][0][1] = serde_json::json!(0.5);
        let err = Rig::from_json_text(Path::new("hand.json"), &doc.to_string())
            .unwrap_err()
            .to_string();
        assert!(err.contains("handheld.magnetometer.soft_iron"), "{err}");
        let mut doc = rig.to_json();
        doc["handheld"]["laser_plane"]["normal"] = serde_json::json!([0.0, 2.0, 0.0]);
        let err = Rig::from_json_text(Path::new("hand.json"), &doc.to_string())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("hand.json") && err.contains("handheld.laser_plane.normal"),
            "{err}"
        );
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
