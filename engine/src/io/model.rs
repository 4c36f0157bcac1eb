//! A scan result to look at: a cloud (PLY vertices), a surface (PLY with faces, STL, GLB), or a
//! scan directory (its fused mesh, else its merged cloud). What the viewer opens; every reader
//! is the engine's own, so a file the viewer shows is the file the pipeline wrote.

use std::path::{Path, PathBuf};

use crate::mesh::TriangleMesh;
use crate::{fsutil, ply, Error, Result};

/// Files a scan directory's result is looked for in, best first: the fused mesh with its
/// quality (`arch3d demo`, `arch3d scan`), the same as STL, the demo's merged cloud.
pub const SCAN_RESULTS: [&str; 3] = ["arch.ply", "arch.stl", "merged.ply"];

/// Points, and triangles when the file is a surface, in the file's frame and unit (mm for
/// arch3d's files).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Model {
    /// The file read (for a scan directory, the result file in it).
    pub path: PathBuf,
    /// Vertex or point positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit normals, when the file has them (zero where a point has none).
    pub normals: Option<Vec<[f32; 3]>>,
    /// Decoding quality 0..1 per point, when the file has it.
    pub quality: Option<Vec<f32>>,
    /// Stored RGB colours 0..1 per vertex (a GLB's `COLOR_0`).
    pub colours: Option<Vec<[f32; 3]>>,
    /// Triangles as vertex indices; empty for a cloud.
    pub triangles: Vec<[u32; 3]>,
}

impl Model {
    /// Reads `path`: a scan directory, PLY, STL or GLB (told by the first bytes, not the name).
    pub fn open(path: &Path) -> Result<Model> {
        if path.is_dir() {
            let found = SCAN_RESULTS
                .iter()
                .map(|n| path.join(n))
                .find(|p| p.is_file());
            return match found {
                Some(p) => Model::open(&p),
                None => Err(Error::invalid(
                    path,
                    "scan directory",
                    format!(
                        "holds none of {}: not a scan (arch3d sim scan, scan or demo writes them)",
                        SCAN_RESULTS.join(", ")
                    ),
                )),
            };
        }
        let bytes = fsutil::read_limited(path, fsutil::limits::MESH_BYTES)?;
        let mut model = if bytes.starts_with(b"glTF") {
            let glb = super::glb_read::read_glb(path, &bytes)?;
            Model {
                positions: glb.positions,
                normals: glb.normals,
                colours: glb.colours,
                triangles: glb.triangles,
                ..Model::default()
            }
        } else if bytes.starts_with(b"ply") {
            drop(bytes);
            read_ply_model(path)?
        } else {
            drop(bytes);
            let mesh = TriangleMesh::load(path)?;
            Model {
                positions: mesh
                    .vertices
                    .iter()
                    .map(|v| [v.x as f32, v.y as f32, v.z as f32])
                    .collect(),
                triangles: mesh.triangles,
                ..Model::default()
            }
        };
        model.path = path.to_path_buf();
        if model.positions.is_empty() {
            return Err(Error::invalid(path, "vertices", "none: nothing to show"));
        }
        if model.positions.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                path,
                "vertices",
                "a coordinate that is not a finite number",
            ));
        }
        Ok(model)
    }

    /// A cloud held in memory (a view reconstructed a moment ago), named `path` for display.
    pub fn of_cloud(path: &Path, points: &[crate::ply::CloudPoint]) -> Model {
        Model {
            path: path.to_path_buf(),
            positions: points.iter().map(|p| p.position).collect(),
            normals: Some(points.iter().map(|p| p.normal).collect()),
            quality: Some(points.iter().map(|p| p.quality).collect()),
            colours: None,
            triangles: Vec::new(),
        }
    }

    /// True when the model has triangles.
    pub fn is_mesh(&self) -> bool {
        !self.triangles.is_empty()
    }

    /// Least and greatest corner of the positions' bounding box.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.positions {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }

    /// Bytes the model's arrays hold.
    pub fn memory_bytes(&self) -> usize {
        let n = self.positions.len();
        12 * n
            + self.normals.as_ref().map_or(0, |_| 12 * n)
            + self.quality.as_ref().map_or(0, |_| 4 * n)
            + self.colours.as_ref().map_or(0, |_| 12 * n)
            + 12 * self.triangles.len()
    }
}

/// A PLY's vertices with their normals and quality, and its faces when it has any.
fn read_ply_model(path: &Path) -> Result<Model> {
    let v = ply::read_vertices(path)?;
    let col = |name: &str| v.column(name);
    let (Some(x), Some(y), Some(z)) = (col("x"), col("y"), col("z")) else {
        return Err(Error::invalid(
            path,
            "element vertex",
            "no x, y, z properties",
        ));
    };
    let positions = v
        .rows
        .iter()
        .map(|r| [r[x] as f32, r[y] as f32, r[z] as f32])
        .collect();
    let normals = match (col("nx"), col("ny"), col("nz")) {
        (Some(a), Some(b), Some(c)) => Some(
            v.rows
                .iter()
                .map(|r| [r[a] as f32, r[b] as f32, r[c] as f32])
                .collect(),
        ),
        _ => None,
    };
    let quality = col("quality").map(|q| v.rows.iter().map(|r| r[q] as f32).collect());
    drop(v);
    let triangles = if ply_has_faces(path)? {
        TriangleMesh::load(path)?.triangles
    } else {
        Vec::new()
    };
    Ok(Model {
        positions,
        normals,
        quality,
        triangles,
        ..Model::default()
    })
}

/// Whether the PLY header declares a non-empty face element.
fn ply_has_faces(path: &Path) -> Result<bool> {
    use std::io::{BufRead, Read};
    let file = fsutil::open_input(path)?;
    let mut header = std::io::BufReader::new(file.take(64 * 1024));
    let mut line = String::new();
    loop {
        line.clear();
        // A binary body read as text: the header ended without an end_header the vertex reader
        // would have refused already.
        if header.read_line(&mut line).unwrap_or(0) == 0 {
            return Ok(false);
        }
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.as_slice() {
            ["end_header"] => return Ok(false),
            ["element", "face", n] => return Ok(n.parse::<usize>().is_ok_and(|n| n > 0)),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fuse::SurfaceMesh;
    use crate::io::{write_glb, ScanMetadata, VertexColours};
    use nalgebra::{Point3, Vector3};

    fn surface() -> SurfaceMesh {
        let mesh = TriangleMesh::height_field((4, 3), 0.5, [1.0, 2.0], |x, y| 0.1 * x - 0.2 * y);
        let n = mesh.vertices.len();
        SurfaceMesh {
            normals: vec![Vector3::z(); n],
            quality: (0..n).map(|i| i as f32 / n as f32).collect(),
            mesh,
        }
    }

    fn meta() -> ScanMetadata {
        ScanMetadata {
            units: "mm".into(),
            frame: "arch".into(),
            captures: vec![],
            trueness_rms_mm: None,
            voxel_um: 50.0,
            colours: "quality".into(),
        }
    }

    /// What the engine writes as GLB, PLY and STL reads back with the same vertices and faces;
    /// a directory finds its result file.
    #[test]
    fn written_meshes_read_back() {
        let dir = tempfile::tempdir().expect("temp dir");
        let s = surface();
        let glb = dir.path().join("a.glb");
        write_glb(&glb, &s, &VertexColours::Quality, &meta()).expect("glb");
        let ply_path = dir.path().join("arch.ply");
        crate::io::write_surface_ply(&ply_path, &s, "test").expect("ply");
        let stl = dir.path().join("a.stl");
        s.mesh.write_stl(&stl).expect("stl");
        let want: Vec<[f32; 3]> = s
            .mesh
            .vertices
            .iter()
            .map(|v| [v.x as f32, v.y as f32, v.z as f32])
            .collect();
        for path in [&glb, &ply_path, &dir.path().to_path_buf()] {
            let m = Model::open(path).expect("opens");
            assert_eq!(m.positions, want, "{}", path.display());
            assert_eq!(m.triangles, s.mesh.triangles, "{}", path.display());
        }
        let from_ply = Model::open(&ply_path).expect("ply");
        assert_eq!(from_ply.quality.as_deref(), Some(&s.quality[..]));
        let from_glb = Model::open(&glb).expect("glb");
        assert_eq!(from_glb.normals.as_ref().map(Vec::len), Some(want.len()));
        assert!(from_glb.colours.is_some());
        // STL stores each triangle's corners: the same surface, vertices welded or not.
        let from_stl = Model::open(&stl).expect("stl");
        assert_eq!(from_stl.triangles.len(), s.mesh.triangles.len());
        let first = from_stl.triangles[0].map(|i| from_stl.positions[i as usize]);
        let [a, b, c] = s
            .mesh
            .corners(0)
            .map(|p: Point3<f64>| [p.x as f32, p.y as f32, p.z as f32]);
        assert_eq!(first, [a, b, c]);
    }

    /// A GLB whose buffer is cut short, or whose accessor reaches past its view, is refused
    /// with the accessor or chunk named; a folder without a result says it is not a scan.
    #[test]
    fn broken_inputs_are_named() {
        let dir = tempfile::tempdir().expect("temp dir");
        let glb = dir.path().join("a.glb");
        write_glb(&glb, &surface(), &VertexColours::Quality, &meta()).expect("glb");
        let bytes = std::fs::read(&glb).expect("read");
        let cut = dir.path().join("cut.glb");
        std::fs::write(&cut, &bytes[..bytes.len() - 40]).expect("write");
        let e = Model::open(&cut).expect_err("cut").to_string();
        assert!(e.contains("cut.glb") && e.contains("length"), "{e}");
        // The same length, but the first accessor claims many more positions.
        let (from, to) = (b"\"count\":12,", b"\"count\":99,");
        let at = bytes
            .windows(from.len())
            .position(|w| w == from)
            .expect("the first accessor's count of 12 vertices");
        let mut forged = bytes.clone();
        forged[at..at + to.len()].copy_from_slice(to);
        let bad = dir.path().join("bad.glb");
        std::fs::write(&bad, &forged).expect("write");
        let e = Model::open(&bad).expect_err("forged").to_string();
        assert!(e.contains("accessors[0]") && e.contains("beyond"), "{e}");
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).expect("dir");
        let e = Model::open(&empty).expect_err("no scan").to_string();
        assert!(e.contains("not a scan"), "{e}");
    }
}
