//! Slider-stage calibration on the simulator (Arch3D §4.4): the marked chessboard seen at a
//! 5 × 4 grid of stage positions, every view identified by its marks, and the bundle against
//! the simulated stage's truth (yaw 0.15°, squareness 0.1°, pitch 0.05°, screw pitch errors
//! +0.03 % and −0.02 %, the head mounted 0.03–0.05° and 20–40 µm off its drawing, 20 µm of
//! backlash taken up from below).

use arch3d_engine::calib::stage::{calibrate_stage, detect_stage_target, StageTargetFile};
use arch3d_engine::formats;
use arch3d_engine::rig::Rig;
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::target::{simulate_stage_target, StageTargetConfig};

fn angle_deg(a: &nalgebra::Vector3<f64>, b: &nalgebra::Vector3<f64>) -> f64 {
    a.normalize()
        .dot(&b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn the_stage_is_calibrated_from_partial_views_of_the_marked_board() {
    let dir = tempfile::tempdir().unwrap();
    let config = StageTargetConfig::new(Jaw::Lower, 1);
    let out = simulate_stage_target(&config, dir.path(), 2, &mut |_, _| {}).unwrap();
    let rig = Rig::load(&out.rig_path).unwrap();
    let (target, observations) = detect_stage_target(&out.manifest, &rig, 2).unwrap();
    // Every image of both cameras is identified, each from part of the board only.
    assert_eq!(observations.len(), 40);
    let board_corners = target.board.board().corner_count();
    for o in &observations {
        assert!(
            o.corners.len() > 100 && o.corners.len() < board_corners / 4,
            "{}: {} of {board_corners} corners",
            o.image.display(),
            o.corners.len()
        );
    }
    // Every identified corner is the right one: through the true stage it reprojects within
    // half a pixel (a corner taken for its neighbour would be ~85 px off).
    let t_board_arch = target.t_arch_board.inverse();
    let mut worst = 0.0f64;
    for o in &observations {
        let cam = &rig.cameras[o.camera];
        let t_cam_board = (t_board_arch
            * out.truth.t_arch_scanner(o.stage_steps, 0.0, target.plate)
            * cam.t_scanner_device)
            .inverse();
        for (k, px) in &o.corners {
            let q = cam
                .model
                .project(&(t_cam_board * target.board.board().point(*k)))
                .unwrap();
            worst = worst.max((q - px).norm());
        }
    }
    assert!(worst < 0.5, "worst corner {worst:.3} px from the truth");

    let fit = calibrate_stage(&rig, &target, &observations).unwrap();
    let (cal, truth, nominal) = (&fit.calibration, &out.truth, &out.nominal);
    let ax = angle_deg(&cal.axis_x, &truth.axis_x);
    let ay = angle_deg(&cal.axis_y, &truth.axis_y);
    let scale = [0, 1].map(|a| (cal.mm_per_step[a] / truth.mm_per_step[a] - 1.0).abs());
    let dt =
        (cal.t_head_scanner.translation.vector - truth.t_head_scanner.translation.vector).norm();
    let dr = cal
        .t_head_scanner
        .rotation
        .angle_to(&truth.t_head_scanner.rotation)
        .to_degrees();
    println!(
        "RMS {:.3} px; axis x {ax:.5}°, axis y {ay:.5}° off; scales {:.1} ppm, {:.1} ppm off; \
         T_head_scanner {:.2} µm, {dr:.5}° off (nominal: axes {:.3}°, {:.3}°, scales {:.3} %, {:.3} %)",
        fit.report.rms_px,
        1e6 * scale[0],
        1e6 * scale[1],
        1e3 * dt,
        angle_deg(&nominal.axis_x, &truth.axis_x),
        angle_deg(&nominal.axis_y, &truth.axis_y),
        100.0 * (nominal.mm_per_step[0] / truth.mm_per_step[0] - 1.0).abs(),
        100.0 * (nominal.mm_per_step[1] / truth.mm_per_step[1] - 1.0).abs(),
    );
    // The bounds: directions within 0.01°, scales within 0.02 % (the faults are 10 to
    // 15 times that). A corner is good to ~0.07 px here, and thousands of them pin the head's
    // place on the carriage to a few µm and thousandths of a degree.
    assert!(ax < 0.01 && ay < 0.01, "{ax} {ay}");
    assert!(scale.iter().all(|s| *s < 2e-4), "{scale:?}");
    assert!(dt < 0.005 && dr < 0.005, "{dt} mm {dr}°");
    assert!(fit.report.rms_px < 0.15, "{}", fit.report.rms_px);
    // Every parameter has a standard deviation, and the truth lies within 5 of them for the
    // squareness and the screws (the bundle's σ is not a wish).
    let param = |name: &str| {
        fit.report
            .parameters
            .iter()
            .find(|p| p.name == name)
            .unwrap_or_else(|| panic!("no {name}"))
    };
    assert!(fit.report.parameters.iter().all(|p| p.std_dev > 0.0));
    let sq = param("squareness_deg");
    assert!((sq.value - 0.1).abs() < 5.0 * sq.std_dev + 1e-3, "{sq:?}");
    let kx = param("mm_per_step_x");
    assert!(
        (kx.value - truth.mm_per_step[0]).abs() < 5.0 * kx.std_dev + 1e-8,
        "{kx:?}"
    );
}

#[test]
fn a_stage_capture_whose_marks_cannot_be_identified_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = StageTargetConfig::new(Jaw::Lower, 2);
    config.grid = [2, 2];
    let out = simulate_stage_target(&config, dir.path(), 2, &mut |_, _| {}).unwrap();
    let rig = Rig::load(&out.rig_path).unwrap();
    let file: StageTargetFile = formats::read(&out.manifest).unwrap();
    // One image replaced by the plate alone (no board in view): no mark can be identified.
    let victim = dir.path().join(&file.captures[1].images["cam1"]);
    let (w, h) = (rig.cameras[1].model.width, rig.cameras[1].model.height);
    arch3d_engine::image::write_png_u8(&victim, w, h, &vec![90u8; (w * h) as usize]).unwrap();
    let e = detect_stage_target(&out.manifest, &rig, 2)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pos_001") && e.contains("cam1.png") && e.contains("board"),
        "{e}"
    );
    // A layout that is not a chessboard is refused naming the row and square.
    let mut bad = file.clone();
    bad.board.layout[2].replace_range(0..1, "-");
    formats::write(&out.manifest, &bad).unwrap();
    let e = detect_stage_target(&out.manifest, &rig, 2)
        .unwrap_err()
        .to_string();
    assert!(e.contains("board") && e.contains("row 2 square 0"), "{e}");
}
