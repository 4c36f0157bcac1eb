//! The GPU kernels against their CPU mirrors, on random and on real inputs. Under
//! `ARCH3D_GPU_TESTS=require` (CI, with Mesa's lavapipe) a missing adapter fails these tests.

use arch3d_engine::capture::{CaptureManifest, FrameStack};
use arch3d_engine::image::Pixels;
use arch3d_engine::kernels::decode::{decode_cpu, AxisDecode, AxisPlan, DecodeKernel};
use arch3d_engine::kernels::normals::normals_cpu;
use arch3d_engine::kernels::triangulate::{triangulate_cpu, Decoded};
use arch3d_engine::kernels::view::{decode_and_triangulate, Extras, ViewKernels};
use arch3d_engine::kernels::Compute;
use arch3d_engine::opencv::SizeOverrides;
use arch3d_engine::patterns::{Axes, Codec, DecodeParams};
use arch3d_engine::ply::CloudPoint;
use arch3d_engine::reconstruct::{load_rig, setup_for, Reconstructor};
use arch3d_engine::rig::Rig;
use arch3d_tests::*;

/// Projector coordinates may differ by float rounding (atan2, division order): the bound.
const COORD_TOLERANCE_PX: f32 = 1e-3;

/// Frames of `codec` as a camera sees them through a random smooth mapping with random albedo,
/// ambient light and noise.
fn random_stack(codec: &Codec, proj: (u32, u32), w: u32, h: u32, seed: u64) -> FrameStack {
    let mut rng = Lcg(seed);
    let (a, b, c) = (
        rng.uniform() * 0.5 + 0.6,
        rng.uniform() * 0.2 - 0.1,
        rng.uniform() * 40.0,
    );
    let (d, e, f) = (
        rng.uniform() * 0.2 - 0.1,
        rng.uniform() * 0.5 + 0.6,
        rng.uniform() * 40.0,
    );
    let n = codec.frame_count(proj.0, proj.1);
    let mut samples = Vec::with_capacity((w * h * n) as usize);
    let albedo: Vec<f64> = (0..w * h).map(|_| 0.3 + 0.7 * rng.uniform()).collect();
    for i in 0..n {
        let frame = codec.frame(i, proj.0, proj.1).expect("frame");
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (f64::from(x), f64::from(y));
                let px = a * xf + b * yf + c + 3.0 * (yf / 40.0).sin();
                let py = d * xf + e * yf + f;
                let v = 10.0
                    + 230.0 * albedo[(y * w + x) as usize] * frame.intensity(px, py)
                    + 6.0 * (rng.uniform() - 0.5);
                samples.push(v.clamp(0.0, 255.0).round() as u8);
            }
        }
    }
    FrameStack {
        width: w,
        height: h,
        frames: n,
        bit_depth: 8,
        samples: Pixels::U8(samples),
    }
}

fn compare(label: &str, cpu: &[AxisDecode], gpu: &[AxisDecode]) {
    for (axis, (c, g)) in cpu.iter().zip(gpu).enumerate() {
        let n = c.coord.len();
        let same_validity = c
            .quality
            .iter()
            .zip(&g.quality)
            .filter(|(a, b)| (**a > 0.0) == (**b > 0.0))
            .count();
        let mut worst = 0.0f32;
        for i in 0..n {
            if c.quality[i] > 0.0 && g.quality[i] > 0.0 {
                worst = worst.max((c.coord[i] - g.coord[i]).abs());
            }
        }
        let share = same_validity as f64 / n as f64;
        let valid = c.quality.iter().filter(|q| **q > 0.0).count();
        eprintln!("{label} axis {axis}: {valid} valid, validity agrees on {:.4} %, max |Δcoord| {worst:.2e} px", 100.0 * share);
        assert!(
            valid > n / 10,
            "{label}: too few valid pixels ({valid}) for a meaningful comparison"
        );
        assert!(
            share >= 0.999,
            "{label} axis {axis}: validity agrees on {share}"
        );
        assert!(
            worst <= COORD_TOLERANCE_PX,
            "{label} axis {axis}: max difference {worst}"
        );
    }
}

fn plans(codec: &Codec, proj: (u32, u32), params: &DecodeParams) -> Vec<AxisPlan> {
    codec
        .plans(proj.0, proj.1, params)
        .into_iter()
        .map(|(_, p)| p)
        .collect()
}

#[test]
fn decode_matches_cpu_mirror_on_random_frames() {
    let Some(Compute::Gpu(ctx)) = gpu_or_skip("decode_matches_cpu_mirror_on_random_frames") else {
        return;
    };
    let kernel = DecodeKernel::new(&ctx).expect("decode kernel");
    let proj = (320, 240);
    let codecs = [
        Codec::GrayInverse {
            axes: Axes::Both,
            step: 1,
        },
        Codec::GrayReference {
            axes: Axes::Both,
            skip_lsb: 1,
            step: 1,
        },
        Codec::GrayPhase {
            axes: Axes::Columns,
            period: 16,
            steps: 8,
        },
        Codec::TwoFrequencyPhase {
            axes: Axes::Columns,
            periods: 10,
            steps: 4,
        },
    ];
    for (k, codec) in codecs.iter().enumerate() {
        let stack = random_stack(codec, proj, 400, 300, 17 + k as u64);
        let p = plans(codec, proj, &DecodeParams::default());
        let cpu = decode_cpu(&stack.view(), &p, 2).expect("cpu");
        let gpu = kernel.run(&ctx, &stack.view(), &p).expect("gpu");
        compare(codec.name(), &cpu, &gpu);
        // Half the frame bytes per binding: several row tiles (halo included) whose seams must
        // not show.
        let tiled = kernel
            .run_with_budget(&ctx, &stack.view(), &p, (stack.byte_len() / 2) as u64)
            .expect("tiled");
        compare(&format!("{} (tiled)", codec.name()), &gpu, &tiled);
        if matches!(codec, Codec::GrayPhase { .. }) {
            // The simulator's thresholds: modulation ratio and Gray-stripe consistency on.
            let strict = arch3d_plugins::sim::sweep::sim_decode_params();
            let p = plans(codec, proj, &strict);
            let cpu = decode_cpu(&stack.view(), &p, 2).expect("cpu");
            let gpu = kernel.run(&ctx, &stack.view(), &p).expect("gpu");
            compare(
                &format!("{} (simulator thresholds)", codec.name()),
                &cpu,
                &gpu,
            );
        }
    }
}

/// The real captures held against their calibrations: manifest name, rig file under the
/// shared data root.
const REAL_CAPTURES: [(&str, &str); 3] = [
    (
        "skull_gray.capture.json",
        "data/structured-light/slstudio-skull/calibration.xml",
    ),
    (
        "skull_2x3.capture.json",
        "data/structured-light/slstudio-skull/calibration.xml",
    ),
    (
        "kamino410_capture0.capture.json",
        "data/structured-light/kamino410-procam-capture0/calibration_result.xml",
    ),
];

/// The manifest, camera 0's frames and the rig (sized to the capture's projector) of one of
/// [`REAL_CAPTURES`].
fn real_capture(name: &str, rig_path: &str) -> (CaptureManifest, FrameStack, Rig) {
    let m = CaptureManifest::load(&manifest(name), &shared_root()).expect("manifest");
    let stack = FrameStack::load(&m.cameras[0].files, m.bit_depth, 2).expect("frames");
    let sizes = SizeOverrides {
        camera: None,
        projector: Some(m.projector_size),
    };
    let rig = load_rig(&shared(rig_path), sizes).expect("rig");
    (m, stack, rig)
}

#[test]
fn decode_and_triangulate_match_cpu_mirror_on_real_captures() {
    let Some(Compute::Gpu(ctx)) =
        gpu_or_skip("decode_and_triangulate_match_cpu_mirror_on_real_captures")
    else {
        return;
    };
    let kernels = ViewKernels::new(&ctx).expect("view kernels");
    let (decode, tri) = (&kernels.decode, &kernels.triangulate);
    for (name, rig_path) in REAL_CAPTURES {
        let (m, stack, rig) = real_capture(name, rig_path);
        let p = plans(&m.codec, m.projector_size, &m.decode);
        let cpu = decode_cpu(&stack.view(), &p, 2).expect("cpu");
        let gpu = decode.run(&ctx, &stack.view(), &p).expect("gpu");
        compare(name, &cpu, &gpu);

        let setup = setup_for(&rig, 0).expect("rig with a projector");
        let input = Decoded {
            col: &cpu[0].coord,
            col_quality: &cpu[0].quality,
            row: cpu.get(1).map(|r| (&r.coord[..], &r.quality[..])),
        };
        let pc = triangulate_cpu(&setup, &input, 2);
        let pg = tri
            .triangulate(&ctx, &setup, &input)
            .expect("gpu triangulate");
        // Decode, triangulation and normals chained on the device (whole image, and in tiles
        // of a third of the frames, whose normals come from the range image read back): the
        // same bits as the kernels run one by one with a trip to the host.
        let gpu_input = Decoded {
            col: &gpu[0].coord,
            col_quality: &gpu[0].quality,
            row: gpu.get(1).map(|r| (&r.coord[..], &r.quality[..])),
        };
        let separate = tri
            .triangulate(&ctx, &setup, &gpu_input)
            .expect("gpu triangulate of the gpu decode");
        let separate_normals = kernels
            .normals
            .normals(&ctx, &setup, &separate, 8.0)
            .expect("gpu normals of the gpu points");
        let row = (p.len() > 1).then_some(1);
        for budget in [ctx.max_binding_bytes(), (stack.byte_len() / 3) as u64] {
            let chained = decode_and_triangulate(
                &ctx,
                &kernels,
                &stack.view(),
                &p,
                (0, row),
                &setup,
                Extras {
                    decoded: true,
                    normals_max_step_footprints: Some(8.0),
                },
                budget,
            )
            .expect("chained decode and triangulation");
            let bits =
                |v: &[[f32; 4]]| -> Vec<u32> { v.iter().flatten().map(|x| x.to_bits()).collect() };
            assert!(
                bits(&chained.points) == bits(&separate),
                "{name}: chained points differ (budget {budget})"
            );
            assert!(
                bits(&chained.normals) == bits(&separate_normals),
                "{name}: chained normals differ (budget {budget})"
            );
            for (k, (a, b)) in chained.decoded.iter().zip(&gpu).enumerate() {
                let same = a
                    .coord
                    .iter()
                    .zip(&b.coord)
                    .all(|(x, y)| x.to_bits() == y.to_bits())
                    && a.quality == b.quality;
                assert!(
                    same,
                    "{name}: chained decode of axis {k} differs (budget {budget})"
                );
            }
        }
        let nc = normals_cpu(&setup, &pc, 8.0, 2);
        let ng = kernels
            .normals
            .normals(&ctx, &setup, &pc, 8.0)
            .expect("gpu normals");
        let (mut same, mut worst, mut worst_n, mut both) = (0usize, 0.0f32, 0.0f32, 0usize);
        for i in 0..pc.len() {
            same += usize::from((pc[i][3] > 0.0) == (pg[i][3] > 0.0));
            if pc[i][3] > 0.0 && pg[i][3] > 0.0 {
                both += 1;
                let d = ((0..3).map(|k| (pc[i][k] - pg[i][k]).powi(2)).sum::<f32>()).sqrt()
                    / pc[i][2].abs();
                worst = worst.max(d);
            }
            if nc[i][3] > 0.0 && ng[i][3] > 0.0 {
                worst_n = worst_n.max(
                    (0..3)
                        .map(|k| (nc[i][k] - ng[i][k]).abs())
                        .fold(0.0, f32::max),
                );
            }
        }
        let share = same as f64 / pc.len() as f64;
        eprintln!("{name}: {both} points, validity agrees on {:.4} %, max |Δp|/z {worst:.2e}, max |Δn| {worst_n:.2e}", 100.0 * share);
        assert!(share >= 0.999, "{name}: point validity agrees on {share}");
        // f32 with a different operation order (fused multiply-add on the GPU): a few ulps of the
        // depth, amplified by the Newton and Gauss–Newton steps; 1e-5 of the depth is 2 µm at 200 mm.
        assert!(worst <= 1e-5, "{name}: relative point difference {worst}");
        assert!(worst_n <= 1e-3, "{name}: normal difference {worst_n}");
    }
}

/// The CPU reconstruction (decoding, triangulation, normals and packing fused over bands of
/// rows, or decoded whole first for codes along columns) against the GPU path's (each stage
/// over the whole image), point by point: the same pixels kept, the same positions and normals
/// to the kernels' own bounds above.
#[test]
fn cpu_reconstruction_matches_the_gpu_path() {
    let Some(gpu) = gpu_or_skip("cpu_reconstruction_matches_the_gpu_path") else {
        return;
    };
    let on_gpu = Reconstructor::new(gpu).expect("gpu reconstructor");
    let on_cpu = Reconstructor::new(Compute::Cpu { threads: 2 }).expect("cpu reconstructor");
    for (name, rig_path) in REAL_CAPTURES {
        let (m, stack, rig) = real_capture(name, rig_path);
        let (c, c_counts, _) = on_cpu.reconstruct_camera(&rig, 0, &stack, &m).expect("cpu");
        let (g, g_counts, _) = on_gpu.reconstruct_camera(&rig, 0, &stack, &m).expect("gpu");
        assert_eq!(
            c_counts.decoded, g_counts.decoded,
            "{name}: decoded pixels per axis"
        );
        let key = |p: &CloudPoint| (p.v as usize) * stack.width as usize + p.u as usize;
        let mut at = vec![None; stack.width as usize * stack.height as usize];
        for p in &g {
            at[key(p)] = Some(*p);
        }
        let (mut matched, mut worst, mut worst_n, mut off_n) = (0usize, 0.0f32, 0.0f32, 0usize);
        for p in &c {
            let Some(q) = at[key(p)] else { continue };
            matched += 1;
            let d = (0..3)
                .map(|k| (p.position[k] - q.position[k]).powi(2))
                .sum::<f32>();
            worst = worst.max(d.sqrt() / p.position[2].abs());
            let dn = (0..3).map(|k| (p.normal[k] - q.normal[k]).abs());
            let dn = dn.fold(0.0, f32::max);
            worst_n = worst_n.max(dn);
            off_n += usize::from(dn > 1e-3);
        }
        let share = matched as f64 / c.len().max(g.len()) as f64;
        eprintln!(
            "{name}: cpu {} points, gpu {}, {:.4} % at the same pixels, max |Δp|/z {worst:.2e}, \
             |Δn| > 1e-3 at {off_n} (max {worst_n:.2e})",
            c.len(),
            g.len(),
            100.0 * share
        );
        // Validity as the kernels' (the filters on depth, support and incidence may tip a point
        // at their edges) and positions as the kernels' bound above. The normals come from two
        // range images that differ by that rounding, which at a depth step can tip a neighbour
        // across the tangent's step limit (another tangent, another normal): the kernels'
        // bound on all but one point in a thousand.
        assert!(
            share >= 0.999,
            "{name}: {share} of the points at the same pixels"
        );
        assert!(worst <= 1e-5, "{name}: relative point difference {worst}");
        assert!(
            off_n as f64 <= 1e-3 * matched as f64,
            "{name}: normals differ by more than 1e-3 at {off_n} of {matched} points"
        );
    }
}
