//! The range images the TSDF kernel takes: for each rig camera in each view, the point each
//! pixel saw and its normal in that camera's frame, weighted by decoding quality and
//! incidence; and the filling of an image's small holes from their nearest neighbours.

use arch3d_kernels::tsdf::{RangeImage, EXTRAPOLATION_MIN_COSINE};
use nalgebra::{Point3, Vector3};

use super::FusionView;
use crate::rig::Rig;
use crate::{Error, Result};

/// The range image of each rig camera in each view (cameras that saw nothing are left out),
/// its normals refined ([`refine_normals`]) and holes up to `fill_radius_px` from a seen pixel
/// filled ([`fill_holes`]), on `threads` threads.
pub fn range_images(
    rig: &Rig,
    views: &[FusionView],
    fill_radius_px: u32,
    threads: usize,
) -> Result<Vec<RangeImage>> {
    let mut out = Vec::new();
    for view in views {
        for (ci, cam) in rig.cameras.iter().enumerate() {
            let m = &cam.model;
            let (w, h) = (m.width as usize, m.height as usize);
            let t_cam_arch = (view.t_arch_scanner * cam.t_scanner_device).inverse();
            let mut image = RangeImage::empty(m.width, m.height);
            let mut any = false;
            for p in view.points.iter().filter(|p| p.camera as usize == ci) {
                let (u, v) = (p.u as usize, p.v as usize);
                if u >= w || v >= h {
                    return Err(Error::Internal(format!(
                        "a point of camera {} at pixel ({u}, {v}) outside its {w}x{h} image",
                        cam.name
                    )));
                }
                let pc = t_cam_arch * Point3::from(p.position.map(f64::from));
                if pc.z <= 0.0 {
                    continue;
                }
                let towards_camera = -pc.coords / pc.coords.norm();
                let n = t_cam_arch.rotation * Vector3::from(p.normal.map(f64::from));
                // An unknown normal counts as head on.
                let n = if n.norm() > 0.5 {
                    n.normalize()
                } else {
                    towards_camera
                };
                let incidence = n.dot(&towards_camera);
                let weight = f64::from(p.quality) * incidence;
                if !(weight > 0.0) {
                    continue;
                }
                image.points[v * w + u] = [pc.x as f32, pc.y as f32, pc.z as f32, weight as f32];
                image.normals[v * w + u] = [n.x as f32, n.y as f32, n.z as f32, incidence as f32];
                any = true;
            }
            if !any {
                continue;
            }
            image.intrinsics = [m.fx as f32, m.fy as f32, m.cx as f32, m.cy as f32];
            image.distortion = m.dist.map(|d| d as f32);
            image.t_cam_volume = crate::register::rigid34(&t_cam_arch).0;
            refine_normals(&mut image, threads);
            fill_holes(&mut image, fill_radius_px, threads);
            out.push(image);
        }
    }
    Ok(out)
}

/// Pixels on each side of a point that its refined normal's slopes are taken over.
const SLOPE_REACH_PX: usize = 3;
/// The largest step between range-image neighbours a slope spans, in pixel footprints per
/// pixel apart (the reconstruction's normals allow 8): beyond it they straddle an edge.
const SLOPE_MAX_STEP_FOOTPRINTS: f32 = 8.0;

/// Replaces each seen pixel's normal by one from least-squares slopes over its 7 × 3
/// neighbourhood along each image axis (pairs of seen pixels 1 to [`SLOPE_REACH_PX`] either side,
/// in its row and the rows beside; the weights of a least-squares derivative), keeping its own
/// where no pair spans it. The reconstruction's normals come from the nearest neighbours
/// alone: on a dark or steep surface, where the decoding is noisy, they scatter by 15 to 20°
/// and lean towards the camera (the slope's noise through the arctangent's bend), and a
/// tangent plane carried a pixel or two into a hole carries that lean into the surface.
pub fn refine_normals(image: &mut RangeImage, threads: usize) {
    let (w, h) = (image.width as usize, image.height as usize);
    let fx = image.intrinsics[0];
    let points = &image.points;
    let seen = |x: usize, y: usize| points[y * w + x][3] > 0.0;
    let mut refined = image.normals.clone();
    arch3d_kernels::par::for_each_part(&mut refined, w, threads, |first, part| {
        for (j, out) in part.iter_mut().enumerate() {
            let (x, y) = ((first + j) % w, (first + j) / w);
            if !seen(x, y) {
                continue;
            }
            let p = points[y * w + x];
            let footprint = p[2] / fx;
            // Slope along image axis `axis` (0: x, 1: y), summed over symmetric pairs.
            let slope = |axis: usize| {
                let mut t = [0.0f32; 3];
                let mut pairs = 0;
                for across in -1i64..=1 {
                    for s in 1..=SLOPE_REACH_PX as i64 {
                        let at = |sign: i64| {
                            let (dx, dy) = if axis == 0 {
                                (sign * s, across)
                            } else {
                                (across, sign * s)
                            };
                            let (qx, qy) = (x as i64 + dx, y as i64 + dy);
                            (qx >= 0
                                && qy >= 0
                                && (qx as usize) < w
                                && (qy as usize) < h
                                && seen(qx as usize, qy as usize))
                            .then(|| points[qy as usize * w + qx as usize])
                        };
                        let (Some(lo), Some(hi)) = (at(-1), at(1)) else {
                            continue;
                        };
                        let limit = SLOPE_MAX_STEP_FOOTPRINTS * footprint * (s + 1) as f32;
                        let far = |q: [f32; 4]| {
                            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > limit * limit
                        };
                        if far(lo) || far(hi) {
                            continue;
                        }
                        for k in 0..3 {
                            t[k] += s as f32 * (hi[k] - lo[k]);
                        }
                        pairs += 1;
                    }
                }
                (pairs > 0).then_some(t)
            };
            let (Some(tx), Some(ty)) = (slope(0), slope(1)) else {
                continue;
            };
            let n = Vector3::new(tx[0], tx[1], tx[2]).cross(&Vector3::new(ty[0], ty[1], ty[2]));
            let Some(mut n) = n.try_normalize(1e-20) else {
                continue;
            };
            let ray = Vector3::new(p[0], p[1], p[2]);
            if n.dot(&ray) > 0.0 {
                n = -n;
            }
            let incidence = -n.dot(&ray) / ray.norm();
            *out = [n.x, n.y, n.z, incidence];
        }
    });
    image.normals = refined;
}

/// Gives every pixel that saw nothing (on `threads` threads) the point, normal and weight of the nearest seen pixel
/// within `radius_px` (ties by row, then column), when the hole lies inside one continuous
/// surface: seen pixels within the radius on both sides of it along a row or a column, none
/// of them a step of more than [`FILL_MAX_STEP_FOOTPRINTS`] per pixel from the source. The
/// kernel measures a voxel's distance to a pixel's tangent plane, which is as right a pixel or
/// two from the point as at it; without the filling a speckled image (dark gum, a steep wall:
/// a third of the pixels or more refused by the decoder) leaves most voxels near the surface
/// unseen by that view, and a cell needs all eight corners seen to be meshed. A hole beside
/// only one surface is left alone: beyond a silhouette nothing is there, and in a band the
/// projector's shadow left between a near and a far surface, the near one's plane carried
/// over would stand within the truncation in front of the far one and pull it in (40 µm on
/// the gum beside a molar before this rule). Only pixels seen within the kernel's
/// extrapolation cosine are copied from.
pub fn fill_holes(image: &mut RangeImage, radius_px: u32, threads: usize) {
    let r = radius_px as i64;
    let mut offsets: Vec<(i64, i64)> = (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dy, dx)))
        .filter(|&(dy, dx)| (dx, dy) != (0, 0) && dx * dx + dy * dy <= r * r)
        .collect();
    offsets.sort_by_key(|&(dy, dx)| (dx * dx + dy * dy, dy, dx));
    let (w, h) = (i64::from(image.width), i64::from(image.height));
    let fx = image.intrinsics[0];
    let (points, normals) = (&image.points, &image.normals);
    let at = |x: i64, y: i64| {
        let k = (y * w + x) as usize;
        (x >= 0 && y >= 0 && x < w && y < h && points[k][3] > 0.0).then_some(k)
    };
    // Per pixel, the pixel it takes its point from (itself where it saw one or stays a hole).
    let mut source: Vec<usize> = (0..points.len()).collect();
    arch3d_kernels::par::for_each_part(&mut source, w as usize, threads, |first, part| {
        for (j, out) in part.iter_mut().enumerate() {
            let (x, y) = (((first + j) as i64) % w, ((first + j) as i64) / w);
            if points[first + j][3] > 0.0 {
                continue;
            }
            let Some(s) = offsets.iter().find_map(|&(dy, dx)| {
                at(x + dx, y + dy).filter(|&s| normals[s][3] >= EXTRAPOLATION_MIN_COSINE)
            }) else {
                continue;
            };
            // The nearest seen pixel in each direction along the row and the column.
            let toward = |(dx, dy): (i64, i64)| {
                (1..=r).find_map(|k| at(x + k * dx, y + k * dy).map(|s| (s, k)))
            };
            let [left, right, up, down] = [(-1, 0), (1, 0), (0, -1), (0, 1)].map(toward);
            let enclosed = (left.is_some() && right.is_some()) || (up.is_some() && down.is_some());
            let z = points[s][2];
            let limit = FILL_MAX_STEP_FOOTPRINTS * z / fx;
            let continuous = [left, right, up, down]
                .into_iter()
                .flatten()
                .all(|(q, k)| (points[q][2] - z).abs() <= limit * (k + r) as f32);
            if enclosed && continuous {
                *out = s;
            }
        }
    });
    for (k, s) in source.into_iter().enumerate() {
        if s != k {
            image.points[k] = image.points[s];
            image.normals[k] = image.normals[s];
        }
    }
}

/// The largest depth step per pixel, in pixel footprints (depth / fx), between the pixels
/// around a hole for it to count as inside one surface (a surface at 80° to the view steps
/// 5.7).
pub const FILL_MAX_STEP_FOOTPRINTS: f32 = 8.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn seen_at(image: &mut RangeImage, k: usize, z: f32) {
        image.points[k] = [0.01 * k as f32, 0.0, z, 0.5];
        image.normals[k] = [0.0, 0.0, -1.0, 1.0];
    }

    /// A hole inside one surface takes its nearest seen neighbour; a hole beside a seen pixel
    /// on one side only (beyond a silhouette), beyond the radius, or between two surfaces
    /// stays empty, and nothing is carried from a pixel seen at grazing incidence.
    #[test]
    fn holes_inside_one_surface_take_their_nearest_seen_neighbour() {
        // 60 mm away at fx 3000: a footprint is 0.02 mm, 8 of them 0.16 mm.
        let mut image = RangeImage::empty(8, 1);
        image.intrinsics = [3000.0, 3000.0, 4.0, 0.0];
        seen_at(&mut image, 0, 60.0);
        seen_at(&mut image, 3, 60.01);
        fill_holes(&mut image, 2, 1);
        let z: Vec<f32> = image.points.iter().map(|p| p[2]).collect();
        // Pixel 1 is nearer pixel 0, pixel 2 nearer pixel 3; 4 has nothing seen to its right.
        assert_eq!(z, [60.0, 60.0, 60.01, 60.01, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(image.normals[1], [0.0, 0.0, -1.0, 1.0]);
        // A step of 2 mm between the sides of a hole: an edge, not filled.
        let mut step = RangeImage::empty(3, 1);
        step.intrinsics = image.intrinsics;
        seen_at(&mut step, 0, 60.0);
        seen_at(&mut step, 2, 62.0);
        fill_holes(&mut step, 2, 1);
        assert!(!step.seen(1));
        // Four pixels apart: the middle pixel has both sides within 2, not within 1.
        let mut wide = RangeImage::empty(5, 1);
        wide.intrinsics = image.intrinsics;
        seen_at(&mut wide, 0, 60.0);
        seen_at(&mut wide, 4, 60.0);
        let mut narrow = wide.clone();
        fill_holes(&mut wide, 2, 1);
        fill_holes(&mut narrow, 1, 1);
        assert!(wide.seen(2) && !narrow.seen(2));
        let mut grazing = RangeImage::empty(3, 1);
        grazing.intrinsics = image.intrinsics;
        seen_at(&mut grazing, 0, 60.0);
        seen_at(&mut grazing, 2, 60.0);
        for k in [0, 2] {
            grazing.normals[k] = [0.0, -0.98, -0.2, 0.2];
        }
        fill_holes(&mut grazing, 2, 1);
        assert!(!grazing.seen(1));
    }

    /// On a tilted plane seen through a speckle of holes, the refined normal is the plane's,
    /// turned towards the camera, with its incidence cosine.
    #[test]
    fn refined_normals_are_the_planes() {
        let (w, h) = (20u32, 20u32);
        let mut image = RangeImage::empty(w, h);
        image.intrinsics = [2500.0, 2500.0, 10.0, 10.0];
        for v in 0..h as usize {
            for u in 0..w as usize {
                if (u * 7 + v * 3) % 5 == 0 {
                    continue;
                }
                let (x, y) = (0.02 * u as f32, 0.02 * v as f32);
                image.points[v * w as usize + u] = [x, y, 50.0 + 0.5 * x + 0.2 * y, 1.0];
            }
        }
        refine_normals(&mut image, 2);
        let n = Vector3::new(0.5f32, 0.2, -1.0).normalize();
        let k = 10 * w as usize + 11;
        let got = image.normals[k];
        assert!(
            (Vector3::new(got[0], got[1], got[2]) - n).norm() < 1e-4,
            "{got:?}"
        );
        let p = Vector3::new(image.points[k][0], image.points[k][1], image.points[k][2]);
        assert!((got[3] - (-n.dot(&p) / p.norm())).abs() < 1e-4);
    }
}
