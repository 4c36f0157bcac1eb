//! The 3D renderer against its CPU mirror (the camera's projection), and the whole viewer
//! rendered offscreen. On the GPU (lavapipe in CI); with `ARCH3D_GPU_TESTS=require` a missing
//! adapter fails these tests instead of skipping them.

use arch3d_kernels::context::GpuContext;
use arch3d_viewer::camera::{OrbitCamera, Preset};
use arch3d_viewer::render::{Frame, Renderer};
use nalgebra::Point3;

fn gpu_or_skip(test: &str) -> Option<GpuContext> {
    let required = std::env::var("ARCH3D_GPU_TESTS").is_ok_and(|v| v == "require");
    match GpuContext::new(true) {
        Ok(Some(g)) => Some(g),
        other if required => panic!(
            "{test}: ARCH3D_GPU_TESTS=require but no GPU: {other:?}",
            other = other.err()
        ),
        _ => {
            eprintln!("{test}: skipped, no GPU adapter");
            None
        }
    }
}

fn lcg(state: &mut u64) -> f32 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 40) as f32) / (1u64 << 24) as f32
}

/// Every point lands on the pixel the CPU projection puts it in, and where several share a
/// pixel the nearest one's colour is shown (each point has its own colour, shown unlit, so a
/// pixel names the point that drew it). Points within 0.01 px of a pixel edge are left out:
/// there the rasteriser's rounding, not the projection, decides.
#[test]
fn points_land_where_the_cpu_projection_puts_them() {
    let Some(gpu) = gpu_or_skip("points_land_where_the_cpu_projection_puts_them") else {
        return;
    };
    let (w, h) = (320u32, 240u32);
    let (lo, hi) = ([-30.0f32, -20.0, -8.0], [30.0f32, 25.0, 10.0]);
    let camera = {
        let mut c = OrbitCamera::fit(lo, hi, Preset::Buccal);
        c.orbit(0.4, 0.3);
        c
    };
    let mut state = 3u64;
    let mut positions = Vec::new();
    let mut expected: std::collections::HashMap<(u32, u32), (f32, u32)> = Default::default();
    while positions.len() < 4000 {
        let p = [
            lo[0] + (hi[0] - lo[0]) * lcg(&mut state),
            lo[1] + (hi[1] - lo[1]) * lcg(&mut state),
            lo[2] + (hi[2] - lo[2]) * lcg(&mut state),
        ];
        let Some([x, y, z]) = camera.project(&Point3::from(p), w, h) else {
            continue;
        };
        let edge = |v: f32| (v - v.round()).abs() < 0.01;
        if edge(x) || edge(y) {
            continue;
        }
        let index = positions.len() as u32 + 1;
        positions.push(p);
        let key = (x.floor() as u32, y.floor() as u32);
        let nearer = expected.get(&key).is_none_or(|(d, _)| z < *d);
        if nearer {
            expected.insert(key, (z, index));
        }
    }
    // Colour = point index + 1 in 24 bits (0 is the black background).
    let colours: Vec<[u8; 4]> = (1..=positions.len() as u32)
        .map(|i| {
            [
                (i & 255) as u8,
                ((i >> 8) & 255) as u8,
                ((i >> 16) & 255) as u8,
                255,
            ]
        })
        .collect();
    let renderer = Renderer::new(&gpu.device);
    let model = renderer.upload(&gpu.device, &positions, None, &colours, &[]);
    let frame = Frame::new(&gpu.device, w, h);
    renderer.render(
        &gpu.device,
        &gpu.queue,
        &frame,
        &[&model],
        (&camera, false),
        [0.0; 3],
    );
    let rgba = frame.read_rgba(&gpu.device, &gpu.queue).expect("read back");
    let mut lit = 0;
    for y in 0..h {
        for x in 0..w {
            let px = &rgba[4 * (y * w + x) as usize..][..3];
            let shown = u32::from(px[0]) | u32::from(px[1]) << 8 | u32::from(px[2]) << 16;
            match expected.get(&(x, y)) {
                Some((_, want)) => {
                    assert_eq!(shown, *want, "pixel ({x}, {y})");
                    lit += 1;
                }
                None => assert_eq!(shown, 0, "pixel ({x}, {y}) lit by no projected point"),
            }
        }
    }
    assert_eq!(lit, expected.len());
    assert!(lit > 3000, "{lit}");
}

/// A selected view's points drawn as a highlight show on the surface they lie on (lifted
/// towards the eye by 0.1 mm, more than the depth buffer's rounding) and stay hidden behind it
/// when they lie 1 mm beyond it.
#[test]
fn highlighted_points_show_on_their_surface_and_not_through_it() {
    let Some(gpu) = gpu_or_skip("highlighted_points_show_on_their_surface_and_not_through_it")
    else {
        return;
    };
    let (w, h) = (320u32, 240u32);
    let (lo, hi) = ([-20.0f32, -20.0, -1.0], [20.0f32, 20.0, 1.0]);
    let mut camera = OrbitCamera::fit(lo, hi, Preset::Occlusal);
    camera.orbit(0.3, 0.2);
    let grey = [90u8, 90, 90, 255];
    let plane = [
        [-20.0f32, -20.0, 0.0],
        [20.0, -20.0, 0.0],
        [20.0, 20.0, 0.0],
        [-20.0, 20.0, 0.0],
    ];
    let renderer = Renderer::new(&gpu.device);
    let mesh = renderer.upload(
        &gpu.device,
        &plane,
        None,
        &[grey; 4],
        &[[0, 1, 2], [0, 2, 3]],
    );
    // On the plane, and 1 mm beyond it as the camera sees it (between the first's points).
    let beyond = if camera.eye().z > 0.0 { -1.0 } else { 1.0 };
    let grid = |offset: f32, z: f32| -> Vec<[f32; 3]> {
        (0..30)
            .flat_map(|i| {
                (0..30).map(move |j| [-15.0 + offset + i as f32, -15.0 + offset + j as f32, z])
            })
            .collect()
    };
    let (on, behind) = (grid(0.0, 0.0), grid(0.5, beyond));
    let all: Vec<[f32; 3]> = on.iter().chain(&behind).copied().collect();
    let points = renderer.upload_highlight(&gpu.device, &all, arch3d_viewer::views::HIGHLIGHT);
    let frame = Frame::new(&gpu.device, w, h);
    renderer.render(
        &gpu.device,
        &gpu.queue,
        &frame,
        &[&mesh, &points],
        (&camera, false),
        [0.0; 3],
    );
    let rgba = frame.read_rgba(&gpu.device, &gpu.queue).expect("read back");
    // Points within 0.01 px of a pixel edge are left out: there the rasteriser's rounding, not
    // the projection, decides.
    let pixel = |p: &[f32; 3]| -> Option<(u32, u32)> {
        let [x, y, _] = camera.project(&Point3::from(*p), w, h)?;
        let edge = |v: f32| (v - v.round()).abs() < 0.01;
        (!edge(x) && !edge(y)).then(|| (x.floor() as u32, y.floor() as u32))
    };
    let shown = |(x, y): (u32, u32)| -> bool {
        let px = &rgba[4 * (y * w + x) as usize..][..4];
        px == arch3d_viewer::views::HIGHLIGHT
    };
    let on_pixels: std::collections::HashSet<(u32, u32)> = on.iter().filter_map(pixel).collect();
    let seen = on_pixels.iter().filter(|p| shown(**p)).count();
    // The lift is along the ray to the eye: it moves no point to another pixel.
    assert_eq!(seen, on_pixels.len());
    let behind_pixels: Vec<(u32, u32)> = behind
        .iter()
        .filter_map(pixel)
        .filter(|p| !on_pixels.contains(p))
        .collect();
    assert!(behind_pixels.len() > 800, "{}", behind_pixels.len());
    let through = behind_pixels.iter().filter(|p| shown(**p)).count();
    assert_eq!(through, 0, "points beyond the surface shown through it");
}
