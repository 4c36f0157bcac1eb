//! Export of fused scans: GLB (glTF 2.0 binary, for CAD viewers and the web) with normals,
//! per-vertex colour and the scan's metadata, and binary PLY with normals and quality; binary
//! STL and plain PLY meshes are [`crate::mesh::TriangleMesh`]'s, as is import of PLY and STL.

mod glb;
mod surface_ply;

pub use glb::{deviation_colour, quality_colour, write_glb, ScanMetadata, VertexColours};
pub use surface_ply::write_surface_ply;
