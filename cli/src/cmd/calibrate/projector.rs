//! `arch3d calibrate projector moreno-taubin|arch3d`: the projector as an inverse camera.

use std::path::PathBuf;

use arch3d_engine::calib::procam;
use arch3d_engine::calib::projector::ProjectedBoard;
use arch3d_engine::Result;
use clap::{Args, Subcommand};

use crate::cmd::{board_arg, compute_from, parse_point, parse_size, threads};

/// The two projector calibrations.
#[derive(Subcommand, Debug)]
pub(crate) enum ProjectorCommand {
    /// From Gray-code captures of a chessboard (Moreno–Taubin local homographies).
    MorenoTaubin(MorenoTaubinArgs),
    /// From camera images of a printed and a projected chessboard (the Arch3D paper's way).
    Arch3d(Arch3dArgs),
}

/// `calibrate projector moreno-taubin`.
#[derive(Args, Debug)]
pub(crate) struct MorenoTaubinArgs {
    /// One arch3d-capture/1 manifest per board pose (Gray code of columns and rows, with a
    /// white frame).
    #[arg(long, num_args = 1.., required = true)]
    captures: Vec<PathBuf>,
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

/// `calibrate projector arch3d`.
#[derive(Args, Debug)]
pub(crate) struct Arch3dArgs {
    /// The calibrated camera (its first camera is used).
    #[arg(long)]
    camera_rig: PathBuf,
    /// Camera images of the printed board, one per pose.
    #[arg(long, num_args = 1.., required = true)]
    printed: Vec<PathBuf>,
    /// Camera images of the projected board on paper over the printed one, same poses.
    #[arg(long, num_args = 1.., required = true)]
    projected: Vec<PathBuf>,
    /// Inner corners of the printed board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side of the printed board in millimetres.
    #[arg(long)]
    square: f64,
    /// Inner corners of the projected board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    pattern: (u32, u32),
    /// Square side of the projected board in projector pixels.
    #[arg(long)]
    pattern_square: f64,
    /// Projector pixel X,Y of the projected board's first inner corner.
    #[arg(long, value_parser = parse_point)]
    pattern_origin: (f64, f64),
    /// Projector size WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    projector_size: (u32, u32),
    /// Output rig (arch3d-rig/1: the camera and the projector).
    #[arg(short, long)]
    output: PathBuf,
}

/// Runs one projector calibration.
pub(crate) fn run(command: ProjectorCommand) -> Result<()> {
    match command {
        ProjectorCommand::MorenoTaubin(a) => moreno_taubin(a),
        ProjectorCommand::Arch3d(a) => arch3d(a),
    }
}

fn moreno_taubin(a: MorenoTaubinArgs) -> Result<()> {
    let board = board_arg(a.board, a.square)?;
    let compute = compute_from(a.compute.as_deref())?;
    let out = procam::projector_from_captures(
        &a.captures,
        &board,
        a.window,
        &compute,
        threads(),
        &mut |line| eprintln!("{line}"),
    )?;
    out.rig.save(&a.output)?;
    let pair = &out.calibration.pair;
    let p = &pair.right;
    println!(
        "{}, camera–projector RMS {:.4} px: projector fx {:.3} fy {:.3} cx {:.3} cy {:.3}, baseline {:.3} mm -> {}",
        arch3d_engine::words::count(out.calibration.poses_used, "pose"),
        pair.rms_px,
        p.fx,
        p.fy,
        p.cx,
        p.cy,
        pair.t_right_left.translation.vector.norm(),
        a.output.display()
    );
    Ok(())
}

fn arch3d(a: Arch3dArgs) -> Result<()> {
    if !(a.pattern_square > 0.0) {
        return Err(arch3d_engine::Error::Usage(format!(
            "--pattern-square must be positive, found {}",
            a.pattern_square
        )));
    }
    let printed_board = board_arg(a.board, a.square)?;
    let pattern = ProjectedBoard {
        cols: a.pattern.0,
        rows: a.pattern.1,
        square_px: a.pattern_square,
        origin_px: nalgebra::Point2::new(a.pattern_origin.0, a.pattern_origin.1),
    };
    let out = procam::projector_from_chessboards(
        &a.camera_rig,
        (&a.printed, &a.projected),
        &printed_board,
        &pattern,
        a.projector_size,
    )?;
    for f in &out.missing {
        println!("no board found in {}", f.display());
    }
    out.rig.save(&a.output)?;
    let p = &out.calibration.projector.model;
    println!(
        "{} poses, projector RMS {:.4} px: fx {:.3} fy {:.3} cx {:.3} cy {:.3} -> {}",
        out.poses_used,
        out.calibration.rms_px,
        p.fx,
        p.fy,
        p.cx,
        p.cy,
        a.output.display()
    );
    Ok(())
}
