//! The CPU mirror of `shaders/normals.wgsl`.

use crate::math::{cross, dot, scale, sub, V3};
use crate::par::for_each_part;
use crate::triangulate::TriangulateSetup;

/// See `tangent` in the shader (squared distances against the squared step, no roots).
fn tangent(p: [f32; 4], lo: [f32; 4], hi: [f32; 4], max_step: f32) -> V3 {
    let xyz = |q: [f32; 4]| [q[0], q[1], q[2]];
    let dist2 = |q: [f32; 4]| {
        let d = sub(xyz(q), xyz(p));
        dot(d, d)
    };
    let limit = max_step * max_step;
    let lo_ok = lo[3] > 0.0 && dist2(lo) < limit;
    let hi_ok = hi[3] > 0.0 && dist2(hi) < limit;
    match (lo_ok, hi_ok) {
        (true, true) => sub(xyz(hi), xyz(lo)),
        (false, true) => sub(xyz(hi), xyz(p)),
        (true, false) => sub(xyz(p), xyz(lo)),
        (false, false) => [0.0; 3],
    }
}

/// The CPU mirror of the `normals` entry point.
pub fn normals_cpu(
    setup: &TriangulateSetup,
    points: &[[f32; 4]],
    max_step_footprints: f32,
    threads: usize,
) -> Vec<[f32; 4]> {
    let mut out = vec![[0.0; 4]; points.len()];
    let w = setup.width as usize;
    // Chunks are whole rows, so that each pixel's column and row follow without a division.
    for_each_part(&mut out, w, threads, |start, chunk| {
        for (r, row) in chunk.chunks_mut(w).enumerate() {
            for (x, o) in row.iter_mut().enumerate() {
                *o = normal_at(setup, points, (x, start / w + r), max_step_footprints);
            }
        }
    });
    out
}

/// The `normals` entry point at pixel (column, row) `(x, y)` of the range image `points`:
/// (nx, ny, nz, 1) towards the camera, or zeros without a point or a tangent plane.
pub fn normal_at(
    setup: &TriangulateSetup,
    points: &[[f32; 4]],
    (x, y): (usize, usize),
    max_step_footprints: f32,
) -> [f32; 4] {
    let (w, h) = (setup.width as usize, setup.height as usize);
    let i = y * w + x;
    let p = points[i];
    if p[3] <= 0.0 {
        return [0.0; 4];
    }
    let focal = 0.5 * (setup.camera.fx + setup.camera.fy);
    let max_step = max_step_footprints * p[2] / focal;
    let at = |j: Option<usize>| j.map_or([0.0; 4], |j| points[j]);
    let l = at((x > 0).then(|| i - 1));
    let r = at((x + 1 < w).then_some(i + 1));
    let up = at((y > 0).then(|| i - w));
    let dn = at((y + 1 < h).then_some(i + w));
    let c = cross(tangent(p, up, dn, max_step), tangent(p, l, r, max_step));
    let len = dot(c, c).sqrt();
    if !(len > 0.0) {
        return [0.0; 4];
    }
    let mut n = scale(c, 1.0 / len);
    if dot(n, [p[0], p[1], p[2]]) > 0.0 {
        n = scale(n, -1.0);
    }
    [n[0], n[1], n[2], 1.0]
}
