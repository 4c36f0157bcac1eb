//! `arch3d bench reconstruct|calibrate|register|sim-cast|attitude`: speed, side by side with a baseline
//! in one run.

use std::path::PathBuf;
use std::time::Instant;

use arch3d_engine::capture::FrameStack;
use arch3d_engine::kernels::{Compute, ComputeMode};
use arch3d_engine::reconstruct::{self, Reconstructor};
use arch3d_engine::{bench, formats, Error, Result};
use clap::{Args, Subcommand};

use super::{board_arg, parse_size, threads};

#[derive(Subcommand, Debug)]
pub(crate) enum BenchCommand {
    /// Decode + triangulate one view with the frames in memory, on the CPU mirror and the GPU,
    /// beside a plain pass over every frame byte.
    Reconstruct(BenchArgs),
    /// Chessboard detection + camera calibration of a set of images.
    Calibrate(BenchCalibrateArgs),
    /// Pairwise ICP (10, 3, 1 mm, point to plane) on the CPU mirror and the GPU, from the
    /// identity and from each --init.
    Register(BenchRegisterArgs),
    /// The simulator's ray casting on one view of an arch: fans beside one ray at a time
    /// through the hierarchy, and whether the two saw the same.
    SimCast(BenchSimCastArgs),
    /// The attitude filter on an IMU log (BROAD .mat or x-io .csv): samples per second with
    /// and without the compass, and the error where the log has a reference.
    Attitude(super::bench_attitude::BenchAttitudeArgs),
}

#[derive(Args, Debug)]
pub(crate) struct BenchSimCastArgs {
    /// Which arch: lower or upper.
    #[arg(long, default_value = "lower")]
    arch: String,
    /// Seed of the arch.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn bench_sim_cast(a: BenchSimCastArgs) -> Result<()> {
    let jaw: arch3d_plugins::sim::arch::Jaw = a.arch.parse().map_err(Error::Usage)?;
    let b = arch3d_plugins::sim::bench::bench_casting(jaw, a.seed, threads())?;
    println!(
        "one view of the {} arch ({} triangles), {} camera sub-pixel rays and their shadow rays:",
        a.arch, b.triangles, b.rays
    );
    let rate = |s: f64| b.rays as f64 / s / 1e6;
    println!(
        "  one ray at a time through the hierarchy  {:>7.2} s  {:>6.2} M rays/s",
        b.traversal_s,
        rate(b.traversal_s)
    );
    println!(
        "  fans through the camera and projector    {:>7.2} s  {:>6.2} M rays/s  ({:.1}x)",
        b.fans_s,
        rate(b.fans_s),
        b.traversal_s / b.fans_s
    );
    println!(
        "  rays whose view differs: {} of {}",
        b.differing_rays, b.rays
    );
    Ok(())
}

#[derive(Args, Debug)]
pub(crate) struct BenchRegisterArgs {
    /// The cloud to move (PLY).
    source: PathBuf,
    /// The cloud to move it onto (PLY).
    target: PathBuf,
    /// Also start from these poses (arch3d-pose/1).
    #[arg(long)]
    init: Vec<PathBuf>,
    /// Lengths of the clouds.
    #[arg(long, value_enum, default_value = "mm")]
    units: super::register::UnitsArg,
    /// Timed runs per path and start (after one warm-up).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Skip the GPU path.
    #[arg(long)]
    cpu_only: bool,
    /// Also write the figures as JSON (arch3d-bench-register/1).
    #[arg(long)]
    json: Option<PathBuf>,
}

fn bench_register(a: BenchRegisterArgs) -> Result<()> {
    let mut computes = vec![Compute::cpu()];
    if !a.cpu_only {
        match Compute::select(ComputeMode::Gpu) {
            Ok(g) => computes.push(g),
            Err(e) => println!("GPU path skipped: {e}"),
        }
    }
    let b = bench::bench_register(
        &computes,
        (&a.source, &a.target),
        &a.init,
        a.units.into(),
        a.repeats,
    )?;
    println!(
        "target normals: {:.3} s (once, not timed below)",
        b.normals_s
    );
    println!(
        "{:<48} {:<28} {:>10} {:>10} {:>6}",
        "path", "start", "median", "rms", "steps"
    );
    for r in &b.runs {
        println!(
            "{:<48} {:<28} {:>8.1}ms {:>8.4}mm {:>6}",
            r.path,
            r.start,
            1e3 * r.median_s,
            r.rms_mm,
            r.iterations
        );
    }
    if let Some(p) = &a.json {
        formats::write(p, &b)?;
    }
    Ok(())
}

#[derive(Args, Debug)]
pub(crate) struct BenchArgs {
    /// The capture manifest.
    capture: PathBuf,
    /// The rig.
    #[arg(long)]
    rig: PathBuf,
    /// Projector size for an OpenCV calibration that lacks it.
    #[arg(long, value_parser = parse_size)]
    projector_size: Option<(u32, u32)>,
    /// Timed runs per path (after one warm-up).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Skip the GPU path (for profiling the CPU mirror alone).
    #[arg(long)]
    cpu_only: bool,
    /// Also write the figures as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub(crate) struct BenchCalibrateArgs {
    /// Chessboard images.
    #[arg(long, num_args = 1.., required = true)]
    images: Vec<PathBuf>,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long, default_value_t = 25.0)]
    square: f64,
    /// Timed runs (after one warm-up).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
}

fn bench_reconstruct(a: BenchArgs) -> Result<()> {
    let reconstruct::CaptureInputs {
        manifest,
        rig,
        cameras: cams,
    } = reconstruct::load_capture_inputs(&a.capture, &a.rig, a.projector_size)?;
    let cam = manifest
        .cameras
        .first()
        .ok_or_else(|| Error::Usage("capture has no camera".into()))?;
    reconstruct::check_frame_size(&cam.files, &a.rig, &rig, cams[0])?;
    let stack = FrameStack::load(&cam.files, manifest.bit_depth, threads())?;
    let cpu = Compute::cpu();
    let threads = match cpu {
        Compute::Cpu { threads } => threads,
        Compute::Gpu(_) => 1,
    };
    // The floor back to back, before the runs and again after them: a machine whose memory
    // speed drifts (other tenants) gives the faster of the two.
    let floor_passes = a.repeats.max(3) * 3;
    let (floor_before_s, checksum) = bench::memory_floor(&stack, threads, floor_passes);
    let mut rows = vec![bench::time_path(
        &Reconstructor::new(cpu)?,
        &rig,
        &stack,
        &manifest,
        a.repeats,
    )?];
    if a.cpu_only {
        println!("GPU path skipped (--cpu-only)");
    } else {
        match Compute::select(ComputeMode::Gpu) {
            Ok(gpu) => rows.push(bench::time_path(
                &Reconstructor::new(gpu)?,
                &rig,
                &stack,
                &manifest,
                a.repeats,
            )?),
            Err(e) => println!("no GPU path: {e}"),
        }
    }
    let floor_s = floor_before_s.min(bench::memory_floor(&stack, threads, floor_passes).0);
    let mb = stack.byte_len() as f64 / 1e6;
    println!(
        "frames in memory: {} x {}x{} = {mb:.1} MB (checksum {checksum})",
        stack.frames, stack.width, stack.height
    );
    println!(
        "memory floor (read every frame byte once as 8-byte words, {threads} threads; the faster median of \
         {floor_passes} passes before and after the runs): {:.2} ms = {:.1} GB/s",
        floor_s * 1e3,
        mb / 1e3 / floor_s
    );
    println!(
        "decode + triangulate, the kernels alone (no normals, no points; the CPU decodes and triangulates band by band, as a reconstruction does):\n{:<44} {:>9} {:>9} {:>9} {:>8} {:>9}",
        "path", "decode", "triang.", "d+t", "×floor", "points"
    );
    for r in &rows {
        let k = &r.kernels;
        println!(
            "{:<44} {:>7.2}ms {:>7.2}ms {:>7.2}ms {:>8.2} {:>9}",
            r.device,
            k.decode_s * 1e3,
            k.triangulate_s * 1e3,
            (k.decode_s + k.triangulate_s) * 1e3,
            (k.decode_s + k.triangulate_s) / floor_s,
            r.kernel_points
        );
    }
    println!(
        "a whole view (decode, triangulate, normals, points; on the CPU triangulate includes the \
         normals and the points, one pass over bands of rows):\n{:<44} {:>9} {:>9} {:>9} {:>9} {:>8} {:>9}",
        "path", "decode", "triang.", "normals", "total", "×floor", "points"
    );
    for r in &rows {
        let v = &r.view;
        println!(
            "{:<44} {:>7.2}ms {:>7.2}ms {:>7.2}ms {:>7.2}ms {:>8.2} {:>9}",
            r.device,
            v.decode_s * 1e3,
            v.triangulate_s * 1e3,
            v.normals_s * 1e3,
            r.view_total_s * 1e3,
            r.view_total_s / floor_s,
            r.points
        );
    }
    println!("medians over {} runs", a.repeats.max(1));
    if let Some(path) = &a.json {
        let report = bench::BenchReport::new(
            manifest.path.display().to_string(),
            stack.byte_len(),
            (floor_s, threads),
            &rows,
        );
        formats::write(path, &report)?;
    }
    Ok(())
}

fn bench_calibrate(a: BenchCalibrateArgs) -> Result<()> {
    use arch3d_engine::calib::{calibrate_camera, detect, CameraOptions};
    let board = board_arg(a.board, a.square)?;
    // Decoding the files is part of the job, as it is for OpenCV's imread.
    let mut times = Vec::new();
    let mut rms = 0.0;
    for i in 0..=a.repeats.max(1) {
        let t = Instant::now();
        let (set, _) = detect::detect_in_files(&a.images, &board)?;
        let cal = calibrate_camera(&board, &set, &CameraOptions::default())?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
        rms = cal.rms_px;
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!(
        "arch3d detect + calibrate, {} images: {:.1} ms (median of {}), RMS {rms:.6} px",
        a.images.len(),
        median * 1e3,
        times.len()
    );
    println!("arch3d_seconds {median:.6}");
    Ok(())
}

/// Runs one benchmark.
pub(crate) fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Reconstruct(a) => bench_reconstruct(a),
        BenchCommand::Calibrate(a) => bench_calibrate(a),
        BenchCommand::Register(a) => bench_register(a),
        BenchCommand::SimCast(a) => bench_sim_cast(a),
        BenchCommand::Attitude(a) => super::bench_attitude::bench_attitude(a),
    }
}
