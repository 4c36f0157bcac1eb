//! `arch3d guide`: one planned implant guided on a robot (the simulator or a controller on a
//! serial line), or trials of random plans on simulated arches with each error source's share.

use std::path::{Path, PathBuf};

use arch3d_engine::formats::{self, Versioned};
use arch3d_engine::guide::{
    guide, Deviations, GuideProgress, GuideReport, GuideRequest, GuidedImplant, Summary,
    TrialRecord,
};
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::plan::PlanFile;
use arch3d_engine::register::{register_ct_surface, CoarseStart, CtRegistration, LandmarksFile};
use arch3d_engine::robot::{calibrate, ControlOptions, RobotFile};
use arch3d_engine::scan::Cancel;
use arch3d_engine::{Error, Result};
use arch3d_plugins::serial::SerialRobot;
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::guide::{
    measure_tips, nominal_robot, run_sources, run_trials, TrialErrors,
};
use arch3d_plugins::sim::robot::{RobotErrors, SimRobot};
use clap::Args;

use crate::cmd::compute_from;

/// `arch3d guide`.
#[derive(Args, Debug)]
pub(crate) struct GuideArgs {
    /// The plan (`arch3d-plan/1`, CT frame).
    #[arg(long, conflicts_with = "trials")]
    plan: Option<PathBuf>,
    /// The scanned arch (STL or PLY, arch frame).
    #[arg(long, requires = "plan")]
    scan: Option<PathBuf>,
    /// The tooth surface segmented from the CT (STL or PLY, CT frame).
    #[arg(long = "ct-surface", requires = "plan")]
    ct_surface: Option<PathBuf>,
    /// Landmark pairs for the registration's start (`arch3d-landmarks/1`); shape alone without.
    #[arg(long)]
    landmarks: Option<PathBuf>,
    /// Which of the plan's implants.
    #[arg(long, default_value_t = 0)]
    implant: usize,
    /// The robot: `sim` or `serial:PORT` (a tty such as /dev/ttyUSB0).
    #[arg(long, default_value = "sim")]
    robot: String,
    /// The robot's description (`arch3d-robot/1`, calibrated); for `sim`, the one the
    /// simulated robot is drawn about (the simulator's nominal robot without), calibrated
    /// before guiding.
    #[arg(long = "robot-file")]
    robot_file: Option<PathBuf>,
    /// Run this many random reachable plans on simulated arches instead of a plan.
    #[arg(long)]
    trials: Option<usize>,
    /// Seed of the simulator's draws.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// With --trials: also re-run this many trials with each error source alone (0: none).
    #[arg(long = "source-trials", default_value_t = 0)]
    source_trials: usize,
    /// Where to write the report (`arch3d-guide-report/1`).
    #[arg(long)]
    report: PathBuf,
    /// Compute path of the registration.
    #[arg(long)]
    compute: Option<String>,
}

fn print_summary(label: &str, s: &Summary) {
    println!(
        "{label}: entry {:.3} / {:.3} mm, apex {:.3} / {:.3} mm, angle {:.3} / {:.3}°, depth {:.3} / {:.3} mm, CT registration {:.3} / {:.3} mm (mean / worst of {})",
        s.entry_mm.mean,
        s.entry_mm.max,
        s.apex_mm.mean,
        s.apex_mm.max,
        s.angle_deg.mean,
        s.angle_deg.max,
        s.depth_mm.mean,
        s.depth_mm.max,
        s.ct_registration_mm.mean,
        s.ct_registration_mm.max,
        s.trials
    );
}

fn trials(a: &GuideArgs, n: usize) -> Result<()> {
    if a.robot != "sim" {
        return Err(Error::Usage(format!(
            "--trials runs on the simulated robot (--robot sim), not {}",
            a.robot
        )));
    }
    if n == 0 {
        return Err(Error::Usage("--trials must be at least 1".into()));
    }
    let compute = compute_from(a.compute.as_deref())?;
    let started = std::time::Instant::now();
    let records = run_trials(
        n,
        a.seed,
        &TrialErrors::default(),
        &compute,
        &mut |r: &TrialRecord| {
            eprintln!(
                "trial {:3} ({} {}): entry {:.3} mm, apex {:.3} mm, angle {:.3}°",
                r.trial,
                r.jaw,
                r.fdi,
                r.deviations.entry_mm,
                r.deviations.apex_mm,
                r.deviations.angle_deg
            )
        },
    )?;
    let summary = Summary::of(&records);
    print_summary("every error on", &summary);
    let sources = if a.source_trials > 0 {
        let rows = run_sources(a.source_trials, a.seed, &compute, &mut |_, _| {})?;
        for row in &rows {
            print_summary(&row.source, &row.summary);
        }
        rows
    } else {
        Vec::new()
    };
    formats::write(
        &a.report,
        &GuideReport {
            format: GuideReport::FORMAT.into(),
            robot: "sim".into(),
            seed: Some(a.seed),
            summary: Some(summary),
            sources,
            trials: records,
            guided: Vec::new(),
        },
    )?;
    println!(
        "{} in {:.1} s -> {}",
        arch3d_engine::words::count(n, "trial"),
        started.elapsed().as_secs_f64(),
        a.report.display()
    );
    Ok(())
}

/// The CT surface registered onto the scan (from the landmarks when given).
pub(crate) fn registration(
    scan: &TriangleMesh,
    ct: &TriangleMesh,
    landmarks: Option<&Path>,
    compute: Option<&str>,
) -> Result<CtRegistration> {
    let compute = compute_from(compute)?;
    let pairs = landmarks.map(LandmarksFile::load).transpose()?;
    let start = match &pairs {
        Some(file) => CoarseStart::Landmarks(&file.pairs),
        None => CoarseStart::Shape,
    };
    register_ct_surface(&compute, ct, scan, start, (&mut |_| {}, &Cancel::new()))
}

/// The robot `--robot` names.
enum RobotSpec<'a> {
    /// The simulated robot.
    Sim,
    /// A controller on the serial line `port`, modelled by the calibrated `robot_file`.
    Serial {
        port: &'a Path,
        robot_file: &'a Path,
    },
}

fn robot_spec<'a>(robot: &'a str, robot_file: Option<&'a Path>) -> Result<RobotSpec<'a>> {
    match (robot, robot.strip_prefix("serial:"), robot_file) {
        ("sim", _, _) => Ok(RobotSpec::Sim),
        (_, Some(port), Some(robot_file)) if !port.is_empty() => Ok(RobotSpec::Serial {
            port: Path::new(port),
            robot_file,
        }),
        (_, Some(_), None) => Err(Error::Usage(
            "--robot serial:PORT needs --robot-file (the calibrated robot)".into(),
        )),
        _ => Err(Error::Usage(format!("--robot {robot}: sim or serial:PORT"))),
    }
}

fn guide_plan(a: &GuideArgs, plan_path: &Path) -> Result<()> {
    // Everything the command line says is checked before the slow steps.
    let spec = robot_spec(&a.robot, a.robot_file.as_deref())?;
    let serial_model = match spec {
        RobotSpec::Serial { robot_file, .. } => Some(RobotFile::load_robot(robot_file)?),
        RobotSpec::Sim => None,
    };
    let plan = PlanFile::load(plan_path)?;
    let (Some(scan_path), Some(ct_path)) = (&a.scan, &a.ct_surface) else {
        return Err(Error::Usage(
            "guide --plan needs --scan and --ct-surface (the plan is in the CT's frame)".into(),
        ));
    };
    let scan = TriangleMesh::load(scan_path)?;
    let ct = TriangleMesh::load(ct_path)?;
    let reg = registration(&scan, &ct, a.landmarks.as_deref(), a.compute.as_deref())?;
    println!(
        "CT surface registered onto the scan: residual {:.3} mm RMS over {:.0} % of its vertices",
        reg.rms_mm,
        100.0 * reg.overlap
    );
    let mut show = |p: GuideProgress| {
        if let GuideProgress::Moving { joints } = p {
            eprintln!(
                "moving to stage {:.2}, {:.2} mm, crank {:.3}°, roll {:.3}°",
                joints.stage_mm[0],
                joints.stage_mm[1],
                joints.crank_rad.to_degrees(),
                joints.roll_rad.to_degrees()
            );
        }
    };
    let (outcome, truth) = if let (RobotSpec::Serial { port, .. }, Some(model)) =
        (spec, serial_model)
    {
        let mut device = SerialRobot::connect(port)?;
        let request = GuideRequest {
            plan: &plan,
            implant: a.implant,
            t_arch_ct: reg.t_arch_ct,
            robot: model,
            control: ControlOptions::default(),
        };
        (guide(&mut device, &request, &mut show)?, None)
    } else {
        let jaw = match plan.jaw {
            arch3d_engine::plan::Jaw::Lower => Jaw::Lower,
            arch3d_engine::plan::Jaw::Upper => Jaw::Upper,
        };
        let nominal = match &a.robot_file {
            Some(p) => RobotFile::load_robot(p)?,
            None => nominal_robot(jaw)?,
        };
        let mut sim = SimRobot::new(&nominal, RobotErrors::default(), a.seed);
        let tips = measure_tips(&mut sim, &nominal, TrialErrors::default().tip_noise_mm)?;
        let calibration = calibrate(&nominal, &tips)?;
        println!(
            "simulated robot calibrated: tips {:.3} mm RMS before, {:.4} mm after",
            calibration.rms_before_mm, calibration.rms_after_mm
        );
        let request = GuideRequest {
            plan: &plan,
            implant: a.implant,
            t_arch_ct: reg.t_arch_ct,
            robot: calibration.robot,
            control: ControlOptions::default(),
        };
        let outcome = guide(&mut sim, &request, &mut show)?;
        let implant = &plan.implants[a.implant];
        let (entry, apex) = sim
            .true_implant(implant.length_mm)
            .ok_or_else(|| Error::Internal("the simulated linkage does not close".into()))?;
        let truth = Deviations::between((&outcome.entry_arch, &outcome.apex_arch), (&entry, &apex));
        (outcome, Some(truth))
    };
    let implant = &plan.implants[a.implant];
    let d = &outcome.model_deviations;
    println!(
        "implant {} (site {}): drilled to slide {:.3} mm; as the robot reads it: entry {:.3} mm, apex {:.3} mm, angle {:.3}°",
        a.implant, implant.fdi, outcome.slide_mm, d.entry_mm, d.apex_mm, d.angle_deg
    );
    if let Some(t) = &truth {
        println!(
            "against the simulator's truth: entry {:.3} mm, apex {:.3} mm, angle {:.3}°, depth {:+.3} mm",
            t.entry_mm, t.apex_mm, t.angle_deg, t.depth_mm
        );
    }
    let j = outcome.joints;
    let guided = GuidedImplant {
        implant: a.implant,
        fdi: implant.fdi,
        entry_arch_mm: outcome.entry_arch.coords.into(),
        apex_arch_mm: outcome.apex_arch.coords.into(),
        joints: [
            j.stage_mm[0],
            j.stage_mm[1],
            j.crank_rad.to_degrees(),
            j.roll_rad.to_degrees(),
        ],
        slide_mm: outcome.slide_mm,
        model_deviations: outcome.model_deviations,
        truth_deviations: truth,
        ct_residual_mm: reg.rms_mm,
        log: outcome.log,
    };
    formats::write(
        &a.report,
        &GuideReport {
            format: GuideReport::FORMAT.into(),
            robot: a.robot.clone(),
            seed: None,
            summary: None,
            sources: Vec::new(),
            trials: Vec::new(),
            guided: vec![guided],
        },
    )?;
    println!("-> {}", a.report.display());
    Ok(())
}

/// `arch3d guide`.
pub(crate) fn guide_command(a: GuideArgs) -> Result<()> {
    match (a.trials, &a.plan) {
        (Some(n), _) => trials(&a, n),
        (None, Some(plan)) => guide_plan(&a, &plan.clone()),
        (None, None) => Err(Error::Usage(
            "guide needs --plan PLAN --scan MESH --ct-surface MESH, or --trials N".into(),
        )),
    }
}
