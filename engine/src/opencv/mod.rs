//! OpenCV FileStorage (XML and YAML) reading, and import of projector–camera calibrations into
//! a [`Rig`] through a key mapping ([`ProcamLayout`]) rather than one parser per tool. Here: the
//! parsed tree ([`FileStorage`], [`FsNode`]); `xml.rs` and `yaml.rs` the two readers;
//! `layouts.rs` the key layouts and the import; `export.rs` the YAML a calibration exports.
//!
//! [`Rig`]: crate::rig::Rig

use std::path::Path;

use crate::error::{Error, Result};

mod export;
mod layouts;
mod xml;
mod yaml;

use xml::parse_xml;
use yaml::parse_yaml;

pub use export::camera_yaml;
pub use layouts::{
    detect_layout, import_procam, ProcamLayout, SizeKeys, SizeOverrides, LAYOUTS, PROCAM, SLSTUDIO,
};

/// One node of a FileStorage document.
#[derive(Debug, Clone, PartialEq)]
pub enum FsNode {
    /// An integer.
    Int(i64),
    /// A real number.
    Real(f64),
    /// A string.
    Str(String),
    /// A sequence.
    Seq(Vec<FsNode>),
    /// A mapping, in file order.
    Map(Vec<(String, FsNode)>),
    /// An `opencv-matrix`.
    Mat(FsMatrix),
}

/// An `opencv-matrix` node.
#[derive(Debug, Clone, PartialEq)]
pub struct FsMatrix {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// OpenCV type code (`d`, `f`, `i`, ...).
    pub dt: String,
    /// Row-major data.
    pub data: Vec<f64>,
}

impl FsNode {
    /// Child of a mapping by key.
    pub fn get(&self, key: &str) -> Option<&FsNode> {
        match self {
            FsNode::Map(m) => m.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The node as a number.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            FsNode::Int(i) => Some(*i as f64),
            FsNode::Real(r) => Some(*r),
            _ => None,
        }
    }

    /// The node's numbers: a matrix's data, a sequence of numbers, or a single number.
    pub fn numbers(&self) -> Option<Vec<f64>> {
        match self {
            FsNode::Mat(m) => Some(m.data.clone()),
            FsNode::Seq(s) => s.iter().map(FsNode::as_f64).collect(),
            n => n.as_f64().map(|v| vec![v]),
        }
    }
}

/// A parsed FileStorage file.
#[derive(Debug, Clone)]
pub struct FileStorage {
    /// Where it came from (for errors).
    pub path: std::path::PathBuf,
    /// The top-level mapping.
    pub root: FsNode,
}

impl FileStorage {
    /// Reads an XML (`<opencv_storage>`) or YAML (`%YAML:1.0`) FileStorage file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            crate::fsutil::read_to_string_limited(path, crate::fsutil::limits::CALIBRATION_BYTES)?;
        Self::parse(path, &text)
    }

    /// Parses FileStorage text; the format is told by its first characters.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let trimmed = text.trim_start();
        let root = if trimmed.starts_with("<?xml") || trimmed.starts_with("<opencv_storage") {
            parse_xml(path, text)?
        } else if trimmed.starts_with("%YAML") {
            parse_yaml(path, text)?
        } else {
            return Err(Error::invalid(
                path,
                "(header)",
                "not an OpenCV FileStorage file (expected <?xml or %YAML)",
            ));
        };
        Ok(Self {
            path: path.to_path_buf(),
            root,
        })
    }

    fn node(&self, key: &str) -> Result<&FsNode> {
        self.root
            .get(key)
            .ok_or_else(|| Error::invalid(&self.path, key, "missing"))
    }

    /// The numbers under `key`, exactly `n` of them, all finite.
    pub fn numbers(&self, key: &str, n: usize) -> Result<Vec<f64>> {
        let v = self
            .node(key)?
            .numbers()
            .ok_or_else(|| Error::invalid(&self.path, key, "expected numbers"))?;
        if v.len() != n {
            return Err(Error::invalid(
                &self.path,
                key,
                format!("expected {n} numbers, found {}", v.len()),
            ));
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(Error::invalid(
                &self.path,
                format!("{key}[{i}]"),
                "not a finite number",
            ));
        }
        Ok(v)
    }

    /// A 3x3 camera matrix under `key` (zero skew required).
    pub fn camera_matrix(&self, key: &str) -> Result<(f64, f64, f64, f64)> {
        let k = self.numbers(key, 9)?;
        if k[1].abs() > 1e-9
            || k[3] != 0.0
            || k[6] != 0.0
            || k[7] != 0.0
            || (k[8] - 1.0).abs() > 1e-12
        {
            return Err(Error::invalid(
                &self.path,
                key,
                "expected [fx 0 cx; 0 fy cy; 0 0 1] (skew is not supported)",
            ));
        }
        Ok((k[0], k[4], k[2], k[5]))
    }

    /// Distortion coefficients under `key`: 1, 4, 5 or more (only k1 k2 p1 p2 k3 may be non-zero).
    pub fn distortion(&self, key: &str) -> Result<[f64; 5]> {
        let v = self
            .node(key)?
            .numbers()
            .ok_or_else(|| Error::invalid(&self.path, key, "expected numbers"))?;
        if !matches!(v.len(), 1 | 4 | 5 | 8 | 12 | 14) {
            return Err(Error::invalid(
                &self.path,
                key,
                format!("expected 4, 5, 8, 12 or 14 coefficients, found {}", v.len()),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::invalid(&self.path, key, "not a finite number"));
        }
        if v.iter().skip(5).any(|x| *x != 0.0) {
            return Err(Error::invalid(
                &self.path,
                key,
                "rational or thin-prism terms are not supported",
            ));
        }
        let mut d = [0.0; 5];
        for (o, x) in d.iter_mut().zip(&v) {
            *o = *x;
        }
        Ok(d)
    }
}

fn matrix<'a>(
    path: &Path,
    at: &str,
    rows: &str,
    cols: &str,
    dt: &str,
    data: impl Iterator<Item = &'a str>,
) -> Result<FsNode> {
    let parse_dim = |s: &str, name: &str| {
        s.trim().parse::<usize>().map_err(|_| {
            Error::invalid(
                path,
                format!("{at}.{name}"),
                format!("expected a count, found '{s}'"),
            )
        })
    };
    let rows = parse_dim(rows, "rows")?;
    let cols = parse_dim(cols, "cols")?;
    let channels = dt
        .trim()
        .chars()
        .next()
        .and_then(|c| c.to_digit(10))
        .unwrap_or(1) as usize;
    let mut values = Vec::new();
    for (i, tok) in data.enumerate() {
        let tok = tok.trim().trim_end_matches(',');
        if tok.is_empty() {
            continue;
        }
        let v = parse_real(tok).ok_or_else(|| {
            Error::invalid(
                path,
                format!("{at}.data[{i}]"),
                format!("not a number: '{tok}'"),
            )
        })?;
        values.push(v);
    }
    if values.len() != rows * cols * channels {
        return Err(Error::invalid(
            path,
            format!("{at}.data"),
            format!("{} values for a {rows}x{cols} matrix", values.len()),
        ));
    }
    Ok(FsNode::Mat(FsMatrix {
        rows,
        cols,
        dt: dt.trim().to_string(),
        data: values,
    }))
}

fn parse_real(tok: &str) -> Option<f64> {
    match tok.to_ascii_lowercase().as_str() {
        ".nan" | "nan" => Some(f64::NAN),
        ".inf" | "inf" => Some(f64::INFINITY),
        "-.inf" | "-inf" => Some(f64::NEG_INFINITY),
        _ => tok.parse::<f64>().ok(),
    }
}

fn scalar(tok: &str) -> FsNode {
    let tok = tok.trim();
    if let Ok(i) = tok.parse::<i64>() {
        return FsNode::Int(i);
    }
    if let Some(r) = parse_real(tok) {
        return FsNode::Real(r);
    }
    FsNode::Str(tok.trim_matches(|c| c == '"' || c == '\'').to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::PinholeModel;

    const YAML: &str = "%YAML:1.0\n---\nimage_width: 640\nname: \"left cam\"\nimages:\n  - a.jpg\n  - b.jpg\nK: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0.,\n       501., 240., 0., 0., 1. ]\nD: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0.1, -0.2, 0., 0., 0. ]\n";

    #[test]
    fn reads_yaml_scalars_sequences_and_matrices() {
        let fs = FileStorage::parse(Path::new("t.yml"), YAML).unwrap();
        assert_eq!(fs.root.get("image_width"), Some(&FsNode::Int(640)));
        assert_eq!(fs.root.get("name"), Some(&FsNode::Str("left cam".into())));
        assert_eq!(
            fs.root
                .get("images")
                .and_then(|n| if let FsNode::Seq(s) = n {
                    Some(s.len())
                } else {
                    None
                }),
            Some(2)
        );
        assert_eq!(fs.camera_matrix("K").unwrap(), (500.0, 501.0, 320.0, 240.0));
        assert_eq!(fs.distortion("D").unwrap(), [0.1, -0.2, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn camera_yaml_reads_back() {
        let m = PinholeModel {
            width: 640,
            height: 480,
            fx: 532.8269,
            fy: 532.9457,
            cx: 342.4871,
            cy: 233.8562,
            dist: [-0.28, 0.025, 0.0012, -0.00013, 0.163],
        };
        let fs = FileStorage::parse(Path::new("c.yml"), &camera_yaml(&m, Some(0.195))).unwrap();
        assert_eq!(
            fs.camera_matrix("camera_matrix").unwrap(),
            (m.fx, m.fy, m.cx, m.cy)
        );
        assert_eq!(fs.distortion("distortion_coefficients").unwrap(), m.dist);
        assert_eq!(fs.numbers("image_width", 1).unwrap(), vec![640.0]);
    }

    #[test]
    fn a_short_matrix_names_its_key() {
        let bad = YAML.replace("0., 0., 1. ]", "0., 0. ]");
        let err = FileStorage::parse(Path::new("t.yml"), &bad)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("t.yml") && err.contains("data") && err.contains("8 values"),
            "{err}"
        );
    }
}
