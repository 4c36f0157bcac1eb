//! `arch3d sim stage-target`: the slider-stage calibration capture (Arch3D §4.4). A chessboard
//! with identification marks lies on the lower plate at the height the arch's crowns will be
//! scanned at, larger than the stage's travel over the arch; the simulated stage (its faults
//! included) drives the head to a grid of positions over it, each reached from below as a scan
//! reaches its views, and every camera takes one evenly lit frame of the board there.
//!
//! The calibration moves run slowly, as a calibration routine runs its steppers, so no step is
//! lost (the scan's lost-step rate is for scanning speed); backlash, the axes' errors, the
//! screws' pitch errors and the head's mounting error are all there.

use std::path::{Path, PathBuf};

use arch3d_engine::calib::marked::MarkedBoard;
use arch3d_engine::calib::stage::{StageTargetCapture, StageTargetFile};
use arch3d_engine::device::{move_to, Plate, Stage};
use arch3d_engine::formats::{self, PoseRowMajor, Versioned};
use arch3d_engine::scan::Cancel;
use arch3d_engine::stage::StageCalibration;
use arch3d_engine::{Error, Result};
use nalgebra::{Isometry3, Point2, Vector3};

use super::arch::{generate, ArchParams, Jaw};
use super::blur::{gaussian_taps, par_rows, separable};
use super::effects::Effects;
use super::rig::Preset;
use super::rng::Rng;
use super::scan::{
    config_rig, sim_motion, stage_calibration, steps_over, view_targets, SimScanConfig,
};
use super::stage::{SimStage, StageFaults};

/// Reflectance of the board's white and black print and of the plate around it.
const WHITE: f32 = 0.8;
const BLACK: f32 = 0.04;
const PLATE: f32 = 0.35;

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTargetConfig {
    /// The arch the stage is calibrated for (its crowns set the plane in focus).
    pub jaw: Jaw,
    /// Seed of the arch (as `sim scan`'s) and of the board's marks.
    pub seed: u64,
    /// Seed of the image noise and the stage's random faults (as `sim scan`'s).
    pub capture_seed: u64,
    /// Rig preset.
    pub preset: Preset,
    /// Number of cameras.
    pub cameras: usize,
    /// Image formation knobs (noise, blur, distortion, response).
    pub effects: Effects,
    /// Stage faults (the lost-step rate is not used: see the module doc).
    pub faults: StageFaults,
    /// Stage positions along x and along y.
    pub grid: [usize; 2],
    /// Board square side, mm.
    pub square_mm: f64,
}

impl StageTargetConfig {
    /// Defaults matching [`SimScanConfig::new`]: a 5 × 4 grid over the arch's views, 1.5 mm
    /// squares (about 85 pixels on the modern rig's cameras).
    pub fn new(jaw: Jaw, seed: u64) -> Self {
        let scan = SimScanConfig::new(jaw, 1, seed);
        Self {
            jaw,
            seed,
            capture_seed: seed,
            preset: scan.preset,
            cameras: scan.cameras,
            effects: scan.effects,
            faults: scan.faults,
            grid: [5, 4],
            square_mm: 1.5,
        }
    }
}

/// What a simulated stage-target capture wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTargetOutput {
    /// The `arch3d-stage-target/1` manifest.
    pub manifest: PathBuf,
    /// The rig file.
    pub rig_path: PathBuf,
    /// The nominal stage calibration the positions were planned with.
    pub nominal: StageCalibration,
    /// The stage as it truly is, as reached from below (`truth/stage_true.json`).
    pub truth: StageCalibration,
}

/// Simulates the capture into `out_dir` (created if missing): `stage_target.json`,
/// `pos_NNN/camK.png`, `rig.json`, `stage.json` (nominal) and `truth/stage_true.json`.
/// `progress(done, of)` hears of each stage position.
pub fn simulate_stage_target(
    config: &StageTargetConfig,
    out_dir: &Path,
    threads: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<StageTargetOutput> {
    simulate_stage_target_until(config, out_dir, threads, progress, &Cancel::new())
}

/// As [`simulate_stage_target`], stopping with [`Error::Cancelled`] at the next position once
/// `cancel` is raised (what was written stays: the caller owns `out_dir`).
pub fn simulate_stage_target_until(
    config: &StageTargetConfig,
    out_dir: &Path,
    threads: usize,
    progress: &mut dyn FnMut(usize, usize),
    cancel: &Cancel,
) -> Result<StageTargetOutput> {
    if config.grid.iter().any(|&n| n < 2) {
        return Err(Error::Usage(format!(
            "a {}x{} grid: the stage calibration needs at least 2x2 positions",
            config.grid[0], config.grid[1]
        )));
    }
    if !(config.square_mm > 0.2 && config.square_mm < 20.0) {
        return Err(Error::Usage(format!(
            "square {} mm is outside 0.2..20",
            config.square_mm
        )));
    }
    // The teeth's places do not depend on the mesh's grid: a coarse arch gives the same stage.
    let arch = generate(&ArchParams {
        grid_mm: 0.5,
        ..ArchParams::new(config.jaw, config.seed)
    });
    let mut scan = SimScanConfig::new(config.jaw, 1, config.seed);
    scan.preset = config.preset;
    scan.cameras = config.cameras;
    scan.effects = config.effects.clone();
    let rig = config_rig(&scan);
    let nominal = stage_calibration(&arch, config.jaw, &rig);
    let faults = StageFaults {
        lost_step_rate: 0.0,
        ..config.faults.clone()
    };
    let mut stage = SimStage::new(nominal.clone(), faults, config.capture_seed);
    stage.set_plate(Plate::Lower)?;
    stage.set_tilt(0.0)?;

    // Positions: a grid over the views' span; the board covers it and a camera's field more.
    let targets = view_targets(&arch, 14);
    let span = |k: usize| {
        let lo = targets.iter().map(|t| t[k]).fold(f64::INFINITY, f64::min);
        let hi = targets
            .iter()
            .map(|t| t[k])
            .fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    let ((x0, x1), (y0, y1)) = (span(0), span(1));
    let margin = 18.0;
    let focus_z = nominal.t_arch_stage.translation.z - rig.focus_mm;
    let cols = ((x1 - x0 + 2.0 * margin) / config.square_mm).ceil() as u32;
    let rows = ((y1 - y0 + 2.0 * margin) / config.square_mm).ceil() as u32;
    let board = MarkedBoard::generate(cols, rows, config.square_mm, config.seed);
    let t_arch_board = Isometry3::translation(x0 - margin, y0 - margin, focus_z);
    let rays: Vec<Vec<[f32; 6]>> = rig
        .rig
        .cameras
        .iter()
        .map(|c| ray_table(&c.model, threads))
        .collect();

    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let positions = config.grid[0] * config.grid[1];
    let mut captures = Vec::with_capacity(positions);
    for k in 0..positions {
        cancel.check()?;
        let (i, j) = (k % config.grid[0], k / config.grid[0]);
        let at = |lo: f64, hi: f64, n: usize, m: usize| lo + (hi - lo) * m as f64 / (n - 1) as f64;
        let target = [at(x0, x1, config.grid[0], i), at(y0, y1, config.grid[1], j)];
        let steps = move_to(
            &mut stage,
            steps_over(&nominal, &rig, Jaw::Lower, target),
            &sim_motion(),
        )?;
        let t_arch_scanner = stage.true_t_arch_head() * rig.t_head_scanner;
        let dir = out_dir.join(format!("pos_{k:03}"));
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let mut images = std::collections::BTreeMap::new();
        for (c, device) in rig.rig.cameras.iter().enumerate() {
            let t_board_cam = t_arch_board.inverse() * t_arch_scanner * device.t_scanner_device;
            let pixels = render(
                &board,
                &t_board_cam,
                (&device.model, &rays[c]),
                &config.effects,
                (config.capture_seed, &[k as u64, c as u64]),
                threads,
            );
            let name = format!("pos_{k:03}/{}.png", device.name);
            arch3d_engine::image::write_png_u8(
                &out_dir.join(&name),
                device.model.width,
                device.model.height,
                &pixels,
            )?;
            images.insert(device.name.clone(), name);
        }
        captures.push(StageTargetCapture {
            stage_steps: steps,
            images,
        });
        progress(k + 1, positions);
    }
    let manifest = out_dir.join("stage_target.json");
    formats::write(
        &manifest,
        &StageTargetFile {
            format: StageTargetFile::FORMAT.into(),
            board: board.to_record(),
            t_arch_board: PoseRowMajor::of(&t_arch_board),
            t_arch_stage: PoseRowMajor::of(&nominal.t_arch_stage),
            plate: Plate::Lower,
            tilt_deg: 0.0,
            captures,
        },
    )?;
    let rig_path = out_dir.join("rig.json");
    rig.rig.save(&rig_path)?;
    nominal.save(&out_dir.join("stage.json"))?;
    let truth = stage.true_calibration();
    let truth_dir = out_dir.join("truth");
    std::fs::create_dir_all(&truth_dir).map_err(|e| Error::io(&truth_dir, e))?;
    truth.save(&truth_dir.join("stage_true.json"))?;
    Ok(StageTargetOutput {
        manifest,
        rig_path,
        nominal,
        truth,
    })
}

/// Sub-pixel rays per pixel side where an edge crosses the pixel (64 rays: edges rendered to
/// 1/8 px, well under the corner detector's noise).
const EDGE_SUPERSAMPLING: usize = 8;

/// Each pixel's undistorted normalised image coordinates at its centre and their Jacobian with
/// respect to the pixel position (the same at every stage position, so cast once): a ray
/// anywhere in the pixel is then one multiply-add away.
fn ray_table(model: &arch3d_engine::camera::PinholeModel, threads: usize) -> Vec<[f32; 6]> {
    let (w, h) = (model.width as usize, model.height as usize);
    let mut out = vec![[0.0f32; 6]; w * h];
    par_rows(&mut out, w, threads, |first, band| {
        for (k, ray) in band.iter_mut().enumerate() {
            let p = first * w + k;
            let px = Point2::new((p % w) as f64, (p / w) as f64);
            let n = model.undistort_pixel(px);
            let j = model.undistort_jacobian(px);
            *ray = [n.x, n.y, j[(0, 0)], j[(0, 1)], j[(1, 0)], j[(1, 1)]].map(|v| v as f32);
        }
    });
    out
}

/// One evenly lit 8-bit frame of `board` seen from `t_board_cam`: each pixel integrated over
/// its area (its four corners where they agree, 8 × 8 rays where an edge crosses it), the
/// camera's blur at focus, vignetting, shot and read noise, the response curve.
fn render(
    board: &MarkedBoard,
    t_board_cam: &Isometry3<f64>,
    (model, rays): (&arch3d_engine::camera::PinholeModel, &[[f32; 6]]),
    effects: &Effects,
    (seed, stream): (u64, &[u64]),
    threads: usize,
) -> Vec<u8> {
    let (w, h) = (model.width as usize, model.height as usize);
    let rotation = t_board_cam.rotation.to_rotation_matrix();
    let origin = t_board_cam.translation.vector;
    let (x_end, y_end) = (
        f64::from(board.cols) * board.square_mm,
        f64::from(board.rows) * board.square_mm,
    );
    // Reflectance where the ray at offset (du, dv) px from the pixel's centre lands.
    let reflectance = |ray: &[f32; 6], du: f64, dv: f64| -> f32 {
        let nx = f64::from(ray[0]) + f64::from(ray[2]) * du + f64::from(ray[3]) * dv;
        let ny = f64::from(ray[1]) + f64::from(ray[4]) * du + f64::from(ray[5]) * dv;
        let d = rotation * Vector3::new(nx, ny, 1.0);
        let lambda = -origin.z / d.z;
        if !(lambda > 0.0) {
            return 0.0;
        }
        let (x, y) = (origin.x + lambda * d.x, origin.y + lambda * d.y);
        let on_board = x > -board.square_mm && y > -board.square_mm && x < x_end && y < y_end;
        match (on_board, board.is_dark(x, y)) {
            (false, _) => PLATE,
            (true, true) => BLACK,
            (true, false) => WHITE,
        }
    };
    let mut light = vec![0.0f32; w * h];
    par_rows(&mut light, w, threads, |first, band| {
        for (k, o) in band.iter_mut().enumerate() {
            let ray = &rays[first * w + k];
            let corners = [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)]
                .map(|(du, dv)| reflectance(ray, du, dv));
            *o = if corners.iter().all(|c| *c == corners[0]) {
                corners[0]
            } else {
                let n = EDGE_SUPERSAMPLING;
                let at = |s: usize| (s as f64 + 0.5) / n as f64 - 0.5;
                let sum: f32 = (0..n * n)
                    .map(|s| reflectance(ray, at(s % n), at(s / n)))
                    .sum();
                sum / (n * n) as f32
            };
        }
    });
    let blurred = separable(
        &light,
        w,
        h,
        &gaussian_taps(effects.camera_blur_px),
        threads,
    );
    let (cx, cy) = (model.cx, model.cy);
    let corner2 = cx * cx + cy * cy;
    let full_well = effects.full_well_e;
    let mut out = vec![0u8; w * h];
    par_rows(&mut out, w, threads, |first, band| {
        for (k, row) in band.chunks_mut(w).enumerate() {
            let y = first + k;
            let mut rng = Rng::stream(seed, &[stream, &[0x7A26E7, y as u64]].concat());
            for (x, o) in row.iter_mut().enumerate() {
                let r2 = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)) / corner2;
                let gain = 1.0 - effects.vignetting * r2;
                let mean = f64::from(blurred[y * w + x]) * gain * effects.exposure * full_well;
                let (n1, n2) = rng.normal_pair();
                let mut e = mean + effects.read_noise_e * n2;
                if effects.shot_noise {
                    e += mean.max(0.0).sqrt() * n1;
                }
                *o = ((e / full_well).clamp(0.0, 1.0).powf(1.0 / effects.gamma) * 255.0).round()
                    as u8;
            }
        }
    });
    out
}
