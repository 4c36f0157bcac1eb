//! `arch3d plan check`: an implant plan read, checked field by field and against its safety
//! margins (CT frame).

use std::path::PathBuf;

use arch3d_engine::plan::{check, PlanFile};
use arch3d_engine::{Error, Result};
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
            Ok(())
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
