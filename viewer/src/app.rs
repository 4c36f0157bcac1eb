//! The viewer's window: a bar (open, recent files, presets, fit), a side panel (layers, colour
//! mode, deviation range, the Scan and Guidance panels, what is held), the views panel of a scan
//! folder, the 3D view, and under it the deviation colour bar and histogram. [`Viewer::ui`] draws it into any egui `Ui`: eframe's window, the offscreen
//! renderer of `--screenshot`, or a test harness (which may have no GPU).

use std::path::{Path, PathBuf};
use std::time::Instant;

use arch3d_engine::io::ViewerSettings;

use crate::camera::{OrbitCamera, Preset};
use crate::colour::{colours, ColourMode};
use crate::guidance::GuidancePanel;
use crate::live::{ScanOutcome, ScanPanel};
use crate::render::{Frame, GpuModel, Renderer, Segment};
use crate::scene::Scene;
use crate::views::ViewsPanel;

/// The device the 3D view renders on, and egui's renderer that shows it.
pub struct Gpu<'a> {
    /// The device.
    pub device: &'a wgpu::Device,
    /// Its queue.
    pub queue: &'a wgpu::Queue,
    /// egui's wgpu renderer (where the view's texture is registered).
    pub egui: &'a mut egui_wgpu::Renderer,
}

/// Files remembered in the bar's "Recent" menu.
const RECENT: usize = 8;

/// Deviation range offered by the slider, µm.
const RANGE_UM: std::ops::RangeInclusive<f32> = 5.0..=500.0;

/// What the 3D view holds on the device.
struct ViewGpu {
    renderer: Renderer,
    /// One per layer, in order.
    models: Vec<GpuModel>,
    frame: Option<Frame>,
    texture: Option<egui::TextureId>,
    /// The guidance's axes and their buffers, uploaded again only when they change.
    overlay: Option<(Vec<Segment>, GpuModel)>,
    /// The highlighted view's points, as (view, buffers).
    highlight: Option<(usize, GpuModel)>,
}

/// The viewer's state.
pub struct Viewer {
    /// What is open.
    pub scene: Scene,
    /// How points are coloured.
    pub mode: ColourMode,
    /// Deviation at which the map saturates, µm.
    pub range_um: f32,
    /// The view.
    pub camera: Option<OrbitCamera>,
    /// Light by normals.
    pub lit: bool,
    /// Messages for the user (errors naming the file and what is wrong), newest last.
    pub messages: Vec<String>,
    /// Recently opened files, newest first.
    pub recent: Vec<PathBuf>,
    /// The path typed into the open field.
    pub path_input: String,
    /// Time the last 3D frame took to render (submitted and finished), ms.
    pub frame_ms: Option<f64>,
    /// Show the frame time in the side panel (off for screenshots that must be reproducible).
    pub show_timing: bool,
    /// Bytes the 3D view holds on the device.
    pub gpu_bytes: u64,
    /// The views panel of an open scan folder.
    pub views: ViewsPanel,
    /// The Scan panel.
    pub scan: ScanPanel,
    /// The guidance screen.
    pub guidance: GuidancePanel,
    /// The scan folder opened last.
    pub folder: Option<PathBuf>,
    /// Where the recent files are remembered between runs (the window's; none in tests and
    /// screenshots).
    pub settings: Option<PathBuf>,
    reference_mesh: Option<arch3d_engine::mesh::TriangleMesh>,
    colours_stale: bool,
    gpu: Option<ViewGpu>,
}

impl Default for Viewer {
    fn default() -> Self {
        Self {
            scene: Scene::default(),
            mode: ColourMode::Quality,
            range_um: 50.0,
            camera: None,
            lit: true,
            messages: Vec::new(),
            recent: Vec::new(),
            path_input: String::new(),
            frame_ms: None,
            show_timing: true,
            gpu_bytes: 0,
            views: ViewsPanel::default(),
            scan: ScanPanel::default(),
            guidance: GuidancePanel::default(),
            folder: None,
            settings: None,
            reference_mesh: None,
            colours_stale: true,
            gpu: None,
        }
    }
}

impl Viewer {
    /// Opens `path` as a new layer; a failure becomes a message naming the file, and nothing
    /// of it is kept.
    pub fn open(&mut self, path: &Path) {
        if path.is_file()
            && path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("json"))
        {
            return self.open_json(path);
        }
        match self.scene.open(path, self.reference_mesh.as_ref()) {
            Ok(()) => {
                if path.is_dir() {
                    self.scene.views = match crate::scene::reported_views(path) {
                        Ok(Some(v)) => v,
                        Ok(None) => crate::scene::listed_views(path),
                        Err(e) => {
                            self.messages.push(format!(
                                "{}: its report is not read ({e}); the views are listed without their figures",
                                path.display()
                            ));
                            crate::scene::listed_views(path)
                        }
                    };
                    self.views = ViewsPanel::of_folder(path, &self.scene.views, &mut self.messages);
                    self.folder = Some(path.to_path_buf());
                }
                self.remember(path);
                if self.scene.layers.len() == 1 {
                    self.mode = default_mode(self);
                }
                self.fit(None);
                self.colours_stale = true;
            }
            // The engine's errors name the file and the field.
            Err(e) => self.messages.push(format!("not opened: {e}")),
        }
    }

    /// A capture manifest (shown in the views panel, selected) or a demo report (its folder
    /// opened); another JSON file is named with its format.
    fn open_json(&mut self, path: &Path) {
        let opened = (|| -> arch3d_engine::Result<Option<PathBuf>> {
            let text = arch3d_engine::fsutil::read_to_string_limited(
                path,
                arch3d_engine::fsutil::limits::DESCRIPTION_BYTES,
            )?;
            let doc = arch3d_engine::json_fields::parse(path, &text)?;
            let format = doc.get("format").and_then(|f| f.as_str()).unwrap_or("");
            if format == arch3d_engine::capture::CAPTURE_FORMAT {
                let shared = arch3d_engine::capture::shared_root();
                arch3d_engine::capture::CaptureManifest::load(path, &shared)?;
                return Ok(None);
            }
            if format
                == <arch3d_engine::scan::DemoReport as arch3d_engine::formats::Versioned>::FORMAT
            {
                return Ok(path.parent().map(Path::to_path_buf));
            }
            Err(arch3d_engine::Error::invalid(
                path,
                "format",
                format!(
                    "'{format}': the viewer opens capture manifests ({}) and demo reports",
                    arch3d_engine::capture::CAPTURE_FORMAT
                ),
            ))
        })();
        match opened {
            Ok(Some(folder)) => self.open(&folder),
            Ok(None) => {
                self.scene.views = vec![crate::scene::ViewEntry::bare(path.to_path_buf())];
                self.views = ViewsPanel::default();
                self.views.selected = Some(0);
                self.remember(path);
            }
            Err(e) => self.messages.push(format!("not opened: {e}")),
        }
    }

    /// Sets the reference mesh the deviation map is measured against.
    pub fn set_reference(&mut self, path: &Path) {
        match self.scene.set_reference(path) {
            Ok(mesh) => {
                self.reference_mesh = Some(mesh);
                self.mode = ColourMode::Deviation;
                self.colours_stale = true;
            }
            Err(e) => self
                .messages
                .push(format!("not used as the reference: {e}")),
        }
    }

    /// Points the camera at everything visible from `preset` (the current side when `None`).
    pub fn fit(&mut self, preset: Option<Preset>) {
        if let Some((lo, hi)) = self.scene.bounds() {
            let mut cam = OrbitCamera::fit(lo, hi, preset.unwrap_or(Preset::Occlusal));
            if let (None, Some(old)) = (preset, self.camera) {
                cam.azimuth = old.azimuth;
                cam.elevation = old.elevation;
            }
            self.camera = Some(cam);
        }
    }

    /// Sets the colour mode (the colours are rebuilt on the next frame).
    pub fn set_mode(&mut self, mode: ColourMode) {
        if mode != self.mode {
            self.mode = mode;
            self.colours_stale = true;
        }
    }

    /// Whether `mode` has values for anything open.
    pub fn mode_available(&self, mode: ColourMode) -> bool {
        let layers = &self.scene.layers;
        match mode {
            ColourMode::Quality => layers.iter().any(|l| l.model.quality.is_some()),
            ColourMode::View => !layers.is_empty(),
            ColourMode::Deviation => layers.iter().any(|l| l.deviation_mm.is_some()),
            ColourMode::Stored => layers.iter().any(|l| l.model.colours.is_some()),
        }
    }

    /// Reads the recent files remembered at `settings` (a missing file is a first run), and
    /// remembers there from now on.
    pub fn remember_at(&mut self, settings: PathBuf) {
        if settings.is_file() {
            match arch3d_engine::formats::read::<ViewerSettings>(&settings) {
                Ok(s) => self.recent = s.recent.into_iter().take(RECENT).collect(),
                Err(e) => self.messages.push(format!("recent files not read: {e}")),
            }
        }
        self.settings = Some(settings);
    }

    fn remember(&mut self, path: &Path) {
        let path = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        self.recent.retain(|p| *p != path);
        self.recent.insert(0, path);
        self.recent.truncate(RECENT);
        if let Some(file) = &self.settings {
            let written = file
                .parent()
                .map_or(Ok(()), std::fs::create_dir_all)
                .map_err(|e| arch3d_engine::Error::io(file, e))
                .and_then(|()| {
                    arch3d_engine::formats::write(file, &ViewerSettings::new(self.recent.clone()))
                });
            if let Err(e) = written {
                self.messages.push(format!("recent files not saved: {e}"));
            }
        }
    }

    /// Opens `mesh`, fused again without some views, over the layers it replaces (hidden).
    fn open_refused(&mut self, mesh: &Path) {
        let before = self.scene.layers.len();
        match self.scene.open(mesh, self.reference_mesh.as_ref()) {
            Ok(()) => {
                for l in &mut self.scene.layers[..before] {
                    l.visible = false;
                }
                self.colours_stale = true;
            }
            Err(e) => self.messages.push(format!("not opened: {e}")),
        }
    }

    /// Removes the views a running scan showed as they came (with their device buffers).
    fn remove_live_layers(&mut self) {
        let keep: Vec<bool> = self.scene.layers.iter().map(|l| !l.live).collect();
        if let Some(view) = self.gpu.as_mut() {
            let mut k = 0;
            view.models.retain(|_| {
                k += 1;
                keep.get(k - 1).copied().unwrap_or(true)
            });
        }
        self.scene.layers.retain(|l| !l.live);
        self.colours_stale = true;
    }

    /// Per-layer colours under the current mode.
    fn layer_colours(&self, k: usize) -> Vec<[u8; 4]> {
        let l = &self.scene.layers[k];
        colours(
            self.mode,
            (l.model.positions.len(), k),
            l.model.quality.as_deref(),
            (l.deviation_mm.as_deref(), 1e-3 * self.range_um),
            l.model.colours.as_deref(),
        )
    }

    /// Draws the whole viewer into `ui`; the 3D view needs `gpu`.
    pub fn ui(&mut self, ui: &mut egui::Ui, gpu: Option<&mut Gpu<'_>>) {
        let dropped: Vec<PathBuf> = ui.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        for p in dropped {
            self.open(&p);
        }
        egui::Panel::top("bar").show(ui, |ui| self.bar(ui));
        egui::Panel::left("side")
            .resizable(true)
            .default_size(250.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.side(ui));
            });
        if self.mode == ColourMode::Deviation && self.mode_available(ColourMode::Deviation) {
            egui::Panel::bottom("deviation")
                .resizable(true)
                .min_size(160.0)
                .default_size(180.0)
                .show(ui, |ui| {
                    crate::deviation::panel(ui, &self.scene.visible_deviations(), self.range_um)
                });
        }
        if !self.scene.views.is_empty() {
            let refused = egui::Panel::right("views")
                .resizable(true)
                .default_size(330.0)
                .show(ui, |ui| {
                    egui::ScrollArea::vertical()
                        .show(ui, |ui| {
                            self.views.ui(ui, &self.scene.views, &mut self.messages)
                        })
                        .inner
                })
                .inner;
            if let Some(mesh) = refused {
                self.open_refused(&mesh);
            }
        }
        if !self.messages.is_empty() {
            egui::Panel::bottom("messages").show(ui, |ui| self.messages_panel(ui));
        }
        egui::CentralPanel::no_frame().show(ui, |ui| self.view(ui, gpu));
    }

    fn bar(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            ui.label("Open:");
            let field = ui.add(
                egui::TextEdit::singleline(&mut self.path_input)
                    .hint_text("a scan folder, PLY, STL or GLB")
                    .desired_width(320.0),
            );
            let enter = field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            if (ui.button("Open").clicked() || enter) && !self.path_input.trim().is_empty() {
                let path = PathBuf::from(self.path_input.trim());
                self.open(&path);
            }
            if ui.button("As reference").clicked() && !self.path_input.trim().is_empty() {
                let path = PathBuf::from(self.path_input.trim());
                self.set_reference(&path);
            }
            ui.menu_button("Recent", |ui| {
                if self.recent.is_empty() {
                    ui.label("nothing yet");
                }
                let mut chosen = None;
                for p in &self.recent {
                    if ui.button(p.display().to_string()).clicked() {
                        chosen = Some(p.clone());
                    }
                }
                if let Some(p) = chosen {
                    self.open(&p);
                    ui.close();
                }
            });
            ui.separator();
            for (preset, label) in Preset::ALL {
                if ui.button(label).clicked() {
                    self.fit(Some(preset));
                }
            }
            if ui.button("Fit").clicked() {
                self.fit(None);
            }
        });
        if !self.path_input.trim().is_empty() {
            self.browse(ui);
        }
    }

    /// The file dialog: the folder of the typed path, its entries clickable.
    fn browse(&mut self, ui: &mut egui::Ui) {
        let typed = PathBuf::from(self.path_input.trim());
        let dir = if typed.is_dir() {
            typed
        } else {
            match typed.parent() {
                Some(p) if p.is_dir() => p.to_path_buf(),
                _ => return,
            }
        };
        let Ok(read) = std::fs::read_dir(&dir) else {
            return;
        };
        let mut entries: Vec<PathBuf> = read.flatten().map(|e| e.path()).collect();
        entries.sort();
        let openable = |p: &Path| {
            p.is_dir()
                || matches!(
                    p.extension()
                        .and_then(|e| e.to_str())
                        .map(str::to_ascii_lowercase)
                        .as_deref(),
                    Some("ply" | "stl" | "glb")
                )
        };
        egui::ScrollArea::horizontal().show(ui, |ui| {
            ui.horizontal(|ui| {
                for p in entries.iter().filter(|p| openable(p)).take(40) {
                    let name = p
                        .file_name()
                        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
                    let label = if p.is_dir() { format!("{name}/") } else { name };
                    if ui.small_button(label).clicked() {
                        self.path_input = p.display().to_string();
                    }
                }
            });
        });
    }

    fn side(&mut self, ui: &mut egui::Ui) {
        ui.heading("Layers");
        if self.scene.layers.is_empty() {
            ui.label("Open a scan folder, a cloud or a mesh (or drop one here).");
        }
        let mut changed = false;
        for (k, l) in self.scene.layers.iter_mut().enumerate() {
            let name = l
                .model
                .path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            let what = if l.model.is_mesh() {
                format!("{} triangles", l.model.triangles.len())
            } else {
                format!("{} points", l.model.positions.len())
            };
            ui.horizontal(|ui| {
                let c = crate::colour::rgba8(crate::colour::view_colour(k));
                let (swatch, _) =
                    ui.allocate_exact_size(egui::vec2(10.0, 10.0), egui::Sense::hover());
                ui.painter()
                    .rect_filled(swatch, 2.0, egui::Color32::from_rgb(c[0], c[1], c[2]));
                changed |= ui
                    .checkbox(&mut l.visible, format!("{name}: {what}"))
                    .changed();
            });
        }
        if changed {
            self.colours_stale = true;
        }
        ui.separator();
        ui.heading("Colour");
        for (mode, label) in ColourMode::ALL {
            let available = self.mode_available(mode);
            if ui
                .add_enabled(available, egui::RadioButton::new(self.mode == mode, label))
                .clicked()
            {
                self.set_mode(mode);
            }
        }
        if self.mode == ColourMode::Deviation {
            let r = ui.add(
                egui::Slider::new(&mut self.range_um, RANGE_UM)
                    .text("± µm")
                    .logarithmic(true),
            );
            if r.changed() {
                self.colours_stale = true;
            }
        }
        ui.checkbox(&mut self.lit, "Shade by normals");
        ui.separator();
        let outcome = self.scan.ui(ui);
        let arrived = self.scan.take_views();
        if !arrived.is_empty() {
            let first = self.scene.layers.is_empty();
            for model in arrived {
                self.scene.add(model, self.reference_mesh.as_ref(), true);
            }
            if first {
                self.mode = ColourMode::View;
                self.fit(Some(Preset::Occlusal));
            }
        }
        match outcome {
            ScanOutcome::Open(folder) => {
                self.remove_live_layers();
                self.open(&folder);
            }
            ScanOutcome::Stopped(message) => {
                self.remove_live_layers();
                self.messages.push(message);
            }
            ScanOutcome::Running => {}
        }
        ui.separator();
        self.guidance.ui(ui, self.folder.as_ref());
        ui.separator();
        ui.heading("Held");
        ui.label(format!(
            "{} points, {} triangles",
            self.scene.points(),
            self.scene.triangles()
        ));
        ui.label(format!(
            "host {:.1} MB, device {:.1} MB",
            self.scene.memory_bytes() as f64 / 1e6,
            self.gpu_bytes as f64 / 1e6
        ));
        if let (true, Some(ms)) = (self.show_timing, self.frame_ms) {
            ui.label(format!("3D frame {ms:.1} ms"));
        }
        if let Some(r) = &self.scene.reference {
            let name = r
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            ui.label(format!("reference: {name}"))
                .on_hover_text(r.display().to_string());
        }
    }

    fn messages_panel(&mut self, ui: &mut egui::Ui) {
        let mut clear = false;
        ui.horizontal(|ui| {
            ui.heading("Messages");
            clear = ui.button("Dismiss").clicked();
        });
        for m in self.messages.iter().rev().take(4) {
            ui.colored_label(egui::Color32::from_rgb(220, 70, 60), m);
        }
        if clear {
            self.messages.clear();
        }
    }

    fn view(&mut self, ui: &mut egui::Ui, gpu: Option<&mut Gpu<'_>>) {
        let size = ui.available_size();
        let Some(gpu) = gpu else {
            ui.centered_and_justified(|ui| ui.label("no GPU: the 3D view is not shown"));
            return;
        };
        let ppp = ui.pixels_per_point();
        let pixels = (
            (size.x * ppp).round().max(1.0) as u32,
            (size.y * ppp).round().max(1.0) as u32,
        );
        self.sync_gpu(gpu, pixels);
        let (Some(view), Some(camera)) = (self.gpu.as_ref(), self.camera) else {
            ui.centered_and_justified(|ui| ui.label("nothing open"));
            return;
        };
        let Some(texture) = view.texture else {
            return;
        };
        let response =
            ui.add(egui::Image::new((texture, size)).sense(egui::Sense::click_and_drag()));
        let mut cam = camera;
        if response.dragged_by(egui::PointerButton::Primary) {
            let d = response.drag_delta();
            cam.orbit(d.x * 0.01, d.y * 0.01);
        }
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
        {
            let d = response.drag_delta() / size.y.max(1.0);
            cam.pan(d.x, d.y);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                cam.zoom((scroll * 0.003).exp());
            }
        }
        if response.double_clicked() {
            self.fit(None);
        } else if cam != camera {
            self.camera = Some(cam);
            ui.ctx().request_repaint();
        }
    }

    /// Uploads new layers, rebuilds stale colours, resizes the target and renders a frame.
    fn sync_gpu(&mut self, gpu: &mut Gpu<'_>, pixels: (u32, u32)) {
        // New layers' colours first: `layer_colours` reads the viewer as a whole.
        let have = self.gpu.as_ref().map_or(0, |v| v.models.len());
        let fresh: Vec<Vec<[u8; 4]>> = (have..self.scene.layers.len())
            .map(|k| self.layer_colours(k))
            .collect();
        let view = self.gpu.get_or_insert_with(|| ViewGpu {
            renderer: Renderer::new(gpu.device),
            models: Vec::new(),
            frame: None,
            texture: None,
            overlay: None,
            highlight: None,
        });
        for (layer, c) in self.scene.layers[have..].iter().zip(fresh) {
            let m = &layer.model;
            view.models.push(view.renderer.upload(
                gpu.device,
                &m.positions,
                m.normals.as_deref(),
                &c,
                &m.triangles,
            ));
        }
        if self.colours_stale {
            for k in 0..self.scene.layers.len() {
                let c = self.layer_colours(k);
                if let Some(view) = self.gpu.as_ref() {
                    view.renderer.recolour(gpu.queue, &view.models[k], &c);
                }
            }
            self.colours_stale = false;
        }
        let Some(view) = self.gpu.as_mut() else {
            return;
        };
        self.gpu_bytes = view.models.iter().map(|m| m.bytes).sum();
        if view.frame.as_ref().is_none_or(|f| f.size != pixels) {
            let frame = Frame::new(gpu.device, pixels.0, pixels.1);
            let colour = frame.colour_view();
            match view.texture {
                Some(id) => gpu.egui.update_egui_texture_from_wgpu_texture(
                    gpu.device,
                    &colour,
                    wgpu::FilterMode::Linear,
                    id,
                ),
                None => {
                    view.texture = Some(gpu.egui.register_native_texture(
                        gpu.device,
                        &colour,
                        wgpu::FilterMode::Linear,
                    ))
                }
            }
            view.frame = Some(frame);
        }
        let (Some(frame), Some(camera)) = (view.frame.as_ref(), self.camera) else {
            return;
        };
        // The guidance's axes, drawn last and over everything.
        let segments = self.guidance.segments();
        if view.overlay.as_ref().map(|(s, _)| s) != Some(&segments) {
            view.overlay = (!segments.is_empty()).then(|| {
                let model = view.renderer.upload_lines(gpu.device, &segments);
                (segments, model)
            });
        }
        let wanted = self.views.highlight();
        if view.highlight.as_ref().map(|(v, _)| *v) != wanted.map(|(v, _)| v) {
            view.highlight = wanted.map(|(v, points)| {
                let model =
                    view.renderer
                        .upload_highlight(gpu.device, points, crate::views::HIGHLIGHT);
                (v, model)
            });
        }
        let shown: Vec<&GpuModel> = view
            .models
            .iter()
            .zip(&self.scene.layers)
            .filter(|(_, l)| l.visible)
            .map(|(m, _)| m)
            .chain(view.highlight.as_ref().map(|(_, m)| m))
            .chain(view.overlay.as_ref().map(|(_, m)| m))
            .collect();
        let started = Instant::now();
        view.renderer.render(
            gpu.device,
            gpu.queue,
            frame,
            &shown,
            (&camera, self.lit),
            [0.11, 0.12, 0.14],
        );
        // Finished, not just submitted: the figure the side panel shows is the frame's cost.
        if gpu.device.poll(wgpu::PollType::wait_indefinitely()).is_ok() {
            self.frame_ms = Some(1e3 * started.elapsed().as_secs_f64());
        }
    }
}

/// The mode a freshly opened scene starts in: the deviation when measured, else quality when
/// the file has it, else the file's colours, else by view.
fn default_mode(v: &Viewer) -> ColourMode {
    [
        ColourMode::Deviation,
        ColourMode::Quality,
        ColourMode::Stored,
    ]
    .into_iter()
    .find(|m| v.mode_available(*m))
    .unwrap_or(ColourMode::View)
}
