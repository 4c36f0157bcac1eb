//! The Scan panel's worker: a quick simulated scan (the Arch3D paper's small cameras, eight
//! overlapping views) from stage calibration to mesh, each view handed over as it is
//! reconstructed, opened when done; on that scan a view highlighted, the scan fused again
//! without a view from the views panel, and an implant guided onto it by the guidance screen;
//! and a cancelled scan, which stops, says so, and leaves no half-written folder.

use std::time::{Duration, Instant};

use arch3d_plugins::sim::rig::Preset;
use arch3d_viewer::app::Viewer;
use arch3d_viewer::live::{ScanOutcome, ScanPanel};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;

fn panel(folder: &std::path::Path) -> ScanPanel {
    let mut p = ScanPanel::default();
    p.views = 8;
    p.preset = Preset::Arch3dPaper;
    p.folder = folder.display().to_string();
    p
}

/// Polls until the scan ends (10 minutes at most: the paper's rig scans in well under one);
/// the outcome and the views handed over on the way, as (name, points).
fn finish(p: &mut ScanPanel) -> (ScanOutcome, Vec<(String, usize)>) {
    let started = Instant::now();
    let mut views = Vec::new();
    while started.elapsed() < Duration::from_secs(600) {
        let outcome = p.poll();
        views.extend(p.take_views().into_iter().map(|m| {
            let name = m
                .path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            (name, m.positions.len())
        }));
        match outcome {
            ScanOutcome::Running => std::thread::sleep(Duration::from_millis(50)),
            done => return (done, views),
        }
    }
    panic!("the scan did not end in 10 minutes");
}

#[test]
fn a_scan_runs_to_a_mesh_that_opens() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut p = panel(dir.path());
    p.start(&egui::Context::default()).expect("starts");
    assert!(p.running());
    let (outcome, arrived) = finish(&mut p);
    let folder = match outcome {
        ScanOutcome::Open(folder) => folder,
        ScanOutcome::Stopped(m) => panic!("{m}"),
        ScanOutcome::Running => unreachable!(),
    };
    assert!(!p.running());
    for mesh in ["arch.stl", "arch.ply", "arch.glb", "scan.json"] {
        assert!(folder.join(mesh).is_file(), "{mesh}");
    }
    // Each view came as it was reconstructed, in order, with the points the record keeps.
    let record = arch3d_engine::scan::ScanRecord::read(&folder).expect("record");
    let expected: Vec<(String, usize)> = record
        .views
        .iter()
        .enumerate()
        .map(|(k, v)| (format!("view_{k:03} (live)"), v.points))
        .collect();
    assert_eq!(arrived, expected);

    let mut h = Harness::builder()
        .with_size(egui::vec2(1400.0, 1000.0))
        .build_ui_state(|ui, v: &mut Viewer| v.ui(ui, None), Viewer::default());
    h.state_mut().open(&folder);
    h.run();
    assert!(h.state().messages.is_empty(), "{:?}", h.state().messages);
    assert!(h.state().scene.layers[0].model.is_mesh());
    assert_eq!(h.state().scene.views.len(), 8);
    let first_triangles = h.state().scene.layers[0].model.triangles.len();

    // Selecting a view highlights its points, reconstructed again where they were fused.
    h.get_by_label("view_002").click();
    h.run();
    let (view, points) = h.state().views.highlight().expect("a highlight");
    assert_eq!((view, points.len()), (2, record.views[2].points));
    h.get_by_label("view_002").click();
    h.run();
    assert!(h.state().views.highlight().is_none());

    // Untick view 0 and fuse again: a new mesh of fewer triangles, shown over the hidden first.
    h.get_by_label("fuse view 0").click();
    h.run();
    h.get_by_label("Fuse again without 1 view").click();
    h.run();
    let started = Instant::now();
    while h.state().views.refusing() && started.elapsed() < Duration::from_secs(600) {
        std::thread::sleep(Duration::from_millis(100));
        h.run();
    }
    let v = h.state();
    assert!(v.messages.is_empty(), "{:?}", v.messages);
    assert_eq!(v.scene.layers.len(), 2);
    let refused = &v.scene.layers[1];
    assert_eq!(refused.model.path, folder.join("refused_000/arch.ply"));
    assert!(refused.visible && !v.scene.layers[0].visible);
    let kept = refused.model.triangles.len() as f64 / first_triangles as f64;
    assert!(kept < 0.97, "{kept}");
    let kept_record = arch3d_engine::scan::ScanRecord::read(&folder.join("refused_000"))
        .expect("the refused mesh's record");
    assert_eq!(kept_record.views, record.views[1..]);
    drop(h);

    let mut viewer = Viewer::default();
    viewer.open(&folder);

    // The guidance screen on that scan: the engine's loop to the planned depth, the axes shown.
    assert!(arch3d_viewer::guidance::GuidancePanel::available(&folder));
    viewer.guidance.start(&folder, &egui::Context::default());
    let started = Instant::now();
    while viewer.guidance.running() && started.elapsed() < Duration::from_secs(600) {
        viewer.guidance.poll();
        std::thread::sleep(Duration::from_millis(50));
    }
    let s = &viewer.guidance.state;
    assert!(s.stopped.is_none(), "{:?}", s.stopped);
    let record = s.finished.as_ref().expect("a guided implant");
    // The trials' accuracy (issue 15: mean entry 0.3 mm, angle 0.5°) on one implant, with room:
    // the 100-trial worst cases are 0.074 mm and 0.099°.
    assert!(record.deviations.entry_mm < 0.3, "{:?}", record.deviations);
    assert!(record.deviations.angle_deg < 0.5, "{:?}", record.deviations);
    assert_eq!(s.cue, Some(arch3d_engine::device::DepthCue::Stop));
    assert!(s.to_go_mm.is_some_and(|t| t <= 0.0));
    // Planned axis (overhang and implant), current axis and the tip's cross.
    assert_eq!(viewer.guidance.segments().len(), 5);
}

#[test]
fn a_cancelled_scan_stops_and_leaves_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut p = panel(dir.path());
    p.start(&egui::Context::default()).expect("starts");
    p.cancel();
    match finish(&mut p).0 {
        ScanOutcome::Stopped(m) => assert!(m.contains("cancel"), "{m}"),
        ScanOutcome::Open(f) => panic!("finished despite the cancel: {}", f.display()),
        ScanOutcome::Running => unreachable!(),
    }
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .expect("read")
        .flatten()
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
