//! `arch3d patterns` and `arch3d chessboard-pattern`: the images a projector shows.

use std::path::PathBuf;

use arch3d_engine::formats::Versioned;
use arch3d_engine::patterns::{Axes, Codec, PatternsListing, ProjectorSize};
use arch3d_engine::{formats, image, Error, Result};
use clap::{Args, ValueEnum};

use super::{parse_point, parse_size, prepare_output_dir};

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
pub(crate) struct PatternsArgs {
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
    /// gray-inverse, gray-reference: projector pixels per pattern pixel (OpenCV's
    /// graycode_step).
    #[arg(long, default_value_t = 1)]
    step: u32,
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
pub(crate) struct ChessboardPatternArgs {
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

fn codec_from(a: &PatternsArgs) -> Result<Codec> {
    let axes = match a.axes {
        AxesArg::Columns => Axes::Columns,
        AxesArg::Rows => Axes::Rows,
        AxesArg::Both => Axes::Both,
    };
    let codec = match a.codec {
        CodecName::GrayInverse => Codec::GrayInverse { axes, step: a.step },
        CodecName::GrayReference => Codec::GrayReference {
            axes,
            skip_lsb: a.skip_lsb,
            step: a.step,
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

/// `arch3d patterns`.
pub(crate) fn patterns(a: PatternsArgs) -> Result<()> {
    let codec = codec_from(&a)?;
    let (w, h) = a.projector;
    prepare_output_dir(&a.output, a.force)?;
    let n = codec.frame_count(w, h);
    let bar = indicatif::ProgressBar::new(u64::from(n));
    let mut names = Vec::new();
    for i in 0..n {
        let frame = codec
            .frame(i, w, h)
            .ok_or_else(|| Error::Internal(format!("frame {i} out of range")))?;
        let name = format!("{i:02}-{}.png", frame.name);
        image::write_png_u8(&a.output.join(&name), w, h, &frame.render(w, h))?;
        names.push(name);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let listing = PatternsListing {
        format: PatternsListing::FORMAT.into(),
        codec: codec.clone(),
        projector: ProjectorSize {
            width: w,
            height: h,
        },
        frames: names,
    };
    formats::write(&a.output.join("patterns.json"), &listing)?;
    println!(
        "wrote {n} frames of {} for a {w}x{h} projector to {}",
        codec.name(),
        a.output.display()
    );
    Ok(())
}

/// `arch3d chessboard-pattern`.
pub(crate) fn chessboard_pattern(a: ChessboardPatternArgs) -> Result<()> {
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
