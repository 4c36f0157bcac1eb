//! The *Scan* panel: a plugin scanner (the simulator) run from capture to mesh by the plugins'
//! [`scan_to_mesh`] on a worker thread, a progress bar per stage, cancellable; each view is
//! handed to the viewer as it is reconstructed and placed, and the scan folder opens when it is
//! done. A cancelled or failed scan's folder is removed: nothing half written
//! is left to be mistaken for a scan.

use std::path::PathBuf;
use std::sync::mpsc::{channel, Receiver};

use arch3d_engine::device::CaptureProgress;
use arch3d_engine::fsutil::JobFolder;
use arch3d_engine::io::Model;
use arch3d_engine::register::GraphProgress;
use arch3d_engine::scan::{self, Cancel, PipelineOptions, PipelineProgress};
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::live::{scan_to_mesh, LiveProgress, LiveScan};
use arch3d_plugins::sim::rig::Preset;
use arch3d_plugins::sim::scan::{SimProgress, SimScanConfig};

/// The stages shown, in order.
pub const STAGES: [&str; 5] = [
    "stage calibration",
    "capture",
    "reconstruction",
    "registration",
    "fusion",
];

/// A scan running on its thread.
struct Job {
    events: Receiver<Event>,
    cancel: Cancel,
    /// The scan's folder, made for it (removed when the scan does not finish).
    folder: JobFolder,
    /// Share done of each of [`STAGES`].
    done: [f32; 5],
}

enum Event {
    /// Shares done of each stage.
    Stages([f32; 5]),
    /// A view reconstructed and placed by the stage.
    View(Model),
    Finished(Result<(), String>),
}

/// The panel's settings and its running scan.
pub struct ScanPanel {
    /// The arch to scan.
    pub jaw: Jaw,
    /// Views along it.
    pub views: usize,
    /// Seed of the simulated arch.
    pub seed: u64,
    /// The simulated rig: the modern one, or the Arch3D paper's small cameras (a quick scan).
    pub preset: Preset,
    /// Folder the scans go into (each in a numbered subfolder).
    pub folder: String,
    job: Option<Job>,
    /// Views reconstructed since the viewer last took them ([`Self::take_views`]).
    arrived: Vec<Model>,
}

impl Default for ScanPanel {
    fn default() -> Self {
        Self {
            jaw: Jaw::Lower,
            views: 10,
            seed: 1,
            preset: Preset::Modern,
            folder: "out/viewer-scans".into(),
            job: None,
            arrived: Vec::new(),
        }
    }
}

/// What a frame of the panel asks of the viewer.
pub enum ScanOutcome {
    /// Nothing yet.
    Running,
    /// The scan is done: open this folder.
    Open(PathBuf),
    /// The scan stopped: say this.
    Stopped(String),
}

impl ScanPanel {
    /// Whether a scan is running.
    pub fn running(&self) -> bool {
        self.job.is_some()
    }

    /// Shares done of each of [`STAGES`], while a scan runs.
    pub fn progress(&self) -> Option<[f32; 5]> {
        self.job.as_ref().map(|j| j.done)
    }

    /// Starts a scan into a new numbered folder under [`Self::folder`].
    pub fn start(&mut self, ctx: &egui::Context) -> Result<(), String> {
        if self.job.is_some() {
            return Err("a scan is running".into());
        }
        let parent = PathBuf::from(&self.folder);
        std::fs::create_dir_all(&parent).map_err(|e| format!("{}: {e}", parent.display()))?;
        let output = (0..10_000)
            .map(|k| parent.join(format!("scan_{k:03}")))
            .find(|p| !p.exists())
            .ok_or_else(|| format!("{}: no free scan_NNN folder", parent.display()))?;
        let folder = JobFolder::new(&output).map_err(|e| e.to_string())?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let live = LiveScan {
            config: SimScanConfig {
                preset: self.preset,
                ..SimScanConfig::new(self.jaw, self.views.max(2), self.seed)
            },
            output: output.clone(),
            stage: None,
            pipeline: PipelineOptions {
                registration: Some(scan::ScanRegistrationOptions::default()),
                threads,
                ..Default::default()
            },
        };
        let (tx, events) = channel();
        let cancel = Cancel::new();
        let flag = cancel.clone();
        let repaint = ctx.clone();
        std::thread::spawn(move || {
            let compute =
                arch3d_engine::kernels::Compute::select(arch3d_engine::kernels::ComputeMode::Auto);
            let mut done = [0.0; 5];
            let result = compute.map_err(|e| e.to_string()).and_then(|compute| {
                scan_to_mesh(
                    &live,
                    compute,
                    &mut |p| {
                        advance(&mut done, p);
                        let _ = tx.send(Event::Stages(done));
                        if let LiveProgress::Pipeline(PipelineProgress::Views(
                            scan::Progress::Views { done, points, .. },
                        )) = p
                        {
                            let name = live.output.join(format!("view_{:03} (live)", done - 1));
                            let _ = tx.send(Event::View(Model::of_cloud(&name, points)));
                        }
                        repaint.request_repaint();
                    },
                    &flag,
                )
                .map(|_| ())
                .map_err(|e| e.to_string())
            });
            let _ = tx.send(Event::Finished(result));
            repaint.request_repaint();
        });
        self.job = Some(Job {
            events,
            cancel,
            folder,
            done: [0.0; 5],
        });
        Ok(())
    }

    /// The views reconstructed since the last call, each placed in the arch frame by the stage
    /// (before registration), for the viewer to show as they come.
    pub fn take_views(&mut self) -> Vec<Model> {
        std::mem::take(&mut self.arrived)
    }

    /// Asks the running scan to stop (at its next frame or view).
    pub fn cancel(&self) {
        if let Some(job) = &self.job {
            job.cancel.cancel();
        }
    }

    /// Takes in what the scan reported; the outcome once it has finished.
    pub fn poll(&mut self) -> ScanOutcome {
        let Some(job) = self.job.as_mut() else {
            return ScanOutcome::Running;
        };
        let mut finished = None;
        while let Ok(event) = job.events.try_recv() {
            match event {
                Event::Stages(done) => job.done = done,
                Event::View(model) => self.arrived.push(model),
                Event::Finished(r) => finished = Some(r),
            }
        }
        let Some(result) = finished else {
            return ScanOutcome::Running;
        };
        let Some(job) = self.job.take() else {
            return ScanOutcome::Running;
        };
        match result {
            Ok(()) => ScanOutcome::Open(job.folder.path),
            Err(e) => {
                let message = format!("scan into {} stopped: {e}", job.folder.path.display());
                job.folder.discard();
                ScanOutcome::Stopped(message)
            }
        }
    }

    /// Draws the panel; what the viewer should do about a finished scan.
    pub fn ui(&mut self, ui: &mut egui::Ui) -> ScanOutcome {
        let outcome = self.poll();
        ui.heading("Scan");
        let idle = !self.running();
        ui.add_enabled_ui(idle, |ui| {
            ui.horizontal(|ui| {
                ui.radio_value(&mut self.jaw, Jaw::Lower, "lower");
                ui.radio_value(&mut self.jaw, Jaw::Upper, "upper");
            });
            ui.horizontal(|ui| {
                for (name, preset) in Preset::ALL {
                    ui.radio_value(&mut self.preset, preset, name);
                }
            });
            ui.add(egui::Slider::new(&mut self.views, 2..=16).text("views"));
            ui.add(egui::DragValue::new(&mut self.seed).prefix("seed "));
            ui.add(egui::TextEdit::singleline(&mut self.folder).hint_text("folder for the scans"));
        });
        let mut started = Ok(());
        ui.horizontal(|ui| {
            if ui
                .add_enabled(idle, egui::Button::new("Scan with the simulator"))
                .clicked()
            {
                started = self.start(ui.ctx());
            }
            if ui.add_enabled(!idle, egui::Button::new("Cancel")).clicked() {
                self.cancel();
            }
        });
        if let Some(done) = self.progress() {
            for (label, share) in STAGES.iter().zip(done) {
                ui.add(egui::ProgressBar::new(share).text(*label));
            }
        }
        match started {
            Err(e) => ScanOutcome::Stopped(e),
            Ok(()) => outcome,
        }
    }
}

/// Moves the stage shares on by `p`.
fn advance(done: &mut [f32; 5], p: LiveProgress<'_>) {
    let share = |a: usize, b: usize| a as f32 / b.max(1) as f32;
    match p {
        LiveProgress::StageTarget { done: d, of } => done[0] = 0.9 * share(d, of),
        LiveProgress::StageSolve => done[0] = 1.0,
        LiveProgress::Capture(SimProgress::Scene) => done[0] = 1.0,
        LiveProgress::Capture(SimProgress::Capture(CaptureProgress::Moving { view, views })) => {
            done[0] = 1.0;
            done[1] = share(view, views);
        }
        LiveProgress::Capture(_) => {}
        LiveProgress::Pipeline(PipelineProgress::Views(scan::Progress::Views {
            done: d,
            of,
            ..
        })) => {
            done[1] = 1.0;
            done[2] = share(d, of);
        }
        LiveProgress::Pipeline(PipelineProgress::Registration(GraphProgress::Pairs {
            done: d,
            of,
        })) => {
            done[2] = 1.0;
            done[3] = 0.9 * share(d, of);
        }
        LiveProgress::Pipeline(PipelineProgress::Registration(GraphProgress::Refining)) => {
            done[3] = done[3].max(0.9)
        }
        LiveProgress::Pipeline(PipelineProgress::Fusion(_)) => {
            done[2] = 1.0;
            done[3] = 1.0;
            done[4] = (done[4] + 0.25).min(0.95);
        }
    }
}
