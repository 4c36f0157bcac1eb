//! The trueness report against analytic truth: points placed at known signed offsets from the
//! facets of a tessellated sphere, a known misalignment for the best fit, and half coverage.

use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::report::{trueness, TruenessOptions};
use arch3d_tests::Lcg;
use nalgebra::{Isometry3, Point3, Vector3};

/// The simulator's icosphere of `radius` mm about the origin, subdivided `levels` times.
fn icosphere(radius: f64, levels: u32) -> TriangleMesh {
    arch3d_plugins::sim::shapes::icosphere(Point3::origin(), radius, levels)
}

/// Points inside facets (barycentric coordinates ≥ 0.2) offset along the facet normal.
fn points_at(
    mesh: &TriangleMesh,
    offsets: &dyn Fn(usize) -> f64,
    keep: &dyn Fn(&Point3<f64>) -> bool,
) -> (Vec<Point3<f64>>, Vec<f64>) {
    let mut rng = Lcg(9);
    let (mut pts, mut ds) = (Vec::new(), Vec::new());
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        for _ in 0..4 {
            let (u, v) = (0.2 + 0.3 * rng.uniform(), 0.2 + 0.3 * rng.uniform());
            let p = a + (b - a) * u + (c - a) * v;
            if !keep(&p) {
                continue;
            }
            let d = offsets(pts.len());
            pts.push(p + mesh.normal(t) * d);
            ds.push(d);
        }
    }
    (pts, ds)
}

#[test]
fn distances_equal_the_known_offsets() {
    let mesh = icosphere(10.0, 4);
    // Offsets cycle through −60.6 … +60.6 µm in steps of 10.1 µm (none on a share's limit).
    let (pts, ds) = points_at(&mesh, &|i| ((i % 13) as f64 - 6.0) * 0.0101, &|_| true);
    let rep = trueness(&pts, &mesh, &TruenessOptions::default());
    let n = ds.len() as f64;
    let rms = (ds.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
    let within50 = ds.iter().filter(|d| d.abs() <= 0.05).count() as f64 / n;
    eprintln!("{}", rep.summary());
    assert_eq!(rep.points, pts.len());
    // 1 µm is the bound; the arithmetic gives far better.
    assert!(
        (rep.rms_mm - rms).abs() < 1e-6,
        "RMS {} vs {rms}",
        rep.rms_mm
    );
    assert!(
        (rep.abs_percentiles_mm[3] - 0.0606).abs() < 1e-6,
        "p99 {}",
        rep.abs_percentiles_mm[3]
    );
    assert!(rep.mean_signed_mm.abs() < 1e-6 + (ds.iter().sum::<f64>() / n).abs());
    assert!(
        (rep.within[1] - within50).abs() < 1e-9,
        "within 50 µm {} vs {within50}",
        rep.within[1]
    );
}

#[test]
fn best_fit_removes_a_known_misalignment() {
    let mesh = icosphere(10.0, 4);
    // Points on one cap only, so that the fit is not free to spin the sphere.
    let (pts, _) = points_at(&mesh, &|_| 0.0, &|p| p.z > 3.0 && p.x > -2.0);
    let misaligned = Isometry3::new(
        Vector3::new(0.2, -0.1, 0.05),
        Vector3::new(0.004, -0.006, 0.002),
    );
    let moved: Vec<_> = pts.iter().map(|p| misaligned * p).collect();
    let plain = trueness(&moved, &mesh, &TruenessOptions::default());
    let fitted = trueness(
        &moved,
        &mesh,
        &TruenessOptions {
            best_fit: true,
            ..Default::default()
        },
    );
    eprintln!(
        "misaligned: {}\nbest fit:  {}",
        plain.summary(),
        fitted.summary()
    );
    assert!(
        plain.rms_mm > 0.05,
        "the misalignment shows: {}",
        plain.rms_mm
    );
    assert!(fitted.rms_mm < 1e-3, "best-fit RMS {} mm", fitted.rms_mm);
}

#[test]
fn coverage_counts_the_reference_area_that_points_reach() {
    let mesh = icosphere(10.0, 4);
    // Dense points on the upper hemisphere only: half of the area is covered.
    let mut pts = Vec::new();
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        for i in 0..=12 {
            for j in 0..=12 - i {
                let p = a + (b - a) * (i as f64 / 12.0) + (c - a) * (j as f64 / 12.0);
                if p.z > 0.0 {
                    pts.push(p);
                }
            }
        }
    }
    let rep = trueness(&pts, &mesh, &TruenessOptions::default());
    eprintln!("hemisphere: coverage {:.3}", rep.coverage);
    assert!(
        (rep.coverage - 0.5).abs() < 0.02,
        "coverage {}",
        rep.coverage
    );
}

#[test]
fn meshes_round_trip_through_stl_and_ply() {
    let mesh = icosphere(10.0, 2);
    let dir = tempfile::tempdir().unwrap();
    for name in ["sphere.stl", "sphere.ply"] {
        let path = dir.path().join(name);
        if name.ends_with("stl") {
            mesh.write_stl(&path).unwrap()
        } else {
            mesh.write_ply(&path).unwrap()
        }
        let back = TriangleMesh::load(&path).unwrap();
        assert_eq!(back.triangles.len(), mesh.triangles.len(), "{name}");
        // Written as f32: the same surface to 1e-5 mm.
        let rep = trueness(&back.vertices, &mesh, &TruenessOptions::default());
        assert!(
            rep.abs_percentiles_mm[3] < 1e-5,
            "{name}: {}",
            rep.abs_percentiles_mm[3]
        );
    }
}
