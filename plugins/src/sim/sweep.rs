//! Single-view trueness with one effect turned up at a time: how much each part of the image
//! formation model costs in accuracy, for a rig preset. Everything stays in memory.

use arch3d_engine::capture::{FrameStack, ViewPose};
use arch3d_engine::device::{Cameras, Projector, Stage};
use arch3d_engine::image::Pixels;
use arch3d_engine::kernels::Compute;
use arch3d_engine::patterns::DecodeParams;
use arch3d_engine::reconstruct::{self, Reconstructor};
use arch3d_engine::report::{coverage, trueness_with_coverage, TruenessOptions};
use arch3d_engine::{Error, Result};
use nalgebra::Point3;

use super::arch::{Arch, Jaw};
use super::effects::Effects;
use super::optics::Scene;
use super::rig::Preset;
use super::scan::{
    config_rig, plate_for, sim_scanner, stage_calibration, steps_over, submesh, SimScanConfig,
};
use super::stage::StageFaults;

/// One row of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// What was changed from the defaults.
    pub label: String,
    /// Points reconstructed.
    pub points: usize,
    /// RMS distance to the ground truth at the true pose, mm.
    pub rms_mm: f64,
    /// 95th percentile of |distance|, mm.
    pub p95_mm: f64,
    /// Share of the seen (lit) surface covered.
    pub coverage_seen: f64,
    /// Share of the surface lit within the grazing limit covered.
    pub coverage_measurable: f64,
}

/// The effects of the sweep: the defaults, every effect off, then each effect turned up alone.
pub fn sweep_effects() -> Vec<(String, Effects)> {
    let d = Effects::default();
    let mut rows = vec![
        ("defaults".to_string(), d.clone()),
        ("all effects off".to_string(), Effects::ideal()),
    ];
    let mut up = |label: &str, f: &dyn Fn(&mut Effects)| {
        let mut e = d.clone();
        f(&mut e);
        rows.push((label.to_string(), e));
    };
    up("supersampling 2 -> 1", &|e| e.supersampling = 1);
    up("lens distortion x3", &|e| e.lens_distortion = 3.0);
    up("projector blur 0.6 -> 1.5 px", &|e| {
        e.projector_blur_px = 1.5
    });
    up("camera blur 0.5 -> 1.5 px", &|e| e.camera_blur_px = 1.5);
    up("defocus growth x3", &|e| {
        e.projector_blur_px_per_mm *= 3.0;
        e.camera_blur_px_per_mm *= 3.0;
    });
    up("gamma 1.5 -> 2.2", &|e| e.gamma = 2.2);
    up("ambient 0.05 -> 0.3", &|e| e.ambient = 0.3);
    up("projector black 0.002 -> 0.02", &|e| {
        e.projector_black = 0.02
    });
    up("exposure 0.7 -> 1.4", &|e| e.exposure = 1.4);
    up("read noise 5 -> 20 e", &|e| e.read_noise_e = 20.0);
    up("full well 10000 -> 2500 e", &|e| e.full_well_e = 2500.0);
    up("bits 10 -> 8", &|e| e.bits = 8);
    up("vignetting 0.3 -> 0.7", &|e| e.vignetting = 0.7);
    up("specular x3", &|e| e.specular = 3.0);
    up("subsurface x3", &|e| e.subsurface = 3.0);
    rows
}

/// Captures one view of `scene` over the arch point `target_mm` with `config` and measures its
/// trueness at the true pose.
pub fn single_view(
    arch: &Arch,
    scene: &Scene,
    config: &SimScanConfig,
    target_mm: [f64; 2],
    label: &str,
    threads: usize,
) -> Result<SweepRow> {
    config.validate()?;
    let rig = config_rig(config);
    let calibration = stage_calibration(arch, config.jaw, &rig);
    let plate = plate_for(config.jaw);
    let steps = steps_over(&calibration, &rig, config.jaw, target_mm);
    let mut scanner = sim_scanner(
        scene,
        config,
        &rig,
        calibration,
        StageFaults::none(),
        threads,
    )?;
    scanner.set_plate(plate)?;
    scanner.start_move(steps)?;
    let (pw, ph) = scanner.projector_size();
    let n = config.codec.frame_count(pw, ph);
    let cams = scanner.camera_names().len();
    let mut samples: Vec<Vec<u16>> = vec![Vec::new(); cams];
    let mut size = (0, 0);
    for i in 0..n {
        let frame = config
            .codec
            .frame(i, pw, ph)
            .ok_or_else(|| Error::Internal(format!("frame {i} out of range")))?;
        scanner.show(&frame.render(pw, ph))?;
        for (k, img) in scanner.capture()?.into_iter().enumerate() {
            size = (img.width, img.height);
            match img.pixels {
                Pixels::U8(p) => samples[k].extend(p.iter().map(|&v| u16::from(v))),
                Pixels::U16(p) => samples[k].extend_from_slice(&p),
            }
        }
    }
    let truth = scanner
        .poses()
        .last()
        .cloned()
        .ok_or_else(|| Error::Internal("no view".into()))?;
    let manifest = arch3d_engine::capture::CaptureManifest {
        path: "sweep".into(),
        codec: config.codec.clone(),
        projector_size: (pw, ph),
        bit_depth: config.effects.bits,
        cameras: Vec::new(),
        decode: sim_decode_params(),
        view_pose: Some(ViewPose::default()),
        filters: super::scan::sim_filters(&rig),
    };
    let rec = Reconstructor::new(Compute::Cpu { threads })?.with_filters(&manifest.filters);
    let mut points = Vec::new();
    for (k, s) in samples.into_iter().enumerate() {
        let stack = FrameStack {
            width: size.0,
            height: size.1,
            frames: n,
            bit_depth: manifest.bit_depth,
            samples: if config.effects.bits == 8 {
                Pixels::U8(s.iter().map(|&v| v as u8).collect())
            } else {
                Pixels::U16(s)
            },
        };
        let (mut p, _, _) = rec.reconstruct_camera(&rig.rig, k, &stack, &manifest)?;
        reconstruct::transform_points(&mut p, &truth.t_arch_scanner);
        points.extend(
            p.iter()
                .map(|q| Point3::new(q.position[0], q.position[1], q.position[2]).cast()),
        );
    }
    let seen = submesh(&arch.mesh, &truth.seen_triangles);
    let measurable = submesh(&arch.mesh, &truth.measurable_triangles);
    let options = TruenessOptions::default();
    let rep = trueness_with_coverage(&points, &arch.mesh, Some(&seen), &options);
    Ok(SweepRow {
        label: label.to_string(),
        points: rep.points,
        rms_mm: rep.rms_mm,
        p95_mm: rep.abs_percentiles_mm[2],
        coverage_seen: rep.coverage,
        coverage_measurable: coverage(&points, &measurable, &options),
    })
}

/// Neighbours that must agree with a point of a simulated view (of 8; see
/// `Reconstructor::with_min_support`).
pub const SIM_MIN_SUPPORT: u32 = 4;

/// The decoder thresholds the simulated captures are written with.
pub fn sim_decode_params() -> DecodeParams {
    // The simulated cameras have 10-16 bits and little noise: dim gingiva at grazing incidence
    // still decodes at a few 8-bit levels of contrast (the defaults, 20 and 8, suit SLStudio's
    // 8-bit webcam frames), still ≥ 8 σ of the read + shot noise there. Pixels whose modulation
    // is under 25 % of their brightness are lit mostly by light that scattered or defocused in
    // from elsewhere (shadow edges, translucency); 40 % also rejected sharp but blurred enamel
    // (`arch3d sim sweep`: 59 % instead of 94 % coverage at 1.5 px projector blur).
    DecodeParams {
        shadow_threshold: 5.0,
        min_modulation: 2.5,
        min_modulation_ratio: 0.25,
        max_stripe_offset: 0.75,
        ..DecodeParams::default()
    }
}

/// The sweep over [`sweep_effects`] for `preset` on the lower arch of `seed`, viewing the first
/// molar 36. `progress` hears each row's label as it starts.
pub fn sweep(
    preset: Preset,
    seed: u64,
    threads: usize,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<SweepRow>> {
    let base = SimScanConfig {
        preset,
        ..SimScanConfig::new(Jaw::Lower, 1, seed)
    };
    let arch = super::arch::generate(&super::arch::ArchParams::new(Jaw::Lower, seed));
    let scene = Scene::new(arch.mesh.clone(), arch.materials.clone());
    let molar = arch
        .teeth
        .iter()
        .find(|t| t.fdi == 36)
        .ok_or_else(|| Error::Internal("the arch has no tooth 36".into()))?;
    let target = [molar.centre_mm[0], molar.centre_mm[1]];
    let mut rows = Vec::new();
    for (label, effects) in sweep_effects() {
        progress(&label);
        let config = SimScanConfig {
            effects,
            ..base.clone()
        };
        rows.push(single_view(
            &arch, &scene, &config, target, &label, threads,
        )?);
    }
    Ok(rows)
}
