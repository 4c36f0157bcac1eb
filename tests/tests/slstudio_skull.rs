//! SLStudio's skull captures against SLStudio's own reference cloud, matched pixel by pixel.

use arch3d_engine::capture::{CaptureManifest, FrameStack};
use arch3d_engine::kernels::Compute;
use arch3d_engine::opencv::SizeOverrides;
use arch3d_engine::reconstruct::{load_rig, Reconstructor};
use arch3d_tests::*;

const W: usize = 1688;
const H: usize = 1352;

fn reconstruct(manifest_name: &str) -> RangeImage {
    let manifest =
        CaptureManifest::load(&manifest(manifest_name), &shared_root()).expect("manifest");
    let rig = load_rig(
        &shared("data/structured-light/slstudio-skull/calibration.xml"),
        SizeOverrides::default(),
    )
    .expect("rig");
    let stack = FrameStack::load(&manifest.cameras[0].files, 8, 2).expect("frames");
    let rec = Reconstructor::new(Compute::cpu()).expect("cpu path");
    let (points, _, _) = rec
        .reconstruct_camera(&rig, 0, &stack, &manifest)
        .expect("reconstruct");
    RangeImage::from_cloud(W, H, &points)
}

struct Comparison {
    /// Share of the reference's pixels that we reconstructed.
    coverage: f64,
    /// Distance of each reference point to our surface at the same pixel (point to tangent plane).
    surface_mm: Vec<f64>,
    /// Point-to-point distance at the same pixel, for the record.
    point_mm: Vec<f64>,
    /// Per-pixel 5x5 plane RMS (ours, reference) over the pixels both have.
    smooth_mm: (Vec<f64>, Vec<f64>),
}

/// Matches `ours` to the reference pixel by pixel through (u, v).
///
/// The distance is taken to our tangent plane at that pixel, not to our point: SLStudio's points
/// sit on stripe edges and reproject up to 2 px away from their own (u, v) labels (median −0.4 px
/// in u, spread ±2 px in v, checked by projecting them through calibration.xml), so a
/// point-to-point distance would mostly measure that lateral labelling offset.
fn compare(ours: &RangeImage, reference: &RangeImage) -> Comparison {
    let mut c = Comparison {
        coverage: 0.0,
        surface_mm: Vec::new(),
        point_mm: Vec::new(),
        smooth_mm: (Vec::new(), Vec::new()),
    };
    let mut matched = 0usize;
    for (i, r) in reference.points.iter().enumerate() {
        let (Some(r), Some(o)) = (r, ours.points[i]) else {
            continue;
        };
        matched += 1;
        c.point_mm.push((o - r).norm());
        if let Some(n) = ours.normals[i] {
            c.surface_mm.push((r - o).dot(&n).abs());
        }
        if let (Some(a), Some(b)) = (ours.local_plane_rms(i, 5), reference.local_plane_rms(i, 5)) {
            c.smooth_mm.0.push(a);
            c.smooth_mm.1.push(b);
        }
    }
    c.coverage = matched as f64 / reference.count() as f64;
    c
}

#[test]
fn gray_code_matches_slstudio_reference_and_is_smoother() {
    let ours = reconstruct("skull_gray.capture.json");
    let reference = RangeImage::from_ply(
        W,
        H,
        &shared("data/structured-light/slstudio-skull/skull_gray/reference_cloud.ply"),
    );
    assert_eq!(
        reference.count(),
        93_876,
        "reference cloud as documented in SOURCE.md"
    );
    let mut c = compare(&ours, &reference);
    let median = quantile(&mut c.surface_mm, 0.5);
    let p90 = quantile(&mut c.surface_mm, 0.9);
    let ours_smooth = quantile(&mut c.smooth_mm.0, 0.5);
    let ref_smooth = quantile(&mut c.smooth_mm.1, 0.5);
    eprintln!(
        "skull_gray: coverage {:.2} % of {} reference pixels; to our surface: median {median:.3} mm, p90 {p90:.3} mm \
         (point to point: median {:.3} mm, p90 {:.3} mm); 5x5 plane RMS over {} pixels: median ours {ours_smooth:.4} mm, \
         reference {ref_smooth:.4} mm ({:.2}x); p90 ours {:.4} mm, reference {:.4} mm",
        100.0 * c.coverage,
        reference.count(),
        quantile(&mut c.point_mm.clone(), 0.5),
        quantile(&mut c.point_mm, 0.9),
        c.smooth_mm.0.len(),
        ref_smooth / ours_smooth,
        quantile(&mut c.smooth_mm.0, 0.9),
        quantile(&mut c.smooth_mm.1, 0.9),
    );
    assert!(c.coverage >= 0.95, "coverage {:.4}", c.coverage);
    assert!(median <= 0.25, "median {median}");
    assert!(p90 <= 1.0, "p90 {p90}");
    // The median, not the mean: occlusion edges, where a plane is the wrong model, are alike in
    // both clouds and would otherwise dominate; the median measures the decoding noise.
    assert!(
        ref_smooth >= 1.5 * ours_smooth,
        "smoothness {ours_smooth} vs {ref_smooth}"
    );
}

#[test]
fn two_frequency_phase_matches_slstudio_reference() {
    let ours = reconstruct("skull_2x3.capture.json");
    let reference = RangeImage::from_ply(
        W,
        H,
        &shared("data/structured-light/slstudio-skull/skull_gray/reference_cloud.ply"),
    );
    let mut c = compare(&ours, &reference);
    let median = quantile(&mut c.surface_mm, 0.5);
    eprintln!(
        "skull_2x3: coverage {:.2} %, to our surface: median {median:.3} mm, p90 {:.3} mm (point to point: median {:.3} mm)",
        100.0 * c.coverage,
        quantile(&mut c.surface_mm, 0.9),
        quantile(&mut c.point_mm, 0.5)
    );
    assert!(c.coverage >= 0.85, "coverage {:.4}", c.coverage);
    assert!(median <= 0.35, "median {median}");
}
