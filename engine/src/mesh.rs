//! Triangle meshes: binary and ASCII STL, and PLY with a face list, read and written.

use std::io::{BufRead, Read};
use std::path::Path;

use nalgebra::{Point3, Vector3};

use crate::error::{Error, Result};
use crate::fsutil;

/// An indexed triangle mesh in millimetres.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriangleMesh {
    /// Vertex positions.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriangleMesh {
    /// A height field over an `nx` × `ny` vertex grid `step_mm` apart from `origin` (x, y),
    /// each square split in two, counter-clockwise seen from +z: a test surface.
    pub fn height_field(
        (nx, ny): (usize, usize),
        step_mm: f64,
        origin: [f64; 2],
        height: impl Fn(f64, f64) -> f64,
    ) -> Self {
        let mut m = Self::default();
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (
                    origin[0] + step_mm * i as f64,
                    origin[1] + step_mm * j as f64,
                );
                m.vertices.push(Point3::new(x, y, height(x, y)));
            }
        }
        for j in 0..ny.saturating_sub(1) {
            for i in 0..nx.saturating_sub(1) {
                let (k, n) = ((j * nx + i) as u32, nx as u32);
                m.triangles.push([k, k + 1, k + n + 1]);
                m.triangles.push([k, k + n + 1, k + n]);
            }
        }
        m
    }

    /// Area-weighted vertex normals (unit; zero for a vertex no triangle uses).
    pub fn vertex_normals(&self) -> Vec<Vector3<f64>> {
        let mut n = vec![Vector3::zeros(); self.vertices.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let face = (b - a).cross(&(c - a));
            for i in t {
                n[*i as usize] += face;
            }
        }
        n.into_iter()
            .map(|v| v.try_normalize(1e-300).unwrap_or_else(Vector3::zeros))
            .collect()
    }

    /// The corners of triangle `t`.
    pub fn corners(&self, t: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Unit normal of triangle `t` (zero for a degenerate one).
    pub fn normal(&self, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.corners(t);
        (b - a)
            .cross(&(c - a))
            .try_normalize(1e-300)
            .unwrap_or_else(Vector3::zeros)
    }

    /// Area of triangle `t`.
    pub fn area(&self, t: usize) -> f64 {
        let [a, b, c] = self.corners(t);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// Reads a mesh from STL (binary or ASCII) or PLY, told by the file's first bytes.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = fsutil::read_limited(path, fsutil::limits::MESH_BYTES)?;
        if bytes.starts_with(b"ply") {
            return read_ply(path, &bytes);
        }
        read_stl(path, &bytes)
    }

    /// Writes binary STL atomically.
    pub fn write_stl(&self, path: &Path) -> Result<()> {
        fsutil::write_atomic(path, |w| {
            let mut header = [0u8; 80];
            header[..22].copy_from_slice(b"arch3d binary STL (mm)");
            w.write_all(&header)?;
            w.write_all(&(self.triangles.len() as u32).to_le_bytes())?;
            for t in 0..self.triangles.len() {
                let n = self.normal(t);
                for v in std::iter::once(n).chain(self.corners(t).iter().map(|p| p.coords)) {
                    for c in [v.x, v.y, v.z] {
                        w.write_all(&(c as f32).to_le_bytes())?;
                    }
                }
                w.write_all(&[0, 0])?;
            }
            Ok(())
        })
    }

    /// Writes binary little-endian PLY (float x y z, uchar-counted int face lists) atomically.
    pub fn write_ply(&self, path: &Path) -> Result<()> {
        fsutil::write_atomic(path, |w| {
            write!(
                w,
                "ply\nformat binary_little_endian 1.0\ncomment arch3d mesh, mm\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
                self.vertices.len(),
                self.triangles.len()
            )?;
            for v in &self.vertices {
                for c in [v.x, v.y, v.z] {
                    w.write_all(&(c as f32).to_le_bytes())?;
                }
            }
            for t in &self.triangles {
                w.write_all(&[3])?;
                for i in t {
                    w.write_all(&(*i as i32).to_le_bytes())?;
                }
            }
            Ok(())
        })
    }
}

/// The `k`-th little-endian f32 of `rec`, widened.
fn le_f32(rec: &[u8], k: usize) -> f64 {
    f64::from(f32::from_le_bytes([
        rec[4 * k],
        rec[4 * k + 1],
        rec[4 * k + 2],
        rec[4 * k + 3],
    ]))
}

fn read_stl(path: &Path, bytes: &[u8]) -> Result<TriangleMesh> {
    let bad = |field: &str, m: String| Error::invalid(path, field, m);
    // Binary when the size matches the triangle count; ASCII STL starts with "solid" too but
    // never has that exact size.
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if bytes.len() == 84 + 50 * n {
            let mut mesh = TriangleMesh::default();
            for t in 0..n {
                let rec = &bytes[84 + 50 * t..84 + 50 * (t + 1)];
                let f = |k: usize| le_f32(rec, k);
                let base = mesh.vertices.len() as u32;
                for v in 0..3 {
                    let p = Point3::new(f(3 + 3 * v), f(4 + 3 * v), f(5 + 3 * v));
                    if !p.coords.iter().all(|c| c.is_finite()) {
                        return Err(bad(&format!("facet {t}"), "vertex is not finite".into()));
                    }
                    mesh.vertices.push(p);
                }
                mesh.triangles.push([base, base + 1, base + 2]);
            }
            return Ok(mesh);
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|_| {
        bad(
            "header",
            "neither binary STL (size does not match its count) nor ASCII".into(),
        )
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err(bad("header", "not an STL or PLY file".into()));
    }
    let mut mesh = TriangleMesh::default();
    let mut facet = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t: Vec<&str> = line.split_whitespace().collect();
        if t.first() == Some(&"vertex") {
            let v: Vec<f64> = t[1..].iter().filter_map(|s| s.parse().ok()).collect();
            if v.len() != 3 || v.iter().any(|c| !c.is_finite()) {
                return Err(bad(
                    &format!("line {}", i + 1),
                    "expected 'vertex x y z'".into(),
                ));
            }
            facet.push(Point3::new(v[0], v[1], v[2]));
        } else if t.first() == Some(&"endfacet") {
            if facet.len() != 3 {
                return Err(bad(
                    &format!("line {}", i + 1),
                    format!("facet with {} vertices", facet.len()),
                ));
            }
            let base = mesh.vertices.len() as u32;
            mesh.vertices.append(&mut facet);
            mesh.triangles.push([base, base + 1, base + 2]);
        }
    }
    Ok(mesh)
}

fn read_ply(path: &Path, bytes: &[u8]) -> Result<TriangleMesh> {
    let bad = |field: &str, m: String| Error::invalid(path, field, m);
    let mut r = std::io::Cursor::new(bytes);
    let mut line = String::new();
    let mut nv = None;
    let mut nf = None;
    let mut vprops: Vec<String> = Vec::new();
    let mut face_types = None;
    let mut current = String::new();
    let mut format = String::new();
    loop {
        line.clear();
        if r.read_line(&mut line).map_err(|e| Error::io(path, e))? == 0 {
            return Err(bad("header", "ends before end_header".into()));
        }
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.as_slice() {
            ["end_header"] => break,
            ["format", f, _] => format = f.to_string(),
            ["element", name, n] => {
                current = name.to_string();
                let n: usize = n
                    .parse()
                    .map_err(|_| bad("element", format!("bad count '{n}'")))?;
                match *name {
                    "vertex" => nv = Some(n),
                    "face" => nf = Some(n),
                    _ => {}
                }
            }
            ["property", "list", ct, it, _] if current == "face" => {
                face_types = Some((ct.to_string(), it.to_string()))
            }
            ["property", ty, _] if current == "vertex" => vprops.push(ty.to_string()),
            _ => {}
        }
    }
    if format != "binary_little_endian" {
        return Err(bad(
            "format",
            format!("'{format}' meshes are not supported (binary_little_endian only)"),
        ));
    }
    let (nv, nf) = (
        nv.ok_or_else(|| bad("element vertex", "missing".into()))?,
        nf.ok_or_else(|| bad("element face", "missing".into()))?,
    );
    if vprops.len() < 3 || vprops[..3].iter().any(|t| t != "float" && t != "float32") {
        return Err(bad(
            "vertex",
            "the first three properties must be float x y z".into(),
        ));
    }
    let size = |t: &str| match t {
        "char" | "uchar" | "int8" | "uint8" => 1,
        "short" | "ushort" | "int16" | "uint16" => 2,
        "double" | "float64" => 8,
        _ => 4,
    };
    let stride: usize = vprops.iter().map(|t| size(t)).sum();
    // Every vertex takes `stride` bytes and every face at least 13: counts the file cannot
    // hold are refused before anything is allocated for them.
    let body = bytes.len() - r.position() as usize;
    if nv
        .saturating_mul(stride)
        .saturating_add(nf.saturating_mul(13))
        > body
    {
        return Err(bad(
            "element",
            format!("{nv} vertices and {nf} faces do not fit the {body} bytes after the header"),
        ));
    }
    let mut mesh = TriangleMesh::default();
    let mut rec = vec![0u8; stride];
    for i in 0..nv {
        r.read_exact(&mut rec)
            .map_err(|_| bad(&format!("vertex {i}"), "file ends early".into()))?;
        let f = |k: usize| le_f32(&rec, k);
        let v = Point3::new(f(0), f(1), f(2));
        if !v.coords.iter().all(|c| c.is_finite()) {
            return Err(bad(&format!("vertex {i}"), "not a finite point".into()));
        }
        mesh.vertices.push(v);
    }
    let (ct, it) = face_types.ok_or_else(|| bad("face", "no vertex_indices list".into()))?;
    if size(&ct) != 1 || size(&it) != 4 {
        return Err(bad(
            "face",
            "expected 'property list uchar int vertex_indices'".into(),
        ));
    }
    for i in 0..nf {
        let mut n = [0u8; 1];
        r.read_exact(&mut n)
            .map_err(|_| bad(&format!("face {i}"), "file ends early".into()))?;
        let mut idx = vec![0u8; 4 * n[0] as usize];
        r.read_exact(&mut idx)
            .map_err(|_| bad(&format!("face {i}"), "file ends early".into()))?;
        let ids: Vec<u32> = idx
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        if ids.iter().any(|&v| v as usize >= nv) || ids.len() < 3 {
            return Err(bad(
                &format!("face {i}"),
                "vertex index out of range".into(),
            ));
        }
        for k in 1..ids.len() - 1 {
            mesh.triangles.push([ids[0], ids[k], ids[k + 1]]);
        }
    }
    Ok(mesh)
}
