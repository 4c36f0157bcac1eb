//! The views panel on a simulated scan folder (one view, the Arch3D paper's small cameras):
//! listed, selected, its frames stepped through and its decoded maps shown; and the engine's
//! decoded maps of that view checked for their size and range.

use arch3d_engine::reconstruct::decode_maps;
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::rig::Preset;
use arch3d_plugins::sim::scan::{simulate_scan, SimScanConfig};
use arch3d_viewer::app::Viewer;
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;

fn simulated_scan(dir: &std::path::Path) {
    let config = SimScanConfig {
        preset: Preset::Arch3dPaper,
        ..SimScanConfig::new(Jaw::Lower, 1, 4)
    };
    simulate_scan(&config, dir, 2, &mut |_| {}).expect("simulated scan");
    // The scan folder's result, as `arch3d scan` writes it: here the truth stands in.
    std::fs::copy(dir.join("truth/arch.stl"), dir.join("arch.stl")).expect("copy");
}

#[test]
fn a_scan_folder_lists_its_views_and_shows_frames_and_maps() {
    let dir = tempfile::tempdir().expect("temp dir");
    simulated_scan(dir.path());
    let mut h = Harness::builder()
        .with_size(egui::vec2(1400.0, 900.0))
        .build_ui_state(|ui, v: &mut Viewer| v.ui(ui, None), Viewer::default());
    h.state_mut().open(dir.path());
    h.run();
    assert!(h.state().messages.is_empty(), "{:?}", h.state().messages);
    assert_eq!(h.state().scene.views.len(), 1);
    h.get_by_label("view_000").click();
    h.run();
    assert_eq!(h.state().views.selected, Some(0));
    for label in ["frame image", "projector column", "decoding quality"] {
        h.get_by_label(label);
    }
    h.state_mut().views.frame = 5;
    h.run();
    assert!(h.state().messages.is_empty(), "{:?}", h.state().messages);
}

/// The maps the panel shows are the engine's decode of that camera: the camera's size, columns
/// within the projector's range wherever decoded, with a quality there (the decode's accuracy
/// is the reconstruction tests' business: single-view trueness to micrometres).
#[test]
fn decoded_maps_cover_the_view_within_the_projector() {
    let dir = tempfile::tempdir().expect("temp dir");
    simulated_scan(dir.path());
    let manifest = dir.path().join("view_000/capture.json");
    let maps = decode_maps(&arch3d_kernels::Compute::cpu(), &manifest, 0, 2).expect("maps");
    assert_eq!((maps.width, maps.height), (352, 288));
    assert_eq!(maps.projector_size, (800, 600));
    let decoded: Vec<f32> = maps
        .column
        .iter()
        .copied()
        .filter(|c| c.is_finite())
        .collect();
    assert!(decoded.len() > 352 * 288 / 10, "{} decoded", decoded.len());
    assert!(decoded.iter().all(|c| (-0.5..799.5).contains(c)));
    let quality_where_decoded = maps
        .column
        .iter()
        .zip(&maps.quality)
        .filter(|(c, _)| c.is_finite())
        .all(|(_, q)| *q > 0.0);
    assert!(quality_where_decoded);
    assert!(maps
        .row
        .as_ref()
        .is_none_or(|r| r.len() == maps.column.len()));
}

/// A capture manifest opens on its own into the views panel, selected; a JSON file of another
/// format is named with it; a demo report opens its folder.
#[test]
fn manifests_and_reports_open_and_other_json_is_named() {
    let dir = tempfile::tempdir().expect("temp dir");
    simulated_scan(dir.path());
    let mut v = Viewer::default();
    let manifest = dir.path().join("view_000/capture.json");
    v.open(&manifest);
    assert!(v.messages.is_empty(), "{:?}", v.messages);
    assert_eq!(v.scene.views.len(), 1);
    assert_eq!(v.views.selected, Some(0));
    assert!(v.scene.layers.is_empty());
    let other = dir.path().join("sim.json");
    v.open(&other);
    let last = v.messages.last().cloned().unwrap_or_default();
    assert!(
        last.contains("sim.json") && last.contains("'arch3d-sim/1'"),
        "{last}"
    );
    // A report opens its folder (this one is only a tag: its figures are refused, the views
    // listed without them).
    let report = dir.path().join("report.json");
    std::fs::write(&report, r#"{"format": "arch3d-demo-report/5"}"#).expect("write");
    let mut v = Viewer::default();
    v.open(&report);
    assert_eq!(v.scene.layers.len(), 1, "{:?}", v.messages);
    assert_eq!(v.scene.views.len(), 1);
    assert!(
        v.messages.iter().any(|m| m.contains("report is not read")),
        "{:?}",
        v.messages
    );
}
