//! Versioned JSON files (`"format": "arch3d-…/N"`) as typed structs: each implements
//! [`Versioned`], is written by [`write`] and read back by [`read`], which checks the tag and
//! names the file and the field of what it refuses. Keys are written in sorted order (through
//! `serde_json::Value`), so that files diff well and a format's bytes do not depend on the
//! order of a struct's fields. Each format is documented in `docs/formats.md`.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::{fsutil, json_fields};

/// The most bytes a versioned JSON file may hold (reports and descriptions are kilobytes to a
/// few megabytes; a larger file is not one of ours).
pub const MAX_JSON_BYTES: u64 = 256 << 20;

/// A struct that is one versioned JSON format.
pub trait Versioned: Serialize + DeserializeOwned {
    /// The `format` tag, such as `arch3d-demo-report/1`.
    const FORMAT: &'static str;
}

/// Writes `value` to `path` atomically, as pretty JSON with sorted keys.
pub fn write<T: Versioned>(path: &Path, value: &T) -> Result<()> {
    let json = serde_json::to_value(value)
        .map_err(|e| Error::Internal(format!("{}: not serialisable: {e}", T::FORMAT)))?;
    if json.get("format").and_then(|f| f.as_str()) != Some(T::FORMAT) {
        return Err(Error::Internal(format!(
            "a {} value without its format tag",
            T::FORMAT
        )));
    }
    fsutil::write_json(path, &json)
}

/// Reads a `T` from `path`: at most [`MAX_JSON_BYTES`], the `format` tag checked first, then
/// every field (an error names the file and, where serde knows it, the field).
pub fn read<T: Versioned>(path: &Path) -> Result<T> {
    let text = fsutil::read_to_string_limited(path, MAX_JSON_BYTES)?;
    let value = json_fields::parse(path, &text)?;
    json_fields::Fields::root(path, &value)?.expect_format(T::FORMAT)?;
    serde_json::from_value(value).map_err(|e| Error::invalid(path, T::FORMAT, e.to_string()))
}

/// A rigid transform as these files write it: `rotation` row-major, `translation` in mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    /// Rotation matrix, rows.
    pub rotation: [[f64; 3]; 3],
    /// Translation, mm.
    pub translation: [f64; 3],
}

impl PoseJson {
    /// The matrix and vector of `t`.
    pub fn of(t: &nalgebra::Isometry3<f64>) -> Self {
        let r = t.rotation.to_rotation_matrix();
        let m = r.matrix();
        let v = t.translation.vector;
        Self {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation: [v.x, v.y, v.z],
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Writes `value`, reads it back, and returns what was read (for each format's own test).
    pub(crate) fn round_trip<T: Versioned>(value: &T) -> T {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("f.json");
        write(&path, value).expect("written");
        read(&path).expect("read back")
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Probe {
        format: String,
        x: f64,
    }
    impl Versioned for Probe {
        const FORMAT: &'static str = "arch3d-probe/1";
    }

    #[test]
    fn a_wrong_version_or_field_is_named() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("p.json");
        std::fs::write(&path, r#"{"format": "arch3d-probe/2", "x": 1}"#).expect("write");
        let e = read::<Probe>(&path)
            .expect_err("version 2 refused")
            .to_string();
        assert!(
            e.contains("p.json") && e.contains("format") && e.contains("arch3d-probe/2"),
            "{e}"
        );
        std::fs::write(&path, r#"{"format": "arch3d-probe/1"}"#).expect("write");
        let e = read::<Probe>(&path).expect_err("missing x").to_string();
        assert!(e.contains("p.json") && e.contains("`x`"), "{e}");
        let p = Probe {
            format: Probe::FORMAT.into(),
            x: 0.5,
        };
        assert_eq!(round_trip(&p), p);
    }
}
