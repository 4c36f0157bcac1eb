//! CPU mirror of `shaders/icp.wgsl`: each match's contribution computed in f32 as the shader
//! computes it, summed in f64.

use super::{Linearisation, Metric, NormalEquations};
use crate::contract::icp::SUMS;
use crate::math::{cross, dot, sub};
use crate::nn::{Match, PointGrid};

/// Tukey's biweight of a residual `r` at scale `k`, as the shader computes it.
fn tukey(r: f32, k: f32) -> f32 {
    let u = r / k;
    if u.abs() >= 1.0 {
        return 0.0;
    }
    let s = 1.0 - u * u;
    s * s
}

fn add_row(acc: &mut [f32; SUMS as usize], j0: [f32; 3], j1: [f32; 3], r: f32, w: f32) {
    let j = [j0[0], j0[1], j0[2], j1[0], j1[1], j1[2]];
    let mut k = 0;
    for a in 0..6 {
        for b in a..6 {
            acc[k] += w * j[a] * j[b];
            k += 1;
        }
    }
    for a in 0..6 {
        acc[21 + a] += w * j[a] * r;
    }
    acc[27] += w * r * r;
    acc[28] += r * r;
}

/// The sums one source point `s` matched to target `q` (with normal `n`) adds, in the shader's
/// order; zeros where point to plane finds no normal.
fn contribution(s: [f32; 3], q: [f32; 3], n: [f32; 4], at: &Linearisation) -> [f32; SUMS as usize] {
    let mut acc = [0.0f32; SUMS as usize];
    let p = at.transform.apply(s);
    let a = sub(p, at.centre);
    let k = at.tukey_mm;
    match at.metric {
        Metric::PointToPlane => {
            if n[3] > 0.0 {
                let nrm = [n[0], n[1], n[2]];
                let r = dot(nrm, sub(p, q));
                let w = tukey(r, k);
                add_row(&mut acc, cross(a, nrm), nrm, r, w);
                acc[29] += w;
                acc[30] += 1.0;
            }
        }
        Metric::PointToPoint => {
            let d = sub(p, q);
            let w = tukey(dot(d, d).sqrt(), k);
            for (axis, r) in d.iter().enumerate() {
                let mut e = [0.0f32; 3];
                e[axis] = 1.0;
                add_row(&mut acc, cross(a, e), e, *r, w);
            }
            acc[29] += w;
            acc[30] += 1.0;
        }
    }
    acc
}

/// [`super::IcpSession::normal_equations`] on the CPU: each thread matches its share of the
/// source and sums what the matches contribute, in one pass.
pub fn normal_equations_cpu(
    grid: &PointGrid,
    source: &[[f32; 4]],
    target: &[[f32; 4]],
    normals: &[[f32; 4]],
    at: &Linearisation,
    threads: usize,
) -> NormalEquations {
    let stride = at.stride.max(1) as usize;
    let chunk = source.len().div_ceil(threads.max(1)).max(1);
    let parts: Vec<usize> = (0..source.len()).step_by(chunk).collect();
    let sums = crate::par::map(&parts, threads, |&first| {
        let mut ne = NormalEquations::default();
        let last = (first + chunk).min(source.len());
        // The first multiple of the stride at or after `first`.
        let start = first.div_ceil(stride) * stride;
        for i in (start..last).step_by(stride) {
            let s = source[i];
            if s[3] <= 0.0 {
                continue;
            }
            let s = [s[0], s[1], s[2]];
            if let Some(Match { index, .. }) = grid.nearest(at.transform.apply(s)) {
                let t = target[index as usize];
                ne.add_sums(&contribution(
                    s,
                    [t[0], t[1], t[2]],
                    normals[index as usize],
                    at,
                ));
            }
        }
        ne
    });
    let mut total = NormalEquations::default();
    for ne in &sums {
        total.add(ne);
    }
    total.symmetrise();
    total
}
