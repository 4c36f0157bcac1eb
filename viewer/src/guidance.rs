//! The guidance screen: an implant planned on the CT of a simulated scan's arch and guided onto
//! the scan's mesh by the simulated robot — the plugins' `sim::guide` case and trial, which run
//! the engine's guidance loop (CT registration, robot calibration, pose, move, depth) — on a
//! worker thread. It shows the planned and the current drill axis over the arch, the entry,
//! apex and angle deviations as numbers and bars, the distance to go on the manual depth slide,
//! and STOP at the planned depth.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{channel, Receiver};

use arch3d_engine::device::DepthCue;
use arch3d_engine::guide::{Deviations, GuideProgress, TrialRecord};
use arch3d_plugins::sim::guide::guide_on_scan;

/// The accuracy the guidance is held to (the means: entry 0.3 mm, apex 0.35 mm, angle
/// 0.5°): a bar is full there and turns red beyond.
const LIMITS: [f64; 3] = [0.3, 0.35, 0.5];

/// Drawn length of the axes beyond the implant, mm.
const AXIS_OVERHANG_MM: f64 = 6.0;

enum Event {
    Progress(GuideProgress),
    Finished(Result<TrialRecord, String>),
}

/// What the guidance has shown so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GuidanceState {
    /// The planned entry and apex, arch frame (mm).
    pub planned: Option<([f64; 3], [f64; 3])>,
    /// The drill axis as the encoders read it: point and unit direction (arch frame).
    pub axis: Option<([f64; 3], [f64; 3])>,
    /// Deviations drilled along that axis to the planned depth (the robot's model).
    pub deviations: Option<Deviations>,
    /// Distance to the planned depth, mm.
    pub to_go_mm: Option<f64>,
    /// The slide's reading, mm.
    pub slide_mm: Option<f64>,
    /// The cue the dentist sees.
    pub cue: Option<DepthCue>,
    /// The drill's tip, arch frame (mm).
    pub tip: Option<[f64; 3]>,
    /// The trial's record once done: the deviations against the simulator's truth.
    pub finished: Option<TrialRecord>,
    /// Why the guidance stopped, if it did.
    pub stopped: Option<String>,
}

/// The panel.
#[derive(Default)]
pub struct GuidancePanel {
    events: Option<Receiver<Event>>,
    /// What the last or current guidance showed.
    pub state: GuidanceState,
}

impl GuidancePanel {
    /// Whether `folder` is a simulated scan with a mesh (the simulated robot needs its arch).
    pub fn available(folder: &Path) -> bool {
        folder.join("sim.json").is_file() && folder.join("arch.stl").is_file()
    }

    /// Whether a guidance is running.
    pub fn running(&self) -> bool {
        self.events.is_some()
    }

    /// Starts guiding an implant onto the scan in `folder`.
    pub fn start(&mut self, folder: &Path, ctx: &egui::Context) {
        let (tx, rx) = channel();
        let folder = folder.to_path_buf();
        let repaint = ctx.clone();
        std::thread::spawn(move || {
            let send = |e| {
                let _ = tx.send(e);
                repaint.request_repaint();
            };
            let result = run(&folder, &mut |p| send(Event::Progress(p)));
            send(Event::Finished(result));
        });
        self.state = GuidanceState::default();
        self.events = Some(rx);
    }

    /// Takes in what the guidance reported.
    pub fn poll(&mut self) {
        let Some(rx) = &self.events else {
            return;
        };
        let mut done = false;
        while let Ok(e) = rx.try_recv() {
            let s = &mut self.state;
            match e {
                Event::Progress(GuideProgress::Moving { .. }) => {}
                Event::Progress(GuideProgress::Holding {
                    entry_arch_mm,
                    apex_arch_mm,
                    axis_point_arch_mm,
                    axis_direction_arch,
                    deviations,
                }) => {
                    s.planned = Some((entry_arch_mm, apex_arch_mm));
                    s.axis = Some((axis_point_arch_mm, axis_direction_arch));
                    s.deviations = Some(deviations);
                }
                Event::Progress(GuideProgress::Drilling {
                    to_go_mm,
                    slide_mm,
                    cue,
                    tip_arch_mm,
                }) => {
                    s.to_go_mm = Some(to_go_mm);
                    s.slide_mm = Some(slide_mm);
                    s.cue = Some(cue);
                    s.tip = Some(tip_arch_mm);
                }
                Event::Finished(Ok(record)) => {
                    s.finished = Some(record);
                    done = true;
                }
                Event::Finished(Err(m)) => {
                    s.stopped = Some(m);
                    done = true;
                }
            }
        }
        if done {
            self.events = None;
        }
    }

    /// Line segments for the 3D view: the planned axis (white, the implant itself brighter)
    /// and the current one (cyan), its tip marked.
    pub fn segments(&self) -> Vec<crate::render::Segment> {
        let f = |p: [f64; 3]| p.map(|v| v as f32);
        let mut out = Vec::new();
        if let Some((entry, apex)) = self.state.planned {
            let (e, a) = (nalgebra::Point3::from(entry), nalgebra::Point3::from(apex));
            let d = (a - e).normalize();
            let before = e - d * AXIS_OVERHANG_MM;
            out.push((f(before.coords.into()), f(entry), [150, 150, 150, 255]));
            out.push((f(entry), f(apex), [255, 255, 255, 255]));
        }
        if let (Some((point, dir)), Some((entry, apex))) = (self.state.axis, self.state.planned) {
            let (p, d) = (nalgebra::Point3::from(point), nalgebra::Vector3::from(dir));
            // From above the entry to the planned apex's depth along the axis.
            let reach = (nalgebra::Point3::from(apex) - p).dot(&d);
            let start = (nalgebra::Point3::from(entry) - p).dot(&d) - AXIS_OVERHANG_MM;
            out.push((
                f((p + d * start).coords.into()),
                f((p + d * reach).coords.into()),
                [60, 220, 255, 255],
            ));
            if let Some(tip) = self.state.tip {
                let t = nalgebra::Point3::from(tip);
                for axis in [nalgebra::Vector3::x(), nalgebra::Vector3::y()] {
                    out.push((
                        f((t - axis * 0.5).coords.into()),
                        f((t + axis * 0.5).coords.into()),
                        [255, 200, 40, 255],
                    ));
                }
            }
        }
        out
    }

    /// Draws the panel for the scan in `folder` (if a simulated one is open).
    pub fn ui(&mut self, ui: &mut egui::Ui, folder: Option<&PathBuf>) {
        self.poll();
        ui.heading("Guidance");
        let Some(folder) = folder.filter(|f| Self::available(f)) else {
            ui.label("Open a simulated scan folder (arch3d demo, arch3d scan --plugin sim) to guide an implant onto it.");
            return;
        };
        if ui
            .add_enabled(
                !self.running(),
                egui::Button::new("Guide an implant (simulated robot)"),
            )
            .clicked()
        {
            self.start(folder, ui.ctx());
        }
        if self.running() && self.state.planned.is_none() {
            ui.label("registering the CT, calibrating the robot, finding the pose …");
        }
        let s = &self.state;
        if let Some(d) = s.deviations {
            ui.label("Along the held axis, to the planned depth:");
            deviation_bars(ui, &d);
        }
        if let (Some(to_go), Some(slide)) = (s.to_go_mm, s.slide_mm) {
            ui.label(format!("slide {slide:.2} mm; to go {to_go:.2} mm"));
            let planned = slide + to_go;
            ui.add(
                egui::ProgressBar::new((slide / planned.max(1e-6)).clamp(0.0, 1.0) as f32)
                    .text("depth"),
            );
        }
        match s.cue {
            Some(DepthCue::Stop) => {
                ui.label(
                    egui::RichText::new("STOP")
                        .size(28.0)
                        .strong()
                        .color(egui::Color32::from_rgb(230, 50, 40)),
                );
            }
            Some(DepthCue::Near) => {
                ui.colored_label(
                    egui::Color32::from_rgb(240, 190, 40),
                    "slow: the planned depth is near",
                );
            }
            Some(DepthCue::Advance) => {
                ui.label("advance the slide");
            }
            _ => {}
        }
        if let Some(r) = &s.finished {
            ui.separator();
            ui.label(format!(
                "implant at site {} placed; against the simulator's truth:",
                r.fdi
            ));
            deviation_bars(ui, &r.deviations);
            ui.label(format!(
                "CT registered to {:.3} mm RMS, robot calibrated to {:.3} mm",
                r.ct_registration_mm, r.calibration_rms_mm[1]
            ));
        }
        if let Some(m) = &s.stopped {
            ui.colored_label(
                egui::Color32::from_rgb(220, 70, 60),
                format!("guidance stopped: {m}"),
            );
        }
    }
}

/// Entry, apex and angle as numbers and bars scaled to [`LIMITS`].
fn deviation_bars(ui: &mut egui::Ui, d: &Deviations) {
    for ((label, value, unit), limit) in [
        ("entry", d.entry_mm, "mm"),
        ("apex", d.apex_mm, "mm"),
        ("angle", d.angle_deg, "°"),
    ]
    .into_iter()
    .zip(LIMITS)
    {
        let share = (value / limit) as f32;
        let colour = if share <= 1.0 {
            egui::Color32::from_rgb(60, 170, 90)
        } else {
            egui::Color32::from_rgb(220, 70, 60)
        };
        ui.add(
            egui::ProgressBar::new(share.min(1.0))
                .fill(colour)
                .text(format!("{label} {value:.3} {unit} (of {limit} {unit})")),
        );
    }
}

/// The case of the scan in `folder` guided on the simulated robot (as `arch3d demo` does).
fn run(folder: &Path, progress: &mut dyn FnMut(GuideProgress)) -> Result<TrialRecord, String> {
    let compute =
        arch3d_engine::kernels::Compute::select(arch3d_engine::kernels::ComputeMode::Auto)
            .map_err(|e| e.to_string())?;
    guide_on_scan(folder, &compute, progress).map_err(|e| e.to_string())
}
