//! `arch3d register` (one pair) and `arch3d register-views` (every view together).

use std::path::PathBuf;

use arch3d_engine::register::{self, GraphOptions, GraphProgress, IcpOptions, Metric, Units};
use arch3d_engine::scan::Cancel;
use arch3d_engine::{formats, Error, Result};
use clap::{Args, ValueEnum};

use crate::cmd::compute_from;

/// Lengths of the input clouds' coordinates.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum UnitsArg {
    /// Metres.
    M,
    /// Millimetres.
    Mm,
}

impl From<UnitsArg> for Units {
    fn from(u: UnitsArg) -> Self {
        match u {
            UnitsArg::M => Units::Metres,
            UnitsArg::Mm => Units::Millimetres,
        }
    }
}

/// What ICP minimises.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum MetricArg {
    /// Distance along the target's normals.
    PointToPlane,
    /// Euclidean distance (Besl–McKay).
    PointToPoint,
}

/// ICP's settings on the command line.
#[derive(Args, Debug)]
pub(crate) struct IcpArgs {
    /// Correspondence radii in mm, coarse to fine.
    #[arg(long, value_delimiter = ',', default_value = "10,3,1")]
    schedule: Vec<f64>,
    /// What ICP minimises.
    #[arg(long, value_enum, default_value = "point-to-plane")]
    metric: MetricArg,
    /// Lengths of the input clouds (the output is in mm).
    #[arg(long, value_enum, default_value = "mm")]
    units: UnitsArg,
    /// Compute path.
    #[arg(long)]
    compute: Option<String>,
}

impl IcpArgs {
    fn options(&self) -> Result<IcpOptions> {
        if self.schedule.is_empty() || self.schedule.iter().any(|r| !(*r > 0.0 && r.is_finite())) {
            return Err(Error::Usage(format!(
                "--schedule: each radius must be a positive number of mm, found {:?}",
                self.schedule
            )));
        }
        Ok(IcpOptions {
            metric: match self.metric {
                MetricArg::PointToPlane => Metric::PointToPlane,
                MetricArg::PointToPoint => Metric::PointToPoint,
            },
            schedule_mm: self.schedule.clone(),
            ..IcpOptions::default()
        })
    }
}

/// `arch3d register`.
#[derive(Args, Debug)]
pub(crate) struct RegisterArgs {
    /// The cloud to move (PLY).
    source: PathBuf,
    /// The cloud to move it onto (PLY; its normals are used when it has them).
    target: PathBuf,
    /// Start from this pose (arch3d-pose/1) instead of the identity.
    #[arg(long)]
    init: Option<PathBuf>,
    #[command(flatten)]
    icp: IcpArgs,
    /// Output pose (arch3d-pose/1, T_target_source in mm).
    #[arg(short, long)]
    output: PathBuf,
}

/// `arch3d register-views`.
#[derive(Args, Debug)]
pub(crate) struct RegisterViewsArgs {
    /// The views' clouds (PLY); the first is the anchor.
    #[arg(required = true, num_args = 2..)]
    views: Vec<PathBuf>,
    /// Start from these poses (arch3d-view-poses/1) instead of the identity for each.
    #[arg(long)]
    poses: Option<PathBuf>,
    #[command(flatten)]
    icp: IcpArgs,
    /// Output poses (arch3d-view-poses/1, T_anchor_view in mm).
    #[arg(short, long)]
    output: PathBuf,
}

/// Registers one pair.
pub(crate) fn register(a: RegisterArgs) -> Result<()> {
    arch3d_engine::fsutil::check_writable([a.output.as_path()])?;
    let compute = compute_from(a.icp.compute.as_deref())?;
    let file = register::register_clouds(
        &compute,
        (&a.source, &a.target),
        a.init.as_deref(),
        a.icp.units.into(),
        &a.icp.options()?,
        (&mut |_| {}, &Cancel::new()),
    )?;
    formats::write(&a.output, &file)?;
    let t = file.t_target_source.translation;
    println!(
        "{} onto {}: RMS {:.4} mm over {:.1} % of the source, {} steps; translation ({:.3}, {:.3}, {:.3}) mm -> {}",
        a.source.display(),
        a.target.display(),
        file.rms_mm,
        100.0 * file.overlap,
        file.iterations,
        t[0],
        t[1],
        t[2],
        a.output.display()
    );
    Ok(())
}

/// Registers every view together.
pub(crate) fn register_views(a: RegisterViewsArgs) -> Result<()> {
    arch3d_engine::fsutil::check_writable([a.output.as_path()])?;
    let compute = compute_from(a.icp.compute.as_deref())?;
    let options = GraphOptions {
        icp: a.icp.options()?,
        ..GraphOptions::default()
    };
    let bar = indicatif::ProgressBar::new(0);
    let file = register::register_view_files(
        &compute,
        &a.views,
        a.poses.as_deref(),
        a.icp.units.into(),
        &options,
        (
            &mut |p| match p {
                GraphProgress::Pairs { done, of } => {
                    bar.set_length(of as u64);
                    bar.set_position(done as u64);
                }
                GraphProgress::Refining => bar.set_message("refining every pose together"),
            },
            &Cancel::new(),
        ),
    )?;
    bar.finish_and_clear();
    for p in &file.pairs {
        if let Some(why) = &p.rejected {
            println!(
                "pair {} -> {} left out: {why}",
                a.views[p.source].display(),
                a.views[p.target].display()
            );
        }
    }
    formats::write(&a.output, &file)?;
    println!(
        "{} registered over {} of {} pairs, RMS {:.4} mm -> {}",
        arch3d_engine::words::count(file.views.len(), "view"),
        file.pairs.iter().filter(|p| p.rejected.is_none()).count(),
        file.pairs.len(),
        file.rms_mm,
        a.output.display()
    );
    Ok(())
}
