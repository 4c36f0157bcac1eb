//! The viewer driven through its widgets (egui_kittest, by their accessibility labels): open a
//! file by typing its path, switch colour modes, set a reference, hide a layer; and bad input
//! (a folder that is not a scan, a truncated PLY, a GLB with a broken buffer) named in a
//! message while the viewer keeps its state and goes on. No GPU: the 3D view says so.

use std::path::Path;

use arch3d_engine::fuse::SurfaceMesh;
use arch3d_engine::io::{write_glb, write_surface_ply, ScanMetadata, VertexColours};
use arch3d_engine::mesh::TriangleMesh;
use arch3d_viewer::app::Viewer;
use arch3d_viewer::colour::ColourMode;
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use nalgebra::Vector3;

fn surface(lift_mm: f64) -> SurfaceMesh {
    let mesh = TriangleMesh::height_field((20, 15), 0.5, [-5.0, -3.5], |x, y| {
        lift_mm + 0.05 * x * x - 0.03 * y
    });
    let n = mesh.vertices.len();
    SurfaceMesh {
        normals: vec![Vector3::z(); n],
        quality: (0..n).map(|i| (i % 7) as f32 / 7.0).collect(),
        mesh,
    }
}

fn harness() -> Harness<'static, Viewer> {
    Harness::builder()
        .with_size(egui::vec2(1200.0, 800.0))
        .build_ui_state(|ui, v: &mut Viewer| v.ui(ui, None), Viewer::default())
}

/// Types `path` into the open field and presses `button`.
fn type_and_press(h: &mut Harness<'static, Viewer>, path: &Path, button: &str) {
    h.state_mut().path_input = path.display().to_string();
    h.run();
    h.get_by_label(button).click();
    h.run();
}

#[test]
fn open_colour_reference_and_hide() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scan = dir.path().join("arch.ply");
    write_surface_ply(&scan, &surface(0.0), "test").expect("ply");
    let reference = dir.path().join("truth.stl");
    // The reference 20 µm above the scan everywhere: every deviation is about −20 µm.
    surface(0.02).mesh.write_stl(&reference).expect("stl");

    let mut h = harness();
    h.run();
    h.get_by_label_contains("Open a scan folder");
    type_and_press(&mut h, &scan, "Open");
    assert_eq!(h.state().scene.layers.len(), 1);
    assert_eq!(
        h.state().mode,
        ColourMode::Quality,
        "a file with quality opens in quality"
    );
    assert!(h.state().messages.is_empty(), "{:?}", h.state().messages);
    h.get_by_label_contains("arch.ply: 532 triangles");

    h.get_by_label("View").click();
    h.run();
    assert_eq!(h.state().mode, ColourMode::View);

    type_and_press(&mut h, &reference, "As reference");
    assert_eq!(h.state().mode, ColourMode::Deviation);
    // Lifted 20 µm along z, the reference lies 20 µm · cos(slope) along the normal: below it,
    // every vertex is that far (to 0.5 µm: the curvature over 20 µm is far smaller).
    let layer = &h.state().scene.layers[0];
    let d = layer.deviation_mm.clone().expect("deviations");
    for (p, got) in layer.model.positions.iter().zip(&d) {
        let slope2 = (0.1 * f64::from(p[0])).powi(2) + 0.03f64.powi(2);
        let want = -0.02 / (1.0 + slope2).sqrt();
        assert!(
            (f64::from(*got) - want).abs() < 5e-4,
            "{p:?}: {got} mm, {want} expected"
        );
    }
    // The colour bar is up, with its range.
    h.get_by_label("deviation colour bar, -50 to +50 µm");

    h.get_by_label("arch.ply: 532 triangles").click();
    h.run();
    assert!(!h.state().scene.layers[0].visible);
    h.get_by_label("Quality").click();
    h.run();
    assert_eq!(h.state().mode, ColourMode::Quality);
}

#[test]
fn bad_input_is_named_and_the_viewer_goes_on() {
    let dir = tempfile::tempdir().expect("temp dir");
    let good = dir.path().join("arch.ply");
    write_surface_ply(&good, &surface(0.0), "test").expect("ply");
    let bytes = std::fs::read(&good).expect("read");
    let truncated = dir.path().join("truncated.ply");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("write");
    let glb = dir.path().join("good.glb");
    let meta = ScanMetadata {
        units: "mm".into(),
        frame: "arch".into(),
        captures: vec![],
        trueness_rms_mm: None,
        voxel_um: 50.0,
        colours: "quality".into(),
    };
    write_glb(&glb, &surface(0.0), &VertexColours::Quality, &meta).expect("glb");
    let glb_bytes = std::fs::read(&glb).expect("read");
    let broken = dir.path().join("broken.glb");
    std::fs::write(&broken, &glb_bytes[..glb_bytes.len() - 64]).expect("write");
    let not_a_scan = dir.path().join("holiday photos");
    std::fs::create_dir(&not_a_scan).expect("dir");

    let mut h = harness();
    type_and_press(&mut h, &good, "Open");
    for (path, says) in [
        (&not_a_scan, "scan directory: holds none of"),
        (&truncated, "element vertex"),
        (&broken, "length: the header declares"),
    ] {
        type_and_press(&mut h, path, "Open");
        let last = h.state().messages.last().cloned().unwrap_or_default();
        // The file and what is wrong with it.
        assert!(
            last.contains(&path.display().to_string()) && last.contains(says),
            "{last}"
        );
        // The message is on screen, and nothing of the bad file was kept.
        h.get_by_label_contains(&format!("not opened: {}", path.display()));
        assert_eq!(h.state().scene.layers.len(), 1);
    }
    h.get_by_label("Dismiss").click();
    h.run();
    assert!(h.state().messages.is_empty());
    // Still working: the good file opens again as a second layer.
    type_and_press(&mut h, &good, "Open");
    assert_eq!(h.state().scene.layers.len(), 2);
}

/// What one run opened, the next finds under *Recent* (through `arch3d-viewer-settings/1`).
#[test]
fn recent_files_are_remembered_between_runs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scan = dir.path().join("arch.ply");
    write_surface_ply(&scan, &surface(0.0), "test").expect("ply");
    let settings = dir.path().join("config/arch3d/viewer.json");
    let mut first = Viewer::default();
    first.remember_at(settings.clone());
    first.open(&scan);
    assert!(first.messages.is_empty(), "{:?}", first.messages);
    let mut next = Viewer::default();
    next.remember_at(settings);
    assert_eq!(next.recent, vec![scan.canonicalize().expect("absolute")]);
    let mut h = Harness::builder()
        .with_size(egui::vec2(1200.0, 800.0))
        .build_ui_state(|ui, v: &mut Viewer| v.ui(ui, None), next);
    h.get_by_label("Recent").click();
    h.run();
    h.get_by_label(&scan.canonicalize().expect("absolute").display().to_string())
        .click();
    h.run();
    assert_eq!(h.state().scene.layers.len(), 1);
}
