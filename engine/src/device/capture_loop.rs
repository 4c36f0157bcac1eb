//! The capture loop: drives any [`Scanner`] through a pattern sequence at each of a list of stage
//! positions and writes one `arch3d-capture/1` set per view.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::{Plate, Scanner};
use crate::capture::{manifest_json, ViewPose};
use crate::error::{Error, Result};
use crate::fsutil;
use crate::image::{write_png, GrayImage};
use crate::patterns::{Codec, DecodeParams};

/// What to capture.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanPlan {
    /// The pattern sequence shown at every view.
    pub codec: Codec,
    /// Decoder thresholds written into each manifest.
    pub decode: DecodeParams,
    /// Stage positions, motor steps (x, y), one view each.
    pub stage_steps: Vec<[i64; 2]>,
    /// Lateral tilt of the head, radians.
    pub tilt_rad: f64,
    /// Plate orientation.
    pub plate: Plate,
    /// Longest wait for the stage to stop after a move.
    pub settle_timeout: Duration,
    /// Pause between two stage polls.
    pub poll_interval: Duration,
}

/// One captured view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewCapture {
    /// Its manifest.
    pub manifest: PathBuf,
    /// The stage position the stage reported once it had stopped, motor steps.
    pub stage_steps: [i64; 2],
}

/// Progress of [`capture_views`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureProgress {
    /// The stage is moving to view `view` (0-based) of `views`.
    Moving {
        /// This view.
        view: usize,
        /// All views.
        views: usize,
    },
    /// Frame `frame` of `frames` of the current view was captured.
    Frame {
        /// This frame.
        frame: u32,
        /// Frames per view.
        frames: u32,
    },
}

/// Captures every view of `plan` into `out_dir/view_NNN/` (`capture.json` + one folder of PNG
/// frames per camera). Each view is written into a hidden folder first and renamed when whole,
/// so an interrupted scan leaves only complete views behind.
pub fn capture_views<S: Scanner + ?Sized>(
    scanner: &mut S,
    plan: &ScanPlan,
    out_dir: &Path,
    progress: &mut dyn FnMut(CaptureProgress),
) -> Result<Vec<ViewCapture>> {
    let (pw, ph) = scanner.projector_size();
    plan.codec
        .validate()
        .map_err(|m| Error::Usage(format!("codec {}: {m}", plan.codec.name())))?;
    let frames = plan.codec.frame_count(pw, ph);
    let patterns: Vec<(String, Vec<u8>)> = (0..frames)
        .map(|i| {
            let f = plan
                .codec
                .frame(i, pw, ph)
                .ok_or_else(|| Error::Usage(format!("pattern frame {i} out of range")))?;
            Ok((format!("{i:02}-{}.png", f.name), f.render(pw, ph)))
        })
        .collect::<Result<_>>()?;
    let names = scanner.camera_names();
    let bit_depth = scanner.bit_depth();
    scanner.set_plate(plan.plate)?;
    scanner.set_tilt(plan.tilt_rad)?;
    let mut views = Vec::with_capacity(plan.stage_steps.len());
    for (v, target) in plan.stage_steps.iter().enumerate() {
        progress(CaptureProgress::Moving {
            view: v,
            views: plan.stage_steps.len(),
        });
        let steps = move_and_settle(scanner, *target, plan)?;
        let dir_name = format!("view_{v:03}");
        let final_dir = out_dir.join(&dir_name);
        let partial = out_dir.join(format!(".{dir_name}.partial"));
        if final_dir.exists() {
            return Err(Error::Usage(format!(
                "{} exists already; capture into an empty folder",
                final_dir.display()
            )));
        }
        let result = capture_one_view(scanner, &patterns, &names, bit_depth, &partial, progress)
            .and_then(|cams| {
                let pose = ViewPose {
                    stage_steps: Some(steps.to_vec()),
                    t_arch_scanner: None,
                };
                let doc = manifest_json(
                    &plan.codec,
                    (pw, ph),
                    bit_depth,
                    &cams,
                    &plan.decode,
                    Some(&pose),
                );
                fsutil::write_json(&partial.join("capture.json"), &doc)?;
                std::fs::rename(&partial, &final_dir).map_err(|e| Error::io(&final_dir, e))
            });
        if let Err(e) = result {
            let _ = std::fs::remove_dir_all(&partial);
            return Err(e);
        }
        views.push(ViewCapture {
            manifest: final_dir.join("capture.json"),
            stage_steps: steps,
        });
    }
    Ok(views)
}

fn move_and_settle<S: Scanner + ?Sized>(
    scanner: &mut S,
    target: [i64; 2],
    plan: &ScanPlan,
) -> Result<[i64; 2]> {
    scanner.start_move(target)?;
    let start = Instant::now();
    loop {
        let status = scanner.status()?;
        if !status.moving {
            return Ok(status.steps);
        }
        if start.elapsed() > plan.settle_timeout {
            return Err(Error::Device(format!(
                "the stage did not reach {target:?} within {:.1} s (at {:?})",
                plan.settle_timeout.as_secs_f64(),
                status.steps
            )));
        }
        std::thread::sleep(plan.poll_interval);
    }
}

fn capture_one_view<S: Scanner + ?Sized>(
    scanner: &mut S,
    patterns: &[(String, Vec<u8>)],
    names: &[String],
    bit_depth: u32,
    dir: &Path,
    progress: &mut dyn FnMut(CaptureProgress),
) -> Result<Vec<(String, Vec<String>)>> {
    for name in names {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    }
    let mut cams: Vec<(String, Vec<String>)> =
        names.iter().map(|n| (n.clone(), Vec::new())).collect();
    for (i, (file, pixels)) in patterns.iter().enumerate() {
        scanner.show(pixels)?;
        let images = scanner.capture()?;
        if images.len() != names.len() {
            return Err(Error::Device(format!(
                "{} frames from {} cameras",
                images.len(),
                names.len()
            )));
        }
        for ((name, list), image) in cams.iter_mut().zip(&images) {
            check_bits(image, bit_depth, name)?;
            let rel = format!("{name}/{file}");
            write_png(&dir.join(&rel), image, bit_depth)?;
            list.push(rel);
        }
        progress(CaptureProgress::Frame {
            frame: i as u32 + 1,
            frames: patterns.len() as u32,
        });
    }
    Ok(cams)
}

fn check_bits(image: &GrayImage, bit_depth: u32, camera: &str) -> Result<()> {
    let want = if bit_depth == 8 { 8 } else { 16 };
    if image.sample_bits() != want {
        return Err(Error::Device(format!(
            "camera {camera} returned {}-bit samples for bit depth {bit_depth}",
            image.sample_bits()
        )));
    }
    Ok(())
}
