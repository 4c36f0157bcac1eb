//! The CPU mirror of `shaders/triangulate.wgsl`: the same operations in f32, eight rays side by
//! side.

use super::{Decoded, TriangulateSetup};
use crate::math::{add, dot, scale, sub, triple_product, V3};
use crate::par::for_each_part;

/// Distorts a normalised point with k1 k2 p1 p2 k3 (f32, as the shader).
pub fn distort_f32(p: [f32; 2], k: &[f32; 5]) -> [f32; 2] {
    let (x, y) = (p[0], p[1]);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
    [
        x * radial + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x),
        y * radial + k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y,
    ]
}

/// The distorted normalised x of (x, y) and its partial derivatives along x and y (the
/// shader's `distort_x_grad`).
fn distort_x_grad(x: f32, y: f32, k: &[f32; 5]) -> [f32; 3] {
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
    let dr = k[0] + r2 * (2.0 * k[1] + 3.0 * k[4] * r2);
    [
        x * radial + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x),
        radial + 2.0 * x * x * dr + 2.0 * k[2] * y + 6.0 * k[3] * x,
        2.0 * x * y * dr + 2.0 * k[2] * x + 2.0 * k[3] * y,
    ]
}

/// Undistorts [`LANES`] normalised points by Newton steps (f32, as the shader: at most 8, a
/// point stopping once its residual is below 1e-7 or its system is singular). Each lane takes
/// the shader's steps and stops where it stops, the lanes side by side so that their
/// divisions overlap.
fn undistort_lanes(target: &[[f32; 2]; LANES], k: &[f32; 5]) -> [[f32; 2]; LANES] {
    // One array per coordinate, and a select rather than a branch per lane, so that each
    // step is a plain loop over the lanes (and vectorises).
    let (gx, gy): ([f32; LANES], [f32; LANES]) = (
        std::array::from_fn(|l| target[l][0]),
        std::array::from_fn(|l| target[l][1]),
    );
    let (mut px, mut py) = (gx, gy);
    let mut active = [true; LANES];
    for _ in 0..8 {
        for l in 0..LANES {
            let (x, y) = (px[l], py[l]);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]));
            let dr = k[0] + r2 * (2.0 * k[1] + 3.0 * k[4] * r2);
            let d = distort_f32([x, y], k);
            let e = [d[0] - gx[l], d[1] - gy[l]];
            let a = radial + 2.0 * x * x * dr + 2.0 * k[2] * y + 6.0 * k[3] * x;
            let b = 2.0 * x * y * dr + 2.0 * k[2] * x + 2.0 * k[3] * y;
            let dd = radial + 2.0 * y * y * dr + 6.0 * k[2] * y + 2.0 * k[3] * x;
            let det = a * dd - b * b;
            let moving = active[l] & !(e[0].abs().max(e[1].abs()) < 1e-7) & !(det.abs() < 1e-12);
            let (nx, ny) = (
                x - (dd * e[0] - b * e[1]) / det,
                y - (-b * e[0] + a * e[1]) / det,
            );
            px[l] = if moving { nx } else { x };
            py[l] = if moving { ny } else { y };
            active[l] = moving;
        }
        if !active.contains(&true) {
            break;
        }
    }
    std::array::from_fn(|l| [px[l], py[l]])
}

struct Geometry {
    setup: TriangulateSetup,
}

impl Geometry {
    fn rot(&self, v: V3) -> V3 {
        let r = &self.setup.r_proj_cam;
        [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
    }
    fn rot_t(&self, v: V3) -> V3 {
        let r = &self.setup.r_proj_cam;
        add(add(scale(r[0], v[0]), scale(r[1], v[1])), scale(r[2], v[2]))
    }
    fn t(&self) -> V3 {
        self.setup.t_proj_cam
    }

    /// See `column_point` in the shader: Newton on the depth along the ray, here for
    /// [`LANES`] rays at once. Each lane takes the shader's steps and stops where it stops;
    /// lanes run side by side so that their division chains overlap (and vectorise).
    fn column_points(&self, rays: &[V3; LANES], cols: &[f32; LANES]) -> [[f32; 4]; LANES] {
        let p = &self.setup.projector;
        let (t, k) = (self.t(), &p.dist);
        // One array per coordinate, so that each step is a plain loop over the lanes.
        let r = &self.setup.r_proj_cam;
        let (mut rd, mut goal, mut z) = ([[0.0f32; LANES]; 3], [0.0f32; LANES], [0.0f32; LANES]);
        for l in 0..LANES {
            for c in 0..3 {
                rd[c][l] = dot(r[c], rays[l]);
            }
            goal[l] = (cols[l] - p.cx) / p.fx;
            z[l] = -(t[0] - goal[l] * t[2]) / (rd[0][l] - goal[l] * rd[2][l]);
        }
        let mut active = [true; LANES];
        for _ in 0..6 {
            for l in 0..LANES {
                let (d0, d1, d2) = (rd[0][l], rd[1][l], rd[2][l]);
                let xp = [d0 * z[l] + t[0], d1 * z[l] + t[1], d2 * z[l] + t[2]];
                let iz = 1.0 / xp[2];
                let (a, b) = (xp[0] * iz, xp[1] * iz);
                let [x_d, dx_da, dx_db] = distort_x_grad(a, b, k);
                let slope = dx_da * (d0 - a * d2) * iz + dx_db * (d1 - b * d2) * iz;
                let step = (x_d - goal[l]) / slope;
                let moving = active[l] & (slope != 0.0);
                // A select rather than a branch, so that the lanes stay side by side.
                z[l] = if moving { z[l] - step } else { z[l] };
                active[l] = moving & !(step.abs() <= 1e-6 * z[l].abs());
            }
            if !active.contains(&true) {
                break;
            }
        }
        std::array::from_fn(|l| {
            let xp2 = rd[2][l] * z[l] + t[2];
            let ok = z[l] > 0.0 && xp2 > 0.0 && z[l].abs() < 1e30;
            let x = scale(rays[l], z[l]);
            [x[0], x[1], x[2], if ok { 1.0 } else { 0.0 }]
        })
    }

    /// See `two_view_point` in the shader: the start, the midpoint of the common perpendicular
    /// of the camera ray and the projector ray through the undistorted normalised projector
    /// point `pn`; `None` for parallel rays.
    #[inline(always)]
    fn two_view_start(&self, ray: V3, pn: [f32; 2]) -> Option<V3> {
        let t = self.t();
        let origin = scale(self.rot_t(t), -1.0);
        let e = self.rot_t([pn[0], pn[1], 1.0]);
        let (a, b, c) = (dot(ray, ray), dot(ray, e), dot(e, e));
        let det = a * c - b * b;
        if det.abs() < 1e-12 {
            return None;
        }
        let (r1, r2) = (dot(ray, origin), dot(e, origin));
        let s = (r1 * c - b * r2) / det;
        let u = (b * r1 - a * r2) / det;
        Some(scale(add(add(scale(ray, s), origin), scale(e, u)), 0.5))
    }

    /// One Gauss–Newton step of `two_view_point` in the shader on the reprojection error in
    /// both devices (pixels) at `x`: the step to subtract, and whether the system was regular
    /// (the step is meaningless otherwise). Without an early return, so that lanes side by
    /// side run the same instructions.
    #[inline(always)]
    fn two_view_step(&self, ray: V3, pn: [f32; 2], x: V3) -> (V3, bool) {
        let t = self.t();
        let cam = &self.setup.camera;
        let pr = &self.setup.projector;
        let fc = 0.5 * (cam.fx + cam.fy);
        let fp = 0.5 * (pr.fx + pr.fy);
        let xp = add(self.rot(x), t);
        let ic = 1.0 / x[2];
        let ip = 1.0 / xp[2];
        let res = [
            fc * (x[0] * ic - ray[0]),
            fc * (x[1] * ic - ray[1]),
            fp * (xp[0] * ip - pn[0]),
            fp * (xp[1] * ip - pn[1]),
        ];
        let j = [
            scale([ic, 0.0, -x[0] * ic * ic], fc),
            scale([0.0, ic, -x[1] * ic * ic], fc),
            scale(self.rot_t([ip, 0.0, -xp[0] * ip * ip]), fp),
            scale(self.rot_t([0.0, ip, -xp[1] * ip * ip]), fp),
        ];
        let col = |k: usize| {
            let mut s = [0.0f32; 3];
            for jr in &j {
                s = add(s, scale(*jr, jr[k]));
            }
            s
        };
        let h = [col(0), col(1), col(2)];
        let mut g = [0.0f32; 3];
        for (jr, r) in j.iter().zip(res) {
            g = add(g, scale(*jr, r));
        }
        let dh = triple_product(h[0], h[1], h[2]);
        let step = [
            triple_product(g, h[1], h[2]) / dh,
            triple_product(h[0], g, h[2]) / dh,
            triple_product(h[0], h[1], g) / dh,
        ];
        (step, !(dh.abs() < 1e-20))
    }

    /// The distorted normalised point of camera pixel `index`, whose undistortion is the
    /// shader's first step (the pixel's ray).
    fn normalised(&self, index: usize) -> [f32; 2] {
        let w = self.setup.width as usize;
        let (u, v) = ((index % w) as f32, (index / w) as f32);
        let cam = &self.setup.camera;
        [(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy]
    }

    /// `two_view_point` in the shader for [`LANES`] rays at once (the same steps per lane, the
    /// lanes side by side so that their divisions overlap).
    fn two_view_points(&self, rays: &[V3; LANES], proj: &[[f32; 2]; LANES]) -> [[f32; 4]; LANES] {
        let pr = &self.setup.projector;
        let goal: [[f32; 2]; LANES] =
            std::array::from_fn(|l| [(proj[l][0] - pr.cx) / pr.fx, (proj[l][1] - pr.cy) / pr.fy]);
        let pn = undistort_lanes(&goal, &pr.dist);
        let start: [Option<V3>; LANES] =
            std::array::from_fn(|l| self.two_view_start(rays[l], pn[l]));
        let mut x: [V3; LANES] = std::array::from_fn(|l| start[l].unwrap_or_default());
        // Three steps, a lane stopping at its first singular system, as in the shader.
        let mut active: [bool; LANES] = std::array::from_fn(|l| start[l].is_some());
        for _ in 0..3 {
            for l in 0..LANES {
                let (dx, regular) = self.two_view_step(rays[l], pn[l], x[l]);
                let moving = active[l] & regular;
                let moved = sub(x[l], dx);
                x[l] = if moving { moved } else { x[l] };
                active[l] = moving;
            }
        }
        std::array::from_fn(|l| {
            if start[l].is_none() {
                return [0.0; 4];
            }
            let xp = add(self.rot(x[l]), self.t());
            let ok = x[l][2] > 0.0 && xp[2] > 0.0;
            [x[l][0], x[l][1], x[l][2], if ok { 1.0 } else { 0.0 }]
        })
    }
}

/// Rays triangulated side by side by the CPU mirror's column path.
const LANES: usize = 8;
/// Pixels per block whose decoded columns are tested at once (and skipped when none is); the
/// bits of a u32.
const SKIP_BLOCK: usize = 32;

/// The CPU mirror of the `triangulate` entry point, over the whole image (the reconstruction
/// triangulates band by band with [`triangulate_span`] instead).
pub fn triangulate_cpu(
    setup: &TriangulateSetup,
    decoded: &Decoded,
    threads: usize,
) -> Vec<[f32; 4]> {
    let rays = camera_rays(setup, threads);
    let mut out = vec![[0.0; 4]; decoded.col.len()];
    for_each_part(&mut out, 1, threads, |start, chunk| {
        triangulate_span(setup, decoded, &rays, start, chunk);
    });
    out
}

/// The undistorted normalised ray (x/z, y/z) of every camera pixel, as the shader computes it
/// first: a rig's table, computed once and reused for every view.
pub fn camera_rays(setup: &TriangulateSetup, threads: usize) -> Vec<[f32; 2]> {
    let g = Geometry { setup: *setup };
    let mut rays = vec![[0.0f32; 2]; setup.width as usize * setup.height as usize];
    for_each_part(&mut rays, setup.width as usize, threads, |start, chunk| {
        // LANES pixels at a time (a last, short group repeats its last pixel).
        for (b, group) in chunk.chunks_mut(LANES).enumerate() {
            let first = start + b * LANES;
            let last = group.len() - 1;
            let goal = std::array::from_fn(|l| g.normalised(first + l.min(last)));
            let ray = undistort_lanes(&goal, &setup.camera.dist);
            group.copy_from_slice(&ray[..group.len()]);
        }
    });
    rays
}

/// The CPU mirror for the pixels `start..start + out.len()` on the calling thread (for a caller
/// that works through the image in bands of its own); `rays` is the whole image's table from
/// [`camera_rays`]. Returns the number of valid points written.
pub fn triangulate_span(
    setup: &TriangulateSetup,
    decoded: &Decoded,
    rays: &[[f32; 2]],
    start: usize,
    out: &mut [[f32; 4]],
) -> usize {
    let g = Geometry { setup: *setup };
    let ray = |i: usize| {
        let r = rays[i];
        [r[0], r[1], 1.0]
    };
    let col_quality = &decoded.col_quality[start..start + out.len()];
    if let Some((row, row_quality)) = decoded.row {
        // Columns and rows: the two-view point where both were decoded.
        let row_quality = &row_quality[start..start + out.len()];
        in_batches(out, start, col_quality, Some(row_quality), |lane| {
            let proj = gather(&lane, |i| [decoded.col[i], row[i]]);
            g.two_view_points(&gather(&lane, ray), &proj)
        })
    } else {
        // Columns only: Newton on the depth where a column was decoded.
        in_batches(out, start, col_quality, None, |lane| {
            g.column_points(&gather(&lane, ray), &gather(&lane, |i| decoded.col[i]))
        })
    }
}

/// `f` of every lane's pixel (a plain loop, which inlines where `array::map` may not).
#[inline(always)]
fn gather<T: Copy + Default>(lane: &[usize; LANES], f: impl Fn(usize) -> T) -> [T; LANES] {
    let mut out = [T::default(); LANES];
    for (o, &i) in out.iter_mut().zip(lane) {
        *o = f(i);
    }
    out
}

/// `solve` over the pixels of `out` (pixel `start + k` at `out[k]`) whose column (and row,
/// when given) has a quality above 0 (`col_quality[k]`, `row_quality[k]`), [`LANES`] pixels at
/// a time (a last, short batch repeats its first pixel); the other pixels are cleared, unlit
/// blocks (most of an image) whole. Returns the number of valid points.
fn in_batches(
    out: &mut [[f32; 4]],
    start: usize,
    col_quality: &[f32],
    row_quality: Option<&[f32]>,
    solve: impl Fn([usize; LANES]) -> [[f32; 4]; LANES],
) -> usize {
    let mut batch = [0usize; LANES];
    let mut filled = 0;
    let mut valid = 0;
    let mut flush = |out: &mut [[f32; 4]], batch: &[usize; LANES], filled: usize| {
        let lanes = std::array::from_fn(|l| start + batch[l.min(filled - 1)]);
        for (k, p) in batch[..filled].iter().zip(solve(lanes)) {
            out[*k] = p;
            valid += usize::from(p[3] > 0.0);
        }
    };
    for first in (0..out.len()).step_by(SKIP_BLOCK) {
        let end = (first + SKIP_BLOCK).min(out.len());
        // The block's wanted pixels as bits, from contiguous slices without a branch (so that
        // the test vectorises).
        let col = &col_quality[first..end];
        let mut wanted = 0u32;
        match row_quality {
            Some(row) => {
                for (j, (c, r)) in col.iter().zip(&row[first..end]).enumerate() {
                    wanted |= u32::from((*c > 0.0) & (*r > 0.0)) << j;
                }
            }
            None => {
                for (j, c) in col.iter().enumerate() {
                    wanted |= u32::from(*c > 0.0) << j;
                }
            }
        }
        out[first..end].fill([0.0; 4]);
        while wanted != 0 {
            batch[filled] = first + wanted.trailing_zeros() as usize;
            wanted &= wanted - 1;
            filled += 1;
            if filled == LANES {
                flush(out, &batch, filled);
                filled = 0;
            }
        }
    }
    if filled > 0 {
        flush(out, &batch, filled);
    }
    valid
}
