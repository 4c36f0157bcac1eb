//! `arch3d report trueness` and `arch3d report drift`.

use std::path::{Path, PathBuf};

use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::{formats, ply, Error, Result};
use clap::{Args, Subcommand};
use nalgebra::Point3;

#[derive(Subcommand, Debug)]
pub(crate) enum ReportCommand {
    /// Signed distances of a cloud or mesh to a reference mesh (ISO 12836-style trueness).
    Trueness(TruenessArgs),
    /// Cross-arch drift: a best fit on one side's premolars and first molar, the deviation at
    /// the other side's first molar (both sides in turn).
    Drift(DriftArgs),
}

#[derive(Args, Debug)]
pub(crate) struct TruenessArgs {
    /// The reconstruction: a PLY cloud, or an STL/PLY mesh (its vertices are compared).
    input: PathBuf,
    /// The reference mesh (STL or binary PLY with faces), same frame and unit.
    #[arg(long)]
    reference: PathBuf,
    /// Align the input to the reference first (point-to-plane ICP).
    #[arg(long)]
    best_fit: bool,
    /// A reference point counts as covered within this distance, mm.
    #[arg(long, default_value_t = 0.1)]
    coverage_radius: f64,
    /// Leave out the points whose nearest reference point lies within this distance of the
    /// reference's open edge, mm (scan against scan: where one reached farther than the other).
    #[arg(long)]
    exclude_boundary: Option<f64>,
    /// Output JSON report.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args, Debug)]
pub(crate) struct DriftArgs {
    /// The reconstruction: a PLY cloud, or an STL/PLY mesh (its vertices are compared).
    input: PathBuf,
    /// The reference mesh (STL or binary PLY with faces), same frame and unit.
    #[arg(long)]
    reference: PathBuf,
    /// The teeth (`arch3d-teeth/1`, as the simulator writes to truth/teeth.json).
    #[arg(long)]
    teeth: PathBuf,
    /// Output JSON report (`arch3d-drift-report/1`).
    #[arg(short, long)]
    output: PathBuf,
}

/// The points of a PLY cloud, or the vertices of an STL or PLY mesh; an error for none.
fn load_points(path: &Path) -> Result<Vec<Point3<f64>>> {
    let head = {
        use std::io::Read;
        let mut head = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(3).read_to_end(&mut head))
            .map_err(|e| Error::io(path, e))?;
        head
    };
    let points: Vec<Point3<f64>> = if head.starts_with(b"ply") {
        let v = ply::read_vertices(path)?;
        let col = |n: &str| {
            v.column(n)
                .ok_or_else(|| Error::invalid(path, format!("property {n}"), "missing"))
        };
        let (x, y, z) = (col("x")?, col("y")?, col("z")?);
        v.rows
            .iter()
            .map(|r| Point3::new(r[x], r[y], r[z]))
            .collect()
    } else {
        TriangleMesh::load(path)?.vertices
    };
    if points.is_empty() {
        return Err(Error::invalid(path, "vertex", "no points"));
    }
    Ok(points)
}

/// The reference mesh at `path`, which must have faces.
fn load_reference(path: &Path) -> Result<TriangleMesh> {
    let reference = TriangleMesh::load(path)?;
    if reference.triangles.is_empty() {
        return Err(Error::invalid(
            path,
            "faces",
            "the reference has no triangles",
        ));
    }
    Ok(reference)
}

fn report_trueness(a: TruenessArgs) -> Result<()> {
    use arch3d_engine::report::{trueness, TruenessOptions};
    if !(a.coverage_radius > 0.0 && a.coverage_radius.is_finite()) {
        return Err(Error::Usage(format!(
            "--coverage-radius must be positive, found {}",
            a.coverage_radius
        )));
    }
    let reference = load_reference(&a.reference)?;
    let mut points = load_points(&a.input)?;
    if let Some(margin) = a.exclude_boundary {
        if !(margin >= 0.0 && margin.is_finite()) {
            return Err(Error::Usage(format!(
                "--exclude-boundary must be a distance in mm, found {margin}"
            )));
        }
        let (kept, left_out) =
            arch3d_engine::report::away_from_boundary(&points, &reference, margin);
        println!(
            "{left_out} of {} points left out: their nearest reference point lies within {margin} mm of its boundary",
            points.len()
        );
        if kept.is_empty() {
            return Err(Error::invalid(
                &a.input,
                "vertex",
                "no point away from the reference's boundary",
            ));
        }
        points = kept;
    }
    let options = TruenessOptions {
        best_fit: a.best_fit,
        coverage_radius_mm: a.coverage_radius,
        ..Default::default()
    };
    let rep = trueness(&points, &reference, &options);
    formats::write(&a.output, &rep.to_file())?;
    println!("{}", rep.summary());
    if a.best_fit {
        if let Some(why) = rep.doubtful_fit(&reference) {
            eprintln!("arch3d: warning: {why}");
        }
    }
    Ok(())
}

fn report_drift(a: DriftArgs) -> Result<()> {
    use arch3d_engine::report::{cross_arch_drift, drift_file, ToothRegion};
    use arch3d_plugins::sim::files::TeethFile;
    let reference = load_reference(&a.reference)?;
    let teeth: TeethFile = formats::read(&a.teeth)?;
    let regions: Vec<ToothRegion> = teeth
        .teeth
        .iter()
        .map(|t| ToothRegion {
            fdi: t.fdi,
            centre_mm: t.centre_mm,
            // The crown's larger width: the crown and the gum at its neck.
            radius_mm: 0.5 * t.size_mm[0].max(t.size_mm[1]),
        })
        .collect();
    let points = load_points(&a.input)?;
    let sides = cross_arch_drift(&points, &reference, &regions).map_err(|e| match e {
        Error::Usage(m) => Error::invalid(&a.teeth, "teeth", m),
        e => e,
    })?;
    for s in &sides {
        println!(
            "fitted on {:?} ({} points, RMS {:.1} µm): at tooth {} RMS {:.1} µm, mean {:+.1} µm, p95 {:.1} µm",
            s.fit_teeth,
            s.fit.points,
            1e3 * s.fit.rms_mm,
            s.at_tooth,
            1e3 * s.at.rms_mm,
            1e3 * s.at.mean_signed_mm,
            1e3 * s.at.abs_percentiles_mm[2]
        );
    }
    formats::write(&a.output, &drift_file(&sides))
}

/// Runs one report.
pub(crate) fn run(command: ReportCommand) -> Result<()> {
    match command {
        ReportCommand::Trueness(a) => report_trueness(a),
        ReportCommand::Drift(a) => report_drift(a),
    }
}
