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
