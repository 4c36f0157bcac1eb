//! `arch3d reconstruct` and `arch3d rig import`.

use std::path::PathBuf;
use std::time::Instant;

use arch3d_engine::opencv::{self, FileStorage, SizeOverrides};
use arch3d_engine::reconstruct::{self, CaptureCloud, CaptureStep, Reconstructor};
use arch3d_engine::scan::Cancel;
use arch3d_engine::{formats, fsutil, ply, Error, Result};
use clap::{Args, Subcommand};

use super::{compute_from, parse_size, threads};

#[derive(Args, Debug)]
pub(crate) struct ReconstructArgs {
    /// The capture manifest (arch3d-capture/1).
    capture: PathBuf,
    /// The rig: arch3d-rig/1 JSON or an OpenCV FileStorage calibration.
    #[arg(long)]
    rig: PathBuf,
    /// Projector size WIDTHxHEIGHT for an OpenCV calibration that does not store it
    /// (default: the capture's projector size).
    #[arg(long, value_parser = parse_size)]
    projector_size: Option<(u32, u32)>,
    /// Compute path: auto, gpu or cpu (default: $ARCH3D_COMPUTE, else auto).
    #[arg(long)]
    compute: Option<String>,
    /// Output cloud (binary PLY).
    #[arg(short, long)]
    output: PathBuf,
    /// Optional JSON report.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the points in the arch (model) frame, by the view's `T_arch_scanner` that the
    /// manifest records (`arch3d sim scan` writes it from the stage position and the stage
    /// calibration), instead of the scanner frame.
    #[arg(long)]
    place: bool,
}

#[derive(Subcommand, Debug)]
pub(crate) enum RigCommand {
    /// Convert an OpenCV FileStorage projector-camera calibration into arch3d-rig/1.
    Import(RigImportArgs),
}

#[derive(Args, Debug)]
pub(crate) struct RigImportArgs {
    /// The FileStorage file (XML or YAML).
    input: PathBuf,
    /// Key layout (default: detected from the keys).
    #[arg(long)]
    layout: Option<String>,
    /// Camera size WIDTHxHEIGHT when the file lacks it.
    #[arg(long, value_parser = parse_size)]
    camera_size: Option<(u32, u32)>,
    /// Projector size WIDTHxHEIGHT when the file lacks it.
    #[arg(long, value_parser = parse_size)]
    projector_size: Option<(u32, u32)>,
    /// Length unit of the calibration's translations.
    #[arg(long, default_value = "mm")]
    length_unit: String,
    /// Output rig file.
    #[arg(short, long)]
    output: PathBuf,
}

/// `arch3d reconstruct`.
pub(crate) fn reconstruct(a: ReconstructArgs) -> Result<()> {
    // All outputs or none: a bad --report path must not leave the cloud behind.
    fsutil::check_writable(std::iter::once(a.output.as_path()).chain(a.report.as_deref()))?;
    let inputs = reconstruct::load_capture_inputs(&a.capture, &a.rig, a.projector_size)?;
    let (manifest, rig) = (&inputs.manifest, &inputs.rig);
    let compute = compute_from(a.compute.as_deref())?;
    // The filters the manifest's scanner calls for (a simulated scan's working volume).
    let rec = Reconstructor::new(compute)?.with_filters(&manifest.filters);
    let placement = if a.place {
        let t = manifest.view_pose.as_ref().and_then(|p| p.t_arch_scanner);
        Some(t.ok_or_else(|| {
            Error::invalid(
                &manifest.path,
                "view_pose.T_arch_scanner",
                "--place needs the view's pose in the manifest",
            )
        })?)
    } else {
        None
    };
    let bar = indicatif::ProgressBar::new_spinner();
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let names: Vec<&str> = manifest.cameras.iter().map(|c| c.name.as_str()).collect();
    let CaptureCloud {
        mut points,
        counts,
        times: total,
        load_s,
    } = reconstruct::reconstruct_capture(
        &rec,
        (&inputs, &a.rig),
        threads(),
        (
            &mut |step| match step {
                CaptureStep::Loading { camera, .. } => {
                    bar.set_message(format!("{}: loading frames", names[camera]))
                }
                CaptureStep::Decoding { camera, .. } => {
                    bar.set_message(format!("{}: decoding and triangulating", names[camera]))
                }
            },
            &Cancel::new(),
        ),
    )?;
    bar.set_message("writing");
    let t = Instant::now();
    if let Some(t_arch_scanner) = &placement {
        reconstruct::transform_points(&mut points, t_arch_scanner);
    }
    let comment = format!(
        "arch3d reconstruct {}\nunits {} in the {} frame",
        manifest.path.display(),
        rig.length_unit,
        if placement.is_some() {
            "arch"
        } else {
            "scanner"
        }
    );
    ply::write_cloud(&a.output, &points, manifest.cameras.len() > 1, &comment)?;
    let write_s = t.elapsed().as_secs_f64();
    bar.finish_and_clear();
    if let Some(r) = &a.report {
        let report = reconstruct::ReconstructReport::new(
            manifest,
            &a.rig,
            rec.compute(),
            &counts,
            (load_s, &total, write_s),
        );
        formats::write(r, &report)?;
    }
    println!(
        "{} points -> {} ({}; load {:.3} s, decode {:.3} s, triangulate {:.3} s, normals {:.3} s, write {:.3} s)",
        points.len(),
        a.output.display(),
        rec.compute().describe(),
        load_s,
        total.decode_s,
        total.triangulate_s,
        total.normals_s,
        write_s
    );
    if points.is_empty() {
        // The cloud is kept (an empty cloud is a valid answer), but the user is told why.
        eprintln!(
            "arch3d: warning: no point reconstructed: every pixel was dark (white − black ≤ decode.shadow_threshold = {}) or failed its decode; check the manifest's decode thresholds and the exposure",
            manifest.decode.shadow_threshold
        );
    }
    Ok(())
}

fn rig_import(a: RigImportArgs) -> Result<()> {
    let fs = FileStorage::load(&a.input)?;
    let layout = match &a.layout {
        Some(name) => opencv::ProcamLayout::by_name(name).ok_or_else(|| {
            Error::Usage(format!(
                "unknown layout '{name}' (known: {})",
                opencv::LAYOUTS.map(|l| l.name).join(", ")
            ))
        })?,
        None => opencv::detect_layout(&fs)?,
    };
    let rig = opencv::import_procam(
        &fs,
        &layout,
        SizeOverrides {
            camera: a.camera_size,
            projector: a.projector_size,
        },
        &a.length_unit,
    )?;
    rig.save(&a.output)?;
    println!(
        "imported {} ({} layout) -> {}",
        a.input.display(),
        layout.name,
        a.output.display()
    );
    Ok(())
}

/// Runs one rig command.
pub(crate) fn rig(command: RigCommand) -> Result<()> {
    match command {
        RigCommand::Import(a) => rig_import(a),
    }
}
