//! Fusing a scan again without the views a person has unticked: the engine's
//! [`scan::refuse`] run on a worker thread from the scan folder's record, at the poses the views
//! were fused at. The mesh and its record go into a new `refused_NNN/` folder of the scan
//! (written only once the fusion has finished: a failed or cancelled one leaves nothing).

use std::path::PathBuf;
use std::sync::mpsc::{channel, Receiver};

use arch3d_engine::io::{ScanMetadata, VertexColours};
use arch3d_engine::scan::{self, Cancel, PipelineProgress, ScanRecord};

/// What a fusion running on its thread reports.
enum Event {
    /// Share done (reconstruction to 0.5, fusion after).
    Done(f32),
    Finished(Result<PathBuf, String>),
}

/// A fusion running on its thread.
pub struct Refusing {
    events: Receiver<Event>,
    cancel: Cancel,
    /// Share done.
    pub done: f32,
}

/// What a frame of a running fusion asks of the viewer.
pub enum RefuseOutcome {
    /// Still fusing.
    Running,
    /// Done: open this mesh.
    Open(PathBuf),
    /// It stopped: say this.
    Stopped(String),
}

impl Refusing {
    /// Starts fusing the views `keep` of `record` (the record of scan folder `folder`).
    pub fn start(
        record: &ScanRecord,
        folder: PathBuf,
        keep: Vec<usize>,
        ctx: &egui::Context,
    ) -> Self {
        let (tx, events) = channel();
        let cancel = Cancel::new();
        let flag = cancel.clone();
        let record = record.clone();
        let repaint = ctx.clone();
        std::thread::spawn(move || {
            let views = keep.len();
            let result = (|| -> arch3d_engine::Result<PathBuf> {
                let compute = arch3d_engine::kernels::Compute::select(
                    arch3d_engine::kernels::ComputeMode::Auto,
                )?;
                let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
                let result = scan::refuse(
                    &record,
                    &keep,
                    (compute, threads),
                    (
                        &mut |p| {
                            let share = match p {
                                PipelineProgress::Views(scan::Progress::Views { done, .. }) => {
                                    0.5 * done as f32 / views.max(1) as f32
                                }
                                _ => 0.75,
                            };
                            let _ = tx.send(Event::Done(share));
                            repaint.request_repaint();
                        },
                        &flag,
                    ),
                )?;
                write_refused(&record, &keep, &folder, &result)
            })();
            let _ = tx.send(Event::Finished(result.map_err(|e| e.to_string())));
            repaint.request_repaint();
        });
        Self {
            events,
            cancel,
            done: 0.0,
        }
    }

    /// Asks the fusion to stop.
    pub fn cancel(&self) {
        self.cancel.cancel();
    }

    /// Takes in what the fusion reported; its outcome once it has finished.
    pub fn poll(&mut self) -> RefuseOutcome {
        let mut outcome = RefuseOutcome::Running;
        while let Ok(event) = self.events.try_recv() {
            match event {
                Event::Done(share) => self.done = share,
                Event::Finished(Ok(mesh)) => outcome = RefuseOutcome::Open(mesh),
                Event::Finished(Err(e)) => {
                    outcome = RefuseOutcome::Stopped(format!("not fused again: {e}"))
                }
            }
        }
        outcome
    }
}

/// Writes the fused mesh (`arch.ply`, `arch.stl`) and its record into a new `refused_NNN/`
/// of `folder`; the PLY's path.
fn write_refused(
    record: &ScanRecord,
    keep: &[usize],
    folder: &std::path::Path,
    result: &scan::PipelineResult,
) -> arch3d_engine::Result<PathBuf> {
    let out = (0..10_000)
        .map(|k| folder.join(format!("refused_{k:03}")))
        .find(|p| !p.exists())
        .ok_or_else(|| {
            arch3d_engine::Error::invalid(folder, "refused_NNN", "no free folder name")
        })?;
    std::fs::create_dir(&out).map_err(|e| arch3d_engine::Error::io(&out, e))?;
    let kept = record.keeping(keep);
    let metadata = ScanMetadata::fused_quality(&kept.manifests(), record.fuse.voxel_um);
    let written = (|| {
        for name in ["arch.stl", "arch.ply"] {
            scan::write_mesh(
                &out.join(name),
                &result.surface,
                &VertexColours::Quality,
                &metadata,
            )?;
        }
        kept.write(&out)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&out);
        return Err(e);
    }
    Ok(out.join("arch.ply"))
}
