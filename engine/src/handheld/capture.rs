//! A handheld capture folder: `handheld.json` (`arch3d-handheld/1`) listing the camera's frames
//! (8- or 16-bit PNG, each with its time on the IMU's clock) and the IMU log (x-io CSV). Read
//! with every frame checked present and the clock checked increasing before any work starts.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::attitude::{self, ImuLog};
use crate::{formats, Error, Result};

/// `arch3d-handheld/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandheldManifest {
    /// `arch3d-handheld/1`.
    pub format: String,
    /// The IMU log, relative to the folder (x-io CSV: s, deg/s, g, µT).
    pub imu_log: String,
    /// The camera's frames in time order.
    pub frames: Vec<HandheldFrame>,
    /// How the laser line runs in the image: `columns` (across it, one centre per column) or
    /// `rows` (down it).
    pub line_axis: String,
}

impl formats::Versioned for HandheldManifest {
    const FORMAT: &'static str = "arch3d-handheld/1";
}

/// One frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandheldFrame {
    /// The image, relative to the folder.
    pub file: String,
    /// Exposure time on the IMU log's clock, s.
    pub t_s: f64,
}

/// A capture, read and checked.
#[derive(Debug, Clone)]
pub struct HandheldCapture {
    /// The folder.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: HandheldManifest,
    /// Frame paths, in order.
    pub frame_paths: Vec<PathBuf>,
    /// The IMU log.
    pub imu: ImuLog,
    /// The scan lines of the line kernel.
    pub axis: arch3d_kernels::laser_line::ScanAxis,
}

/// The manifest's name in a capture folder.
pub const MANIFEST: &str = "handheld.json";

impl HandheldCapture {
    /// Reads `dir/handheld.json`, its IMU log (refused with a gap over 0.1 s or a clock that
    /// does not increase) and checks that every frame exists, that frame times increase and
    /// lie within the log.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = dir.join(MANIFEST);
        let manifest: HandheldManifest = formats::read(&path)?;
        let axis = match manifest.line_axis.as_str() {
            "columns" => arch3d_kernels::laser_line::ScanAxis::Columns,
            "rows" => arch3d_kernels::laser_line::ScanAxis::Rows,
            other => {
                return Err(Error::invalid(
                    &path,
                    "line_axis",
                    format!("\"{other}\": expected \"columns\" or \"rows\""),
                ))
            }
        };
        if manifest.frames.is_empty() {
            return Err(Error::invalid(&path, "frames", "no frames"));
        }
        let (imu, (t0, t1)) = open_imu_log(&dir.join(&manifest.imu_log))?;
        let mut frame_paths = Vec::with_capacity(manifest.frames.len());
        let mut last = f64::NEG_INFINITY;
        for (k, f) in manifest.frames.iter().enumerate() {
            let field = format!("frames[{k}]");
            if !(f.t_s > last) {
                return Err(Error::invalid(
                    &path,
                    format!("{field}.t_s"),
                    format!(
                        "{} s does not follow {} s: frame times must increase",
                        f.t_s, last
                    ),
                ));
            }
            if !(f.t_s >= t0 && f.t_s <= t1) {
                return Err(Error::invalid(
                    &path,
                    format!("{field}.t_s"),
                    format!("{} s is outside the IMU log's {t0}..{t1} s", f.t_s),
                ));
            }
            last = f.t_s;
            let p = dir.join(&f.file);
            if !p.is_file() {
                return Err(Error::invalid(
                    &path,
                    format!("{field}.file"),
                    format!("{} does not exist", p.display()),
                ));
            }
            frame_paths.push(p);
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            frame_paths,
            imu,
            axis,
        })
    }
}

/// Reads an x-io IMU log (its clock checked by [`attitude::xio::read_log`]) and its time span.
pub(crate) fn open_imu_log(path: &Path) -> Result<(ImuLog, (f64, f64))> {
    let imu = attitude::xio::read_log(path)?;
    if imu.samples.len() < 2 {
        return Err(Error::invalid(path, "samples", "fewer than two samples"));
    }
    let span = (imu.samples[0].t_s, imu.samples[imu.samples.len() - 1].t_s);
    Ok((imu, span))
}
