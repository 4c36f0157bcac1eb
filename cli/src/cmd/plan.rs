//! `arch3d plan check`: an implant plan read, checked field by field and against its safety
//! margins (CT frame), and with `--scan` against the scanned arch and the robot's reach.

use std::path::PathBuf;

use arch3d_engine::guide::REACH_TOLERANCE_MM;
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::plan::{check, Jaw, PlanFile};
use arch3d_engine::report::trueness::Reference;
use arch3d_engine::robot::{optimise_pose, RobotFile};
use arch3d_engine::{Error, Result};
use arch3d_plugins::sim::arch::Jaw as SimJaw;
use arch3d_plugins::sim::guide::nominal_robot;
use clap::{Args, Subcommand};

#[derive(Subcommand, Debug)]
pub(crate) enum PlanCommand {
    /// Check a plan (`arch3d-plan/1`): every implant's clearance to the mandibular canal and
    /// to the neighbouring roots against the plan's margins; refused when one is broken.
    Check(CheckArgs),
}

#[derive(Args, Debug)]
pub(crate) struct CheckArgs {
    /// The plan.
    plan: PathBuf,
    /// The scanned arch (STL or PLY): also check each implant against it — the entry near
    /// the scanned surface and the planned axis within the robot's reach.
    #[arg(long)]
    scan: Option<PathBuf>,
    /// The CT's tooth surface (STL or PLY, CT frame), registered onto --scan to carry the plan
    /// into the scan's frame; without it the plan is taken to be in the scan's frame already.
    #[arg(long = "ct-surface", requires = "scan")]
    ct_surface: Option<PathBuf>,
    /// Landmark pairs for the registration (`arch3d-landmarks/1`); shape alone without.
    #[arg(long, requires = "ct_surface")]
    landmarks: Option<PathBuf>,
    /// The robot (`arch3d-robot/1`; the simulator's nominal robot for the plan's jaw without).
    #[arg(long = "robot-file", requires = "scan")]
    robot_file: Option<PathBuf>,
    /// Compute path of the registration.
    #[arg(long)]
    compute: Option<String>,
}

/// An entry farther than this from the scanned surface (mm) means the plan and the scan do
/// not belong together: the bone's crest lies under 1–4 mm of gingiva, and a planned entry
/// under a crown still standing lies up to half the crown's width from its side.
const MAX_ENTRY_TO_SCAN_MM: f64 = 8.0;

/// Checks every implant of `plan` against the scan: its entry's distance to the scanned
/// surface and whether the robot reaches its axis. The first failure is the error.
fn check_against_scan(a: &CheckArgs, plan: &PlanFile, scan_path: &std::path::Path) -> Result<()> {
    let scan = TriangleMesh::load(scan_path)?;
    let t_arch_ct = match &a.ct_surface {
        Some(ct_path) => {
            let ct = TriangleMesh::load(ct_path)?;
            let reg = super::guide::registration(
                &scan,
                &ct,
                a.landmarks.as_deref(),
                a.compute.as_deref(),
            )?;
            println!(
                "{} registered onto {}: residual {:.3} mm RMS over {:.0} % of its vertices",
                ct_path.display(),
                scan_path.display(),
                reg.rms_mm,
                100.0 * reg.overlap
            );
            reg.t_arch_ct
        }
        None => nalgebra::Isometry3::identity(),
    };
    let robot = match &a.robot_file {
        Some(p) => RobotFile::load_robot(p)?,
        None => nominal_robot(match plan.jaw {
            Jaw::Lower => SimJaw::Lower,
            Jaw::Upper => SimJaw::Upper,
        })?,
    };
    let surface = Reference::new(&scan);
    for (i, im) in plan.implants.iter().enumerate() {
        let (entry, apex) = (t_arch_ct * im.entry(), t_arch_ct * im.apex());
        let gap = surface
            .closest(&entry)
            .map_or(f64::INFINITY, |(d, _, _)| d.abs());
        if gap > MAX_ENTRY_TO_SCAN_MM {
            return Err(Error::invalid(
                &a.plan,
                format!("implants[{i}].entry_mm"),
                format!(
                    "{gap:.1} mm from the scanned surface (at most {MAX_ENTRY_TO_SCAN_MM} mm): the plan and the scan do not belong together, or the registration failed"
                ),
            ));
        }
        let pose = optimise_pose(&robot, &entry, &apex)?;
        let reach = pose.entry_deviation_mm.max(pose.apex_deviation_mm);
        println!(
            "implant {i} (site {}): entry {gap:.2} mm under the scanned surface; the robot's nearest axis misses the entry by {:.3} mm, the apex by {:.3} mm, the angle by {:.3}°",
            im.fdi,
            pose.entry_deviation_mm,
            pose.apex_deviation_mm,
            pose.angle_deviation_rad.to_degrees()
        );
        if reach > REACH_TOLERANCE_MM {
            return Err(Error::invalid(
                &a.plan,
                format!("implants[{i}]"),
                format!(
                    "out of the robot's reach: its nearest axis misses the entry by {:.2} mm and the apex by {:.2} mm (at most {REACH_TOLERANCE_MM} mm)",
                    pose.entry_deviation_mm, pose.apex_deviation_mm
                ),
            ));
        }
    }
    Ok(())
}

fn plan_check(a: CheckArgs) -> Result<()> {
    let plan = PlanFile::load(&a.plan)?;
    let (clearances, violations) = check(&plan);
    for c in &clearances {
        let im = &plan.implants[c.implant];
        println!(
            "implant {} (site {}): {:.2} mm to the {} (margin {:.2} mm){}",
            c.implant,
            im.fdi,
            c.clearance_mm,
            c.structure,
            c.margin_mm,
            if c.clearance_mm < c.margin_mm {
                ": too near"
            } else {
                ""
            }
        );
    }
    match violations.first() {
        None => {
            println!("{}: every margin kept", a.plan.display());
            match &a.scan {
                Some(scan) => check_against_scan(&a, &plan, scan),
                None => Ok(()),
            }
        }
        Some(v) => Err(Error::invalid(
            &a.plan,
            format!("implants[{}]", v.implant),
            format!(
                "{:.2} mm from the {}, within its {:.2} mm margin ({} margin{} broken in all)",
                v.clearance_mm,
                v.structure,
                v.margin_mm,
                violations.len(),
                if violations.len() == 1 { "" } else { "s" }
            ),
        )),
    }
}

/// Runs one plan command.
pub(crate) fn run(command: PlanCommand) -> Result<()> {
    match command {
        PlanCommand::Check(a) => plan_check(a),
    }
}
