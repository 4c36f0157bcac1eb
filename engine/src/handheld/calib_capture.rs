//! A handheld calibration folder: `handheld_calib.json` (`arch3d-handheld-calib/1`) names the
//! chessboard, the IMU log recorded through the whole session (x-io CSV) and the stations: at
//! each the scanner is held still over the board and takes one frame of the board under room
//! light and one of the laser line on it. `arch3d calibrate laser` fits the laser plane from the
//! stations' frames; `arch3d calibrate imu` fits the magnetometer from the log and `R_T_C` from
//! the stations' board poses and the attitude there (Eq. 5).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use arch3d_kernels::laser_line::{LineLimits, ScanAxis};
use arch3d_kernels::Compute;
use nalgebra::Point2;

use super::capture::open_imu_log;
use super::laser_calib::LaserView;
use super::profile::{check_camera_size, each_line};
use crate::attitude::ImuLog;
use crate::calib::detect::{find_chessboard, gray_u8};
use crate::calib::Board;
use crate::camera::PinholeModel;
use crate::{formats, Error, Result};

/// The manifest's name in a calibration folder.
pub const CALIB_MANIFEST: &str = "handheld_calib.json";

/// `arch3d-handheld-calib/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandheldCalibManifest {
    /// `arch3d-handheld-calib/1`.
    pub format: String,
    /// The chessboard.
    pub board: CalibBoard,
    /// The IMU log, relative to the folder (x-io CSV: s, deg/s, g, µT).
    pub imu_log: String,
    /// The stations in time order.
    pub stations: Vec<CalibStation>,
}

impl formats::Versioned for HandheldCalibManifest {
    const FORMAT: &'static str = "arch3d-handheld-calib/1";
}

/// The chessboard: inner corners and square side.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibBoard {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side, mm.
    pub square_mm: f64,
}

/// One station: the scanner still over the board.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibStation {
    /// The board under room light, laser off (relative to the folder).
    pub board_image: String,
    /// The laser line on the board, room light dimmed.
    pub line_image: String,
    /// When both were taken, on the IMU log's clock, s; the scanner is still for at least
    /// [`STILL_HALF_S`] either side.
    pub t_s: f64,
}

/// How long the scanner is held still either side of a station's time, s (the attitude is
/// averaged over this window).
pub const STILL_HALF_S: f64 = 0.25;

/// A calibration folder, read and checked.
#[derive(Debug, Clone)]
pub struct HandheldCalibCapture {
    /// The manifest's path.
    pub path: PathBuf,
    /// The manifest.
    pub manifest: HandheldCalibManifest,
    /// The board.
    pub board: Board,
    /// Each station's board and line image paths.
    pub images: Vec<(PathBuf, PathBuf)>,
    /// The IMU log.
    pub imu: ImuLog,
}

impl HandheldCalibCapture {
    /// Reads `dir/handheld_calib.json` and its IMU log; checks the board, that every image
    /// exists, and that station times increase and lie within the log with their still window.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = dir.join(CALIB_MANIFEST);
        let manifest: HandheldCalibManifest = formats::read(&path)?;
        let b = manifest.board;
        if b.cols < 3 || b.rows < 3 {
            return Err(Error::invalid(
                &path,
                "board",
                format!(
                    "{}x{} inner corners: at least 3x3",
                    manifest.board.cols, manifest.board.rows
                ),
            ));
        }
        if !(b.square_mm > 0.0 && b.square_mm.is_finite()) {
            return Err(Error::invalid(
                &path,
                "board.square_mm",
                "not a positive length",
            ));
        }
        if manifest.stations.len() < 3 {
            return Err(Error::invalid(
                &path,
                "stations",
                format!(
                    "{} stations: at least 3 (boards at different tilts) are needed",
                    manifest.stations.len()
                ),
            ));
        }
        let (imu, (t0, t1)) = open_imu_log(&dir.join(&manifest.imu_log))?;
        let mut images = Vec::with_capacity(manifest.stations.len());
        let mut last = f64::NEG_INFINITY;
        for (k, s) in manifest.stations.iter().enumerate() {
            let field = format!("stations[{k}]");
            if !(s.t_s > last) {
                return Err(Error::invalid(
                    &path,
                    format!("{field}.t_s"),
                    format!(
                        "{} s does not follow {last} s: station times must increase",
                        s.t_s
                    ),
                ));
            }
            if !(s.t_s - STILL_HALF_S >= t0 && s.t_s + STILL_HALF_S <= t1) {
                return Err(Error::invalid(
                    &path,
                    format!("{field}.t_s"),
                    format!(
                        "{} s ± {STILL_HALF_S} s is outside the IMU log's {t0}..{t1} s",
                        s.t_s
                    ),
                ));
            }
            last = s.t_s;
            let file = |name: &str, key: &str| -> Result<PathBuf> {
                let p = dir.join(name);
                if p.is_file() {
                    Ok(p)
                } else {
                    Err(Error::invalid(
                        &path,
                        format!("{field}.{key}"),
                        format!("{} does not exist", p.display()),
                    ))
                }
            };
            images.push((
                file(&s.board_image, "board_image")?,
                file(&s.line_image, "line_image")?,
            ));
        }
        Ok(Self {
            board: Board {
                cols: b.cols,
                rows: b.rows,
                square: b.square_mm,
            },
            path,
            manifest,
            images,
            imu,
        })
    }
}

impl HandheldCalibCapture {
    /// The IMU log's path.
    pub fn imu_path(&self) -> PathBuf {
        self.path.with_file_name(&self.manifest.imu_log)
    }

    /// Every station's board corners, found in its board image (checked to be `model`'s
    /// size), on `threads` threads. Refuses a board image where the board is not found.
    pub fn board_corners(
        &self,
        model: &PinholeModel,
        threads: usize,
    ) -> Result<Vec<Vec<Point2<f64>>>> {
        let found = arch3d_kernels::par::map(&self.images, threads, |(board_path, _)| {
            let img = crate::image::read_image(board_path)?;
            check_camera_size(board_path, (img.width, img.height), model)?;
            let gray = gray_u8(&img, board_path)?;
            find_chessboard(&gray, &self.board).ok_or_else(|| {
                Error::invalid(
                    board_path,
                    "chessboard",
                    format!(
                        "no {}x{} chessboard found",
                        self.board.cols, self.board.rows
                    ),
                )
            })
        });
        found.into_iter().collect()
    }

    /// Every station's board corners and laser line centres (the line kernel on `compute`,
    /// its GPU dispatch or its CPU mirror, on the line image; the line runs along the
    /// image's x).
    pub fn laser_views(
        &self,
        compute: &Compute,
        model: &PinholeModel,
        limits: &LineLimits,
    ) -> Result<Vec<LaserView>> {
        let corners = self.board_corners(model, compute.host_threads())?;
        let paths: Vec<&Path> = self.images.iter().map(|(_, line)| line.as_path()).collect();
        let lines = each_line(
            compute,
            &paths,
            model,
            ScanAxis::Columns,
            limits,
            &|_, centres| {
                Ok(centres
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| c[0] >= 0.0)
                    .map(|(col, c)| Point2::new(col as f64, f64::from(c[0])))
                    .collect::<Vec<_>>())
            },
        )?;
        Ok(corners
            .into_iter()
            .zip(lines)
            .zip(&self.images)
            .map(|((corners, line), (_, line_path))| LaserView {
                name: line_path.display().to_string(),
                corners,
                line,
            })
            .collect())
    }
}
