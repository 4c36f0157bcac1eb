//! `arch3d sim guide-case`, `sim robot-tips` and `sim robot-firmware`: what the guidance needs
//! from the simulator — a scanned arch with its CT surface, a plan and landmarks; the drill tips
//! a calibration measures; and a robot controller on a pseudo-terminal for the serial driver.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use arch3d_engine::formats::{self, Versioned};
use arch3d_engine::register::LandmarksFile;
use arch3d_engine::robot::{Robot, RobotFile, TipObservationsFile};
use arch3d_engine::{Error, Result};
use arch3d_plugins::serial::{pty_pair, Firmware, FirmwareConfig};
use arch3d_plugins::sim::arch::{generate, ArchParams, Jaw};
use arch3d_plugins::sim::guide::{draw_case, measure_tips, nominal_robot, scanned, TrialErrors};
use arch3d_plugins::sim::rng::Rng;
use arch3d_plugins::sim::robot::{RobotErrors, SimRobot};
use clap::Args;

use crate::cmd::prepare_output_dir;

/// `arch3d sim guide-case`.
#[derive(Args, Debug)]
pub(crate) struct GuideCaseArgs {
    /// `lower` or `upper`.
    #[arg(long, default_value = "lower")]
    jaw: Jaw,
    /// Seed of the arch, the CT, the plan and the landmarks.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory: scan.stl, ct.stl, plan.json, landmarks.json.
    #[arg(short, long)]
    output: PathBuf,
    /// Write into a non-empty directory.
    #[arg(long)]
    force: bool,
}

/// Which simulated robot: drawn about a description, for a jaw, with a seed.
#[derive(Args, Debug)]
pub(crate) struct SimRobotArgs {
    /// The robot description the simulated robot is drawn about (the simulator's nominal
    /// robot for --jaw without).
    #[arg(long = "robot-file")]
    robot_file: Option<PathBuf>,
    /// `lower` or `upper`.
    #[arg(long, default_value = "lower")]
    jaw: Jaw,
    /// Seed of the simulated robot's errors (the same seed gives the same robot in
    /// `sim robot-tips`, `sim robot-firmware` and `guide --robot sim`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

impl SimRobotArgs {
    /// The description and the simulated robot drawn about it.
    fn robot(&self) -> Result<(Robot, SimRobot)> {
        let nominal = match &self.robot_file {
            Some(p) => RobotFile::load_robot(p)?,
            None => nominal_robot(self.jaw)?,
        };
        let sim = SimRobot::new(&nominal, RobotErrors::default(), self.seed);
        Ok((nominal, sim))
    }
}

/// `arch3d sim robot-tips`.
#[derive(Args, Debug)]
pub(crate) struct RobotTipsArgs {
    #[command(flatten)]
    robot: SimRobotArgs,
    /// Where to write the tips (`arch3d-tip-observations/1`).
    #[arg(short, long)]
    output: PathBuf,
}

/// `arch3d sim robot-firmware`.
#[derive(Args, Debug)]
pub(crate) struct RobotFirmwareArgs {
    #[command(flatten)]
    robot: SimRobotArgs,
    /// A file to write the serial line's path into once it is open.
    #[arg(long)]
    link: PathBuf,
    /// Serve for at most this long (s).
    #[arg(long, default_value_t = 600.0)]
    seconds: f64,
}

pub(crate) fn guide_case(a: GuideCaseArgs) -> Result<()> {
    prepare_output_dir(&a.output, a.force)?;
    let errors = TrialErrors::default();
    let arch = generate(&ArchParams {
        grid_mm: 0.2,
        ..ArchParams::new(a.jaw, a.seed)
    });
    let mut rng = Rng::stream(a.seed, &[0x5CA2]);
    let scan = scanned(&arch, errors.scan_noise_mm, &mut rng);
    let case = draw_case((0, a.seed), (&arch, a.jaw, scan), &errors)?;
    case.scan.write_stl(&a.output.join("scan.stl"))?;
    case.ct.mesh.write_stl(&a.output.join("ct.stl"))?;
    formats::write(&a.output.join("plan.json"), &case.plan)?;
    formats::write(
        &a.output.join("landmarks.json"),
        &LandmarksFile {
            format: LandmarksFile::FORMAT.into(),
            pairs: case.landmarks.clone(),
        },
    )?;
    let im = &case.implant_arch;
    println!(
        "{:?} arch {}: implant at site {} ({:.1} × {:.1} mm), CT surface {} triangles, {} landmarks -> {}",
        a.jaw,
        a.seed,
        im.fdi,
        im.diameter_mm,
        im.length_mm,
        case.ct.mesh.triangles.len(),
        case.landmarks.len(),
        a.output.display()
    );
    Ok(())
}

pub(crate) fn robot_tips(a: RobotTipsArgs) -> Result<()> {
    let (nominal, mut sim) = a.robot.robot()?;
    let observations = measure_tips(&mut sim, &nominal, TrialErrors::default().tip_noise_mm)?;
    let n = observations.len();
    formats::write(
        &a.output,
        &TipObservationsFile {
            format: TipObservationsFile::FORMAT.into(),
            observations,
        },
    )?;
    println!("{n} drill tips measured -> {}", a.output.display());
    Ok(())
}

pub(crate) fn robot_firmware(a: RobotFirmwareArgs) -> Result<()> {
    if !(a.seconds > 0.0 && a.seconds.is_finite()) {
        return Err(Error::Usage(format!(
            "--seconds {}: a positive time",
            a.seconds
        )));
    }
    let (nominal, sim) = a.robot.robot()?;
    let (master, slave) = pty_pair()?;
    let drive = nominal.drive;
    // The firmware's own limits: the rods' full lever, the stage's travel and 1 mm beyond.
    let config = FirmwareConfig {
        rod_limit_steps: (drive.lever_mm.max(drive.spacing_mm) / drive.mm_per_step) as i64,
        stage_limit_steps: [0, 1].map(|k| {
            let [lo, hi] = nominal.limits.stage_mm[k];
            ((lo.abs().max(hi.abs()) + 1.0) / drive.stage_mm_per_step[k]) as i64
        }),
        watchdog: Duration::from_millis(500),
        silent_after: None,
    };
    let mut firmware = Firmware::new(master, sim, config);
    let stop = Arc::new(AtomicBool::new(false));
    let timer = stop.clone();
    let seconds = a.seconds;
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs_f64(seconds));
        timer.store(true, Ordering::Relaxed);
    });
    // Written whole or not at all: a host that sees the file reads the full path.
    let written = format!("{}\n", slave.display());
    arch3d_engine::fsutil::write_atomic(&a.link, |w| w.write_all(written.as_bytes()))?;
    eprintln!(
        "simulated robot controller on {} for {seconds} s",
        slave.display()
    );
    firmware.serve(&stop)
}
