//! `arch3d sim scan`: generate an arch, put it under the simulated scanner, capture views along
//! the arch with the engine's capture loop, and write the rig, the nominal stage calibration
//! and the ground truth beside the captures.

use std::path::{Path, PathBuf};
use std::time::Duration;

use arch3d_engine::capture::Filters;
use arch3d_engine::device::{
    capture_views, CaptureProgress, Plate, ScanPlan, StageMotion, ViewCapture,
};
use arch3d_engine::formats::{self, PoseRowMajor, Versioned};
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::patterns::{Axes, Codec};
use arch3d_engine::scan::Cancel;
use arch3d_engine::stage::StageCalibration;
use arch3d_engine::{Error, Result};
use nalgebra::{Isometry3, Point3, Vector3};

use super::arch::{generate, Arch, ArchParams, Jaw};
use super::effects::Effects;
use super::files::{SimRecord, StagePoseRecord, StagePosesFile, TeethFile};
use super::optics::Scene;
use super::rig::{preset_rig, Preset, RigGeometry};
use super::scanner::{PoseTruth, SimScanner};
use super::stage::{SimStage, StageFaults};
use super::sweep::SIM_MIN_SUPPORT;

/// Motor steps per mm of the simulated lead screws' travel: 1 mm pitch, 200 full steps per turn.
pub const STEPS_PER_MM: f64 = 200.0;

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct SimScanConfig {
    /// Which arch.
    pub jaw: Jaw,
    /// Views spread evenly along the arch (ignored when `targets_mm` is set).
    pub views: usize,
    /// Seed of the arch.
    pub seed: u64,
    /// Seed of the capture: the image noise and the stage's random faults (lost steps); a
    /// second scan of the same arch on the same scanner takes another.
    pub capture_seed: u64,
    /// Rig preset.
    pub preset: Preset,
    /// Number of cameras.
    pub cameras: usize,
    /// Image formation knobs.
    pub effects: Effects,
    /// Stage faults.
    pub faults: StageFaults,
    /// Pattern sequence.
    pub codec: Codec,
    /// Arch mesh grid spacing, mm.
    pub grid_mm: f64,
    /// Head tilt, radians.
    pub tilt_rad: f64,
    /// Explicit view centres (x, y in the arch frame, mm) instead of an even spread.
    pub targets_mm: Option<Vec<[f64; 2]>>,
}

impl SimScanConfig {
    /// Defaults (the capture seeded as the arch): Arch3D's Gray code + 8-step phase shift, the modern rig with two cameras,
    /// every effect at its default strength, a stage with its default faults.
    pub fn new(jaw: Jaw, views: usize, seed: u64) -> Self {
        Self {
            jaw,
            views,
            seed,
            capture_seed: seed,
            preset: Preset::Modern,
            cameras: 2,
            effects: Effects::default(),
            faults: StageFaults::default(),
            codec: Codec::GrayPhase {
                axes: Axes::Columns,
                period: 16,
                steps: 8,
            },
            grid_mm: 0.1,
            tilt_rad: 0.0,
            targets_mm: None,
        }
    }

    /// Checks the settings, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        if self.views == 0 && self.targets_mm.as_ref().is_none_or(|t| t.is_empty()) {
            return Err(Error::Usage("--views must be at least 1".into()));
        }
        if self.cameras == 0 {
            return Err(Error::Usage("the rig needs at least one camera".into()));
        }
        if !(self.grid_mm > 0.005 && self.grid_mm <= 1.0) {
            return Err(Error::Usage(format!(
                "grid spacing {} mm is outside 0.005..1",
                self.grid_mm
            )));
        }
        self.effects
            .validate()
            .map_err(|m| Error::Usage(format!("effects: {m}")))?;
        self.codec
            .validate()
            .map_err(|m| Error::Usage(format!("codec {}: {m}", self.codec.name())))
    }
}

/// Where a simulated scan went.
pub struct SimScanOutput {
    /// The views' capture manifests with their reported stage positions.
    pub views: Vec<ViewCapture>,
    /// Ground truth of each view's head pose.
    pub truth: Vec<PoseTruth>,
    /// The arch (the ground-truth mesh is `arch.mesh`).
    pub arch: Arch,
    /// The rig file.
    pub rig_path: PathBuf,
    /// The nominal stage calibration file.
    pub stage_path: PathBuf,
    /// The plate the scan used.
    pub plate: Plate,
    /// The head tilt the scan used, radians.
    pub tilt_rad: f64,
    /// The rig's working volume as camera-frame depths, mm (the focus distance ± 25 mm).
    pub working_depth_mm: (f64, f64),
}

/// The rig of `config`, with the effects' distortion scale applied.
pub fn config_rig(config: &SimScanConfig) -> RigGeometry {
    let mut rig = preset_rig(config.preset, config.cameras);
    let scale = config.effects.lens_distortion;
    for d in rig.rig.cameras.iter_mut().chain(rig.rig.projector.as_mut()) {
        d.model.dist.iter_mut().for_each(|k| *k *= scale);
    }
    rig
}

/// The nominal stage calibration: the stage's axes along the arch frame's x and −y, the head
/// looking down −z at the lower arch with the plane in focus at mid-crown height.
pub fn stage_calibration(arch: &Arch, jaw: Jaw, rig: &RigGeometry) -> StageCalibration {
    let crowns_up = |z: f64| if jaw == Jaw::Upper { -z } else { z };
    let tips = arch
        .teeth
        .iter()
        .map(|t| crowns_up(t.centre_mm[2]))
        .sum::<f64>()
        / arch.teeth.len().max(1) as f64;
    let focus_level = tips - 2.5;
    StageCalibration {
        mm_per_step: [1.0 / STEPS_PER_MM; 2],
        axis_x: Vector3::x(),
        axis_y: Vector3::y(),
        t_arch_stage: Isometry3::new(
            Vector3::new(0.0, 0.0, focus_level + rig.focus_mm),
            Vector3::x() * std::f64::consts::PI,
        ),
        t_head_scanner: rig.t_head_scanner,
    }
}

/// The simulated scanner of `config` over `scene`, on a stage with `calibration` and `faults`.
pub fn sim_scanner<'s>(
    scene: &'s Scene,
    config: &SimScanConfig,
    rig: &RigGeometry,
    calibration: StageCalibration,
    faults: StageFaults,
    threads: usize,
) -> Result<SimScanner<'s>> {
    let stage = SimStage::new(calibration, faults, config.capture_seed);
    SimScanner::new(
        scene,
        rig.clone(),
        config.effects.clone(),
        stage,
        config.capture_seed,
        threads,
    )
}

/// How the simulated stage is driven: every position approached from 1 mm below on both axes
/// (the lead screws' backlash is 0.02 mm), so scans and the stage calibration see the same lag.
pub fn sim_motion() -> StageMotion {
    StageMotion {
        approach_steps: STEPS_PER_MM as i64,
        settle_timeout: Duration::from_secs(10),
        poll_interval: Duration::from_millis(2),
    }
}

/// The plate orientation that scans `jaw`.
pub fn plate_for(jaw: Jaw) -> Plate {
    match jaw {
        Jaw::Lower => Plate::Lower,
        Jaw::Upper => Plate::Upper,
    }
}

/// Stage steps that put the head's focus point over `target_mm` (x, y in the arch frame).
pub fn steps_over(
    calibration: &StageCalibration,
    rig: &RigGeometry,
    jaw: Jaw,
    target_mm: [f64; 2],
) -> [i64; 2] {
    let crowns_up = if jaw == Jaw::Upper { -1.0 } else { 1.0 };
    let focus_z = calibration.t_arch_stage.translation.z - rig.focus_mm;
    calibration.steps_for(
        &Point3::new(target_mm[0], target_mm[1], crowns_up * focus_z),
        plate_for(jaw),
    )
}

/// View centres spread evenly by arc length over the line through the teeth's centres, from
/// one second molar to the other.
pub fn view_targets(arch: &Arch, views: usize) -> Vec<[f64; 2]> {
    let mut teeth: Vec<_> = arch.teeth.iter().collect();
    // Right quadrant from the molar forwards, then the left one backwards.
    teeth.sort_by_key(|t| {
        let (q, p) = (t.fdi / 10, (t.fdi % 10) as i64);
        if q == 4 || q == 1 {
            -p
        } else {
            p
        }
    });
    let pts: Vec<[f64; 2]> = teeth
        .iter()
        .map(|t| [t.centre_mm[0], t.centre_mm[1]])
        .collect();
    let mut s = vec![0.0];
    for w in pts.windows(2) {
        let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        s.push(s[s.len() - 1] + d);
    }
    let total = s[s.len() - 1];
    (0..views)
        .map(|k| {
            let at = if views == 1 {
                total / 2.0
            } else {
                total * k as f64 / (views - 1) as f64
            };
            let i = s.partition_point(|v| *v < at).clamp(1, pts.len() - 1);
            let t = ((at - s[i - 1]) / (s[i] - s[i - 1]).max(1e-9)).clamp(0.0, 1.0);
            [
                pts[i - 1][0] + t * (pts[i][0] - pts[i - 1][0]),
                pts[i - 1][1] + t * (pts[i][1] - pts[i - 1][1]),
            ]
        })
        .collect()
}

/// Progress of [`simulate_scan`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimProgress {
    /// Generating the arch and its ray-casting hierarchy.
    Scene,
    /// The capture loop's progress.
    Capture(CaptureProgress),
}

/// Simulates a scan into `out_dir` (which must exist and hold no `view_*` folders):
/// `view_NNN/` captures, `rig.json`, `stage.json`, `sim.json` and `truth/` (the arch as STL and
/// PLY, the teeth, the true and nominal stage poses, the part of the arch the views saw lit
/// and the part they saw lit within the grazing limit).
pub fn simulate_scan(
    config: &SimScanConfig,
    out_dir: &Path,
    threads: usize,
    progress: &mut dyn FnMut(SimProgress),
) -> Result<SimScanOutput> {
    simulate_scan_until(config, out_dir, threads, progress, &Cancel::new())
}

/// As [`simulate_scan`], stopping with [`Error::Cancelled`] at the next frame once `cancel`
/// is raised (what was written of the scan stays: the caller owns `out_dir`).
pub fn simulate_scan_until(
    config: &SimScanConfig,
    out_dir: &Path,
    threads: usize,
    progress: &mut dyn FnMut(SimProgress),
    cancel: &Cancel,
) -> Result<SimScanOutput> {
    config.validate()?;
    progress(SimProgress::Scene);
    let arch = generate(&ArchParams {
        grid_mm: config.grid_mm,
        ..ArchParams::new(config.jaw, config.seed)
    });
    let scene = Scene::new(arch.mesh.clone(), arch.materials.clone());
    let rig = config_rig(config);
    let calibration = stage_calibration(&arch, config.jaw, &rig);
    let plate = plate_for(config.jaw);
    let targets = match &config.targets_mm {
        Some(t) if !t.is_empty() => t.clone(),
        _ => view_targets(&arch, config.views),
    };
    let stage_steps = targets
        .iter()
        .map(|t| steps_over(&calibration, &rig, config.jaw, *t))
        .collect();
    let mut scanner = sim_scanner(
        &scene,
        config,
        &rig,
        calibration.clone(),
        config.faults.clone(),
        threads,
    )?
    .with_cancel(cancel.clone());
    let plan = ScanPlan {
        codec: config.codec.clone(),
        decode: super::sweep::sim_decode_params(),
        stage_steps,
        tilt_rad: config.tilt_rad,
        plate,
        motion: sim_motion(),
        stage_calibration: Some(calibration.clone()),
        filters: sim_filters(&rig),
    };
    let views = capture_views(&mut scanner, &plan, out_dir, &mut |p| {
        progress(SimProgress::Capture(p))
    })?;
    let truth = scanner.poses().to_vec();

    let rig_path = out_dir.join("rig.json");
    rig.rig.save(&rig_path)?;
    let stage_path = out_dir.join("stage.json");
    calibration.save(&stage_path)?;
    formats::write(
        &out_dir.join("sim.json"),
        &SimRecord {
            format: SimRecord::FORMAT.into(),
            jaw: config.jaw,
            seed: config.seed,
            capture_seed: Some(config.capture_seed),
            preset: Preset::ALL
                .iter()
                .find(|(_, p)| *p == config.preset)
                .map(|(n, _)| n.to_string()),
            cameras: config.cameras,
            grid_mm: config.grid_mm,
            tilt_deg: config.tilt_rad.to_degrees(),
            effects: config.effects.clone(),
            stage_faults: config.faults.clone(),
        },
    )?;
    let truth_dir = out_dir.join("truth");
    std::fs::create_dir_all(&truth_dir).map_err(|e| Error::io(&truth_dir, e))?;
    arch.mesh.write_stl(&truth_dir.join("arch.stl"))?;
    arch.mesh.write_ply(&truth_dir.join("arch.ply"))?;
    let union = |pick: fn(&PoseTruth) -> &Vec<u32>| {
        let mut all: Vec<u32> = truth.iter().flat_map(|p| pick(p).iter().copied()).collect();
        all.sort_unstable();
        all.dedup();
        all
    };
    submesh(&arch.mesh, &union(|p| &p.seen_triangles)).write_ply(&truth_dir.join("seen.ply"))?;
    submesh(&arch.mesh, &union(|p| &p.measurable_triangles))
        .write_ply(&truth_dir.join("measurable.ply"))?;
    formats::write(
        &truth_dir.join("teeth.json"),
        &TeethFile {
            format: TeethFile::FORMAT.into(),
            teeth: arch.teeth.clone(),
        },
    )?;
    let views_poses = views
        .iter()
        .zip(&truth)
        .enumerate()
        .map(|(k, (v, t))| StagePoseRecord {
            view: format!("view_{k:03}"),
            stage_steps: v.stage_steps,
            t_arch_scanner_true: PoseRowMajor::of(&t.t_arch_scanner),
            t_arch_scanner_nominal: PoseRowMajor::of(&calibration.t_arch_scanner(
                v.stage_steps,
                config.tilt_rad,
                plate,
            )),
        })
        .collect();
    formats::write(
        &truth_dir.join("stage_poses.json"),
        &StagePosesFile {
            format: StagePosesFile::FORMAT.into(),
            views: views_poses,
        },
    )?;
    Ok(SimScanOutput {
        views,
        truth,
        arch,
        rig_path,
        stage_path,
        plate,
        tilt_rad: config.tilt_rad,
        working_depth_mm: working_depth(&rig),
    })
}

/// The filters a reconstruction of a simulated view applies (the demo's): points seen at more
/// than 75° from their normal, outside the rig's working volume, or with fewer than
/// [`SIM_MIN_SUPPORT`] neighbours are dropped.
pub fn sim_filters(rig: &RigGeometry) -> Filters {
    let (near, far) = working_depth(rig);
    Filters {
        min_incidence_cosine: Some(arch3d_engine::reconstruct::GRAZING_LIMIT_COSINE),
        depth_range_mm: Some([near as f32, far as f32]),
        min_support: Some(SIM_MIN_SUPPORT),
    }
}

/// The rig's working volume along the cameras' axes: their distance to the focus point ± 25 mm
/// (an arch with its gingiva is ~20 mm deep; beyond that a decoded point is a wrong code).
pub fn working_depth(rig: &RigGeometry) -> (f64, f64) {
    let focus = Point3::new(0.0, 0.0, rig.focus_mm);
    let head_cam = rig.t_head_scanner;
    let d = (focus - Point3::from(head_cam.translation.vector)).norm();
    (d - 25.0, d + 25.0)
}

/// The triangles `keep` of `mesh` (vertices shared as before).
pub fn submesh(mesh: &TriangleMesh, keep: &[u32]) -> TriangleMesh {
    TriangleMesh {
        vertices: mesh.vertices.clone(),
        triangles: keep
            .iter()
            .filter_map(|&t| mesh.triangles.get(t as usize).copied())
            .collect(),
    }
}
