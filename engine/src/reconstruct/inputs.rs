//! What a reconstruction reads: the rig (arch3d JSON or OpenCV), which rig camera each of a
//! manifest's cameras is, the decode plans of a manifest, and the triangulation's inputs.

use std::path::Path;

use arch3d_kernels::decode::{AxisDecode, AxisPlan};
use arch3d_kernels::triangulate::{Decoded, TriangulateSetup};

use crate::capture::CaptureManifest;
use crate::error::{Error, Result};
use crate::opencv::{self, FileStorage, SizeOverrides};
use crate::patterns::Axis;
use crate::rig::Rig;

/// Reads a rig: `arch3d-rig/1` JSON, or an OpenCV FileStorage calibration (XML/YAML) whose
/// layout is detected from its keys.
pub fn load_rig(path: &Path, sizes: SizeOverrides) -> Result<Rig> {
    let text =
        crate::fsutil::read_to_string_limited(path, crate::fsutil::limits::CALIBRATION_BYTES)?;
    let is_json = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if is_json || text.trim_start().starts_with('{') {
        let rig = Rig::from_json_text(path, &text)?;
        // The sizes an arch3d rig stores are the calibration's: another one is a mistake.
        if let (Some((w, h)), Some(p)) = (sizes.projector, &rig.projector) {
            if (p.model.width, p.model.height) != (w, h) {
                return Err(Error::invalid(
                    path,
                    "projector.model.width",
                    format!(
                        "the rig's projector is {}x{}, but {w}x{h} was given (the capture's projector or --projector-size)",
                        p.model.width, p.model.height
                    ),
                ));
            }
        }
        return Ok(rig);
    }
    let fs = FileStorage::parse(path, &text)?;
    let layout = opencv::detect_layout(&fs)?;
    opencv::import_procam(&fs, &layout, sizes, "mm")
}

/// The decode plans of `manifest`'s codec for its projector, and the axis each decodes, in
/// codec order.
pub(crate) fn axes_and_plans(manifest: &CaptureManifest) -> (Vec<Axis>, Vec<AxisPlan>) {
    let (pw, ph) = manifest.projector_size;
    manifest
        .codec
        .plans(pw, ph, &manifest.decode)
        .into_iter()
        .unzip()
}

/// The error of a codec without columns, which triangulation needs.
pub(super) fn no_columns() -> Error {
    Error::Usage("triangulation needs projector columns; the codec codes rows only".into())
}

/// The kernels' view of camera `camera` of `rig`.
pub fn setup_for(rig: &Rig, camera: usize) -> Result<TriangulateSetup> {
    let cam = &rig.cameras[camera].model;
    let (Some(projector), Some(t)) = (&rig.projector, rig.t_proj_cam(camera)) else {
        return Err(Error::Usage(
            "the rig has no projector: it cannot triangulate".into(),
        ));
    };
    let r = t.rotation.to_rotation_matrix();
    let m = r.matrix();
    let v = t.translation.vector;
    Ok(TriangulateSetup {
        camera: cam.to_lens_f32(),
        projector: projector.model.to_lens_f32(),
        r_proj_cam: [
            [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
            [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
            [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
        ],
        t_proj_cam: [v.x as f32, v.y as f32, v.z as f32],
        width: cam.width,
        height: cam.height,
    })
}

/// Checks that the rig fits the capture: every capture camera is a rig camera of the frames'
/// size, and the projectors agree. Returns the rig index of each capture camera.
pub fn match_cameras(manifest: &CaptureManifest, rig_path: &Path, rig: &Rig) -> Result<Vec<usize>> {
    let (pw, ph) = manifest.projector_size;
    let Some(projector) = &rig.projector else {
        return Err(Error::invalid(
            rig_path,
            "projector",
            "missing: a rig of cameras only cannot reconstruct",
        ));
    };
    let pm = &projector.model;
    if (pm.width, pm.height) != (pw, ph) {
        return Err(Error::invalid(
            rig_path,
            "projector.model.width/height",
            format!(
                "{}x{}, but the capture {} was made with a {pw}x{ph} projector",
                pm.width,
                pm.height,
                manifest.path.display()
            ),
        ));
    }
    manifest
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            rig.cameras
                .iter()
                .position(|d| d.name == c.name)
                .ok_or_else(|| {
                    Error::invalid(
                        &manifest.path,
                        format!("cameras[{i}].name"),
                        format!("'{}' is not a camera of rig {}", c.name, rig_path.display()),
                    )
                })
        })
        .collect()
}

/// Checks, from its header alone, that a camera's first frame has the size of its rig camera
/// (the others are held to the first as they load), so that a capture of the wrong size is
/// refused before anything is decoded.
pub fn check_frame_size(
    frames: &[std::path::PathBuf],
    rig_path: &Path,
    rig: &Rig,
    camera: usize,
) -> Result<()> {
    let first_frame = frames
        .first()
        .ok_or_else(|| Error::Usage("a capture needs at least one frame".into()))?;
    let m = &rig.cameras[camera].model;
    let (width, height) = crate::image::declared_size(first_frame)?;
    if (m.width, m.height) != (width, height) {
        return Err(Error::invalid(
            first_frame,
            "size",
            format!(
                "{width}x{height}, but camera '{}' of rig {} is {}x{}",
                rig.cameras[camera].name,
                rig_path.display(),
                m.width,
                m.height
            ),
        ));
    }
    Ok(())
}

/// The triangulation's input from `decoded` (in the order of `axes`): the column decode, and
/// the row decode if there is one.
pub(super) fn decoded_input<'a>(axes: &[Axis], decoded: &'a [AxisDecode]) -> Result<Decoded<'a>> {
    let axis = |want: Axis| axes.iter().position(|a| *a == want).map(|i| &decoded[i]);
    let col = axis(Axis::Column).ok_or_else(no_columns)?;
    Ok(Decoded {
        col: &col.coord,
        col_quality: &col.quality,
        row: axis(Axis::Row).map(|r| (&r.coord[..], &r.quality[..])),
    })
}
