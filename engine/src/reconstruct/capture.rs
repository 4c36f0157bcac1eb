//! One capture reconstructed, camera by camera: what `arch3d reconstruct` and the server's
//! `reconstruct` run. The inputs are checked first (manifest, rig, cameras matched by name),
//! then every camera's frames are loaded, decoded and triangulated into one cloud.

use std::path::Path;
use std::time::Instant;

use super::{check_frame_size, load_rig, match_cameras, CameraCounts, Reconstructor, StageTimes};
use crate::capture::{shared_root, CaptureManifest, FrameStack};
use crate::opencv::SizeOverrides;
use crate::ply::CloudPoint;
use crate::rig::Rig;
use crate::scan::Cancel;
use crate::Result;

/// A capture and the rig it is reconstructed with, checked against each other.
pub struct CaptureInputs {
    /// The capture's manifest.
    pub manifest: CaptureManifest,
    /// The rig.
    pub rig: Rig,
    /// Per manifest camera, its index in the rig.
    pub cameras: Vec<usize>,
}

/// Reads the manifest at `capture` and the rig at `rig_path` (`arch3d-rig/1` or an OpenCV
/// calibration, whose projector size is `projector_size` or else the capture's) and matches
/// their cameras by name.
pub fn load_capture_inputs(
    capture: &Path,
    rig_path: &Path,
    projector_size: Option<(u32, u32)>,
) -> Result<CaptureInputs> {
    let manifest = CaptureManifest::load(capture, &shared_root())?;
    let sizes = SizeOverrides {
        camera: None,
        projector: Some(projector_size.unwrap_or(manifest.projector_size)),
    };
    let rig = load_rig(rig_path, sizes)?;
    let cameras = match_cameras(&manifest, rig_path, &rig)?;
    Ok(CaptureInputs {
        manifest,
        rig,
        cameras,
    })
}

/// What [`reconstruct_capture`] is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureStep {
    /// Loading camera `camera`'s frames (of `of` cameras).
    Loading {
        /// The camera, in manifest order.
        camera: usize,
        /// Cameras in all.
        of: usize,
    },
    /// Decoding and triangulating them.
    Decoding {
        /// The camera, in manifest order.
        camera: usize,
        /// Cameras in all.
        of: usize,
    },
}

/// A reconstructed capture.
#[derive(Debug, Default)]
pub struct CaptureCloud {
    /// Every camera's points, camera after camera, in the scanner frame (the rig's unit).
    pub points: Vec<CloudPoint>,
    /// Per camera, in manifest order: what its pixels gave.
    pub counts: Vec<CameraCounts>,
    /// Seconds spent decoding, triangulating and estimating normals, all cameras.
    pub times: StageTimes,
    /// Seconds spent loading frames.
    pub load_s: f64,
}

/// Reconstructs every camera of `inputs` (rig read from `rig_path`) with `reconstructor`,
/// loading frames on `threads` threads; `progress` hears of each camera, `cancel` stops before
/// the next one.
pub fn reconstruct_capture(
    reconstructor: &Reconstructor,
    (inputs, rig_path): (&CaptureInputs, &Path),
    threads: usize,
    (progress, cancel): (&mut dyn FnMut(CaptureStep), &Cancel),
) -> Result<CaptureCloud> {
    let mut out = CaptureCloud::default();
    let of = inputs.manifest.cameras.len();
    for (camera, (frames, &rig_index)) in inputs
        .manifest
        .cameras
        .iter()
        .zip(&inputs.cameras)
        .enumerate()
    {
        cancel.check()?;
        progress(CaptureStep::Loading { camera, of });
        let t = Instant::now();
        check_frame_size(&frames.files, rig_path, &inputs.rig, rig_index)?;
        let stack = FrameStack::load(&frames.files, inputs.manifest.bit_depth, threads)?;
        out.load_s += t.elapsed().as_secs_f64();
        cancel.check()?;
        progress(CaptureStep::Decoding { camera, of });
        let (count, times) = reconstructor.reconstruct_camera_into(
            &inputs.rig,
            rig_index,
            &stack,
            &inputs.manifest,
            &mut out.points,
        )?;
        out.counts.push(count);
        out.times.decode_s += times.decode_s;
        out.times.triangulate_s += times.triangulate_s;
        out.times.normals_s += times.normals_s;
    }
    Ok(out)
}
