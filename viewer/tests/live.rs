//! The Scan panel's worker: a quick simulated scan (the Arch3D paper's small cameras, eight
//! overlapping views) from stage calibration to mesh, opened when done, and an implant guided
//! onto it by the guidance screen; and a cancelled scan, which stops, says so, and leaves no
//! half-written folder.

use std::time::{Duration, Instant};

use arch3d_plugins::sim::rig::Preset;
use arch3d_viewer::app::Viewer;
use arch3d_viewer::live::{ScanOutcome, ScanPanel};

fn panel(folder: &std::path::Path) -> ScanPanel {
    let mut p = ScanPanel::default();
    p.views = 8;
    p.preset = Preset::Arch3dPaper;
    p.folder = folder.display().to_string();
    p
}

/// Polls until the scan ends (10 minutes at most: the paper's rig scans in well under one).
fn finish(p: &mut ScanPanel) -> ScanOutcome {
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(600) {
        match p.poll() {
            ScanOutcome::Running => std::thread::sleep(Duration::from_millis(50)),
            done => return done,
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
    let folder = match finish(&mut p) {
        ScanOutcome::Open(folder) => folder,
        ScanOutcome::Stopped(m) => panic!("{m}"),
        ScanOutcome::Running => unreachable!(),
    };
    assert!(!p.running());
    for mesh in ["arch.stl", "arch.ply", "arch.glb"] {
        assert!(folder.join(mesh).is_file(), "{mesh}");
    }
    let mut viewer = Viewer::default();
    viewer.open(&folder);
    assert!(viewer.messages.is_empty(), "{:?}", viewer.messages);
    assert!(viewer.scene.layers[0].model.is_mesh());
    assert_eq!(viewer.scene.views.len(), 8);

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
    match finish(&mut p) {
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
