//! `arch3d robot`: the implant robot's description and calibration.

use std::path::PathBuf;

use arch3d_engine::formats;
use arch3d_engine::robot::{calibrate, Joints, RobotFile, TipObservationsFile};
use arch3d_engine::{Error, Result};
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::guide::nominal_robot;
use clap::{Args, Subcommand};

#[derive(Subcommand, Debug)]
pub(crate) enum RobotCommand {
    /// Write the simulator's nominal robot (`arch3d-robot/1`), seated for a jaw: a starting
    /// description to edit for a real build.
    Nominal(NominalArgs),
    /// The reachable workspace: about the point the mid-range axis reaches at a slide
    /// position, the largest tilt of the drill the joints reach towards each azimuth.
    Workspace(WorkspaceArgs),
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
pub(crate) struct WorkspaceArgs {
    /// The robot's description.
    robot: PathBuf,
    /// The slide position along the mid-range axis that gives the entry point (mm).
    #[arg(long = "slide-mm", default_value_t = 60.0)]
    slide_mm: f64,
    /// Azimuths sampled.
    #[arg(long, default_value_t = 24)]
    azimuths: usize,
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
        RobotCommand::Workspace(a) => {
            let robot = RobotFile::load_robot(&a.robot)?;
            let l = &robot.limits;
            let mid = Joints {
                stage_mm: [0.0, 0.0],
                crank_rad: 0.5 * (l.crank_rad[0] + l.crank_rad[1]),
                roll_rad: 0.5 * (l.roll_rad[0] + l.roll_rad[1]),
            };
            let axis = robot
                .forward(&mid)
                .map_err(|e| Error::invalid(&a.robot, "limits", format!("mid-range: {e}")))?;
            let entry = axis.point + axis.direction.into_inner() * a.slide_mm;
            let w = robot.workspace(&entry, &axis.direction, a.azimuths);
            for (azimuth, tilt) in &w.tilt_by_azimuth {
                println!(
                    "azimuth {:6.1}°: tilts up to {:5.2}°",
                    azimuth.to_degrees(),
                    tilt.to_degrees()
                );
            }
            println!(
                "about ({:.2}, {:.2}, {:.2}) mm, every axis within {:.2}° of the mid-range one is reachable; the stage carries entries over [{:.1}, {:.1}] × [{:.1}, {:.1}] mm",
                entry.x,
                entry.y,
                entry.z,
                w.cone_rad.to_degrees(),
                l.stage_mm[0][0] + entry.x,
                l.stage_mm[0][1] + entry.x,
                l.stage_mm[1][0] + entry.y,
                l.stage_mm[1][1] + entry.y
            );
            Ok(())
        }
        RobotCommand::Calibrate(a) => {
            let nominal = RobotFile::load_robot(&a.robot)?;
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
