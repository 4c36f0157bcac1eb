//! Registration on real range scans: the Stanford Bunny (`../shared/data/registration/
//! stanford-bunny/`), held against the poses of `bun.conf` (conjugated, see its SOURCE.md).
//! That reference is itself Stanford's alignment: pairwise optima sit 0.07–0.13 mm (point RMS)
//! from it, so it bounds what a test can claim.

use arch3d_engine::kernels::Compute;
use arch3d_engine::register::{estimate_normals, point_rms_error, register_pair, IcpOptions};
use arch3d_engine::scan::Cancel;
use arch3d_tests::{bunny, gpu_or_skip};
use nalgebra::Isometry3;

/// Normal radius: about four times the scans' 0.5 mm sampling, enough neighbours for a plane
/// and small against the bunny's curvature.
const NORMAL_RADIUS_MM: f32 = 2.0;

fn pair(compute: &Compute, source: &str, target: &str, init: &Isometry3<f64>) -> (f64, f64, usize) {
    let src = bunny::points(source);
    let dst = bunny::points(target);
    let normals = estimate_normals(&dst, NORMAL_RADIUS_MM, None, 2).expect("normals");
    let t0 = std::time::Instant::now();
    let reg = register_pair(
        compute,
        (&src, &dst, &normals),
        init,
        &IcpOptions::default(),
        (&mut |_| {}, &Cancel::new()),
    )
    .expect("registration");
    let secs = t0.elapsed().as_secs_f64();
    let truth = bunny::pose(target).inverse() * bunny::pose(source);
    let err = point_rms_error(&src, &reg.t_target_source, &truth);
    eprintln!(
        "{source} -> {target} on {}: point RMS error {err:.4} mm vs bun.conf, residual {:.4} mm, overlap {:.1} %, {} steps, {secs:.3} s",
        compute.describe(),
        reg.rms_mm,
        100.0 * reg.overlap,
        reg.iterations
    );
    (err, secs, reg.iterations)
}

#[test]
fn bun045_onto_bun000_from_the_identity() {
    let (err, _, _) = pair(&Compute::cpu(), "bun045", "bun000", &Isometry3::identity());
    assert!(err <= 0.085, "point RMS error {err} mm");
    if let Some(gpu) = gpu_or_skip("bun045_onto_bun000_from_the_identity") {
        let (err, _, _) = pair(&gpu, "bun045", "bun000", &Isometry3::identity());
        assert!(err <= 0.085, "GPU: point RMS error {err} mm");
    }
}

/// `truth` disturbed by `deg` degrees about a random axis through the source's centroid and
/// `deg` millimetres along a random direction (seeded).
fn perturbed(
    truth: &Isometry3<f64>,
    centroid: &nalgebra::Point3<f64>,
    deg: f64,
    seed: u64,
) -> Isometry3<f64> {
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    let mut rng = arch3d_tests::Lcg(seed);
    let mut unit = || Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()).normalize();
    let (axis, dir) = (unit(), unit());
    let c = truth * centroid;
    let turn = Translation3::from(c.coords)
        * UnitQuaternion::from_scaled_axis(axis * deg.to_radians())
        * Translation3::from(-c.coords);
    Translation3::from(dir * deg) * turn * truth
}

fn centroid(points: &[[f32; 4]]) -> nalgebra::Point3<f64> {
    let s = points.iter().fold(nalgebra::Vector3::zeros(), |s, p| {
        s + nalgebra::Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
    });
    nalgebra::Point3::from(s / points.len() as f64)
}

/// From the true pose disturbed by 5, 10, 20 and 30° (and as many mm), five seeds each, ICP
/// reaches the optimum it reaches from the identity: within the same 0.085 mm of bun.conf.
#[test]
fn bun045_onto_bun000_from_disturbed_poses() {
    let (src, dst) = (bunny::points("bun045"), bunny::points("bun000"));
    let normals = estimate_normals(&dst, NORMAL_RADIUS_MM, None, 2).expect("normals");
    let truth = bunny::pose("bun045");
    let c = centroid(&src);
    let mut worst: f64 = 0.0;
    for deg in [5.0, 10.0, 20.0, 30.0] {
        for seed in 0..5 {
            let init = perturbed(&truth, &c, deg, 100 + seed);
            let reg = register_pair(
                &Compute::cpu(),
                (&src, &dst, &normals),
                &init,
                &IcpOptions::default(),
                (&mut |_| {}, &Cancel::new()),
            )
            .unwrap_or_else(|e| panic!("{deg}° seed {seed}: {e}"));
            let err = point_rms_error(&src, &reg.t_target_source, &truth);
            eprintln!(
                "{deg}° / {deg} mm, seed {seed}: start {:.2} mm, error {err:.4} mm, {} steps",
                point_rms_error(&src, &init, &truth),
                reg.iterations
            );
            worst = worst.max(err);
            assert!(err <= 0.085, "{deg}° seed {seed}: error {err} mm");
        }
    }
    eprintln!("worst of 20 trials: {worst:.4} mm");
}

/// All ten scans from poses disturbed by 10° / 10 mm (bun000 the anchor, as given): pairwise
/// ICP over the pairs that overlap, then the joint refinement; the mean over the nine other
/// views of their point RMS error against bun.conf is at most 0.27 mm.
#[test]
fn all_ten_scans_from_disturbed_poses() {
    use arch3d_engine::register::{register_views, GraphOptions, ViewCloud};
    let clouds: Vec<(Vec<[f32; 4]>, Vec<[f32; 4]>)> = bunny::SCANS
        .iter()
        .map(|s| {
            let p = bunny::points(s);
            let n = estimate_normals(&p, NORMAL_RADIUS_MM, None, 2).expect("normals");
            (p, n)
        })
        .collect();
    let views: Vec<ViewCloud> = bunny::SCANS
        .iter()
        .zip(&clouds)
        .map(|(name, (points, normals))| ViewCloud {
            name,
            points,
            normals,
        })
        .collect();
    let truth: Vec<Isometry3<f64>> = bunny::SCANS.iter().map(|s| bunny::pose(s)).collect();
    let initial: Vec<Isometry3<f64>> = truth
        .iter()
        .zip(&clouds)
        .enumerate()
        .map(|(i, (t, (p, _)))| {
            if i == 0 {
                *t
            } else {
                perturbed(t, &centroid(p), 10.0, 200 + i as u64)
            }
        })
        .collect();
    let t0 = std::time::Instant::now();
    let reg = register_views(
        &Compute::cpu(),
        &views,
        &initial,
        &GraphOptions::default(),
        (&mut |_| {}, &Cancel::new()),
    )
    .expect("registration");
    let secs = t0.elapsed().as_secs_f64();
    for e in &reg.edges {
        eprintln!(
            "{} -> {}: rms {:?} overlap {:?} {}",
            bunny::SCANS[e.source],
            bunny::SCANS[e.target],
            e.rms_mm.map(|r| (r * 1e4).round() / 1e4),
            e.overlap.map(|o| (o * 1e3).round() / 1e3),
            e.rejected.as_deref().unwrap_or("kept")
        );
    }
    let mut sum = 0.0;
    for (i, s) in bunny::SCANS.iter().enumerate().skip(1) {
        let start = point_rms_error(&clouds[i].0, &initial[i], &truth[i]);
        let err = point_rms_error(&clouds[i].0, &reg.poses[i], &truth[i]);
        eprintln!("{s}: start {start:.2} mm, after the refinement {err:.4} mm");
        sum += err;
    }
    let mean = sum / 9.0;
    eprintln!(
        "mean pose error {mean:.4} mm over 9 views; graph RMS {:.4} mm, {} kept of {} pairs, {secs:.1} s",
        reg.rms_mm,
        reg.edges.iter().filter(|e| e.rejected.is_none()).count(),
        reg.edges.len()
    );
    assert!(mean <= 0.27, "mean pose error {mean} mm");
}
