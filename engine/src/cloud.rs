//! Point-cloud merging: points from overlapping views pooled on a voxel grid, one averaged point
//! per occupied voxel, so a merged scan's size follows the surface area, not the view count.

use std::collections::HashMap;

use crate::ply::CloudPoint;

/// Averages `points` per cubic voxel of `voxel_mm` (positions, normals renormalised, quality);
/// the result keeps the first point's camera, u and v. Output order follows first occurrence.
pub fn voxel_merge(points: &[CloudPoint], voxel_mm: f64) -> Vec<CloudPoint> {
    let inv = 1.0 / voxel_mm.max(1e-9);
    let mut slots: HashMap<[i64; 3], usize> = HashMap::with_capacity(points.len() / 4);
    let mut sums: Vec<([f64; 3], [f64; 3], f64, u32, CloudPoint)> = Vec::new();
    for p in points {
        let key = p.position.map(|c| (f64::from(c) * inv).floor() as i64);
        let slot = *slots.entry(key).or_insert_with(|| {
            sums.push(([0.0; 3], [0.0; 3], 0.0, 0, *p));
            sums.len() - 1
        });
        let s = &mut sums[slot];
        for k in 0..3 {
            s.0[k] += f64::from(p.position[k]);
            s.1[k] += f64::from(p.normal[k]);
        }
        s.2 += f64::from(p.quality);
        s.3 += 1;
    }
    sums.into_iter()
        .map(|(pos, nrm, q, n, first)| {
            let n = f64::from(n);
            let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2])
                .sqrt()
                .max(1e-12);
            CloudPoint {
                position: pos.map(|v| (v / n) as f32),
                normal: nrm.map(|v| (v / len) as f32),
                quality: (q / n) as f32,
                ..first
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_within_a_voxel_and_keeps_separate_voxels_apart() {
        let p = |x: f32, y: f32| CloudPoint {
            position: [x, y, 0.0],
            normal: [0.0, 0.0, 1.0],
            quality: 1.0,
            u: 0,
            v: 0,
            camera: 0,
        };
        let merged = voxel_merge(&[p(0.01, 0.01), p(0.03, 0.02), p(0.21, 0.0)], 0.1);
        assert_eq!(merged.len(), 2);
        assert!((merged[0].position[0] - 0.02).abs() < 1e-6);
        assert!((merged[0].position[1] - 0.015).abs() < 1e-6);
        assert!((merged[1].position[0] - 0.21).abs() < 1e-6);
    }
}
