//! CPU mirror of `shaders/tsdf.wgsl`, in f32 as the shader computes (`mix(a, b, t)` is
//! a·(1 − t) + b·t).

use super::{RangeImage, VolumeSpec, BLOCK_EDGE, BLOCK_VOXELS, NEAREST_MIN_COSINE};

fn distort(p: [f32; 2], d: &[f32; 5]) -> [f32; 2] {
    let (x, y) = (p[0], p[1]);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
    [
        x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x),
        y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y,
    ]
}

fn mix(a: f32, b: f32, t: f32) -> f32 {
    a * (1.0 - t) + b * t
}

/// The (depth, weight, incidence cosine) `image` sees at pixel (u, v), as the shader samples it:
/// bilinear among the four pixels around it when they hold one continuous surface, beside a
/// hole the pixel it falls in; `None` outside, across an edge or where that pixel holds nothing.
fn sample(image: &RangeImage, spec: &VolumeSpec, u: f32, v: f32) -> Option<(f32, f32, f32)> {
    let (w, h) = (image.width as f32, image.height as f32);
    if !(u >= -0.5 && v >= -0.5 && u < w - 0.5 && v < h - 0.5) {
        return None;
    }
    let (u0, v0) = (u.floor(), v.floor());
    let width = image.width as usize;
    if u0 >= 0.0 && v0 >= 0.0 && u0 + 1.0 < w && v0 + 1.0 < h {
        let k = v0 as usize * width + u0 as usize;
        let at = [k, k + 1, k + width, k + width + 1];
        let d = at.map(|i| image.depth[i]);
        let wt = at.map(|i| image.weight[i]);
        let cs = at.map(|i| image.cosine[i]);
        let mut holes = 0;
        let (mut lo, mut hi) = (1e30f32, 0.0f32);
        for dj in d {
            if dj > 0.0 {
                lo = lo.min(dj);
                hi = hi.max(dj);
            } else {
                holes += 1;
            }
        }
        let continuous = hi - lo <= spec.max_depth_step * lo / image.intrinsics[0];
        if holes > 0 && holes < 4 && continuous {
            // Beside a hole, the pixel the voxel falls in speaks for its own footprint alone.
            let n = (v + 0.5).floor() as usize * width + (u + 0.5).floor() as usize;
            return (image.depth[n] > 0.0 && image.cosine[n] >= NEAREST_MIN_COSINE)
                .then(|| (image.depth[n], image.weight[n], image.cosine[n]));
        }
        if holes == 0 && continuous {
            let (fu, fv) = (u - u0, v - v0);
            return Some((
                mix(mix(d[0], d[1], fu), mix(d[2], d[3], fu), fv),
                mix(mix(wt[0], wt[1], fu), mix(wt[2], wt[3], fu), fv),
                mix(mix(cs[0], cs[1], fu), mix(cs[2], cs[3], fu), fv),
            ));
        }
    }
    None
}

/// [`super::integrate`] on the CPU.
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
    crate::par::for_each_part(voxels, BLOCK_VOXELS, threads, |first, part| {
        for (j, voxel) in part.iter_mut().enumerate() {
            let i = first + j;
            let b = blocks[i / BLOCK_VOXELS];
            let local = i % BLOCK_VOXELS;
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
            let Some((d, wt, cosine)) = sample(image, spec, u, v) else {
                continue;
            };
            if d <= 0.0 || wt <= 0.0 {
                continue;
            }
            let sdf = (d - pc[2]) * cosine;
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
    });
}
