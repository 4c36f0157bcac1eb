//! The command line, one module per command family: each handler parses its arguments, calls
//! the engine, and prints what it did. Shared here: the top-level parser, the dispatch, and the
//! argument helpers every family uses.

mod bench;
mod bench_attitude;
mod calibrate;
mod external;
mod fuse;
mod guide;
mod handheld;
mod patterns;
mod plan;
mod reconstruct;
mod register;
mod report;
mod robot;
mod serve;
mod sim;
mod sim_handheld;
mod sim_robot;

use std::path::Path;

use arch3d_engine::kernels::{Compute, ComputeMode};
use arch3d_engine::{Error, Result};
use clap::{Parser, Subcommand};

/// arch3d: structured-light dental arch scanning and guided implant drilling.
#[derive(Parser, Debug)]
#[command(name = "arch3d", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The top-level commands.
#[derive(Subcommand, Debug)]
enum Command {
    /// Write the projector images of a pattern codec as PNG files.
    Patterns(patterns::PatternsArgs),
    /// Write the chessboard a projector shows for the Arch3D projector calibration, as PNG.
    ChessboardPattern(patterns::ChessboardPatternArgs),
    /// Reconstruct a point cloud from a capture set and a rig.
    Reconstruct(reconstruct::ReconstructArgs),
    /// Rig files: import an OpenCV calibration.
    #[command(subcommand)]
    Rig(reconstruct::RigCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Calibrations; each writes an arch3d-rig/1 file.
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
    /// Register one cloud onto another (ICP): writes arch3d-pose/1.
    Register(register::RegisterArgs),
    /// Register every view together (pairwise ICP, then one joint refinement): writes
    /// arch3d-view-poses/1.
    RegisterViews(register::RegisterViewsArgs),
    /// Reconstruct, place, register and fuse captured views into one mesh (STL, PLY, GLB).
    Fuse(fuse::FuseArgs),
    /// Scan with a plugin scanner from capture to mesh (the simulator: --plugin sim).
    Scan(fuse::ScanArgs),
    /// Reports on reconstructions.
    #[command(subcommand)]
    Report(report::ReportCommand),
    /// Implant plans.
    #[command(subcommand)]
    Plan(plan::PlanCommand),
    /// The implant robot: its description and calibration.
    #[command(subcommand)]
    Robot(robot::RobotCommand),
    /// Guide an implant drill on the robot to a planned implant, or run trials of random
    /// plans on simulated arches (--trials).
    Guide(guide::GuideArgs),
    /// Serve the engine to a CAD host: JSON-RPC 2.0 over standard input and output, framed as
    /// the Language Server Protocol frames it (docs/protocol.md).
    Serve(serve::ServeArgs),
    /// The simulated scanner.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Simulate a lower arch, reconstruct every view, merge by stage position, report trueness.
    Demo(sim::DemoArgs),
    /// The Tele-3D handheld laser scanner.
    #[command(subcommand)]
    Handheld(handheld::HandheldCommand),
}

/// Runs one command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Patterns(a) => patterns::patterns(a),
        Command::ChessboardPattern(a) => patterns::chessboard_pattern(a),
        Command::Reconstruct(a) => reconstruct::reconstruct(a),
        Command::Rig(c) => reconstruct::rig(c),
        Command::Bench(c) => bench::run(c),
        Command::Calibrate(c) => calibrate::run(c),
        Command::Register(a) => register::register(a),
        Command::RegisterViews(a) => register::register_views(a),
        Command::Fuse(a) => fuse::fuse(a),
        Command::Scan(a) => fuse::scan_command(a),
        Command::Report(c) => report::run(c),
        Command::Plan(c) => plan::run(c),
        Command::Robot(c) => robot::run(c),
        Command::Guide(a) => guide::guide_command(a),
        Command::Serve(a) => serve::serve(a),
        Command::Sim(c) => sim::run(c),
        Command::Demo(a) => sim::demo(a),
        Command::Handheld(c) => handheld::run(c),
    }
}

/// Parses `WIDTHxHEIGHT` (both positive).
pub(crate) fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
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

/// Creates `dir`, refusing a non-empty one unless `force`.
pub(crate) fn prepare_output_dir(dir: &Path, force: bool) -> Result<()> {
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

/// The compute path of `--compute` (or `ARCH3D_COMPUTE`, or auto).
pub(crate) fn compute_from(flag: Option<&str>) -> Result<Compute> {
    let mode = match flag {
        Some(s) => s.parse::<ComputeMode>()?,
        None => ComputeMode::from_env()?,
    };
    Ok(Compute::select(mode)?)
}

/// Worker threads: every core.
pub(crate) fn threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The board of `--board COLSxROWS --square MM`, refusing a square that is not a positive length.
pub(crate) fn board_arg(board: (u32, u32), square: f64) -> Result<arch3d_engine::calib::Board> {
    if !(square > 0.0 && square.is_finite()) {
        return Err(Error::Usage(format!(
            "--square must be a positive length, found {square}"
        )));
    }
    // A printed or projected board has a few dozen inner corners a side; a larger count is a
    // typing error, and would size the detector's buffers by it.
    const MAX_SIDE: u32 = 200;
    if board.0 < 2 || board.1 < 2 || board.0 > MAX_SIDE || board.1 > MAX_SIDE {
        return Err(Error::Usage(format!(
            "--board {}x{}: each side counts 2 to {MAX_SIDE} inner corners (a board of 10x7 squares has 9x6)",
            board.0, board.1
        )));
    }
    Ok(arch3d_engine::calib::Board {
        cols: board.0,
        rows: board.1,
        square,
    })
}

/// Parses `X,Y`.
pub(crate) fn parse_point(s: &str) -> std::result::Result<(f64, f64), String> {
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
