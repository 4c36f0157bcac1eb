//! `arch3d handheld reconstruct DIR --rig RIG -o arch.stl|ply|glb`: a Tele-3D handheld capture
//! to a mesh (engine::handheld); on a simulated capture (with `truth/`) the trueness and the
//! strips' and attitude's errors too.

use std::path::PathBuf;

use arch3d_engine::handheld::{
    reconstruct_handheld, HandheldCapture, HandheldOptions, HandheldProgress,
};
use arch3d_engine::io::{ScanMetadata, VertexColours};
use arch3d_engine::rig::Rig;
use arch3d_engine::scan::{write_mesh, Cancel, MeshFormat};
use arch3d_engine::{formats, Result};
use clap::{Args, Subcommand};

use super::compute_from;

#[derive(Subcommand, Debug)]
pub(crate) enum HandheldCommand {
    /// Reconstruct a handheld capture (handheld.json) into a mesh.
    Reconstruct(HandheldReconstructArgs),
}

#[derive(Args, Debug)]
pub(crate) struct HandheldReconstructArgs {
    /// The capture folder (with handheld.json).
    dir: PathBuf,
    /// The rig: the camera, its laser plane and R_T_C (arch3d calibrate laser / imu).
    #[arg(long)]
    rig: PathBuf,
    /// The mesh to write (.stl, .ply or .glb).
    #[arg(short, long)]
    output: PathBuf,
    /// Also write the report (arch3d-handheld-report/1) here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Register the strips without the attitude's rotation (the gyro alone turns them).
    #[arg(long)]
    no_attitude_prior: bool,
    /// Leave the magnetometer out of the attitude.
    #[arg(long)]
    no_compass: bool,
    /// Voxel side of the fusion, µm.
    #[arg(long, default_value_t = 50.0)]
    voxel_um: f64,
    /// Compute path: auto, gpu or cpu (default: ARCH3D_COMPUTE or auto).
    #[arg(long)]
    compute: Option<String>,
}

pub(crate) fn run(command: HandheldCommand) -> Result<()> {
    match command {
        HandheldCommand::Reconstruct(a) => reconstruct(a),
    }
}

fn reconstruct(a: HandheldReconstructArgs) -> Result<()> {
    MeshFormat::of(&a.output)?;
    let compute = compute_from(a.compute.as_deref())?;
    let rig = Rig::load(&a.rig)?;
    let capture = HandheldCapture::open(&a.dir)?;
    let mut options = HandheldOptions::default();
    options.use_compass = !a.no_compass;
    options.fuse.voxel_um = a.voxel_um;
    if a.no_attitude_prior {
        options.strips.solve.rotation_prior_deg = None;
    }
    let bar = indicatif::ProgressBar::new(0);
    let progress = |p: HandheldProgress| match p {
        HandheldProgress::Profiles { done, total } => {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
        HandheldProgress::Register(r) => {
            bar.set_length(r.total as u64);
            bar.set_position(r.done as u64);
        }
        HandheldProgress::Fuse(_) => {}
    };
    let result = reconstruct_handheld(
        &compute,
        &capture,
        &rig,
        &a.rig,
        &options,
        (&progress, &Cancel::new()),
    )?;
    bar.finish_and_clear();
    let r = &result.report;
    println!(
        "{} frames ({} without a line), {} points; {} strips: {} registered, {} not crossing, {} without overlap, {} detached ({} the attitude prior); compass left out for {} IMU samples",
        r.frames,
        r.frames_without_line,
        r.points,
        r.strips,
        r.strips_registered,
        r.strips_not_crossing,
        r.strips_no_overlap,
        r.strips_detached,
        if r.attitude_prior { "with" } else { "without" },
        r.compass_disturbed_samples
    );
    println!(
        "{}: profiles {:.2} s, strips {:.2} s, registration {:.2} s, fusion {:.2} s: {:.2} ms a frame; {} triangles",
        r.device, r.seconds[0], r.seconds[1], r.seconds[2], r.seconds[3], r.ms_per_frame, r.triangles
    );
    if a.dir.join("truth/handheld_truth.json").is_file() {
        let mount = rig.handheld.as_ref().and_then(|h| h.r_sensor_camera);
        if let Some(r_sensor_camera) = mount {
            let e = arch3d_plugins::sim::handheld::evaluate(&a.dir, &result, &r_sensor_camera)?;
            println!(
                "against the simulator's truth: trueness {:.1} µm RMS after a best fit (95 % within {:.1} µm), the mesh within 0.1 mm of {:.1} % of the arch's whole surface; {} of {} registered strips within 0.1 mm and 0.3° of their true pose; attitude {:.3}° RMS",
                1000.0 * e.trueness_rms_mm,
                1000.0 * e.trueness_p95_mm,
                100.0 * e.arch_covered,
                e.strips_true,
                e.strips_registered,
                e.attitude_rms_deg
            );
        }
    }
    let metadata = ScanMetadata {
        frame: "earth".into(),
        ..ScanMetadata::fused_quality(&[a.dir.join("handheld.json")], a.voxel_um)
    };
    write_mesh(
        &a.output,
        &result.surface,
        &VertexColours::Quality,
        &metadata,
    )?;
    if let Some(path) = &a.report {
        formats::write(path, r)?;
    }
    println!("{}", a.output.display());
    Ok(())
}
