//! A fused surface as binary little-endian PLY: x y z nx ny nz quality per vertex, triangles.

use std::path::Path;

use crate::fsutil;
use crate::fuse::SurfaceMesh;
use crate::Result;

/// Writes `surface` atomically as binary PLY with normals and quality (mm).
pub fn write_surface_ply(path: &Path, surface: &SurfaceMesh, comment: &str) -> Result<()> {
    let m = &surface.mesh;
    fsutil::write_atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment {}\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty float quality\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            comment.replace('\n', " "),
            m.vertices.len(),
            m.triangles.len()
        )?;
        for ((v, n), q) in m
            .vertices
            .iter()
            .zip(&surface.normals)
            .zip(&surface.quality)
        {
            for c in [v.x, v.y, v.z, n.x, n.y, n.z] {
                w.write_all(&(c as f32).to_le_bytes())?;
            }
            w.write_all(&q.to_le_bytes())?;
        }
        for t in &m.triangles {
            w.write_all(&[3])?;
            for i in t {
                w.write_all(&(*i as i32).to_le_bytes())?;
            }
        }
        Ok(())
    })
}
