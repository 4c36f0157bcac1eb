//! PLY point clouds: writing arch3d's binary little-endian cloud and reading the vertex element
//! of any PLY (binary little/big endian or ASCII) as named f64 columns.

use std::io::{BufRead, Read};
use std::path::Path;

use crate::error::{Error, Result};
use crate::fsutil;

/// One reconstructed point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudPoint {
    /// Position in the scanner frame, in the rig's length unit.
    pub position: [f32; 3],
    /// Unit normal towards the camera, or zero when unknown.
    pub normal: [f32; 3],
    /// Decoding quality in 0..=1.
    pub quality: f32,
    /// Camera pixel column.
    pub u: u32,
    /// Camera pixel row.
    pub v: u32,
    /// Index of the camera in the rig.
    pub camera: u8,
}

/// Writes `points` as binary little-endian PLY with `x y z nx ny nz quality u v` (plus `camera`
/// when `with_camera`), atomically.
pub fn write_cloud(
    path: &Path,
    points: &[CloudPoint],
    with_camera: bool,
    comment: &str,
) -> Result<()> {
    fsutil::write_atomic(path, |w| {
        writeln!(w, "ply\nformat binary_little_endian 1.0")?;
        for line in comment.lines() {
            writeln!(w, "comment {line}")?;
        }
        writeln!(w, "element vertex {}", points.len())?;
        for p in ["x", "y", "z", "nx", "ny", "nz", "quality"] {
            writeln!(w, "property float {p}")?;
        }
        writeln!(w, "property int u\nproperty int v")?;
        if with_camera {
            writeln!(w, "property uchar camera")?;
        }
        writeln!(w, "end_header")?;
        let mut buf = Vec::with_capacity(40 * 4096);
        for chunk in points.chunks(4096) {
            buf.clear();
            for p in chunk {
                buf.extend_from_slice(&vertex_record(p));
                if with_camera {
                    buf.push(p.camera);
                }
            }
            w.write_all(&buf)?;
        }
        Ok(())
    })
}

/// A point's `x y z nx ny nz quality u v` as the file stores them: seven little-endian floats
/// and two ints, one fixed record (filled in place rather than appended field by field).
fn vertex_record(p: &CloudPoint) -> [u8; 36] {
    let floats = [
        p.position[0],
        p.position[1],
        p.position[2],
        p.normal[0],
        p.normal[1],
        p.normal[2],
        p.quality,
    ];
    let mut record = [0u8; 36];
    for (field, f) in record.chunks_exact_mut(4).zip(floats) {
        field.copy_from_slice(&f.to_le_bytes());
    }
    record[28..32].copy_from_slice(&(p.u as i32).to_le_bytes());
    record[32..36].copy_from_slice(&(p.v as i32).to_le_bytes());
    record
}

/// The vertex element of a PLY file: property names and one row of values per vertex.
#[derive(Debug, Clone, PartialEq)]
pub struct PlyVertices {
    /// Property names in file order.
    pub names: Vec<String>,
    /// Values, vertex-major (`rows[i][j]` is property j of vertex i).
    pub rows: Vec<Vec<f64>>,
}

impl PlyVertices {
    /// Column index of a property.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

#[derive(Clone, Copy)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

fn scalar_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "char" | "uchar" | "int8" | "uint8" => 1,
        "short" | "ushort" | "int16" | "uint16" => 2,
        "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
        "double" | "float64" => 8,
        _ => return None,
    })
}

fn decode(ty: &str, b: &[u8], enc: Encoding) -> f64 {
    macro_rules! num {
        ($t:ty) => {{
            let a = b.try_into().unwrap_or([0; std::mem::size_of::<$t>()]);
            f64::from(match enc {
                Encoding::Big => <$t>::from_be_bytes(a),
                _ => <$t>::from_le_bytes(a),
            })
        }};
    }
    match ty {
        "char" | "int8" => num!(i8),
        "uchar" | "uint8" => num!(u8),
        "short" | "int16" => num!(i16),
        "ushort" | "uint16" => num!(u16),
        "int" | "int32" => num!(i32),
        "uint" | "uint32" => num!(u32),
        "float" | "float32" => num!(f32),
        _ => num!(f64),
    }
}

/// Reads the vertex element (which must come first) of a PLY file.
pub fn read_vertices(path: &Path) -> Result<PlyVertices> {
    let file = crate::fsutil::open_input(path)?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if file_len > crate::fsutil::limits::MESH_BYTES {
        return Err(Error::invalid(
            path,
            "size",
            format!("{file_len} bytes: too large for a cloud"),
        ));
    }
    let mut r = std::io::BufReader::new(file);
    let bad = |field: &str, m: String| Error::invalid(path, field, m);
    let mut line = String::new();
    // A line longer than this is no PLY header or vertex line (and a device such as /dev/zero
    // has no line end at all).
    const MAX_LINE: u64 = 4096;
    let read_line = |r: &mut std::io::BufReader<std::fs::File>, line: &mut String| -> Result<()> {
        line.clear();
        let n = (&mut *r)
            .take(MAX_LINE)
            .read_line(line)
            .map_err(|e| Error::io(path, e))?;
        if n == 0 {
            return Err(Error::invalid(path, "header", "ends before end_header"));
        }
        if n as u64 == MAX_LINE && !line.ends_with('\n') {
            return Err(Error::invalid(
                path,
                "header",
                format!("a line longer than {MAX_LINE} bytes"),
            ));
        }
        Ok(())
    };
    read_line(&mut r, &mut line)?;
    if line.trim() != "ply" {
        return Err(bad("header", "not a PLY file".into()));
    }
    let mut enc = None;
    let mut count = None;
    let mut props: Vec<(String, String)> = Vec::new();
    let mut in_vertex = false;
    loop {
        read_line(&mut r, &mut line)?;
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.as_slice() {
            ["end_header"] => break,
            ["format", f, _] => {
                enc = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Little,
                    "binary_big_endian" => Encoding::Big,
                    other => return Err(bad("format", format!("unknown encoding {other}"))),
                })
            }
            ["element", name, n] => {
                in_vertex = *name == "vertex";
                if in_vertex {
                    if count.is_some() || !props.is_empty() {
                        return Err(bad("element vertex", "declared twice".into()));
                    }
                    count = Some(
                        n.parse::<usize>()
                            .map_err(|_| bad("element vertex", format!("bad count '{n}'")))?,
                    );
                } else if count.is_none() {
                    return Err(bad(
                        "element",
                        format!("'{name}' comes before the vertex element"),
                    ));
                }
            }
            ["property", "list", ..] if in_vertex => {
                return Err(bad(
                    "property",
                    "list properties on vertices are not supported".into(),
                ))
            }
            ["property", ty, name] if in_vertex => {
                scalar_size(ty).ok_or_else(|| bad("property", format!("unknown type {ty}")))?;
                props.push((ty.to_string(), name.to_string()));
            }
            _ => {}
        }
    }
    let enc = enc.ok_or_else(|| bad("format", "missing".into()))?;
    let count = count.ok_or_else(|| bad("element vertex", "missing".into()))?;
    if props.is_empty() {
        return Err(bad("element vertex", "no vertex properties".into()));
    }
    // The header admitted known types only.
    let sizes: Vec<usize> = props
        .iter()
        .map(|(ty, _)| scalar_size(ty).unwrap_or(0))
        .collect();
    let stride: usize = sizes.iter().sum();
    // Each vertex takes its record's bytes (binary) or at least a byte per property (ASCII): a
    // count the file cannot hold is refused before anything is allocated.
    let least = match enc {
        Encoding::Ascii => props.len(),
        _ => stride,
    };
    if count.saturating_mul(least) as u64 > file_len {
        return Err(bad(
            "element vertex",
            format!(
                "{count} vertices of at least {least} bytes do not fit a file of {file_len} bytes"
            ),
        ));
    }
    let mut rows = Vec::with_capacity(count);
    match enc {
        Encoding::Ascii => {
            for i in 0..count {
                read_line(&mut r, &mut line)
                    .map_err(|_| bad(&format!("vertex {i}"), "file ends early".into()))?;
                let vals: Vec<f64> = line
                    .split_whitespace()
                    .take(props.len())
                    .map(|s| s.parse::<f64>().unwrap_or(f64::NAN))
                    .collect();
                if vals.len() != props.len() || vals.iter().any(|v| v.is_nan()) {
                    return Err(bad(
                        &format!("vertex {i}"),
                        format!("expected {} numbers", props.len()),
                    ));
                }
                rows.push(vals);
            }
        }
        _ => {
            let mut buf = vec![0u8; stride * count];
            r.read_exact(&mut buf)
                .map_err(|_| bad("vertex data", format!("file ends before {count} vertices")))?;
            for rec in buf.chunks_exact(stride) {
                let mut at = 0;
                let mut row = Vec::with_capacity(props.len());
                for ((ty, _), s) in props.iter().zip(&sizes) {
                    row.push(decode(ty, &rec[at..at + s], enc));
                    at += s;
                }
                rows.push(row);
            }
        }
    }
    let names: Vec<String> = props.into_iter().map(|(_, n)| n).collect();
    // Positions must be points: a NaN or an infinity would pass silently through every sum.
    for (k, name) in names.iter().enumerate() {
        if !matches!(name.as_str(), "x" | "y" | "z") {
            continue;
        }
        if let Some(i) = rows.iter().position(|r| !r[k].is_finite()) {
            return Err(bad(
                &format!("vertex {i}.{name}"),
                format!("{} is not finite", rows[i][k]),
            ));
        }
    }
    Ok(PlyVertices { names, rows })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_clouds_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ply");
        let pts = vec![
            CloudPoint {
                position: [1.0, 2.0, 3.0],
                normal: [0.0, 0.0, -1.0],
                quality: 0.5,
                u: 7,
                v: 9,
                camera: 0,
            },
            CloudPoint {
                position: [-1.5, 0.25, 300.0],
                normal: [0.0; 3],
                quality: 1.0,
                u: 1687,
                v: 1351,
                camera: 0,
            },
        ];
        write_cloud(&p, &pts, false, "test").unwrap();
        let v = read_vertices(&p).unwrap();
        assert_eq!(
            v.names,
            ["x", "y", "z", "nx", "ny", "nz", "quality", "u", "v"]
        );
        assert_eq!(
            v.rows[1],
            vec![-1.5, 0.25, 300.0, 0.0, 0.0, 0.0, 1.0, 1687.0, 1351.0]
        );
    }
}
