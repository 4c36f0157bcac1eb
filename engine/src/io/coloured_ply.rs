//! A mesh as binary PLY with one display colour per vertex (`red`, `green`, `blue` bytes, sRGB as
//! shown): what CAD hosts import to show a quality or deviation map (`mesh.export`).

use std::path::Path;

use crate::{fsutil, Error, Result};

/// Writes `positions` (mm) and `triangles` with `colours` (one per vertex) to `path` atomically.
pub fn write_coloured_ply(
    path: &Path,
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    colours: &[[u8; 3]],
    comment: &str,
) -> Result<()> {
    if colours.len() != positions.len() {
        return Err(Error::Internal(format!(
            "{} colours for {} vertices",
            colours.len(),
            positions.len()
        )));
    }
    fsutil::write_atomic(path, |w| {
        write!(w, "ply\nformat binary_little_endian 1.0\n")?;
        for line in comment.lines() {
            writeln!(w, "comment {line}")?;
        }
        write!(
            w,
            "element vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            positions.len(),
            triangles.len()
        )?;
        let mut row = Vec::with_capacity(15 * 4096);
        for chunk in positions.chunks(4096).zip(colours.chunks(4096)) {
            row.clear();
            for (p, c) in chunk.0.iter().zip(chunk.1) {
                for v in p {
                    row.extend_from_slice(&v.to_le_bytes());
                }
                row.extend_from_slice(c);
            }
            w.write_all(&row)?;
        }
        for chunk in triangles.chunks(4096) {
            row.clear();
            for t in chunk {
                row.push(3);
                for i in t {
                    row.extend_from_slice(&(*i as i32).to_le_bytes());
                }
            }
            w.write_all(&row)?;
        }
        Ok(())
    })
}
