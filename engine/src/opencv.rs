//! OpenCV FileStorage (XML and YAML) reading, and import of projector–camera calibrations into
//! a [`Rig`] through a key mapping ([`ProcamLayout`]) rather than one parser per tool.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Vector3};

use crate::camera::PinholeModel;
use crate::error::{Error, Result};
use crate::rig::{isometry_from, Rig, RigDevice};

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
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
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

// ---------------------------------------------------------------------------------------------
// XML

fn parse_xml(path: &Path, text: &str) -> Result<FsNode> {
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| Error::invalid(path, "(xml)", e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "opencv_storage" {
        return Err(Error::invalid(
            path,
            root.tag_name().name(),
            "expected <opencv_storage>",
        ));
    }
    xml_node(path, root, "")
}

fn xml_node(path: &Path, el: roxmltree::Node, at: &str) -> Result<FsNode> {
    let children: Vec<_> = el.children().filter(|c| c.is_element()).collect();
    if el.attribute("type_id") == Some("opencv-matrix") {
        let field = |name: &str| -> Result<String> {
            children
                .iter()
                .find(|c| c.tag_name().name() == name)
                .map(|c| c.text().unwrap_or("").trim().to_string())
                .ok_or_else(|| {
                    Error::invalid(path, format!("{at}.{name}"), "missing in opencv-matrix")
                })
        };
        return matrix(
            path,
            at,
            &field("rows")?,
            &field("cols")?,
            &field("dt")?,
            field("data")?.split_whitespace(),
        );
    }
    if children.is_empty() {
        let text = el.text().unwrap_or("").trim();
        let tokens: Vec<&str> = text.split_whitespace().collect();
        return Ok(match tokens.len() {
            0 => FsNode::Str(String::new()),
            1 => scalar(tokens[0]),
            _ if text.starts_with('"') => FsNode::Str(text.trim_matches('"').to_string()),
            _ => FsNode::Seq(tokens.into_iter().map(scalar).collect()),
        });
    }
    if children.iter().all(|c| c.tag_name().name() == "_") {
        let items = children
            .iter()
            .enumerate()
            .map(|(i, c)| xml_node(path, *c, &format!("{at}[{i}]")))
            .collect::<Result<_>>()?;
        return Ok(FsNode::Seq(items));
    }
    let mut map = Vec::new();
    for c in children {
        let name = c.tag_name().name().to_string();
        let sub = if at.is_empty() {
            name.clone()
        } else {
            format!("{at}.{name}")
        };
        map.push((name, xml_node(path, c, &sub)?));
    }
    Ok(FsNode::Map(map))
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

// ---------------------------------------------------------------------------------------------
// YAML (the subset OpenCV writes: block maps and sequences, flow sequences, !!opencv-matrix)

struct Line<'a> {
    number: usize,
    indent: usize,
    text: &'a str,
}

fn parse_yaml(path: &Path, text: &str) -> Result<FsNode> {
    let lines: Vec<Line> = text
        .lines()
        .enumerate()
        .filter_map(|(i, raw)| {
            let content = strip_comment(raw);
            let t = content.trim_end();
            let trimmed = t.trim_start();
            if trimmed.is_empty()
                || trimmed.starts_with('%')
                || trimmed == "---"
                || trimmed == "..."
            {
                return None;
            }
            Some(Line {
                number: i + 1,
                indent: t.len() - trimmed.len(),
                text: trimmed,
            })
        })
        .collect();
    let mut pos = 0;
    let node = yaml_block(path, &lines, &mut pos, 0)?;
    if pos < lines.len() {
        return Err(Error::invalid(
            path,
            format!("line {}", lines[pos].number),
            "unexpected indentation",
        ));
    }
    Ok(node)
}

fn strip_comment(line: &str) -> &str {
    let mut in_quote = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => in_quote = !in_quote,
            '#' if !in_quote => return &line[..i],
            _ => {}
        }
    }
    line
}

fn yaml_block(path: &Path, lines: &[Line], pos: &mut usize, min_indent: usize) -> Result<FsNode> {
    let Some(first) = lines.get(*pos) else {
        return Ok(FsNode::Map(Vec::new()));
    };
    if first.indent < min_indent {
        return Ok(FsNode::Map(Vec::new()));
    }
    let indent = first.indent;
    if first.text.starts_with("- ") || first.text == "-" {
        let mut items = Vec::new();
        while let Some(l) = lines.get(*pos) {
            if l.indent != indent || !(l.text.starts_with("- ") || l.text == "-") {
                break;
            }
            let rest = l.text[1..].trim();
            *pos += 1;
            items.push(if rest.is_empty() {
                yaml_block(path, lines, pos, indent + 1)?
            } else {
                yaml_value(path, lines, pos, rest, l.number, indent + 1)?
            });
        }
        return Ok(FsNode::Seq(items));
    }
    let mut map = Vec::new();
    while let Some(l) = lines.get(*pos) {
        if l.indent < indent {
            break;
        }
        if l.indent > indent {
            return Err(Error::invalid(
                path,
                format!("line {}", l.number),
                "unexpected indentation",
            ));
        }
        let Some((key, rest)) = l.text.split_once(':') else {
            return Err(Error::invalid(
                path,
                format!("line {}", l.number),
                "expected 'key: value'",
            ));
        };
        *pos += 1;
        let key = key.trim().trim_matches('"').to_string();
        let value = yaml_value(path, lines, pos, rest.trim(), l.number, indent + 1)?;
        map.push((key, value));
    }
    Ok(FsNode::Map(map))
}

fn yaml_value(
    path: &Path,
    lines: &[Line],
    pos: &mut usize,
    rest: &str,
    number: usize,
    child_indent: usize,
) -> Result<FsNode> {
    if let Some(tag) = rest.strip_prefix("!!") {
        let node = yaml_block(path, lines, pos, child_indent)?;
        if tag.trim() == "opencv-matrix" {
            let field = |k: &str| -> Result<String> {
                match node.get(k) {
                    Some(FsNode::Int(i)) => Ok(i.to_string()),
                    Some(FsNode::Str(s)) => Ok(s.clone()),
                    _ => Err(Error::invalid(
                        path,
                        format!("line {number}: {k}"),
                        "missing in opencv-matrix",
                    )),
                }
            };
            let data = match node.get("data") {
                Some(FsNode::Seq(items)) => items.clone(),
                _ => {
                    return Err(Error::invalid(
                        path,
                        format!("line {number}: data"),
                        "missing in opencv-matrix",
                    ))
                }
            };
            let toks: Vec<String> = data
                .iter()
                .map(|n| match n {
                    FsNode::Int(i) => i.to_string(),
                    FsNode::Real(r) => r.to_string(),
                    FsNode::Str(s) => s.clone(),
                    _ => String::from("?"),
                })
                .collect();
            return matrix(
                path,
                &format!("line {number}"),
                &field("rows")?,
                &field("cols")?,
                &field("dt")?,
                toks.iter().map(String::as_str),
            );
        }
        return Ok(node);
    }
    if rest.starts_with('[') || rest.starts_with('{') {
        let (open, close) = if rest.starts_with('[') {
            ('[', ']')
        } else {
            ('{', '}')
        };
        let mut text = rest.to_string();
        while depth(&text, open, close) > 0 {
            let Some(l) = lines.get(*pos) else {
                return Err(Error::invalid(
                    path,
                    format!("line {number}"),
                    format!("unclosed '{open}'"),
                ));
            };
            text.push(' ');
            text.push_str(l.text);
            *pos += 1;
        }
        let inner = text.trim().trim_start_matches(open).trim_end_matches(close);
        if open == '[' {
            return Ok(FsNode::Seq(
                inner
                    .split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .map(scalar)
                    .collect(),
            ));
        }
        let mut map = Vec::new();
        for item in inner.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = item.split_once(':').ok_or_else(|| {
                Error::invalid(
                    path,
                    format!("line {number}"),
                    "expected 'key: value' in a flow map",
                )
            })?;
            map.push((k.trim().to_string(), scalar(v)));
        }
        return Ok(FsNode::Map(map));
    }
    if rest.is_empty() {
        return yaml_block(path, lines, pos, child_indent);
    }
    Ok(scalar(rest))
}

fn depth(text: &str, open: char, close: char) -> i32 {
    text.chars().fold(0, |d, c| {
        if c == open {
            d + 1
        } else if c == close {
            d - 1
        } else {
            d
        }
    })
}

// ---------------------------------------------------------------------------------------------
// Projector–camera import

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
    if let Some(s) = given {
        return Ok(s);
    }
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
    match keys {
        SizeKeys::WidthHeight(w, h) => Ok((
            as_size(w, fs.numbers(w, 1)?[0])?,
            as_size(h, fs.numbers(h, 1)?[0])?,
        )),
        SizeKeys::RowsCols(k) => {
            let v = fs.numbers(k, 2)?;
            Ok((as_size(k, v[1])?, as_size(k, v[0])?))
        }
        SizeKeys::Absent => Err(Error::invalid(
            &fs.path,
            format!("{what} size"),
            "not stored in this file: give it on the command line",
        )),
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
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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

/// Writes one camera as OpenCV FileStorage YAML (`image_width`, `image_height`,
/// `camera_matrix`, `distortion_coefficients`), the layout `cv::FileStorage` and OpenCV's
/// calibration sample read.
pub fn camera_yaml(model: &PinholeModel, rms_px: Option<f64>) -> String {
    let mat = |name: &str, rows: usize, cols: usize, data: &[f64]| {
        let values: Vec<String> = data.iter().map(|v| format!("{v:.17e}")).collect();
        format!("{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n", values.join(", "))
    };
    let mut out = format!(
        "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\n",
        model.width, model.height
    );
    if let Some(r) = rms_px {
        out.push_str(&format!("avg_reprojection_error: {r:.17e}\n"));
    }
    out.push_str(&mat(
        "camera_matrix",
        3,
        3,
        &[
            model.fx, 0.0, model.cx, 0.0, model.fy, model.cy, 0.0, 0.0, 1.0,
        ],
    ));
    out.push_str(&mat("distortion_coefficients", 5, 1, &model.dist));
    out
}
