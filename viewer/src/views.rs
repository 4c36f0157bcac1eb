//! The views panel: every view of the open scan folder with its points, registration residual
//! and overlap (plotted along the arch), and the selected view's frames and decoded maps (the
//! engine's decode of that camera: projector column in false colour, quality in grey). With the
//! folder's record (`scan.json`) the selected view's points are reconstructed again where they
//! were fused, for the 3D view to highlight, and views can be unticked and the scan fused again
//! without them.

use std::path::{Path, PathBuf};

use arch3d_engine::scan::{ScanRecord, SCAN_RECORD_FILE};

use arch3d_engine::capture::CaptureManifest;
use arch3d_engine::image::{read_image, GrayImage, Pixels};
use arch3d_engine::reconstruct::{decode_maps, DecodedMaps};

use crate::refuse::{RefuseOutcome, Refusing};
use crate::scene::ViewEntry;

/// Width the panel shows its images at, points.
const IMAGE_WIDTH: f32 = 300.0;

/// What the panel has selected and the textures it shows.
#[derive(Default)]
pub struct ViewsPanel {
    /// The selected view.
    pub selected: Option<usize>,
    /// The selected camera of that view.
    pub camera: usize,
    /// The selected frame.
    pub frame: usize,
    /// Per view: fused (ticked) or left out of the next fusion.
    pub fused: Vec<bool>,
    /// The scan folder and its record, when it has one.
    record: Option<(PathBuf, ScanRecord)>,
    /// Per view of the panel, its index in the record (matched once, when the folder opens).
    record_of: Vec<Option<usize>>,
    /// The highlighted view's points (arch frame, mm), as (view, points).
    highlight: Option<(usize, Vec<[f32; 3]>)>,
    refusing: Option<Refusing>,
    shown: Option<Shown>,
}

/// The colour of the highlighted view's points.
pub const HIGHLIGHT: [u8; 4] = [255, 200, 40, 255];

/// The selected view's manifest and textures.
struct Shown {
    /// (view, camera) the maps are of.
    maps_of: (usize, usize),
    /// (view, camera, frame) the frame is.
    frame_of: (usize, usize, usize),
    manifest: CaptureManifest,
    frame: Option<egui::TextureHandle>,
    column: Option<egui::TextureHandle>,
    quality: Option<egui::TextureHandle>,
}

impl ViewsPanel {
    /// The panel of scan folder `folder` with `views`, its record read when it has one (a
    /// record that cannot be read becomes a message: the views are shown without it).
    pub fn of_folder(folder: &Path, views: &[ViewEntry], messages: &mut Vec<String>) -> Self {
        let record = if folder.join(SCAN_RECORD_FILE).is_file() {
            match ScanRecord::read(folder) {
                Ok(r) => Some((folder.to_path_buf(), r)),
                Err(e) => {
                    messages.push(format!("views not highlighted or fused again: {e}"));
                    None
                }
            }
        } else {
            None
        };
        let record_of = match &record {
            Some((_, r)) => views.iter().map(|v| record_index(r, &v.manifest)).collect(),
            None => Vec::new(),
        };
        Self {
            fused: vec![true; views.len()],
            record,
            record_of,
            ..Self::default()
        }
    }

    /// The highlighted view and its points (arch frame, mm).
    pub fn highlight(&self) -> Option<(usize, &[[f32; 3]])> {
        self.highlight.as_ref().map(|(v, p)| (*v, p.as_slice()))
    }

    /// Whether a fusion is running.
    pub fn refusing(&self) -> bool {
        self.refusing.is_some()
    }

    /// Draws the panel for `views`; a file that cannot be read becomes a message. A mesh fused
    /// again, once done, is returned to be opened.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        views: &[ViewEntry],
        messages: &mut Vec<String>,
    ) -> Option<PathBuf> {
        ui.heading("Views");
        self.fused.resize(views.len(), true);
        self.table(ui, views);
        let refused = self.refuse_ui(ui, messages);
        along_the_arch(ui, views);
        self.ui_selected(ui, views, messages);
        refused
    }

    /// The fuse-again button and its progress; the new mesh once done.
    fn refuse_ui(&mut self, ui: &mut egui::Ui, messages: &mut Vec<String>) -> Option<PathBuf> {
        let Some((folder, record)) = self.record.as_ref() else {
            return None;
        };
        if let Some(job) = self.refusing.as_mut() {
            let outcome = job.poll();
            ui.horizontal(|ui| {
                ui.add(egui::ProgressBar::new(job.done).text("fusing again"));
                if ui.button("Cancel").clicked() {
                    job.cancel();
                }
            });
            return match outcome {
                RefuseOutcome::Running => None,
                RefuseOutcome::Open(mesh) => {
                    self.refusing = None;
                    Some(mesh)
                }
                RefuseOutcome::Stopped(m) => {
                    self.refusing = None;
                    messages.push(m);
                    None
                }
            };
        }
        let keep: Vec<usize> = self
            .record_of
            .iter()
            .zip(&self.fused)
            .filter(|(_, f)| **f)
            .filter_map(|(k, _)| *k)
            .collect();
        let left_out = self.fused.iter().filter(|f| !**f).count();
        let can = left_out > 0 && !keep.is_empty();
        if ui
            .add_enabled(
                can,
                egui::Button::new(format!(
                    "Fuse again without {left_out} view{}",
                    if left_out == 1 { "" } else { "s" }
                )),
            )
            .clicked()
        {
            self.refusing = Some(Refusing::start(record, folder.clone(), keep, ui.ctx()));
        }
        None
    }

    fn ui_selected(&mut self, ui: &mut egui::Ui, views: &[ViewEntry], messages: &mut Vec<String>) {
        let Some(v) = self.selected.filter(|v| *v < views.len()) else {
            self.highlight = None;
            ui.label("Select a view to see its frames and decoded maps.");
            return;
        };
        if let Err(e) = self.load(ui.ctx(), v, &views[v].manifest) {
            messages.push(e);
            self.selected = None;
            return;
        }
        let Some(shown) = self.shown.as_ref() else {
            return;
        };
        let cameras: Vec<String> = shown
            .manifest
            .cameras
            .iter()
            .map(|c| c.name.clone())
            .collect();
        let frames = shown
            .manifest
            .cameras
            .get(self.camera)
            .map_or(0, |c| c.files.len());
        ui.horizontal(|ui| {
            for (k, name) in cameras.iter().enumerate() {
                ui.radio_value(&mut self.camera, k, name);
            }
        });
        if frames > 0 {
            ui.add(egui::Slider::new(&mut self.frame, 0..=frames - 1).text("frame"));
        }
        for (label, texture) in [
            ("frame image", &shown.frame),
            ("projector column", &shown.column),
            ("decoding quality", &shown.quality),
        ] {
            if let Some(t) = texture {
                ui.label(label);
                let size = t.resolution_vec2();
                ui.image((
                    t.id(),
                    egui::vec2(IMAGE_WIDTH, IMAGE_WIDTH * size.y / size.x.max(1.0)),
                ));
            }
        }
    }

    fn table(&mut self, ui: &mut egui::Ui, views: &[ViewEntry]) {
        let fusable = self.record.is_some() && self.refusing.is_none();
        egui::Grid::new("views").striped(true).show(ui, |ui| {
            for h in ["fuse", "view", "points", "residual µm", "overlap %"] {
                ui.strong(h);
            }
            ui.end_row();
            for (k, v) in views.iter().enumerate() {
                let mut ticked = self.fused[k];
                ui.add_enabled(fusable, egui::Checkbox::without_text(&mut ticked))
                    .widget_info(|| {
                        egui::WidgetInfo::selected(
                            egui::Role::CheckBox,
                            fusable,
                            ticked,
                            format!("fuse view {k}"),
                        )
                    });
                self.fused[k] = ticked;
                let name = v
                    .manifest
                    .parent()
                    .and_then(|p| p.file_name())
                    .map_or_else(|| format!("{k}"), |n| n.to_string_lossy().into_owned());
                if ui
                    .selectable_label(self.selected == Some(k), name)
                    .clicked()
                {
                    // A second click on the selected view clears the selection.
                    self.selected = (self.selected != Some(k)).then_some(k);
                    self.frame = 0;
                }
                ui.label(v.points.map_or("—".into(), |p| p.to_string()));
                ui.label(
                    v.residual_mm
                        .map_or("—".into(), |r| format!("{:.1}", 1e3 * r)),
                );
                ui.label(v.overlap.map_or("—".into(), |o| format!("{:.0}", 1e2 * o)));
                ui.end_row();
            }
        });
    }

    /// Loads the manifest, the frame and the maps the selection needs (each once).
    fn load(
        &mut self,
        ctx: &egui::Context,
        view: usize,
        manifest_path: &Path,
    ) -> Result<(), String> {
        let fail = |e: arch3d_engine::Error| format!("view {}: {e}", manifest_path.display());
        if self.shown.as_ref().is_none_or(|s| s.maps_of.0 != view) {
            let shared = arch3d_engine::capture::shared_root();
            let manifest = CaptureManifest::load(manifest_path, &shared).map_err(fail)?;
            self.camera = self.camera.min(manifest.cameras.len().saturating_sub(1));
            self.shown = Some(Shown {
                maps_of: (usize::MAX, 0),
                frame_of: (usize::MAX, 0, 0),
                manifest,
                frame: None,
                column: None,
                quality: None,
            });
        }
        if self.highlight.as_ref().map(|h| h.0) != Some(view) {
            self.highlight = None;
            if let Some((_, record)) = &self.record {
                if let Some(k) = self.record_of.get(view).copied().flatten() {
                    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
                    let points = arch3d_engine::scan::view_points(
                        record,
                        k,
                        arch3d_kernels::Compute::cpu(),
                        threads,
                    )
                    .map_err(fail)?;
                    self.highlight = Some((view, points.iter().map(|p| p.position).collect()));
                }
            }
        }
        let Some(shown) = self.shown.as_mut() else {
            return Ok(());
        };
        if shown.maps_of != (view, self.camera) {
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
            let maps = decode_maps(
                &arch3d_kernels::Compute::cpu(),
                manifest_path,
                self.camera,
                threads,
            )
            .map_err(fail)?;
            let (column, quality) = map_images(&maps);
            shown.column = Some(ctx.load_texture("column", column, egui::TextureOptions::LINEAR));
            shown.quality =
                Some(ctx.load_texture("quality", quality, egui::TextureOptions::LINEAR));
            shown.maps_of = (view, self.camera);
        }
        if shown.frame_of != (view, self.camera, self.frame) {
            if let Some(file) = shown
                .manifest
                .cameras
                .get(self.camera)
                .and_then(|c| c.files.get(self.frame))
            {
                let image = read_image(file).map_err(fail)?;
                let bits = shown.manifest.bit_depth;
                shown.frame = Some(ctx.load_texture(
                    "frame",
                    grey(&image, bits),
                    egui::TextureOptions::LINEAR,
                ));
            }
            shown.frame_of = (view, self.camera, self.frame);
        }
        Ok(())
    }
}

/// The index in `record` of the view whose manifest is `manifest` (the same file, however
/// the two paths are written).
fn record_index(record: &ScanRecord, manifest: &Path) -> Option<usize> {
    let canonical = |p: &Path| std::fs::canonicalize(p).ok();
    let want = canonical(manifest)?;
    record
        .views
        .iter()
        .position(|v| canonical(&v.manifest).as_ref() == Some(&want))
}

/// A frame as 8-bit grey (wider samples scaled by the capture's `bit_depth`).
fn grey(image: &GrayImage, bit_depth: u32) -> egui::ColorImage {
    let size = [image.width as usize, image.height as usize];
    let bytes: Vec<u8> = match &image.pixels {
        Pixels::U8(p) => p.clone(),
        Pixels::U16(p) => {
            let shift = bit_depth.clamp(8, 16) - 8;
            p.iter().map(|v| (v >> shift).min(255) as u8).collect()
        }
    };
    egui::ColorImage::from_gray(size, &bytes)
}

/// The column map in false colour (hue by column, black where not decoded) and the quality map
/// in grey.
fn map_images(maps: &DecodedMaps) -> (egui::ColorImage, egui::ColorImage) {
    let size = [maps.width as usize, maps.height as usize];
    let width = maps.projector_size.0.max(1) as f32;
    let column: Vec<egui::Color32> = maps
        .column
        .iter()
        .map(|c| {
            if c.is_finite() {
                egui::Color32::from(egui::ecolor::Hsva::new(
                    0.8 * (c / width).clamp(0.0, 1.0),
                    0.85,
                    0.95,
                    1.0,
                ))
            } else {
                egui::Color32::BLACK
            }
        })
        .collect();
    let quality: Vec<u8> = maps
        .quality
        .iter()
        .map(|q| (q.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    (
        egui::ColorImage::new(size, column),
        egui::ColorImage::from_gray(size, &quality),
    )
}

/// Each view's registration residual (µm) and overlap (%) against its place along the arch.
fn along_the_arch(ui: &mut egui::Ui, views: &[ViewEntry]) {
    let series = |f: &dyn Fn(&ViewEntry) -> Option<f64>| -> Vec<[f64; 2]> {
        views
            .iter()
            .enumerate()
            .filter_map(|(k, v)| f(v).map(|y| [k as f64, y]))
            .collect()
    };
    let residual = series(&|v| v.residual_mm.map(|r| 1e3 * r));
    let overlap = series(&|v| v.overlap.map(|o| 1e2 * o));
    if residual.is_empty() && overlap.is_empty() {
        return;
    }
    egui_plot::Plot::new("along the arch")
        .height(150.0)
        .width(IMAGE_WIDTH)
        .x_axis_label("view along the arch")
        .legend(egui_plot::Legend::default())
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .show(ui, |plot| {
            plot.line(egui_plot::Line::new("residual µm", residual));
            plot.line(egui_plot::Line::new("overlap %", overlap));
        });
}
