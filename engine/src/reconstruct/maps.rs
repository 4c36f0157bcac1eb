//! One camera's decoded maps of a view as images: per pixel the projector column (and row, when
//! the codec has rows) and the decoding quality, for the viewer to show beside the frames. The
//! decode is the reconstruction's own (GPU kernel or its CPU mirror).

use std::path::Path;

use arch3d_kernels::Compute;

use super::axes_and_plans;
use crate::capture::{CaptureManifest, FrameStack};
use crate::error::{Error, Result};
use crate::patterns::Axis;

/// The decoded maps of one camera, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedMaps {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Projector size, px (the coordinates' range).
    pub projector_size: (u32, u32),
    /// Projector column per pixel (pixel centres at integers); NaN where not decoded.
    pub column: Vec<f32>,
    /// Projector row per pixel, when the codec codes rows.
    pub row: Option<Vec<f32>>,
    /// Decoding quality 0..1 per pixel (of the column axis); 0 where not decoded.
    pub quality: Vec<f32>,
}

/// Decodes camera `camera` of the capture at `manifest_path` on `compute`.
pub fn decode_maps(
    compute: &Compute,
    manifest_path: &Path,
    camera: usize,
    threads: usize,
) -> Result<DecodedMaps> {
    let manifest = CaptureManifest::load(manifest_path, &crate::capture::shared_root())?;
    let cam = manifest.cameras.get(camera).ok_or_else(|| {
        Error::invalid(
            manifest_path,
            "cameras",
            format!("no camera {camera} (it has {})", manifest.cameras.len()),
        )
    })?;
    let stack = FrameStack::load(&cam.files, manifest.bit_depth, threads)?;
    let (axes, plans) = axes_and_plans(&manifest);
    let decoded = arch3d_kernels::decode::decode(compute, &stack.view(), &plans)
        .map_err(|e| Error::invalid(manifest_path, "frames", e.to_string()))?;
    let (mut column, mut row) = (None, None);
    for (axis, d) in axes.iter().zip(decoded) {
        match axis {
            Axis::Column => column = Some(d),
            Axis::Row => row = Some(d.coord),
        }
    }
    let column = column.ok_or_else(super::no_columns)?;
    Ok(DecodedMaps {
        width: stack.width,
        height: stack.height,
        projector_size: manifest.projector_size,
        column: column.coord,
        row,
        quality: column.quality,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A missing manifest is named.
    #[test]
    fn bad_requests_are_named() {
        let dir = tempfile::tempdir().expect("temp dir");
        let missing = dir.path().join("capture.json");
        let e = decode_maps(&Compute::cpu(), &missing, 0, 1)
            .expect_err("no manifest")
            .to_string();
        assert!(e.contains("capture.json"), "{e}");
    }
}
