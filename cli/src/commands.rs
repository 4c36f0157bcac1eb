//! The subcommands. Each one validates its inputs fully before it writes anything.

use std::path::{Path, PathBuf};
use std::time::Instant;

use arch3d_engine::capture::{shared_root, CaptureManifest, FrameStack};
use arch3d_engine::kernels::{Compute, ComputeMode};
use arch3d_engine::opencv::{self, FileStorage, SizeOverrides};
use arch3d_engine::patterns::{Axes, Codec};
use arch3d_engine::reconstruct::{self, Reconstructor, StageTimes};
use arch3d_engine::{bench, fsutil, image, ply, Error, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use serde_json::json;

/// arch3d: structured-light dental arch scanning and guided implant drilling.
#[derive(Parser, Debug)]
#[command(name = "arch3d", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write the projector images of a pattern codec as PNG files.
    Patterns(PatternsArgs),
    /// Write the chessboard a projector shows for the Arch3D projector calibration, as PNG.
    ChessboardPattern(ChessboardPatternArgs),
    /// Reconstruct a point cloud from a capture set and a rig.
    Reconstruct(ReconstructArgs),
    /// Rig files: import an OpenCV calibration.
    #[command(subcommand)]
    Rig(RigCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Calibrations; each writes an arch3d-rig/1 file.
    #[command(subcommand)]
    Calibrate(CalibrateCommand),
    /// Reports on reconstructions.
    #[command(subcommand)]
    Report(ReportCommand),
    /// The simulated scanner.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Simulate a lower arch, reconstruct every view, merge by stage position, report trueness.
    Demo(crate::sim_cmds::DemoArgs),
}

#[derive(Subcommand, Debug)]
enum SimCommand {
    /// Simulate a scan: captures per view, rig.json, stage.json and truth/.
    Scan(crate::sim_cmds::SimScanArgs),
    /// Single-view trueness with each image-formation effect turned up alone (a table).
    Sweep(crate::sim_cmds::SimSweepArgs),
}

#[derive(Subcommand, Debug)]
enum ReportCommand {
    /// Signed distances of a cloud or mesh to a reference mesh (ISO 12836-style trueness).
    Trueness(TruenessArgs),
}

#[derive(Args, Debug)]
struct TruenessArgs {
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

#[derive(Subcommand, Debug)]
enum CalibrateCommand {
    /// One camera from chessboard corners.
    Camera(CalibrateCameraArgs),
    /// Robot–world hand–eye, A_i X = Z B_i, from robot and camera poses (Tabb's text layout).
    Handeye(CalibrateHandEyeArgs),
    /// Two cameras and their relative pose from corners of the same board views.
    Stereo(CalibrateStereoArgs),
    /// Camera and projector from Gray-code captures of a chessboard in several poses
    /// (Moreno–Taubin local homographies).
    Projector(CalibrateProjectorArgs),
}

#[derive(Args, Debug)]
struct CalibrateProjectorArgs {
    /// moreno-taubin: Gray-code captures of the board; arch3d: printed + projected chessboards.
    #[arg(long, value_enum, default_value = "moreno-taubin")]
    method: ProjectorMethod,
    /// moreno-taubin: one arch3d-capture/1 manifest per board pose (Gray code with a white frame).
    #[arg(long, num_args = 1..)]
    captures: Vec<PathBuf>,
    /// arch3d: camera images of the printed board, one per pose.
    #[arg(long, num_args = 1..)]
    printed: Vec<PathBuf>,
    /// arch3d: camera images of the projected board on paper over the printed one, same poses.
    #[arg(long, num_args = 1..)]
    projected: Vec<PathBuf>,
    /// arch3d: the calibrated camera (its first camera is used).
    #[arg(long)]
    camera_rig: Option<PathBuf>,
    /// arch3d: inner corners of the projected board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    pattern: Option<(u32, u32)>,
    /// arch3d: square side of the projected board in projector pixels.
    #[arg(long)]
    pattern_square: Option<f64>,
    /// arch3d: projector pixel X,Y of the projected board's first inner corner.
    #[arg(long, value_parser = parse_point)]
    pattern_origin: Option<(f64, f64)>,
    /// arch3d: projector size WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    projector_size: Option<(u32, u32)>,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long)]
    square: f64,
    /// Half size of the homography window in camera pixels (default: image width / 180).
    #[arg(long)]
    window: Option<usize>,
    /// Compute path for decoding.
    #[arg(long)]
    compute: Option<String>,
    /// Output rig (arch3d-rig/1: cam0 and the projector).
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq)]
enum ProjectorMethod {
    MorenoTaubin,
    Arch3d,
}

#[derive(Args, Debug)]
struct CalibrateStereoArgs {
    /// Left camera's chessboard images; image i pairs with the right camera's image i.
    #[arg(long, num_args = 1.., required_unless_present = "left_corners", conflicts_with = "left_corners")]
    left: Vec<PathBuf>,
    /// Right camera's chessboard images.
    #[arg(long, num_args = 1.., required_unless_present = "right_corners", conflicts_with = "right_corners")]
    right: Vec<PathBuf>,
    /// Left camera's corners (opencv-corners JSON) instead of images.
    #[arg(long)]
    left_corners: Option<PathBuf>,
    /// Right camera's corners.
    #[arg(long)]
    right_corners: Option<PathBuf>,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long)]
    square: f64,
    /// Hold both cameras' intrinsics at those of this two-camera rig.
    #[arg(long)]
    fix_intrinsics: Option<PathBuf>,
    /// Output rig (arch3d-rig/1: cam0 = left, cam1 = right).
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args, Debug)]
struct CalibrateHandEyeArgs {
    /// Robot poses T_gripper_base: a count, then 4x4 row-major matrices.
    #[arg(long)]
    robot: PathBuf,
    /// Camera poses T_cam_world per image with the camera's K and distortion (Tabb's cali.txt).
    #[arg(long)]
    camera: PathBuf,
    /// Inner corners of the board the camera saw, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long)]
    square: f64,
    /// Camera image size WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    image_size: (u32, u32),
    /// Output (arch3d-handeye/1 JSON).
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum DistortionArg {
    None,
    K1,
    K1k2,
    K1k2p1p2,
    Full,
}

#[derive(Args, Debug)]
struct CalibrateCameraArgs {
    /// Chessboard images (PNG or JPEG); the board is detected in each.
    #[arg(long, num_args = 1.., required_unless_present = "corners", conflicts_with = "corners")]
    images: Vec<PathBuf>,
    /// Detected corners in the opencv-corners JSON layout, instead of images.
    #[arg(long)]
    corners: Option<PathBuf>,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long)]
    square: f64,
    /// Distortion coefficients to estimate.
    #[arg(long, value_enum, default_value = "full")]
    distortion: DistortionArg,
    /// Hold the principal point at the image centre.
    #[arg(long)]
    fix_principal_point: bool,
    /// Hold fy/fx at this ratio.
    #[arg(long)]
    fix_aspect: Option<f64>,
    /// Huber loss on corner errors beyond this many pixels (robust to bad corners).
    #[arg(long)]
    huber: Option<f64>,
    /// Name of the camera in the rig.
    #[arg(long, default_value = "cam0")]
    camera: String,
    /// Output rig (arch3d-rig/1, camera only).
    #[arg(short, long)]
    output: PathBuf,
    /// Optional JSON report.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Also export the camera as OpenCV FileStorage YAML.
    #[arg(long)]
    opencv_yaml: Option<PathBuf>,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum CodecName {
    GrayInverse,
    GrayReference,
    GrayPhase,
    TwoFrequencyPhase,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum AxesArg {
    Columns,
    Rows,
    Both,
}

#[derive(Args, Debug)]
struct PatternsArgs {
    /// The codec.
    #[arg(long)]
    codec: CodecName,
    /// Projector size, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    projector: (u32, u32),
    /// Axes to code.
    #[arg(long, value_enum, default_value = "columns")]
    axes: AxesArg,
    /// gray-reference: least significant bits not projected.
    #[arg(long, default_value_t = 0)]
    skip_lsb: u32,
    /// gray-phase: period in projector pixels.
    #[arg(long, default_value_t = 16)]
    period: u32,
    /// Phase shifts per sequence (gray-phase: 8 as in Arch3D; two-frequency-phase: 3).
    #[arg(long)]
    steps: Option<u32>,
    /// two-frequency-phase: periods across the projector.
    #[arg(long, default_value_t = 16)]
    periods: u32,
    /// Output directory (created; must be empty unless --force).
    #[arg(short, long)]
    output: PathBuf,
    /// Write into a non-empty directory.
    #[arg(long)]
    force: bool,
}

#[derive(Args, Debug)]
struct ChessboardPatternArgs {
    /// Projector size, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    projector: (u32, u32),
    /// Inner corners, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in projector pixels.
    #[arg(long)]
    square: f64,
    /// Projector pixel X,Y of the first inner corner.
    #[arg(long, value_parser = parse_point)]
    origin: (f64, f64),
    /// Output PNG.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args, Debug)]
struct ReconstructArgs {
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
}

#[derive(Subcommand, Debug)]
enum RigCommand {
    /// Convert an OpenCV FileStorage projector-camera calibration into arch3d-rig/1.
    Import(RigImportArgs),
}

#[derive(Args, Debug)]
struct RigImportArgs {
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

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Decode + triangulate one view with the frames in memory, on the CPU mirror and the GPU,
    /// beside a plain pass over every frame byte.
    Reconstruct(BenchArgs),
    /// Chessboard detection + camera calibration of a set of images.
    Calibrate(BenchCalibrateArgs),
}

#[derive(Args, Debug)]
struct BenchCalibrateArgs {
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

#[derive(Args, Debug)]
struct BenchArgs {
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

fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, found '{s}'"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("bad width in '{s}'"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("bad height in '{s}'"))?;
    if w == 0 || h == 0 {
        return Err(format!("size must be positive, found '{s}'"));
    }
    Ok((w, h))
}

/// Runs one command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Patterns(a) => patterns(a),
        Command::ChessboardPattern(a) => chessboard_pattern(a),
        Command::Reconstruct(a) => reconstruct_cmd(a),
        Command::Rig(RigCommand::Import(a)) => rig_import(a),
        Command::Bench(BenchCommand::Reconstruct(a)) => bench_reconstruct(a),
        Command::Bench(BenchCommand::Calibrate(a)) => bench_calibrate(a),
        Command::Report(ReportCommand::Trueness(a)) => report_trueness(a),
        Command::Sim(SimCommand::Scan(a)) => crate::sim_cmds::sim_scan(a, threads()),
        Command::Sim(SimCommand::Sweep(a)) => crate::sim_cmds::sim_sweep(a, threads()),
        Command::Demo(a) => {
            let compute = compute_from(a.compute_flag())?;
            crate::sim_cmds::demo(a, threads(), compute)
        }
        Command::Calibrate(CalibrateCommand::Camera(a)) => calibrate_camera(a),
        Command::Calibrate(CalibrateCommand::Handeye(a)) => calibrate_handeye(a),
        Command::Calibrate(CalibrateCommand::Stereo(a)) => calibrate_stereo(a),
        Command::Calibrate(CalibrateCommand::Projector(a)) => calibrate_projector(a),
    }
}

fn codec_from(a: &PatternsArgs) -> Result<Codec> {
    let axes = match a.axes {
        AxesArg::Columns => Axes::Columns,
        AxesArg::Rows => Axes::Rows,
        AxesArg::Both => Axes::Both,
    };
    let codec = match a.codec {
        CodecName::GrayInverse => Codec::GrayInverse { axes },
        CodecName::GrayReference => Codec::GrayReference {
            axes,
            skip_lsb: a.skip_lsb,
        },
        CodecName::GrayPhase => Codec::GrayPhase {
            axes,
            period: a.period,
            steps: a.steps.unwrap_or(8),
        },
        CodecName::TwoFrequencyPhase => Codec::TwoFrequencyPhase {
            axes,
            periods: a.periods,
            steps: a.steps.unwrap_or(3),
        },
    };
    codec
        .validate()
        .map_err(|m| Error::Usage(format!("--codec {}: {m}", codec.name())))?;
    Ok(codec)
}

fn prepare_output_dir(dir: &Path, force: bool) -> Result<()> {
    if dir.exists() {
        let non_empty = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .next()
            .is_some();
        if non_empty && !force {
            return Err(Error::Usage(format!(
                "{} exists and is not empty (use --force to write into it)",
                dir.display()
            )));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

fn patterns(a: PatternsArgs) -> Result<()> {
    let codec = codec_from(&a)?;
    let (w, h) = a.projector;
    prepare_output_dir(&a.output, a.force)?;
    let n = codec.frame_count(w, h);
    let bar = indicatif::ProgressBar::new(u64::from(n));
    let mut names = Vec::new();
    for i in 0..n {
        let frame = codec
            .frame(i, w, h)
            .ok_or_else(|| Error::Usage(format!("frame {i} out of range")))?;
        let name = format!("{i:02}-{}.png", frame.name);
        image::write_png_u8(&a.output.join(&name), w, h, &frame.render(w, h))?;
        names.push(name);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let listing = json!({
        "format": "arch3d-patterns/1",
        "codec": serde_json::to_value(&codec).map_err(|e| Error::Usage(e.to_string()))?,
        "projector": {"width": w, "height": h},
        "frames": names,
    });
    fsutil::write_json(&a.output.join("patterns.json"), &listing)?;
    println!(
        "wrote {n} frames of {} for a {w}x{h} projector to {}",
        codec.name(),
        a.output.display()
    );
    Ok(())
}

fn compute_from(flag: Option<&str>) -> Result<Compute> {
    let mode = match flag {
        Some(s) => s.parse::<ComputeMode>()?,
        None => ComputeMode::from_env()?,
    };
    Ok(Compute::select(mode)?)
}

fn load_inputs(
    capture: &Path,
    rig_path: &Path,
    projector_size: Option<(u32, u32)>,
) -> Result<(CaptureManifest, arch3d_engine::rig::Rig, Vec<usize>)> {
    let manifest = CaptureManifest::load(capture, &shared_root())?;
    let sizes = SizeOverrides {
        camera: None,
        projector: Some(projector_size.unwrap_or(manifest.projector_size)),
    };
    let rig = reconstruct::load_rig(rig_path, sizes)?;
    let cams = reconstruct::match_cameras(&manifest, rig_path, &rig)?;
    Ok((manifest, rig, cams))
}

fn threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

fn reconstruct_cmd(a: ReconstructArgs) -> Result<()> {
    let (manifest, rig, cams) = load_inputs(&a.capture, &a.rig, a.projector_size)?;
    let compute = compute_from(a.compute.as_deref())?;
    let rec = Reconstructor::new(compute)?;
    let bar = indicatif::ProgressBar::new_spinner();
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let mut points = Vec::new();
    let mut counts = Vec::new();
    let mut total = StageTimes::default();
    let mut load_s = 0.0;
    for (cam_frames, &rig_index) in manifest.cameras.iter().zip(&cams) {
        bar.set_message(format!("{}: loading frames", cam_frames.name));
        let t = Instant::now();
        let stack = FrameStack::load(&cam_frames.files, manifest.bit_depth, threads())?;
        load_s += t.elapsed().as_secs_f64();
        reconstruct::check_frame_size(&stack, &a.rig, &rig, rig_index, &cam_frames.files[0])?;
        bar.set_message(format!("{}: decoding and triangulating", cam_frames.name));
        let (c, times) =
            rec.reconstruct_camera_into(&rig, rig_index, &stack, &manifest, &mut points)?;
        counts.push(c);
        total.decode_s += times.decode_s;
        total.triangulate_s += times.triangulate_s;
        total.normals_s += times.normals_s;
    }
    bar.set_message("writing");
    let t = Instant::now();
    let comment = format!(
        "arch3d reconstruct {}\nunits {} in the scanner frame",
        manifest.path.display(),
        rig.length_unit
    );
    ply::write_cloud(&a.output, &points, manifest.cameras.len() > 1, &comment)?;
    let write_s = t.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let report = reconstruct::report_json(
        &manifest,
        &a.rig,
        rec.compute(),
        &counts,
        load_s,
        &total,
        write_s,
    );
    if let Some(r) = &a.report {
        fsutil::write_json(r, &report)?;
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

fn bench_reconstruct(a: BenchArgs) -> Result<()> {
    let (manifest, rig, cams) = load_inputs(&a.capture, &a.rig, a.projector_size)?;
    let cam = manifest
        .cameras
        .first()
        .ok_or_else(|| Error::Usage("capture has no camera".into()))?;
    let stack = FrameStack::load(&cam.files, manifest.bit_depth, threads())?;
    reconstruct::check_frame_size(&stack, &a.rig, &rig, cams[0], &cam.files[0])?;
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
        let v = json!({
            "format": "arch3d-bench-reconstruct/1",
            "capture": manifest.path.display().to_string(),
            "frame_bytes": stack.byte_len(),
            "floor_s": floor_s,
            "floor_threads": threads,
            "paths": rows.iter().map(|r| json!({
                "device": r.device,
                "kernels": {
                    "decode_s": r.kernels.decode_s, "triangulate_s": r.kernels.triangulate_s,
                    "ratio_to_floor": (r.kernels.decode_s + r.kernels.triangulate_s) / floor_s,
                    "points": r.kernel_points,
                },
                "view": {
                    "decode_s": r.view.decode_s, "triangulate_s": r.view.triangulate_s,
                    "normals_s": r.view.normals_s, "total_s": r.view_total_s,
                    "ratio_to_floor": r.view_total_s / floor_s, "points": r.points,
                },
            })).collect::<Vec<_>>(),
        });
        fsutil::write_json(path, &v)?;
    }
    Ok(())
}

fn calibrate_camera(a: CalibrateCameraArgs) -> Result<()> {
    use arch3d_engine::calib::{self, CameraOptions, DistortionModel};
    let board = board_arg(a.board, a.square)?;
    if let Some(h) = a.huber.filter(|h| !(*h > 0.0)) {
        return Err(Error::Usage(format!("--huber must be positive, found {h}")));
    }

    let set = corner_set(a.corners.as_deref(), &a.images, &board)?;
    let options = CameraOptions {
        distortion: match a.distortion {
            DistortionArg::None => DistortionModel::None,
            DistortionArg::K1 => DistortionModel::K1,
            DistortionArg::K1k2 => DistortionModel::K1K2,
            DistortionArg::K1k2p1p2 => DistortionModel::K1K2P1P2,
            DistortionArg::Full => DistortionModel::Full,
        },
        fix_principal_point: a.fix_principal_point,
        fix_aspect_ratio: a.fix_aspect,
        loss: a
            .huber
            .map_or(arch3d_engine::solve::Loss::Squared, |delta| {
                arch3d_engine::solve::Loss::Huber { delta }
            }),
    };
    let cal = calib::calibrate_camera(&board, &set, &options)?;
    let rig = arch3d_engine::rig::Rig {
        cameras: vec![arch3d_engine::rig::RigDevice {
            name: a.camera.clone(),
            model: cal.model,
            t_scanner_device: arch3d_engine::rig::Isometry::identity(),
        }],
        projector: None,
        length_unit: "mm".into(),
    };
    rig.save(&a.output)?;
    if let Some(r) = &a.report {
        fsutil::write_json(r, &cal.report_json(&board, &set))?;
    }
    if let Some(y) = &a.opencv_yaml {
        let text = opencv::camera_yaml(&cal.model, Some(cal.rms_px));
        fsutil::write_atomic(y, |w| w.write_all(text.as_bytes()))?;
    }
    let m = &cal.model;
    println!(
        "{} views, RMS {:.6} px: fx {:.4} fy {:.4} cx {:.4} cy {:.4} dist {:?} -> {}",
        set.views.len(),
        cal.rms_px,
        m.fx,
        m.fy,
        m.cx,
        m.cy,
        m.dist,
        a.output.display()
    );
    Ok(())
}

fn pose_json(t: &arch3d_engine::rig::Isometry) -> serde_json::Value {
    let r = t.rotation.to_rotation_matrix();
    let m = r.matrix();
    let v = t.translation.vector;
    json!({
        "rotation": [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]],
        "translation": [v.x, v.y, v.z],
    })
}

fn calibrate_handeye(a: CalibrateHandEyeArgs) -> Result<()> {
    use arch3d_engine::calib::handeye;
    let board = board_arg(a.board, a.square)?;
    let b = handeye::read_robot_poses(&a.robot)?;
    let (cams, model) = handeye::read_camera_poses(&a.camera, a.image_size)?;
    if b.len() != cams.len() {
        return Err(Error::Usage(format!(
            "{} robot poses in {} but {} camera poses in {}",
            b.len(),
            a.robot.display(),
            cams.len(),
            a.camera.display()
        )));
    }
    let sol = handeye::calibrate(&cams, &b, &model, &board)?;
    let out = json!({
        "format": "arch3d-handeye/1",
        "model": "A_i X = Z B_i; A_i = T_cam_world, B_i = T_gripper_base",
        "T_world_base": pose_json(&sol.x),
        "T_cam_gripper": pose_json(&sol.z),
        "stations": b.len(),
        "rms_px": sol.rms_px,
        "iterations": sol.iterations,
    });
    fsutil::write_json(&a.output, &out)?;
    println!(
        "{} stations, corner RMS through the chain {:.3} px -> {}",
        b.len(),
        sol.rms_px,
        a.output.display()
    );
    Ok(())
}

fn calibrate_stereo(a: CalibrateStereoArgs) -> Result<()> {
    use arch3d_engine::calib::{stereo, CameraOptions};
    use arch3d_engine::rig::{Isometry, Rig, RigDevice};
    let board = board_arg(a.board, a.square)?;
    let (left, right) = stereo_corner_sets(&a, &board)?;
    let fixed = match &a.fix_intrinsics {
        None => None,
        Some(p) => {
            let rig = Rig::load(p)?;
            match rig.cameras.as_slice() {
                [l, r, ..] => Some((l.model, r.model)),
                _ => {
                    return Err(Error::invalid(
                        p,
                        "cameras",
                        "a stereo rig needs two cameras",
                    ))
                }
            }
        }
    };
    let cal = stereo::calibrate_stereo(&board, &left, &right, &CameraOptions::default(), fixed)?;
    let rig = Rig {
        cameras: vec![
            RigDevice {
                name: "cam0".into(),
                model: cal.left,
                t_scanner_device: Isometry::identity(),
            },
            RigDevice {
                name: "cam1".into(),
                model: cal.right,
                t_scanner_device: cal.t_right_left.inverse(),
            },
        ],
        projector: None,
        length_unit: "mm".into(),
    };
    rig.save(&a.output)?;
    println!(
        "{} pairs, RMS {:.4} px, baseline {:.4} mm (± {:.4}) = {:.4} squares -> {}",
        left.views.len(),
        cal.rms_px,
        cal.t_right_left.translation.vector.norm(),
        cal.baseline_std,
        cal.t_right_left.translation.vector.norm() / a.square,
        a.output.display()
    );
    Ok(())
}

/// Corners from a corners file, or detected in images (listing those without a board).
fn corner_set(
    corners: Option<&Path>,
    images: &[PathBuf],
    board: &arch3d_engine::calib::Board,
) -> Result<arch3d_engine::calib::CornerSet> {
    if let Some(c) = corners {
        return arch3d_engine::calib::CornerSet::load(c, board);
    }
    let (set, missing) = arch3d_engine::calib::detect::detect_in_files(images, board)?;
    for f in &missing {
        println!("no board found in {}", f.display());
    }
    println!(
        "board found in {} of {} images",
        set.views.len(),
        images.len()
    );
    Ok(set)
}

/// The two cameras' corner sets: from corner files, or detected in image pairs, keeping the
/// pairs where both cameras found the board.
fn stereo_corner_sets(
    a: &CalibrateStereoArgs,
    board: &arch3d_engine::calib::Board,
) -> Result<(
    arch3d_engine::calib::CornerSet,
    arch3d_engine::calib::CornerSet,
)> {
    use arch3d_engine::calib::{detect, CornerSet};
    if a.left_corners.is_some() || a.right_corners.is_some() {
        let (Some(l), Some(r)) = (&a.left_corners, &a.right_corners) else {
            return Err(Error::Usage(
                "give both --left-corners and --right-corners".into(),
            ));
        };
        return Ok((CornerSet::load(l, board)?, CornerSet::load(r, board)?));
    }
    if a.left.len() != a.right.len() {
        return Err(Error::Usage(format!(
            "{} left images but {} right images",
            a.left.len(),
            a.right.len()
        )));
    }
    let (l, missing_l) = detect::detect_in_files(&a.left, board)?;
    let (r, missing_r) = detect::detect_in_files(&a.right, board)?;
    for f in missing_l.iter().chain(&missing_r) {
        println!("no board found in {}", f.display());
    }
    let view = |set: &CornerSet, f: &PathBuf| {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        set.views.iter().find(|v| v.name == name).cloned()
    };
    let (lv, rv): (Vec<_>, Vec<_>) = a
        .left
        .iter()
        .zip(&a.right)
        .filter_map(|(lf, rf)| Some((view(&l, lf)?, view(&r, rf)?)))
        .unzip();
    println!(
        "board found by both cameras in {} of {} pairs",
        lv.len(),
        a.left.len()
    );
    Ok((
        CornerSet {
            image_size: l.image_size,
            views: lv,
        },
        CornerSet {
            image_size: r.image_size,
            views: rv,
        },
    ))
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

fn parse_point(s: &str) -> std::result::Result<(f64, f64), String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("expected X,Y, found '{s}'"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("bad number in '{s}'"))
    };
    Ok((p(x)?, p(y)?))
}

fn calibrate_projector(a: CalibrateProjectorArgs) -> Result<()> {
    if a.method == ProjectorMethod::Arch3d {
        return calibrate_projector_arch3d(a);
    }
    if a.captures.len() < 3 {
        return Err(Error::Usage(format!(
            "--captures: {} given, the Moreno–Taubin way needs at least 3 poses",
            a.captures.len()
        )));
    }
    use arch3d_engine::calib::detect::{find_chessboard, Gray};
    use arch3d_engine::calib::projector::{self, DecodedPose};
    use arch3d_engine::calib::{CameraOptions, CornerSet, CornerView};
    use arch3d_engine::rig::{Isometry, Rig, RigDevice};
    let board = board_arg(a.board, a.square)?;
    let compute = compute_from(a.compute.as_deref())?;
    let mut views = Vec::new();
    let mut decoded = Vec::new();
    let mut size = None;
    let mut projector_size = None;
    for path in &a.captures {
        let m = CaptureManifest::load(path, &shared_root())?;
        let (pw, ph) = m.projector_size;
        if *projector_size.get_or_insert((pw, ph)) != (pw, ph) {
            return Err(Error::invalid(
                path,
                "projector",
                "all captures must share one projector size",
            ));
        }
        let white = m.codec.white_frame(pw, ph).ok_or_else(|| {
            Error::invalid(path, "codec", "needs a white frame to find the board in")
        })?;
        let cam = m
            .cameras
            .first()
            .ok_or_else(|| Error::invalid(path, "cameras", "no camera"))?;
        let stack = FrameStack::load(&cam.files, m.bit_depth, threads())?;
        if stack.bit_depth != 8 {
            return Err(Error::invalid(
                path,
                "bit_depth",
                "projector calibration reads 8-bit captures",
            ));
        }
        let arch3d_engine::image::Pixels::U8(px) = &stack.samples else {
            return Err(Error::invalid(
                path,
                "bit_depth",
                "projector calibration reads 8-bit captures",
            ));
        };
        let n = stack.width as usize * stack.height as usize;
        let white_px = &px[white as usize * n..(white as usize + 1) * n];
        let gray = Gray {
            width: stack.width as usize,
            height: stack.height as usize,
            pixels: white_px,
        };
        let Some(corners) = find_chessboard(&gray, &board) else {
            println!("no board found in the white frame of {}", path.display());
            continue;
        };
        size.get_or_insert((stack.width, stack.height));
        let plans: Vec<_> = m
            .codec
            .plans(pw, ph, &m.decode)
            .into_iter()
            .map(|(_, p)| p)
            .collect();
        let d = arch3d_engine::kernels::decode::decode(&compute, &stack.view(), &plans)?;
        if d.len() != 2 {
            return Err(Error::invalid(
                path,
                "codec",
                "needs both columns and rows (axes: both)",
            ));
        }
        views.push(CornerView {
            name: path.display().to_string(),
            corners,
        });
        decoded.push((stack.width as usize, d));
    }
    let (size, projector_size) = (size.unwrap_or((0, 0)), projector_size.unwrap_or((0, 0)));
    let poses: Vec<DecodedPose> = decoded
        .iter()
        .map(|(w, d)| DecodedPose {
            width: *w,
            column: &d[0],
            row: &d[1],
        })
        .collect();
    let half = a.window.unwrap_or((size.0 as usize).div_ceil(180).max(2));
    let cal = projector::calibrate_projector(
        &board,
        &CornerSet {
            image_size: size,
            views,
        },
        &poses,
        projector_size,
        half,
        &CameraOptions::default(),
    )?;
    for v in &cal.dropped_views {
        println!("left out {v}: a corner's window did not decode");
    }
    let rig = Rig {
        cameras: vec![RigDevice {
            name: "cam0".into(),
            model: cal.pair.left,
            t_scanner_device: Isometry::identity(),
        }],
        projector: Some(RigDevice {
            name: "proj".into(),
            model: cal.pair.right,
            t_scanner_device: cal.pair.t_right_left.inverse(),
        }),
        length_unit: "mm".into(),
    };
    rig.save(&a.output)?;
    let p = &cal.pair.right;
    println!(
        "{} poses, camera–projector RMS {:.4} px: projector fx {:.3} fy {:.3} cx {:.3} cy {:.3}, baseline {:.3} mm -> {}",
        poses.len(),
        cal.pair.rms_px,
        p.fx,
        p.fy,
        p.cx,
        p.cy,
        cal.pair.t_right_left.translation.vector.norm(),
        a.output.display()
    );
    Ok(())
}

fn calibrate_projector_arch3d(a: CalibrateProjectorArgs) -> Result<()> {
    use arch3d_engine::calib::detect::detect_in_files;
    use arch3d_engine::calib::projector::{calibrate_projector_arch3d, Arch3dView, ProjectedBoard};
    use arch3d_engine::calib::CameraOptions;
    use arch3d_engine::rig::{Rig, RigDevice};
    let need = |what: &str| Error::Usage(format!("--method arch3d needs {what}"));
    let camera_rig = a.camera_rig.as_ref().ok_or_else(|| need("--camera-rig"))?;
    let (cols, rows) = a.pattern.ok_or_else(|| need("--pattern"))?;
    let square_px = a
        .pattern_square
        .filter(|s| *s > 0.0)
        .ok_or_else(|| need("a positive --pattern-square"))?;
    let (ox, oy) = a.pattern_origin.ok_or_else(|| need("--pattern-origin"))?;
    let projector_size = a.projector_size.ok_or_else(|| need("--projector-size"))?;
    if a.printed.len() != a.projected.len() || a.printed.len() < 3 {
        return Err(Error::Usage(format!(
            "--printed and --projected: {} and {} images; give one of each for at least 3 poses",
            a.printed.len(),
            a.projected.len()
        )));
    }
    let printed_board = board_arg(a.board, a.square)?;
    let rig = Rig::load(camera_rig)?;
    let camera = rig
        .cameras
        .first()
        .ok_or_else(|| Error::invalid(camera_rig, "cameras", "no camera"))?
        .clone();
    let pattern = ProjectedBoard {
        cols,
        rows,
        square_px,
        origin_px: nalgebra::Point2::new(ox, oy),
    };
    let (printed, missing_p) = detect_in_files(&a.printed, &printed_board)?;
    let (projected, missing_q) = detect_in_files(&a.projected, &pattern.board())?;
    for f in missing_p.iter().chain(&missing_q) {
        println!("no board found in {}", f.display());
    }
    let name = |f: &PathBuf| {
        f.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let views: Vec<Arch3dView> = a
        .printed
        .iter()
        .zip(&a.projected)
        .filter_map(|(pf, qf)| {
            let p = printed.views.iter().find(|v| v.name == name(pf))?;
            let q = projected.views.iter().find(|v| v.name == name(qf))?;
            Some(Arch3dView {
                printed: p.corners.clone(),
                projected: q.corners.clone(),
            })
        })
        .collect();
    let cal = calibrate_projector_arch3d(
        &camera.model,
        &printed_board,
        &pattern,
        &views,
        projector_size,
        &CameraOptions::default(),
    )?;
    let out = Rig {
        cameras: vec![camera.clone()],
        projector: Some(RigDevice {
            name: "proj".into(),
            model: cal.projector.model,
            t_scanner_device: camera.t_scanner_device * cal.t_proj_cam.inverse(),
        }),
        length_unit: rig.length_unit.clone(),
    };
    out.save(&a.output)?;
    let p = &cal.projector.model;
    println!(
        "{} poses, projector RMS {:.4} px: fx {:.3} fy {:.3} cx {:.3} cy {:.3} -> {}",
        views.len(),
        cal.rms_px,
        p.fx,
        p.fy,
        p.cx,
        p.cy,
        a.output.display()
    );
    Ok(())
}

fn chessboard_pattern(a: ChessboardPatternArgs) -> Result<()> {
    use arch3d_engine::calib::projector::ProjectedBoard;
    if !(a.square > 0.0 && a.square.is_finite()) {
        return Err(Error::Usage(format!(
            "--square must be positive, found {}",
            a.square
        )));
    }
    let b = ProjectedBoard {
        cols: a.board.0,
        rows: a.board.1,
        square_px: a.square,
        origin_px: nalgebra::Point2::new(a.origin.0, a.origin.1),
    };
    let (w, h) = a.projector;
    let last = b.corner(b.corner_count() - 1);
    if b.origin_px.x - a.square < 0.0
        || b.origin_px.y - a.square < 0.0
        || last.x + a.square > f64::from(w)
        || last.y + a.square > f64::from(h)
    {
        return Err(Error::Usage(
            "the board does not fit the projector image".into(),
        ));
    }
    let pixels: Vec<u8> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (y, x)))
        .map(|(y, x)| (b.intensity(f64::from(x), f64::from(y)) * 255.0) as u8)
        .collect();
    image::write_png_u8(&a.output, w, h, &pixels)?;
    println!(
        "{}x{} chessboard with {}x{} inner corners -> {}",
        w,
        h,
        a.board.0,
        a.board.1,
        a.output.display()
    );
    Ok(())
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
    let head = std::fs::read(&a.input).map_err(|e| Error::io(&a.input, e))?;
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
    fsutil::write_json(&a.output, &rep.to_json())?;
    println!("{}", rep.summary());
    Ok(())
}

/// The board of `--board COLSxROWS --square MM`, refusing a square that is not a positive length.
fn board_arg(board: (u32, u32), square: f64) -> Result<arch3d_engine::calib::Board> {
    if !(square > 0.0 && square.is_finite()) {
        return Err(Error::Usage(format!(
            "--square must be a positive length, found {square}"
        )));
    }
    Ok(arch3d_engine::calib::Board {
        cols: board.0,
        rows: board.1,
        square,
    })
}
