//! The whole viewer rendered offscreen (as `--screenshot` does) and compared with the snapshots
//! kept in `tests/snapshots/`: a small saddle coloured by its deviation from a tilted reference,
//! with the colour bar and histogram. `UPDATE_SNAPSHOTS=1` rewrites them.
//!
//! Tolerance: at most 0.5 % of the pixels may differ by more than 16 of 255 in a channel. The
//! snapshots were made on lavapipe; another rasteriser (a hardware GPU, another Mesa) may
//! round triangle edges and antialiased text a pixel differently, which stays well within
//! that, while a wrong colour map, a missing panel or a moved view changes far more pixels.

use std::path::{Path, PathBuf};

use arch3d_engine::fuse::SurfaceMesh;
use arch3d_engine::io::write_surface_ply;
use arch3d_engine::mesh::TriangleMesh;
use arch3d_viewer::app::Viewer;
use arch3d_viewer::camera::Preset;
use arch3d_viewer::offscreen::{Image, Offscreen};

const MAX_DIFFERING_SHARE: f64 = 0.005;
const CHANNEL_TOLERANCE: u8 = 16;

fn offscreen_or_skip(test: &str) -> Option<Offscreen> {
    let required = std::env::var("ARCH3D_GPU_TESTS").is_ok_and(|v| v == "require");
    match Offscreen::new() {
        Ok(o) => Some(o),
        Err(e) if required => panic!("{test}: ARCH3D_GPU_TESTS=require but {e}"),
        Err(e) => {
            eprintln!("{test}: skipped, {e}");
            None
        }
    }
}

fn saddle(tilt: f64) -> SurfaceMesh {
    let mesh = TriangleMesh::height_field((80, 60), 0.25, [-10.0, -7.5], |x, y| {
        0.02 * (x * x - y * y) + tilt * x
    });
    let normals = mesh.vertex_normals();
    let n = mesh.vertices.len();
    SurfaceMesh {
        normals,
        quality: (0..n).map(|i| (i % 13) as f32 / 13.0).collect(),
        mesh,
    }
}

fn read_png(path: &Path) -> Image {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .expect("png header");
    let mut rgba = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut rgba).expect("png data");
    rgba.truncate(info.buffer_size());
    assert_eq!(info.color_type, png::ColorType::Rgba, "{}", path.display());
    Image {
        width: info.width,
        height: info.height,
        rgba,
    }
}

/// Compares `got` with the snapshot `name`, or writes it under `UPDATE_SNAPSHOTS`.
fn check(name: &str, got: &Image) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots");
    let path = dir.join(format!("{name}.png"));
    if std::env::var("UPDATE_SNAPSHOTS").is_ok() {
        std::fs::create_dir_all(&dir).expect("snapshot dir");
        got.write_png(&path).expect("write snapshot");
        return;
    }
    let want = read_png(&path);
    assert_eq!(
        (got.width, got.height),
        (want.width, want.height),
        "{name}: size"
    );
    let differing = got
        .rgba
        .chunks_exact(4)
        .zip(want.rgba.chunks_exact(4))
        .filter(|(a, b)| {
            a.iter()
                .zip(*b)
                .any(|(x, y)| x.abs_diff(*y) > CHANNEL_TOLERANCE)
        })
        .count();
    let share = differing as f64 / (got.width * got.height) as f64;
    if share > MAX_DIFFERING_SHARE {
        let failed = std::env::temp_dir().join(format!("{name}.new.png"));
        let _ = got.write_png(&failed);
        panic!(
            "{name}: {:.2} % of the pixels differ (at most {:.2} %); this run's image: {}",
            100.0 * share,
            100.0 * MAX_DIFFERING_SHARE,
            failed.display()
        );
    }
}

#[test]
fn the_deviation_map_with_its_colour_bar_and_histogram() {
    let Some(mut off) = offscreen_or_skip("the_deviation_map_with_its_colour_bar_and_histogram")
    else {
        return;
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let scan = dir.path().join("arch.ply");
    write_surface_ply(&scan, &saddle(0.0), "snapshot").expect("ply");
    let reference = dir.path().join("reference.stl");
    // Tilted by 4 µm per mm: deviations from −40 to +40 µm across the 20 mm.
    saddle(0.004).mesh.write_stl(&reference).expect("stl");
    let mut viewer = Viewer::default();
    viewer.show_timing = false;
    viewer.open(&scan);
    viewer.set_reference(&reference);
    viewer.fit(Some(Preset::Buccal));
    if let Some(c) = viewer.camera.as_mut() {
        c.orbit(0.5, 0.5);
    }
    assert!(viewer.messages.is_empty(), "{:?}", viewer.messages);
    let image = off.render(&mut viewer, (900, 600), 3).expect("render");
    check("deviation_map", &image);
}
