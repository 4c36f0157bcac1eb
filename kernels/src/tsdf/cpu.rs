//! CPU mirror of `shaders/tsdf.wgsl`, in f32 as the shader computes.

use super::{RangeImage, VolumeSpec, BLOCK_EDGE, BLOCK_VOXELS, EXTRAPOLATION_MIN_COSINE};

fn distort(p: [f32; 2], d: &[f32; 5]) -> [f32; 2] {
    let (x, y) = (p[0], p[1]);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
    [
        x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x),
        y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y,
    ]
}

fn dot(n: &[f32; 4], pc: [f32; 3], q: &[f32; 4]) -> f32 {
    n[0] * (pc[0] - q[0]) + n[1] * (pc[1] - q[1]) + n[2] * (pc[2] - q[2])
}

/// The (signed distance, weight) `image` gives the voxel at `pc` (camera frame) that projects
/// to pixel (u, v), as the shader computes it: the distances to the tangent planes of the four
/// pixels around, averaged with bilinear weights over those that saw something when their
/// depths are continuous, else the pixel it falls in alone; `None` outside or where nothing
/// was seen.
fn sample(
    image: &RangeImage,
    spec: &VolumeSpec,
    pc: [f32; 3],
    u: f32,
    v: f32,
) -> Option<(f32, f32)> {
    let (w, h) = (image.width, image.height);
    if !(u >= -0.5 && v >= -0.5 && u < w as f32 - 0.5 && v < h as f32 - 0.5) {
        return None;
    }
    let (u0, v0) = (u.floor(), v.floor());
    let (fu, fv) = (u - u0, v - v0);
    let clamp = |x: f32, n: u32| x.clamp(0.0, (n - 1) as f32) as usize;
    let (x0, y0) = (clamp(u0, w), clamp(v0, h));
    let (x1, y1) = (clamp(u0 + 1.0, w), clamp(v0 + 1.0, h));
    let width = w as usize;
    let at = [
        y0 * width + x0,
        y0 * width + x1,
        y1 * width + x0,
        y1 * width + x1,
    ];
    let bilinear = [
        (1.0 - fu) * (1.0 - fv),
        fu * (1.0 - fv),
        (1.0 - fu) * fv,
        fu * fv,
    ];
    let (mut lo, mut hi, mut seen) = (1e30f32, 0.0f32, 0);
    for &k in &at {
        if image.seen(k) {
            lo = lo.min(image.points[k][2]);
            hi = hi.max(image.points[k][2]);
            seen += 1;
        }
    }
    let continuous = hi - lo <= spec.max_depth_step * lo / image.intrinsics[0];
    let speaks = |k: usize, among_four: bool| {
        image.seen(k) && (among_four || image.normals[k][3] >= EXTRAPOLATION_MIN_COSINE)
    };
    let (mut sum, mut sdf, mut wt) = (0.0f32, 0.0f32, 0.0f32);
    if continuous {
        for (&k, &b) in at.iter().zip(&bilinear) {
            if speaks(k, seen == 4) {
                sum += b;
                sdf += b * dot(&image.normals[k], pc, &image.points[k]);
                wt += b * image.points[k][3];
            }
        }
    }
    if sum <= 0.0 {
        let k = (v + 0.5).floor() as usize * width + (u + 0.5).floor() as usize;
        if !speaks(k, false) {
            return None;
        }
        sum = 1.0;
        sdf = dot(&image.normals[k], pc, &image.points[k]);
        wt = image.points[k][3];
    }
    Some((sdf / sum, wt / sum))
}

/// Pixels on a side of the tiles [`SeenTiles`] marks.
const TILE_PX: usize = 16;
/// Pixels around a block's projected corners that its voxels may still reach: a voxel's
/// pixel and the four around it (1), and the lens's bending of the block's edges between its
/// corners (under a pixel across a block's few dozen pixels).
const CULL_MARGIN_PX: f32 = 2.0;

/// Which tiles of an image hold a pixel that saw something.
struct SeenTiles {
    columns: usize,
    rows: usize,
    seen: Vec<bool>,
}

impl SeenTiles {
    fn new(image: &RangeImage) -> Self {
        let (w, h) = (image.width as usize, image.height as usize);
        let (columns, rows) = (w.div_ceil(TILE_PX), h.div_ceil(TILE_PX));
        let mut seen = vec![false; columns * rows];
        for (k, p) in image.points.iter().enumerate() {
            if p[3] > 0.0 {
                seen[(k / w / TILE_PX) * columns + (k % w) / TILE_PX] = true;
            }
        }
        Self {
            columns,
            rows,
            seen,
        }
    }

    /// Whether any tile overlapping pixels [u0, u1] × [v0, v1] holds a seen pixel.
    fn any(&self, [u0, u1, v0, v1]: [f32; 4]) -> bool {
        let tile = |x: f32, n: usize| ((x.max(0.0) as usize) / TILE_PX).min(n - 1);
        if u1 < 0.0 || v1 < 0.0 {
            return false;
        }
        let (c0, c1) = (tile(u0, self.columns), tile(u1, self.columns));
        let (r0, r1) = (tile(v0, self.rows), tile(v1, self.rows));
        if u0 > (self.columns * TILE_PX) as f32 || v0 > (self.rows * TILE_PX) as f32 {
            return false;
        }
        (r0..=r1).any(|r| (c0..=c1).any(|c| self.seen[r * self.columns + c]))
    }
}

/// Whether a voxel of block `b` may project into a seen part of `image`: its eight corners
/// (voxel centres ± half a voxel) projected, their bounding box grown by [`CULL_MARGIN_PX`],
/// against the seen tiles. A block any corner of which lies at or behind the camera plane is
/// kept (its projection is unbounded). Skipping the others changes no voxel: it only spares
/// the mirror the projection of voxels that see nothing.
fn block_may_see(spec: &VolumeSpec, image: &RangeImage, tiles: &SeenTiles, b: [i32; 4]) -> bool {
    let t = &image.t_cam_volume;
    let [fx, fy, cx, cy] = image.intrinsics;
    let edge = BLOCK_EDGE as f32;
    let (mut u0, mut u1, mut v0, mut v1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for k in 0..8 {
        let corner = [k & 1, (k >> 1) & 1, (k >> 2) & 1];
        let p: [f32; 3] = std::array::from_fn(|a| {
            spec.origin[a] + (b[a] as f32 * edge - 0.5 + corner[a] as f32 * edge) * spec.voxel
        });
        let row = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
        let pc = [row(&t[0]), row(&t[1]), row(&t[2])];
        if pc[2] <= 0.0 {
            return true;
        }
        let xd = distort([pc[0] / pc[2], pc[1] / pc[2]], &image.distortion);
        let (u, v) = (fx * xd[0] + cx, fy * xd[1] + cy);
        (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
    }
    let m = CULL_MARGIN_PX;
    tiles.any([u0 - m, u1 + m, v0 - m, v1 + m])
}

/// [`super::integrate`] on the CPU, block by block, sparing the blocks that cannot see the
/// image ([`block_may_see`]).
pub fn integrate_cpu(
    spec: &VolumeSpec,
    blocks: &[[i32; 4]],
    image: &RangeImage,
    voxels: &mut [[f32; 2]],
    threads: usize,
) {
    let t = &image.t_cam_volume;
    let [fx, fy, cx, cy] = image.intrinsics;
    let edge = BLOCK_EDGE as usize;
    let tiles = SeenTiles::new(image);
    // An image sees a few neighbouring stretches of the block list: eight parts a thread keep
    // every thread busy.
    crate::par::for_each_part(voxels, BLOCK_VOXELS, 8 * threads, |first, part| {
        for (bi, block) in part.chunks_mut(BLOCK_VOXELS).enumerate() {
            let b = blocks[first / BLOCK_VOXELS + bi];
            if !block_may_see(spec, image, &tiles, b) {
                continue;
            }
            for (local, voxel) in block.iter_mut().enumerate() {
                let cell = [
                    b[0] * edge as i32 + (local % edge) as i32,
                    b[1] * edge as i32 + ((local / edge) % edge) as i32,
                    b[2] * edge as i32 + (local / (edge * edge)) as i32,
                ];
                let p = [
                    spec.origin[0] + cell[0] as f32 * spec.voxel,
                    spec.origin[1] + cell[1] as f32 * spec.voxel,
                    spec.origin[2] + cell[2] as f32 * spec.voxel,
                ];
                let row = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
                let pc = [row(&t[0]), row(&t[1]), row(&t[2])];
                if pc[2] <= 0.0 {
                    continue;
                }
                let xd = distort([pc[0] / pc[2], pc[1] / pc[2]], &image.distortion);
                let (u, v) = (fx * xd[0] + cx, fy * xd[1] + cy);
                let Some((sdf, wt)) = sample(image, spec, pc, u, v) else {
                    continue;
                };
                if sdf < -spec.truncation {
                    continue;
                }
                let tsdf = (sdf / spec.truncation).min(1.0);
                let total = voxel[1] + wt;
                *voxel = [
                    (voxel[0] * voxel[1] + tsdf * wt) / total,
                    total.min(spec.max_weight),
                ];
            }
        }
    });
}
