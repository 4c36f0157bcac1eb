//! `arch3d-viewer [PATH]... [--reference MESH] [--colour MODE] [--screenshot FILE]`: the window,
//! or one frame rendered offscreen to a PNG.

use std::path::PathBuf;
use std::process::ExitCode;

use arch3d_viewer::app::{Gpu, Viewer};
use arch3d_viewer::camera::Preset;
use arch3d_viewer::colour::ColourMode;
use arch3d_viewer::offscreen::Offscreen;
use clap::Parser;

/// The arch3d viewer.
#[derive(Parser, Debug)]
#[command(name = "arch3d-viewer", version)]
struct Args {
    /// Scan folders, clouds or meshes (PLY, STL, GLB) to open.
    paths: Vec<PathBuf>,
    /// A mesh to measure the signed deviation against (STL or PLY).
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Colouring: quality, view, deviation or file.
    #[arg(long)]
    colour: Option<String>,
    /// Deviation at which the map saturates, µm.
    #[arg(long, default_value_t = 50.0)]
    range_um: f32,
    /// View: occlusal, buccal or lingual.
    #[arg(long, default_value = "occlusal")]
    preset: String,
    /// Render one frame offscreen to this PNG and exit (no display needed).
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// Size of the screenshot, WxH pixels.
    #[arg(long, default_value = "1280x800")]
    size: String,
    /// Select this view of a scan folder in the views panel (0-based).
    #[arg(long)]
    view: Option<usize>,
    /// With --view: the frame shown (0-based).
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// With --screenshot and a simulated scan folder: guide an implant onto it with the
    /// simulated robot first, and show the guidance screen at the planned depth.
    #[arg(long)]
    guide: bool,
    /// Frames rendered for the screenshot's timing (the median is printed).
    #[arg(long, default_value_t = 1)]
    frames: usize,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("arch3d-viewer: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<(), String> {
    let mode = match args.colour.as_deref() {
        None => None,
        Some(name) => Some(
            ColourMode::ALL
                .iter()
                .find(|(_, label)| label.to_lowercase().starts_with(&name.to_lowercase()))
                .map(|(m, _)| *m)
                .ok_or_else(|| format!("--colour {name}: quality, view, deviation or file"))?,
        ),
    };
    let preset = Preset::ALL
        .iter()
        .find(|(_, label)| label.eq_ignore_ascii_case(&args.preset))
        .map(|(p, _)| *p)
        .ok_or_else(|| format!("--preset {}: occlusal, buccal or lingual", args.preset))?;
    let mut viewer = Viewer::default();
    viewer.range_um = args.range_um;
    // The window remembers what it opened; a screenshot leaves no trace.
    if args.screenshot.is_none() {
        if let Some(settings) = arch3d_engine::io::ViewerSettings::default_path() {
            viewer.remember_at(settings);
        }
    }
    for p in &args.paths {
        viewer.open(p);
    }
    if let Some(r) = &args.reference {
        viewer.set_reference(r);
    }
    if let Some(m) = mode {
        viewer.set_mode(m);
    }
    viewer.fit(Some(preset));
    if let Some(v) = args.view {
        if v >= viewer.scene.views.len() {
            return Err(format!(
                "--view {v}: the scan has {} views",
                viewer.scene.views.len()
            ));
        }
        viewer.views.selected = Some(v);
        viewer.views.frame = args.frame;
    }
    if args.guide {
        let folder = viewer
            .folder
            .clone()
            .ok_or("--guide needs a simulated scan folder")?;
        viewer.guidance.start(&folder, &egui::Context::default());
        while viewer.guidance.running() {
            viewer.guidance.poll();
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        if let Some(m) = &viewer.guidance.state.stopped {
            return Err(format!("guidance: {m}"));
        }
    }
    match &args.screenshot {
        Some(out) => screenshot(&mut viewer, out, &args.size, args.frames),
        None => window(viewer),
    }
}

fn screenshot(
    viewer: &mut Viewer,
    out: &std::path::Path,
    size: &str,
    frames: usize,
) -> Result<(), String> {
    let (w, h) = size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .filter(|(w, h)| (16..=8192).contains(w) && (16..=8192).contains(h))
        .ok_or_else(|| format!("--size {size}: WxH, 16 to 8192 pixels each"))?;
    // Messages are part of the picture: a file that failed to open shows there, and fails here.
    let failed = viewer.messages.clone();
    viewer.show_timing = false;
    let mut off = Offscreen::new()?;
    let image = off.render(viewer, (w, h), 3)?;
    // The first frame's time, then one per frame more.
    let mut times: Vec<f64> = viewer.frame_ms.into_iter().collect();
    for _ in 1..frames.max(1) {
        off.render(viewer, (w, h), 1)?;
        times.extend(viewer.frame_ms);
    }
    times.sort_by(f64::total_cmp);
    image.write_png(out)?;
    println!(
        "{}: {} points, {} triangles; host {:.1} MB, device {:.1} MB; 3D frame {} on {}",
        out.display(),
        viewer.scene.points(),
        viewer.scene.triangles(),
        viewer.scene.memory_bytes() as f64 / 1e6,
        viewer.gpu_bytes as f64 / 1e6,
        times
            .get(times.len() / 2)
            .map_or("not rendered".to_string(), |ms| format!(
                "{ms:.1} ms (median of {})",
                times.len()
            )),
        off.describe()
    );
    if failed.is_empty() {
        Ok(())
    } else {
        Err(failed.join("; "))
    }
}

/// eframe's window on wgpu.
struct App {
    viewer: Viewer,
}

impl eframe::App for App {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        match frame.wgpu_render_state() {
            Some(rs) => {
                let mut egui = rs.renderer.write();
                let mut gpu = Gpu {
                    device: &rs.device,
                    queue: &rs.queue,
                    egui: &mut egui,
                };
                self.viewer.ui(ui, Some(&mut gpu));
            }
            None => self.viewer.ui(ui, None),
        }
    }
}

fn window(viewer: Viewer) -> Result<(), String> {
    let options = eframe::NativeOptions {
        renderer: eframe::Renderer::Wgpu,
        viewport: egui::ViewportBuilder::default()
            .with_title("arch3d viewer")
            .with_inner_size([1280.0, 800.0])
            .with_drag_and_drop(true),
        ..Default::default()
    };
    eframe::run_native(
        "arch3d viewer",
        options,
        Box::new(|_| Ok(Box::new(App { viewer }))),
    )
    .map_err(|e| format!("the window could not open: {e} (use --screenshot without a display)"))
}
