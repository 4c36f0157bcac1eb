//! `arch3d robot`: the implant robot's description and calibration.

use std::path::PathBuf;

use arch3d_engine::formats;
use arch3d_engine::robot::{calibrate, RobotFile, TipObservationsFile};
use arch3d_engine::Result;
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::guide::nominal_robot;
use clap::{Args, Subcommand};

#[derive(Subcommand, Debug)]
pub(crate) enum RobotCommand {
    /// Write the simulator's nominal robot (`arch3d-robot/1`), seated for a jaw: a starting
    /// description to edit for a real build.
    Nominal(NominalArgs),
    /// Identify the robot's bars, tool, seat and crank encoder zero from drill tips the
    /// scanner measured (`arch3d-tip-observations/1`); writes the calibrated description.
    Calibrate(CalibrateArgs),
}

#[derive(Args, Debug)]
pub(crate) struct NominalArgs {
    /// `lower` or `upper`.
    #[arg(long, default_value = "lower")]
    jaw: Jaw,
    /// Where to write it.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args, Debug)]
pub(crate) struct CalibrateArgs {
    /// The robot's description to start from.
    robot: PathBuf,
    /// The measured tips.
    tips: PathBuf,
    /// Where to write the calibrated description.
    #[arg(short, long)]
    output: PathBuf,
}

pub(crate) fn run(c: RobotCommand) -> Result<()> {
    match c {
        RobotCommand::Nominal(a) => {
            let robot = nominal_robot(a.jaw)?;
            formats::write(&a.output, &RobotFile::of(&robot))?;
            println!(
                "nominal robot for the {:?} arch -> {}",
                a.jaw,
                a.output.display()
            );
            Ok(())
        }
        RobotCommand::Calibrate(a) => {
            let nominal = RobotFile::load(&a.robot)?.robot(&a.robot)?;
            let tips: TipObservationsFile = formats::read(&a.tips)?;
            let cal = calibrate(&nominal, &tips.observations)?;
            for p in &cal.parameters {
                println!(
                    "{:24} {:12.5} -> {:12.5} ± {:.5}",
                    p.name, p.nominal, p.value, p.std_dev
                );
            }
            println!(
                "{} tips: {:.4} mm RMS before, {:.4} mm RMS after (worst {:.4} mm)",
                tips.observations.len(),
                cal.rms_before_mm,
                cal.rms_after_mm,
                cal.max_after_mm
            );
            formats::write(&a.output, &RobotFile::of(&cal.robot))?;
            println!("-> {}", a.output.display());
            Ok(())
        }
    }
}
