//! The simulated scanner: physical plausibility of its images, the round trip through the
//! decoder, and single-view trueness of a full simulated scan of a dental arch.

use arch3d_engine::capture::{CaptureManifest, FrameStack};
use arch3d_engine::device::{Cameras, Projector};
use arch3d_engine::image::{GrayImage, Pixels};
use arch3d_engine::kernels::decode::decode_cpu;
use arch3d_engine::kernels::Compute;
use arch3d_engine::patterns::{Axes, Codec, DecodeParams};
use arch3d_engine::reconstruct::{self, Reconstructor};
use arch3d_engine::report::{trueness_with_coverage, TruenessOptions};
use arch3d_engine::stage::StageCalibration;
use arch3d_plugins::sim::arch::{Jaw, Material};
use arch3d_plugins::sim::effects::Effects;
use arch3d_plugins::sim::optics::Scene;
use arch3d_plugins::sim::rig::{preset_rig, Preset};
use arch3d_plugins::sim::scan::{simulate_scan, submesh, SimScanConfig, SimScanOutput};
use arch3d_plugins::sim::scanner::SimScanner;
use arch3d_plugins::sim::shapes;
use arch3d_plugins::sim::stage::{SimStage, StageFaults};
use nalgebra::{Isometry3, Point3, Vector3};

const CODEC: Codec = Codec::GrayPhase {
    axes: Axes::Columns,
    period: 16,
    steps: 8,
};

/// A scanner looking straight down at `scene` with its focus plane at z = `focus_z`.
fn scanner(scene: &Scene, preset: Preset, effects: Effects, focus_z: f64) -> SimScanner<'_> {
    let rig = preset_rig(preset, 2);
    let calibration = StageCalibration {
        mm_per_step: [0.005, 0.005],
        axis_x: Vector3::x(),
        axis_y: Vector3::y(),
        t_arch_stage: Isometry3::new(
            Vector3::new(0.0, 0.0, focus_z + rig.focus_mm),
            Vector3::x() * std::f64::consts::PI,
        ),
        t_head_scanner: rig.t_head_scanner,
    };
    let stage = SimStage::new(calibration, StageFaults::none(), 7);
    SimScanner::new(scene, rig, effects, stage, 11, 2).unwrap()
}

fn samples(img: &GrayImage) -> Vec<f64> {
    match &img.pixels {
        Pixels::U8(p) => p.iter().map(|&v| f64::from(v)).collect(),
        Pixels::U16(p) => p.iter().map(|&v| f64::from(v)).collect(),
    }
}

fn white_frame(s: &mut SimScanner) -> Vec<GrayImage> {
    let (w, h) = s.projector_size();
    s.show(&vec![255u8; (w * h) as usize]).unwrap();
    s.capture().unwrap()
}

#[test]
fn doubling_exposure_doubles_the_signal_below_saturation() {
    let scene = Scene::new(shapes::plate(60.0, 2.0), vec![Material::Base]);
    let base = Effects {
        exposure: 0.3,
        ..Effects::ideal()
    };
    let mut a = scanner(&scene, Preset::Arch3dPaper, base.clone(), 0.0);
    let mut b = scanner(
        &scene,
        Preset::Arch3dPaper,
        Effects {
            exposure: 0.6,
            ..base
        },
        0.0,
    );
    let (one, two) = (
        samples(&white_frame(&mut a)[0]),
        samples(&white_frame(&mut b)[0]),
    );
    let max = 65535.0;
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for (x, y) in one.iter().zip(&two) {
        if *x > 1000.0 && *y < 0.95 * max {
            // 16-bit rounding: ±0.5 DN on each side.
            worst = worst.max((y - 2.0 * x).abs());
            n += 1;
        }
    }
    println!("{n} lit pixels; worst |DN(2e) - 2 DN(e)| = {worst:.2}");
    assert!(n > 50_000, "{n}");
    assert!(worst <= 1.5, "{worst}");
}

#[test]
fn noise_statistics_match_the_configured_model() {
    let scene = Scene::new(shapes::plate(60.0, 2.0), vec![Material::Base]);
    let effects = Effects {
        shot_noise: true,
        read_noise_e: 12.0,
        exposure: 0.4,
        ..Effects::ideal()
    };
    let mut s = scanner(&scene, Preset::Arch3dPaper, effects.clone(), 0.0);
    let frames: Vec<Vec<f64>> = (0..16).map(|_| samples(&white_frame(&mut s)[0])).collect();
    let to_e = effects.full_well_e / 65535.0;
    let (mut ratio_sum, mut n) = (0.0, 0);
    for p in (0..frames[0].len()).step_by(7) {
        let v: Vec<f64> = frames.iter().map(|f| f[p] * to_e).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        if mean < 500.0 {
            continue;
        }
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
        ratio_sum += var / (mean + effects.read_noise_e.powi(2));
        n += 1;
    }
    let ratio = ratio_sum / n as f64;
    // Each per-pixel variance from 16 frames has a relative standard error of sqrt(2/15) = 0.37;
    // averaged over n > 1,000 pixels that is < 0.012, so 4 % is a > 3 σ bound.
    println!("{n} pixels: measured / modelled variance = {ratio:.4}");
    assert!(n > 1000);
    assert!((ratio - 1.0).abs() < 0.04, "{ratio}");
}

#[test]
fn patterns_decode_back_to_the_projector_coordinates_that_rendered_them() {
    // A plate in focus (no noise; the default rig's blur and distortion on): the frames are
    // the ones `arch3d patterns` writes (Codec::frame + render).
    let scene = Scene::new(shapes::plate(60.0, 2.0), vec![Material::Base]);
    let effects = Effects {
        projector_blur_px: 0.6,
        camera_blur_px: 0.5,
        lens_distortion: 1.0,
        ..Effects::ideal()
    };
    let mut s = scanner(&scene, Preset::Arch3dPaper, effects, 0.0);
    let (w, h) = s.projector_size();
    let per_camera = capture_sequence(&mut s);
    let truth: Vec<Vec<[f32; 2]>> = s
        .geometry()
        .iter()
        .map(|g| g.true_projector.clone())
        .collect();
    let plans: Vec<_> = CODEC
        .plans(w, h, &DecodeParams::default())
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    for (cam, frames) in per_camera.iter().enumerate() {
        let stack = stack_of(frames);
        let decoded = decode_cpu(&stack.view(), &plans, 2).unwrap();
        let (cw, ch) = (frames[0].width as usize, frames[0].height as usize);
        let (mut worst, mut sum2, mut count, mut lit) = (0.0f32, 0.0f64, 0, 0);
        // Pixels within the blur's reach of an image border (the camera's or the projector's)
        // see a clamped, one-sided neighbourhood and are counted apart.
        let (mut edge_worst, mut edge_count) = (0.0f32, 0);
        for (i, (c, t)) in decoded[0].coord.iter().zip(&truth[cam]).enumerate() {
            if !t[0].is_finite() {
                continue;
            }
            lit += 1;
            if c.is_finite() {
                let e = (c - t[0]).abs();
                let (x, y) = (i % cw, i / cw);
                let border = x < 4 || y < 4 || x + 4 >= cw || y + 4 >= ch;
                if border || t[0] < 4.0 || t[0] > w as f32 - 5.0 {
                    edge_worst = edge_worst.max(e);
                    edge_count += 1;
                    continue;
                }
                worst = worst.max(e);
                sum2 += f64::from(e * e);
                count += 1;
            }
        }
        let rms = (sum2 / count as f64).sqrt();
        println!(
            "cam{cam}: {} of {lit} lit pixels decoded; inside: RMS {rms:.4} px, max {worst:.4} px; \
             {edge_count} within 4 px of a border: max {edge_worst:.4} px",
            count + edge_count
        );
        assert!((count + edge_count) as f64 > 0.97 * lit as f64);
        // The bound, as a maximum over every pixel away from the borders.
        assert!(worst < 0.02, "{worst}");
        assert!(rms < 0.01, "{rms}");
    }
}

/// Shows every frame of [`CODEC`] (as `arch3d patterns` renders them) and returns each
/// camera's captures in order.
fn capture_sequence(s: &mut SimScanner) -> Vec<Vec<GrayImage>> {
    let (w, h) = s.projector_size();
    let mut per_camera: Vec<Vec<GrayImage>> = vec![Vec::new(); s.camera_names().len()];
    for i in 0..CODEC.frame_count(w, h) {
        s.show(&CODEC.frame(i, w, h).unwrap().render(w, h)).unwrap();
        for (k, img) in s.capture().unwrap().into_iter().enumerate() {
            per_camera[k].push(img);
        }
    }
    per_camera
}

fn stack_of(frames: &[GrayImage]) -> FrameStack {
    let mut all = Vec::new();
    for f in frames {
        if let Pixels::U16(p) = &f.pixels {
            all.extend_from_slice(p);
        }
    }
    FrameStack {
        width: frames[0].width,
        height: frames[0].height,
        frames: frames.len() as u32,
        bit_depth: 16,
        samples: Pixels::U16(all),
    }
}

#[test]
fn shadowed_pixels_are_masked() {
    // A sphere on a plate: its projector shadow falls on the plate where the cameras see it.
    let mut mesh = shapes::plate(60.0, 2.0);
    // Off the projector's axis, so that its shadow falls beside it onto the plate.
    let ball = shapes::icosphere(Point3::new(6.0, 2.0, 3.0), 3.0, 4);
    let offset = mesh.vertices.len() as u32;
    mesh.vertices.extend(ball.vertices);
    mesh.triangles
        .extend(ball.triangles.iter().map(|t| t.map(|v| v + offset)));
    let scene = Scene::new(mesh, vec![Material::Base]);
    let mut s = scanner(&scene, Preset::Arch3dPaper, Effects::default(), 2.0);
    let (w, h) = s.projector_size();
    let per_camera = capture_sequence(&mut s);
    let truths: Vec<Vec<[f32; 2]>> = s
        .geometry()
        .iter()
        .map(|g| g.true_projector.clone())
        .collect();
    let (mut shadowed, mut decoded_in_shadow) = (0, 0);
    for (frames, truth) in per_camera.iter().zip(&truths) {
        let stack = stack_of(frames);
        let params = arch3d_plugins::sim::sweep::sim_decode_params();
        let plans: Vec<_> = CODEC
            .plans(w, h, &params)
            .into_iter()
            .map(|(_, p)| p)
            .collect();
        let decoded = decode_cpu(&stack.view(), &plans, 2).unwrap();
        let white = samples(&frames[0]);
        // Fully shadowed pixels (and their four neighbours): no ray lit, yet the camera sees the
        // ambient-lit plate.
        for (i, t) in truth.iter().enumerate() {
            let unlit = t[0].is_nan() && white[i] > 0.0;
            let neighbours_unlit = [1usize, frames[0].width as usize].iter().all(|d| {
                truth.get(i + d).is_some_and(|q| q[0].is_nan())
                    && i >= *d
                    && truth[i - d][0].is_nan()
            });
            if unlit && neighbours_unlit {
                shadowed += 1;
                if decoded[0].coord[i].is_finite() {
                    decoded_in_shadow += 1;
                }
            }
        }
    }
    println!("{decoded_in_shadow} of {shadowed} shadowed pixels decoded");
    assert!(shadowed > 1000, "{shadowed}");
    assert!(decoded_in_shadow as f64 <= 0.001 * shadowed as f64);
}

/// View 0 of a simulated scan, reconstructed from its files with the simulator's filters and
/// placed in the arch frame by its true pose.
fn reconstruct_first_view(out: &SimScanOutput, shared: &std::path::Path) -> Vec<Point3<f64>> {
    let rig = arch3d_engine::rig::Rig::load(&out.rig_path).unwrap();
    let manifest = CaptureManifest::load(&out.views[0].manifest, shared).unwrap();
    let rec = Reconstructor::new(Compute::Cpu { threads: 2 })
        .unwrap()
        .with_min_incidence_cosine(reconstruct::GRAZING_LIMIT_COSINE)
        .with_depth_range(out.working_depth_mm.0 as f32, out.working_depth_mm.1 as f32)
        .with_min_support(arch3d_plugins::sim::sweep::SIM_MIN_SUPPORT);
    let mut points = Vec::new();
    for (k, frames) in manifest.cameras.iter().enumerate() {
        let stack = FrameStack::load(&frames.files, manifest.bit_depth, 2).unwrap();
        let (mut p, _, _) = rec.reconstruct_camera(&rig, k, &stack, &manifest).unwrap();
        reconstruct::transform_points(&mut p, &out.truth[0].t_arch_scanner);
        points.extend(
            p.iter()
                .map(|q| Point3::new(q.position[0], q.position[1], q.position[2]).cast::<f64>()),
        );
    }
    points
}

#[test]
fn a_simulated_view_of_a_lower_arch_is_true_to_the_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = SimScanConfig::new(Jaw::Lower, 1, 5);
    // The lower left first molar and second premolar: cusps, fissures, contacts, gingiva.
    let out0 = arch3d_plugins::sim::arch::generate(&arch3d_plugins::sim::arch::ArchParams::new(
        Jaw::Lower,
        5,
    ));
    let m = out0.teeth.iter().find(|t| t.fdi == 36).unwrap();
    config.targets_mm = Some(vec![[m.centre_mm[0], m.centre_mm[1]]]);
    let out = simulate_scan(&config, dir.path(), 2, &mut |_| {}).unwrap();
    let points = reconstruct_first_view(&out, dir.path());
    let seen = submesh(&out.arch.mesh, &out.truth[0].seen_triangles);
    let measurable = submesh(&out.arch.mesh, &out.truth[0].measurable_triangles);
    let options = TruenessOptions::default();
    let all = trueness_with_coverage(&points, &out.arch.mesh, Some(&seen), &options);
    let lit = trueness_with_coverage(&points, &out.arch.mesh, Some(&measurable), &options);
    println!("true pose: {}", all.summary());
    println!(
        "coverage of the surface lit within 75°: {:.1} %",
        100.0 * lit.coverage
    );
    assert!(all.rms_mm <= 0.015, "RMS {:.4} mm", all.rms_mm);
    assert!(lit.coverage >= 0.90, "coverage {:.3}", lit.coverage);

    // The simulation's own files read back as what it was made with.
    use arch3d_engine::formats;
    use arch3d_plugins::sim::files::{SimRecord, StagePosesFile, TeethFile};
    let sim: SimRecord = formats::read(&dir.path().join("sim.json")).expect("arch3d-sim/1");
    assert_eq!(
        (sim.jaw, sim.seed, sim.preset.as_deref()),
        (Jaw::Lower, 5, Some("modern"))
    );
    assert_eq!(sim.effects, config.effects);
    let teeth: TeethFile =
        formats::read(&dir.path().join("truth/teeth.json")).expect("arch3d-teeth/1");
    assert_eq!(teeth.teeth, out.arch.teeth);
    let poses: StagePosesFile =
        formats::read(&dir.path().join("truth/stage_poses.json")).expect("arch3d-stage-poses/1");
    assert_eq!(poses.views.len(), out.views.len());
    assert_eq!(poses.views[0].stage_steps, out.views[0].stage_steps);
    let t = out.truth[0].t_arch_scanner.translation.vector;
    let read = poses.views[0].t_arch_scanner_true.translation;
    assert!(
        (0..3).all(|i| (read[i] - t[i]).abs() < 1e-9),
        "{read:?} vs {t:?}"
    );
}

#[test]
fn trueness_of_a_reconstructed_sphere_agrees_with_the_analytic_distance() {
    // A 5 mm ball on a plate, scanned by the simulator with every effect at its default. The
    // report's point-to-mesh distances are checked against the analytic distance to the sphere
    // the mesh approximates (level-6 facets lie within r (1 - cos(edge / 2r)) ≈ 0.2 µm of it).
    let (centre, radius) = (Point3::new(0.0, 0.0, 0.0), 5.0);
    let ball = shapes::icosphere(centre, radius, 6);
    let scene = Scene::new(ball.clone(), vec![Material::Base]);
    let mut s = scanner(&scene, Preset::Arch3dPaper, Effects::default(), 3.0);
    let (w, h) = s.projector_size();
    let per_camera = capture_sequence(&mut s);
    let t_arch_scanner = s.poses()[0].t_arch_scanner;
    let rig = preset_rig(Preset::Arch3dPaper, 2).rig;
    let manifest = CaptureManifest {
        path: "sphere".into(),
        codec: CODEC,
        projector_size: (w, h),
        bit_depth: 10,
        cameras: Vec::new(),
        decode: arch3d_plugins::sim::sweep::sim_decode_params(),
        view_pose: None,
        filters: Default::default(),
    };
    // The simulator's filters, so that the comparison is over a cloud as the demo makes it.
    let rec = Reconstructor::new(Compute::Cpu { threads: 2 })
        .unwrap()
        .with_min_incidence_cosine(reconstruct::GRAZING_LIMIT_COSINE)
        .with_min_support(arch3d_plugins::sim::sweep::SIM_MIN_SUPPORT);
    let mut points = Vec::new();
    for (k, frames) in per_camera.iter().enumerate() {
        let mut stack = stack_of(frames);
        stack.bit_depth = 10;
        let (mut p, _, _) = rec.reconstruct_camera(&rig, k, &stack, &manifest).unwrap();
        reconstruct::transform_points(&mut p, &t_arch_scanner);
        points.extend(
            p.iter()
                .map(|q| Point3::new(q.position[0], q.position[1], q.position[2]).cast::<f64>()),
        );
    }
    let report = arch3d_engine::report::trueness(&points, &ball, &TruenessOptions::default());
    let analytic: Vec<f64> = points
        .iter()
        .map(|p| (p - centre).norm() - radius)
        .collect();
    let m = analytic.len() as f64;
    let rms = (analytic.iter().map(|d| d * d).sum::<f64>() / m).sqrt();
    let mean_abs = analytic.iter().map(|d| d.abs()).sum::<f64>() / m;
    let mean = analytic.iter().sum::<f64>() / m;
    println!(
        "{} points: report RMS {:.4} µm, analytic {:.4} µm; mean |d| {:.4} / {:.4} µm; bias {:.4} / {:.4} µm",
        points.len(),
        1e3 * report.rms_mm,
        1e3 * rms,
        1e3 * report.mean_abs_mm,
        1e3 * mean_abs,
        1e3 * report.mean_signed_mm,
        1e3 * mean
    );
    assert!(points.len() > 10_000);
    for (a, b) in [
        (report.rms_mm, rms),
        (report.mean_abs_mm, mean_abs),
        (report.mean_signed_mm, mean),
    ] {
        assert!((a - b).abs() < 1e-3, "{a} vs {b}");
    }
}

#[test]
fn frames_are_deterministic_for_a_seed() {
    let scene = Scene::new(shapes::plate(60.0, 2.0), vec![Material::Base]);
    let render = |seed: u64| {
        let rig = preset_rig(Preset::Arch3dPaper, 2);
        let calibration = StageCalibration {
            mm_per_step: [0.005, 0.005],
            axis_x: Vector3::x(),
            axis_y: Vector3::y(),
            t_arch_stage: Isometry3::new(
                Vector3::new(0.0, 0.0, rig.focus_mm),
                Vector3::x() * std::f64::consts::PI,
            ),
            t_head_scanner: rig.t_head_scanner,
        };
        let stage = SimStage::new(calibration, StageFaults::default(), seed);
        // Thread counts differ on purpose: the noise streams are per row, not per thread.
        let mut s = SimScanner::new(
            &scene,
            rig,
            Effects::default(),
            stage,
            seed,
            1 + seed as usize % 2,
        )
        .unwrap();
        samples(&white_frame(&mut s)[0])
    };
    let (a, b, c) = (render(3), render(3), render(4));
    assert_eq!(a, b, "the same seed must give the same frame");
    let differ = a.iter().zip(&c).filter(|(x, y)| x != y).count();
    assert!(
        differ > a.len() / 2,
        "another seed draws other noise ({differ} pixels differ)"
    );
}

#[test]
fn an_upper_arch_scanned_through_the_turned_plate_with_a_tilted_head_is_true() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = SimScanConfig::new(Jaw::Upper, 1, 8);
    config.preset = Preset::Arch3dPaper;
    config.tilt_rad = 8f64.to_radians();
    let out = simulate_scan(&config, dir.path(), 2, &mut |_| {}).unwrap();
    let points = reconstruct_first_view(&out, dir.path());
    // The nominal kinematics (plate turned, head tilted) agree with the true pose up to the
    // stage faults: well under a millimetre.
    let steps = out.views[0].stage_steps;
    let nominal = StageCalibration::load(&out.stage_path)
        .unwrap()
        .t_arch_scanner(steps, config.tilt_rad, out.plate);
    let offset =
        (nominal.translation.vector - out.truth[0].t_arch_scanner.translation.vector).norm();
    let rep = trueness_with_coverage(
        &points,
        &out.arch.mesh,
        Some(&submesh(&out.arch.mesh, &out.truth[0].measurable_triangles)),
        &TruenessOptions::default(),
    );
    println!(
        "upper, tilted 8°: {}; nominal vs true pose {offset:.3} mm",
        rep.summary()
    );
    assert!(offset < 0.5, "{offset}");
    // The paper's rig at default effects gives 16.6 µm on the lower arch (sim sweep); the bound
    // leaves room for the other arch and the tilt, not for a wrong frame (millimetres).
    assert!(rep.rms_mm < 0.03, "{}", rep.rms_mm);
    assert!(rep.coverage > 0.5, "{}", rep.coverage);
}
