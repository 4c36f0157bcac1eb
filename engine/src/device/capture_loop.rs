//! The capture loop: drives any [`Scanner`] through a pattern sequence at each of a list of stage
//! positions and writes one `arch3d-capture/1` set per view.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::{Plate, Scanner, Stage};
use crate::capture::{manifest_json, Filters, ViewPose};
use crate::error::{Error, Result};
use crate::fsutil;
use crate::image::{write_png, GrayImage};
use crate::patterns::{Codec, DecodeParams};
use crate::stage::StageCalibration;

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
    /// How the stage is driven to each position.
    pub motion: StageMotion,
    /// The stage's calibration, when known: each manifest then records the view's
    /// `T_arch_scanner` by it (what `arch3d reconstruct --place` applies).
    pub stage_calibration: Option<StageCalibration>,
    /// The reconstruction filters written into each manifest.
    pub filters: Filters,
}

/// How the stage is driven to a position.
#[derive(Debug, Clone, PartialEq)]
pub struct StageMotion {
    /// Each position is reached from below on both axes: the stage first stops this many
    /// steps short of it, so the lead screws' backlash is taken up the same way at every view
    /// and at every stage-calibration position (0: straight there).
    pub approach_steps: i64,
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
                .ok_or_else(|| Error::Internal(format!("pattern frame {i} out of range")))?;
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
        let steps = move_to(scanner, *target, &plan.motion)?;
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
                    t_arch_scanner: plan
                        .stage_calibration
                        .as_ref()
                        .map(|c| c.t_arch_scanner(steps, plan.tilt_rad, plan.plate)),
                };
                let doc = manifest_json(
                    &plan.codec,
                    (pw, ph),
                    bit_depth,
                    &cams,
                    &plan.decode,
                    (Some(&pose), &plan.filters),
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

/// Moves to `target` from below on both axes (see [`StageMotion::approach_steps`]); the
/// stage's reported position once it has stopped.
pub fn move_to<S: Stage + ?Sized>(
    stage: &mut S,
    target: [i64; 2],
    motion: &StageMotion,
) -> Result<[i64; 2]> {
    if motion.approach_steps > 0 {
        let short = target.map(|t| t - motion.approach_steps);
        move_and_settle(stage, short, motion)?;
    }
    move_and_settle(stage, target, motion)
}

fn move_and_settle<S: Stage + ?Sized>(
    scanner: &mut S,
    target: [i64; 2],
    plan: &StageMotion,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::CaptureManifest;
    use crate::device::{Cameras, Projector, Stage, StageStatus};
    use crate::image::Pixels;
    use crate::patterns::Axes;

    /// A scanner whose camera sees the projector's frame 1:1 and whose stage needs `polls`
    /// status calls to stop (never, for `u32::MAX`).
    struct Mirror {
        shown: Vec<u8>,
        steps: [i64; 2],
        polls_left: u32,
        polls: u32,
    }

    impl Projector for Mirror {
        fn projector_size(&self) -> (u32, u32) {
            (32, 8)
        }
        fn show(&mut self, pixels: &[u8]) -> Result<()> {
            self.shown = pixels.to_vec();
            Ok(())
        }
    }

    impl Cameras for Mirror {
        fn camera_names(&self) -> Vec<String> {
            vec!["cam0".into()]
        }
        fn bit_depth(&self) -> u32 {
            8
        }
        fn capture(&mut self) -> Result<Vec<GrayImage>> {
            Ok(vec![GrayImage {
                width: 32,
                height: 8,
                pixels: Pixels::U8(self.shown.clone()),
            }])
        }
    }

    impl Stage for Mirror {
        fn start_move(&mut self, target_steps: [i64; 2]) -> Result<()> {
            self.steps = target_steps;
            self.polls_left = self.polls;
            Ok(())
        }
        fn status(&mut self) -> Result<StageStatus> {
            self.polls_left = self.polls_left.saturating_sub(1);
            Ok(StageStatus {
                steps: self.steps,
                moving: self.polls_left > 0,
            })
        }
        fn set_tilt(&mut self, _: f64) -> Result<()> {
            Ok(())
        }
        fn set_plate(&mut self, _: Plate) -> Result<()> {
            Ok(())
        }
    }

    fn plan() -> ScanPlan {
        ScanPlan {
            codec: Codec::GrayInverse {
                axes: Axes::Columns,
                step: 1,
            },
            decode: DecodeParams::default(),
            stage_steps: vec![[100, -20], [300, 40]],
            tilt_rad: 0.0,
            plate: Plate::Lower,
            motion: StageMotion {
                approach_steps: 0,
                settle_timeout: Duration::from_millis(200),
                poll_interval: Duration::from_millis(1),
            },
            stage_calibration: None,
            filters: Filters::default(),
        }
    }

    #[test]
    fn writes_one_readable_capture_per_view_with_the_reported_stage_position() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Mirror {
            shown: Vec::new(),
            steps: [0, 0],
            polls_left: 0,
            polls: 3,
        };
        let views = capture_views(&mut s, &plan(), dir.path(), &mut |_| {}).unwrap();
        assert_eq!(views.len(), 2);
        for (v, want) in views.iter().zip([[100, -20], [300, 40]]) {
            assert_eq!(v.stage_steps, want);
            let m = CaptureManifest::load(&v.manifest, dir.path()).unwrap();
            assert_eq!(m.view_pose.and_then(|p| p.stage_steps), Some(want.to_vec()));
            // The camera saw exactly what was shown: frame k is pattern k.
            let frame = crate::image::read_png(&m.cameras[0].files[3]).unwrap();
            let pattern = plan().codec.frame(3, 32, 8).unwrap().render(32, 8);
            assert_eq!(frame.pixels, Pixels::U8(pattern));
        }
    }

    #[test]
    fn a_stage_that_never_settles_stops_the_scan_and_leaves_no_partial_view() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Mirror {
            shown: Vec::new(),
            steps: [0, 0],
            polls_left: 0,
            polls: u32::MAX,
        };
        let e = capture_views(&mut s, &plan(), dir.path(), &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("did not reach [100, -20]"), "{e}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
