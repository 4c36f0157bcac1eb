//! A scan folder's record (`scan.json`): a quick simulated scan (the Arch3D paper's small
//! cameras, eight overlapping views) run by the plugins' `scan_to_mesh`, its record read back, one view
//! reconstructed again where it was fused, and the scan fused again with and without a view.

use arch3d_engine::kernels::Compute;
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::report::trueness::Reference;
use arch3d_engine::scan::{self, Cancel, PipelineOptions, ScanRecord};
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::live::{scan_to_mesh, LiveScan};
use arch3d_plugins::sim::rig::Preset;
use arch3d_plugins::sim::scan::SimScanConfig;

fn threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[test]
fn a_scan_record_reproduces_its_views_and_fuses_again_without_one() {
    let dir = tempfile::tempdir().expect("temp dir");
    let live = LiveScan {
        config: SimScanConfig {
            preset: Preset::Arch3dPaper,
            ..SimScanConfig::new(Jaw::Lower, 8, 3)
        },
        output: dir.path().to_path_buf(),
        stage: None,
        pipeline: PipelineOptions {
            threads: threads(),
            ..Default::default()
        },
    };
    // Every view is reported with its points as it is placed.
    let mut seen_views = Vec::new();
    let out = scan_to_mesh(
        &live,
        Compute::cpu(),
        &mut |p| {
            if let arch3d_plugins::sim::live::LiveProgress::Pipeline(
                scan::PipelineProgress::Views(scan::Progress::Views { done, points, .. }),
            ) = p
            {
                seen_views.push((done, points.len()));
            }
        },
        &Cancel::new(),
    )
    .expect("scan");
    let placed = &out.result.placed;
    let expected: Vec<(usize, usize)> = placed
        .ranges
        .iter()
        .enumerate()
        .map(|(k, r)| (k + 1, r.len()))
        .collect();
    assert_eq!(seen_views, expected);

    let record = ScanRecord::read(dir.path()).expect("scan.json");
    assert_eq!(record.views.len(), 8);
    assert_eq!(record.rig, dir.path().join("rig.json"));
    for (v, p) in record.views.iter().zip(&placed.views) {
        assert!(v.manifest.is_file(), "{}", v.manifest.display());
        assert_eq!(v.points, p.points);
    }
    // Written relative to the folder: the folder can move.
    let text = std::fs::read_to_string(dir.path().join("scan.json")).expect("read");
    assert!(text.contains("\"view_000/capture.json\""), "{text}");

    // View 2 again, where it was fused. The pipeline moved its points twice (stage, then the
    // registration's correction, each rounded to f32); the record's one composed pose gives
    // the same points within a few f32 roundings of coordinates of ~30 mm (2e-6 mm each).
    let again = scan::view_points(&record, 2, Compute::cpu(), threads()).expect("view 2");
    let fused = &placed.points[placed.ranges[2].clone()];
    assert_eq!(again.len(), fused.len());
    let worst = again
        .iter()
        .zip(fused)
        .flat_map(|(a, b)| (0..3).map(move |i| (a.position[i] - b.position[i]).abs()))
        .fold(0.0f32, f32::max);
    eprintln!(
        "view 2 again: {} points, worst coordinate difference {worst:e} mm",
        again.len()
    );
    assert!(worst < 2e-5, "worst {worst} mm");

    // All views again: the same surface (vertices within 0.1 µm of the first mesh's surface
    // for all but a handful: voxel values differ by the same f32 roundings).
    let first = &out.result.surface.mesh;
    let all: Vec<usize> = (0..8).collect();
    let redone = scan::refuse(
        &record,
        &all,
        (Compute::cpu(), threads()),
        (&mut |_| {}, &Cancel::new()),
    )
    .expect("refuse all");
    let distances = |mesh: &TriangleMesh, to: &TriangleMesh| -> Vec<f64> {
        let index = Reference::new(to);
        mesh.vertices
            .iter()
            .map(|v| index.closest(v).map_or(f64::INFINITY, |d| d.0.abs()))
            .collect()
    };
    let d = distances(&redone.surface.mesh, first);
    let far = d.iter().filter(|d| **d > 1e-4).count();
    assert!(far * 1000 <= d.len(), "{far} of {} vertices off", d.len());
    let ratio = redone.surface.mesh.triangles.len() as f64 / first.triangles.len() as f64;
    eprintln!(
        "fused again: {} triangles (first {}), {far} of {} vertices more than 0.1 µm off",
        redone.surface.mesh.triangles.len(),
        first.triangles.len(),
        d.len()
    );
    assert!((ratio - 1.0).abs() < 1e-3, "triangles {ratio}");

    // Without view 0 (an end of the arch): a smaller surface, and what is left lies on the
    // first mesh (within a fifth of a 50 µm voxel: the same measurements, fewer of them).
    let without = scan::refuse(
        &record,
        &[1, 2, 3, 4, 5, 6, 7],
        (Compute::cpu(), threads()),
        (&mut |_| {}, &Cancel::new()),
    )
    .expect("refuse without view 0");
    let kept = without.surface.mesh.triangles.len() as f64 / first.triangles.len() as f64;
    assert!(kept < 0.97, "triangles kept {kept}");
    let d = distances(&without.surface.mesh, first);
    let rms = (d.iter().map(|d| d * d).sum::<f64>() / d.len() as f64).sqrt();
    eprintln!("without view 0: {kept:.3} of the triangles, {rms:.4} mm RMS from the first mesh");
    assert!(rms < 0.01, "rms {rms} mm");
    let kept_record = record.keeping(&[1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(kept_record.views[0], record.views[1]);

    // A view the record does not have, and no views: usage errors, not panics.
    assert!(scan::view_points(&record, 9, Compute::cpu(), 1).is_err());
    assert!(scan::refuse(
        &record,
        &[],
        (Compute::cpu(), 1),
        (&mut |_| {}, &Cancel::new())
    )
    .is_err());
}
