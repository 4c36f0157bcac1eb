//! Export of fused scans: GLB (glTF 2.0 binary, for CAD viewers and the web) with normals,
//! per-vertex colour and the scan's metadata, and binary PLY with normals and quality; binary
//! STL and plain PLY meshes are [`crate::mesh::TriangleMesh`]'s, as is import of PLY and STL.
//! Import for looking at: GLB, and [`Model`] (a cloud or surface from any of these files, or a
//! scan directory's result).

mod coloured_ply;
mod glb;
mod glb_read;
mod model;
mod settings;
mod surface_ply;

pub use coloured_ply::write_coloured_ply;
pub use glb::{deviation_colour, quality_colour, write_glb, ScanMetadata, VertexColours};
pub use glb_read::{read_glb, GlbMesh};
pub use model::{Model, SCAN_RESULTS};
pub use settings::ViewerSettings;
pub use surface_ply::write_surface_ply;
