//! `arch3d-reconstruct-report/1`: what `arch3d reconstruct --report` writes.

use std::collections::BTreeMap;
use std::path::Path;

use arch3d_kernels::Compute;
use serde::{Deserialize, Serialize};

use super::{CameraCounts, StageTimes};
use crate::capture::CaptureManifest;
use crate::formats::Versioned;

/// `arch3d-reconstruct-report/1`: a reconstruction's counts and stage times.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReconstructReport {
    /// `arch3d-reconstruct-report/1`.
    pub format: String,
    /// The capture manifest.
    pub capture: String,
    /// The rig file.
    pub rig: String,
    /// The codec's name.
    pub codec: String,
    /// The compute path.
    pub compute: String,
    /// Points of every camera.
    pub points: usize,
    /// Per camera.
    pub cameras: Vec<CameraRecord>,
    /// Stage times, seconds.
    pub timings_s: Timings,
}

impl Versioned for ReconstructReport {
    const FORMAT: &'static str = "arch3d-reconstruct-report/1";
}

/// One camera of a [`ReconstructReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraRecord {
    /// The camera's name.
    pub name: String,
    /// Its pixels.
    pub pixels: usize,
    /// Per decoded axis (`columns`, `rows`), the pixels it decoded.
    pub decoded: BTreeMap<String, usize>,
    /// Points it gave.
    pub points: usize,
}

/// Stage times of a [`ReconstructReport`], seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Timings {
    pub load_frames: f64,
    pub decode: f64,
    pub triangulate: f64,
    pub normals: f64,
    pub write: f64,
    pub total: f64,
}

impl ReconstructReport {
    /// The report of a reconstruction of `manifest` with the rig at `rig_path` on `compute`:
    /// per camera counts `cams`, the frames loaded in `load_s`, the stages' `times`, the cloud
    /// written in `write_s`.
    pub fn new(
        manifest: &CaptureManifest,
        rig_path: &Path,
        compute: &Compute,
        cams: &[CameraCounts],
        (load_s, times, write_s): (f64, &StageTimes, f64),
    ) -> Self {
        Self {
            format: Self::FORMAT.into(),
            capture: manifest.path.display().to_string(),
            rig: rig_path.display().to_string(),
            codec: manifest.codec.name().to_string(),
            compute: compute.describe(),
            points: cams.iter().map(|c| c.points).sum(),
            cameras: cams
                .iter()
                .map(|c| CameraRecord {
                    name: c.name.clone(),
                    pixels: c.pixels,
                    decoded: c.decoded.iter().cloned().collect(),
                    points: c.points,
                })
                .collect(),
            timings_s: Timings {
                load_frames: load_s,
                decode: times.decode_s,
                triangulate: times.triangulate_s,
                normals: times.normals_s,
                write: write_s,
                total: load_s + times.decode_s + times.triangulate_s + times.normals_s + write_s,
            },
        }
    }
}
