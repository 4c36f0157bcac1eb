//! `arch3d report trueness`.

use std::path::PathBuf;

use arch3d_engine::{formats, ply, Error, Result};
use clap::{Args, Subcommand};

#[derive(Subcommand, Debug)]
pub(crate) enum ReportCommand {
    /// Signed distances of a cloud or mesh to a reference mesh (ISO 12836-style trueness).
    Trueness(TruenessArgs),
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
    /// Output JSON report.
    #[arg(short, long)]
    output: PathBuf,
}

fn report_trueness(a: TruenessArgs) -> Result<()> {
    use arch3d_engine::mesh::TriangleMesh;
    use arch3d_engine::report::{trueness, TruenessOptions};
    if !(a.coverage_radius > 0.0 && a.coverage_radius.is_finite()) {
        return Err(Error::Usage(format!(
            "--coverage-radius must be positive, found {}",
            a.coverage_radius
        )));
    }
    let reference = TriangleMesh::load(&a.reference)?;
    if reference.triangles.is_empty() {
        return Err(Error::invalid(
            &a.reference,
            "faces",
            "the reference has no triangles",
        ));
    }
    let head = {
        use std::io::Read;
        let mut head = Vec::new();
        std::fs::File::open(&a.input)
            .and_then(|f| f.take(3).read_to_end(&mut head))
            .map_err(|e| Error::io(&a.input, e))?;
        head
    };
    let points: Vec<nalgebra::Point3<f64>> = if head.starts_with(b"ply") {
        let v = ply::read_vertices(&a.input)?;
        let col = |n: &str| {
            v.column(n)
                .ok_or_else(|| Error::invalid(&a.input, format!("property {n}"), "missing"))
        };
        let (x, y, z) = (col("x")?, col("y")?, col("z")?);
        v.rows
            .iter()
            .map(|r| nalgebra::Point3::new(r[x], r[y], r[z]))
            .collect()
    } else {
        TriangleMesh::load(&a.input)?.vertices
    };
    if points.is_empty() {
        return Err(Error::invalid(&a.input, "vertex", "no points"));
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

/// Runs one report.
pub(crate) fn run(command: ReportCommand) -> Result<()> {
    match command {
        ReportCommand::Trueness(a) => report_trueness(a),
    }
}
