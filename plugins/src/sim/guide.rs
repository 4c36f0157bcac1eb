//! Guidance trials on simulated arches, end to end: an arch, its scan, its CT tooth surface,
//! a random plan the robot can reach, a robot drawn with its errors and calibrated from tips
//! the scanner measures, the CT registered to the scan, and the engine's guidance loop — the
//! placed implant then held against the plan in the simulator's ground truth. Run again with one
//! error source on at a time, they give each source's share.
//!
//! The scan is the arch's surface with the fused mesh's measured error as noise along its
//! normals (a full simulated scan takes minutes; `arch3d demo` guides on a real one).

use arch3d_engine::guide::{
    guide, Deviations, GuideOutcome, GuideProgress, GuideRequest, SourceRow, Summary, TrialRecord,
};
use arch3d_engine::kernels::Compute;
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::plan::{self, Implant, PlanFile};
use arch3d_engine::register::{register_ct_surface, CoarseStart, LandmarkPair};
use arch3d_engine::robot::{
    calibrate, optimise_pose, ControlOptions, Controller, Joints, Robot, TipObservation,
};
use arch3d_engine::scan::Cancel;
use arch3d_engine::{Error, Result};
use nalgebra::{Isometry3, Point3, Vector3};

use super::arch::{generate, Arch, ArchParams, Jaw};
use super::ct::{ct_surface, CtSurface, CtSurfaceConfig};
use super::rng::Rng;
use super::robot::{nominal_robot_file, RobotErrors, SimRobot};

/// Every error a trial can have.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialErrors {
    /// The robot's.
    pub robot: RobotErrors,
    /// The CT surface's (its noise and point spread; the voxel grid always).
    pub ct: CtSurfaceConfig,
    /// Noise of the scanner's tip measurement during calibration (σ per axis, mm).
    pub tip_noise_mm: f64,
    /// Noise of the scan (σ along the normals, mm).
    pub scan_noise_mm: f64,
    /// Error of each landmark as picked (σ per axis, mm).
    pub landmark_mm: f64,
}

impl Default for TrialErrors {
    /// Every error on: the robot's defaults, a 0.3 mm CBCT, tips measured to 10 µm (a sphere
    /// fitted to a few thousand of the scanner's 7 µm points), the scan's 10 µm (the fused
    /// arch's RMS against its truth), landmarks picked to 0.3 mm.
    fn default() -> Self {
        Self {
            robot: RobotErrors::default(),
            ct: CtSurfaceConfig::default(),
            tip_noise_mm: 0.01,
            scan_noise_mm: 0.01,
            landmark_mm: 0.3,
        }
    }
}

impl TrialErrors {
    /// No error but the encoders' counts and the CT's voxel grid.
    pub fn none() -> Self {
        Self {
            robot: RobotErrors::none(),
            ct: CtSurfaceConfig {
                blur_mm: 0.0,
                noise_mm: 0.0,
                ..CtSurfaceConfig::default()
            },
            tip_noise_mm: 0.0,
            scan_noise_mm: 0.0,
            landmark_mm: 0.3,
        }
    }

    /// The sources [`run_sources`] turns on one at a time, by name.
    pub fn sources() -> Vec<(&'static str, TrialErrors)> {
        let all = Self::default();
        let only = |f: &dyn Fn(&mut TrialErrors)| {
            let mut e = Self::none();
            f(&mut e);
            e
        };
        vec![
            ("encoders' counts and CT voxels only", Self::none()),
            (
                "bars, tool and seat",
                only(&|e| {
                    e.robot.bar_mm = all.robot.bar_mm;
                    e.robot.tool_mm = all.robot.tool_mm;
                    e.robot.tool_rad = all.robot.tool_rad;
                    e.robot.mount_rad = all.robot.mount_rad;
                    e.robot.mount_mm = all.robot.mount_mm;
                }),
            ),
            (
                "crank encoder zero",
                only(&|e| e.robot.crank_zero_rad = all.robot.crank_zero_rad),
            ),
            (
                "drive lever and pitch",
                only(&|e| e.robot.drive_relative = all.robot.drive_relative),
            ),
            (
                "backlash and lost steps",
                only(&|e| {
                    e.robot.backlash_mm = all.robot.backlash_mm;
                    e.robot.lost_step_rate = all.robot.lost_step_rate;
                }),
            ),
            (
                "rocker bending",
                only(&|e| e.robot.compliance_rad = all.robot.compliance_rad),
            ),
            (
                "stage pitch and backlash",
                only(&|e| {
                    e.robot.stage_scale = all.robot.stage_scale;
                    e.robot.stage_backlash_mm = all.robot.stage_backlash_mm;
                }),
            ),
            (
                "tip measurement",
                only(&|e| e.tip_noise_mm = all.tip_noise_mm),
            ),
            (
                "CT noise and point spread",
                only(&|e| e.ct = all.ct.clone()),
            ),
            ("scan noise", only(&|e| e.scan_noise_mm = all.scan_noise_mm)),
        ]
    }
}

/// The nominal robot for `jaw`: the lower arch's is seated above it; for the upper the plate
/// is turned half a turn about x, as the scanner's is.
pub fn nominal_robot(jaw: Jaw) -> Result<Robot> {
    let mut robot = nominal_robot_file().robot(std::path::Path::new("nominal robot"))?;
    if jaw == Jaw::Upper {
        let flip = Isometry3::rotation(Vector3::new(std::f64::consts::PI, 0.0, 0.0));
        robot.t_arch_robot_home = flip * robot.t_arch_robot_home;
    }
    Ok(robot)
}

/// The arch's surface with `noise_mm` of noise along its vertex normals.
pub fn scanned(arch: &Arch, noise_mm: f64, rng: &mut Rng) -> TriangleMesh {
    let mut mesh = arch.mesh.clone();
    let normals = mesh.vertex_normals();
    for (v, n) in mesh.vertices.iter_mut().zip(normals) {
        *v += n * (noise_mm * rng.normal());
    }
    mesh
}

/// Implant lengths and diameters drawn from (mm): common sizes.
const LENGTHS_MM: [f64; 4] = [8.0, 10.0, 11.5, 13.0];
const DIAMETERS_MM: [f64; 3] = [3.5, 4.1, 4.8];
/// Largest tilt of a planned axis from the tooth's long axis.
const MAX_TILT_DEG: f64 = 12.0;

/// A random implant in the arch frame at one of the arch's sites that `robot` reaches:
/// the entry 1.5 mm beyond the crown's neck, the axis tilted up to 12°.
fn random_implant(arch: &Arch, jaw: Jaw, robot: &Robot, rng: &mut Rng) -> Result<Implant> {
    let into_bone = if jaw == Jaw::Lower { -1.0 } else { 1.0 };
    for _ in 0..50 {
        let tooth =
            &arch.teeth[(rng.uniform() * arch.teeth.len() as f64) as usize % arch.teeth.len()];
        let c = tooth.centre_mm;
        let entry = Point3::new(c[0], c[1], c[2] + into_bone * (tooth.size_mm[2] + 1.5));
        let tilt = MAX_TILT_DEG.to_radians() * rng.uniform().sqrt();
        let azimuth = std::f64::consts::TAU * rng.uniform();
        let dir = Vector3::new(
            tilt.sin() * azimuth.cos(),
            tilt.sin() * azimuth.sin(),
            into_bone * tilt.cos(),
        );
        let length = LENGTHS_MM[(rng.uniform() * 4.0) as usize % 4];
        let apex = entry + dir * length;
        let Ok(pose) = optimise_pose(robot, &entry, &apex) else {
            continue;
        };
        let slide_ok = pose.slide_apex_mm <= robot.limits.slide_mm[1]
            && pose.slide_entry_mm >= robot.limits.slide_mm[0];
        if pose.reached && slide_ok {
            return Ok(Implant {
                fdi: tooth.fdi,
                entry_mm: entry.coords.into(),
                apex_mm: apex.coords.into(),
                diameter_mm: DIAMETERS_MM[(rng.uniform() * 3.0) as usize % 3],
                length_mm: length,
            });
        }
    }
    Err(Error::Internal(
        "no reachable implant drawn in 50 tries".into(),
    ))
}

/// Calibration settings: 5 × 5 crank and roll over most of their ranges, the stage spread
/// with them, the tip measured with the slide at 0 and at 40 mm. The robot is driven by its
/// nominal model (it is not calibrated yet) and read by its encoders.
pub fn measure_tips(
    sim: &mut SimRobot,
    nominal: &Robot,
    tip_noise_mm: f64,
) -> Result<Vec<TipObservation>> {
    let l = nominal.limits;
    let spread = |r: [f64; 2], k: usize| r[0] + (r[1] - r[0]) * (0.08 + 0.21 * k as f64);
    let mut observations = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            let joints = Joints {
                stage_mm: [
                    spread(l.stage_mm[0], (i + j) % 5),
                    spread(l.stage_mm[1], (i + 2 * j) % 5),
                ],
                crank_rad: spread(l.crank_rad, i),
                roll_rad: spread(l.roll_rad, j),
            };
            let status = {
                let mut control = Controller::new(sim, *nominal, ControlOptions::default());
                control.move_to(&joints)?;
                control.poll()?
            };
            for slide_mm in [0.0, 40.0] {
                sim.set_slide(slide_mm);
                let tip = sim
                    .scanned_tip(tip_noise_mm)
                    .ok_or_else(|| Error::Internal("the true linkage does not close".into()))?;
                observations.push(TipObservation {
                    stage_steps: status.stage_steps,
                    encoder_counts: status.encoder_counts,
                    slide_mm,
                    tip_arch_mm: tip.coords.into(),
                });
            }
        }
    }
    sim.set_slide(0.0);
    Ok(observations)
}

/// Landmarks: every third tooth's crown centre, picked on the CT and on the scan with
/// `error_mm` of error per axis each.
fn landmarks(
    arch: &Arch,
    t_ct_arch: &Isometry3<f64>,
    error_mm: f64,
    rng: &mut Rng,
) -> Vec<LandmarkPair> {
    arch.teeth
        .iter()
        .step_by(3)
        .map(|t| {
            let p = Point3::from(t.centre_mm);
            let mut picked = |q: Point3<f64>| -> [f64; 3] {
                (q + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * error_mm)
                    .coords
                    .into()
            };
            LandmarkPair {
                ct_mm: picked(t_ct_arch * p),
                scan_mm: picked(p),
            }
        })
        .collect()
}

/// A guidance case: a scanned arch, its CT surface, a plan on the CT and the landmarks a
/// clinician would pick.
#[derive(Debug, Clone)]
pub struct GuideCase {
    /// The jaw.
    pub jaw: Jaw,
    /// The scanned arch (arch frame).
    pub scan: TriangleMesh,
    /// The CT's tooth surface and its true pose.
    pub ct: CtSurface,
    /// The plan, CT frame, one implant.
    pub plan: PlanFile,
    /// The same implant in the arch frame (the truth it is held against).
    pub implant_arch: Implant,
    /// Landmark pairs picked on the CT and the scan.
    pub landmarks: Vec<LandmarkPair>,
}

/// A case on `arch` (a `jaw`) with `scan` as its scan: the CT surface, a random plan the
/// nominal robot reaches, the landmarks; `trial` and `seed` pick the draws.
pub fn draw_case(
    (trial, seed): (usize, u64),
    (arch, jaw, scan): (&Arch, Jaw, TriangleMesh),
    errors: &TrialErrors,
) -> Result<GuideCase> {
    let mut rng = Rng::stream(seed, &[0x6D1DE, trial as u64, 1]);
    let ct = ct_surface(arch, jaw == Jaw::Lower, &errors.ct, rng.next_u64());
    let nominal = nominal_robot(jaw)?;
    let implant_arch = random_implant(arch, jaw, &nominal, &mut rng)?;
    // The plan as the planning software gives it: in the CT's frame.
    let to_ct = |p: [f64; 3]| -> [f64; 3] { (ct.t_ct_arch * Point3::from(p)).coords.into() };
    let plan = PlanFile {
        format: "arch3d-plan/1".into(),
        jaw: match jaw {
            Jaw::Lower => plan::Jaw::Lower,
            Jaw::Upper => plan::Jaw::Upper,
        },
        implants: vec![Implant {
            entry_mm: to_ct(implant_arch.entry_mm),
            apex_mm: to_ct(implant_arch.apex_mm),
            ..implant_arch.clone()
        }],
        anatomy: Default::default(),
        margins: Default::default(),
    };
    let landmarks = landmarks(arch, &ct.t_ct_arch, errors.landmark_mm, &mut rng);
    Ok(GuideCase {
        jaw,
        scan,
        ct,
        plan,
        implant_arch,
        landmarks,
    })
}

/// A guided trial: its record and what the guidance did.
#[derive(Debug, Clone)]
pub struct GuidedTrial {
    /// Deviations against the truth, registration and calibration figures.
    pub record: TrialRecord,
    /// The guidance's outcome (pose, joints, slide, the log).
    pub outcome: GuideOutcome,
}

/// `case` guided on a simulated robot with `errors`, after the robot's calibration and the
/// CT's registration onto the case's scan; `trial` and `seed` pick the robot's draws;
/// `progress` hears the guidance (the pose held, the slide's advance).
pub fn guided_trial(
    (trial, seed): (usize, u64),
    case: &GuideCase,
    errors: &TrialErrors,
    compute: &Compute,
    progress: &mut dyn FnMut(GuideProgress),
) -> Result<GuidedTrial> {
    let mut rng = Rng::stream(seed, &[0x6D1DE, trial as u64, 2]);
    let (ct, plan, implant_arch, jaw) = (&case.ct, &case.plan, &case.implant_arch, case.jaw);
    let nominal = nominal_robot(jaw)?;
    let mut sim = SimRobot::new(&nominal, errors.robot.clone(), rng.next_u64());
    let tips = measure_tips(&mut sim, &nominal, errors.tip_noise_mm)?;
    let calibration = calibrate(&nominal, &tips)?;
    let registration = register_ct_surface(
        compute,
        &ct.mesh,
        &case.scan,
        CoarseStart::Landmarks(&case.landmarks),
        (&mut |_| {}, &Cancel::new()),
    )?;
    let truth_arch_ct = ct.t_ct_arch.inverse();
    let ct_error = (ct
        .mesh
        .vertices
        .iter()
        .map(|p| (registration.t_arch_ct * p - truth_arch_ct * p).norm_squared())
        .sum::<f64>()
        / ct.mesh.vertices.len().max(1) as f64)
        .sqrt();
    let outcome = guide(
        &mut sim,
        &GuideRequest {
            plan,
            implant: 0,
            t_arch_ct: registration.t_arch_ct,
            robot: calibration.robot,
            control: ControlOptions::default(),
        },
        progress,
    )?;
    let (placed_entry, placed_apex) = sim
        .true_implant(implant_arch.length_mm)
        .ok_or_else(|| Error::Internal("the true linkage does not close".into()))?;
    let deviations = Deviations::between(
        (&implant_arch.entry(), &implant_arch.apex()),
        (&placed_entry, &placed_apex),
    );
    let record = TrialRecord {
        trial,
        seed,
        jaw: match jaw {
            Jaw::Lower => "lower".into(),
            Jaw::Upper => "upper".into(),
        },
        fdi: implant_arch.fdi,
        deviations,
        model_deviations: outcome.model_deviations,
        ct_registration_mm: ct_error,
        ct_residual_mm: registration.rms_mm,
        calibration_rms_mm: [calibration.rms_before_mm, calibration.rms_after_mm],
    };
    Ok(GuidedTrial { record, outcome })
}

/// One trial with `errors`, seeded by `seed`: a new arch (lower for even trials, upper for
/// odd), its scan, and [`guided_trial`] on them.
pub fn run_trial(
    trial: usize,
    seed: u64,
    errors: &TrialErrors,
    compute: &Compute,
) -> Result<TrialRecord> {
    let jaw = if trial % 2 == 0 {
        Jaw::Lower
    } else {
        Jaw::Upper
    };
    let mut rng = Rng::stream(seed, &[0x6D1DE, trial as u64]);
    let arch = generate(&ArchParams {
        grid_mm: 0.2,
        ..ArchParams::new(jaw, seed.wrapping_add(trial as u64))
    });
    let scan = scanned(&arch, errors.scan_noise_mm, &mut rng);
    let case = draw_case((trial, seed), (&arch, jaw, scan), errors)?;
    Ok(guided_trial((trial, seed), &case, errors, compute, &mut |_| {})?.record)
}

/// `trials` trials with `errors` from `seed`, `progress` told after each.
pub fn run_trials(
    trials: usize,
    seed: u64,
    errors: &TrialErrors,
    compute: &Compute,
    progress: &mut dyn FnMut(&TrialRecord),
) -> Result<Vec<TrialRecord>> {
    (0..trials)
        .map(|i| {
            let r = run_trial(i, seed, errors, compute)?;
            progress(&r);
            Ok(r)
        })
        .collect()
}

/// Each source of [`TrialErrors::sources`] alone over `trials` trials from `seed`.
pub fn run_sources(
    trials: usize,
    seed: u64,
    compute: &Compute,
    progress: &mut dyn FnMut(&str, &TrialRecord),
) -> Result<Vec<SourceRow>> {
    TrialErrors::sources()
        .into_iter()
        .map(|(name, errors)| {
            let records = run_trials(trials, seed, &errors, compute, &mut |r| progress(name, r))?;
            Ok(SourceRow {
                source: name.into(),
                summary: Summary::of(&records),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Trials with every error on, both jaws: the bounds on the means (0.3 mm entry,
    /// 0.35 mm apex, 0.5°) hold on a small sample, and every trial's CT registration is under
    /// 0.1 mm RMS. (The 100-trial figures are `arch3d guide --robot sim --trials 100`'s.)
    #[test]
    fn guided_implants_land_on_their_plans() {
        let compute = Compute::cpu();
        let records = run_trials(6, 11, &TrialErrors::default(), &compute, &mut |r| {
            eprintln!("{r:?}")
        })
        .expect("trials");
        let s = Summary::of(&records);
        eprintln!("{s:?}");
        assert!(
            s.entry_mm.mean <= 0.3 && s.apex_mm.mean <= 0.35 && s.angle_deg.mean <= 0.5,
            "{s:?}"
        );
        assert!(s.ct_registration_mm.max < 0.1, "{s:?}");
    }
}

/// The simulated scan in `folder` (`sim.json` and its fused `arch.stl`: `arch3d demo`,
/// `arch3d scan --plugin sim`) with an implant planned on its arch's simulated CT and guided
/// onto the scan by the simulated robot, as `arch3d demo`'s last step does; `progress` hears
/// the guidance. The viewer's guidance screen and the server's `guide.run` call it.
pub fn guide_on_scan(
    folder: &std::path::Path,
    compute: &Compute,
    progress: &mut dyn FnMut(GuideProgress),
) -> Result<TrialRecord> {
    let record: super::files::SimRecord = arch3d_engine::formats::read(&folder.join("sim.json"))?;
    let arch = generate(&ArchParams {
        grid_mm: record.grid_mm,
        ..ArchParams::new(record.jaw, record.seed)
    });
    let scan = TriangleMesh::load(&folder.join("arch.stl"))?;
    let errors = TrialErrors::default();
    let case = draw_case((0, record.seed), (&arch, record.jaw, scan), &errors)?;
    guided_trial((0, record.seed), &case, &errors, compute, progress).map(|t| t.record)
}
