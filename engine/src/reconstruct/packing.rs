//! Range images into points: the CPU path's packer (normals and the neighbour-support filter
//! per band) and the placing of points in another frame.

use arch3d_kernels::normals;
use arch3d_kernels::triangulate::{self as tri, Decoded, TriangulateSetup};
use nalgebra::Point3;

use super::bands::{begin_pass, par_bands, BandInput, BandState, BandWorker};
use super::{Reconstructor, NORMAL_MAX_STEP_FOOTPRINTS, SUPPORT_FOOTPRINTS};
use crate::ply::CloudPoint;

/// Pixels per block whose decoded columns the packing tests at once (skipping unlit ones).
const PACK_SKIP_BLOCK: usize = 32;

/// Rows per band of the CPU path's fused pass: a band's decode and range image (and the row
/// above and below it) stay in cache.
pub(super) const PACK_BAND_ROWS: usize = 32;

/// What turns a pixel of a range image into a cloud point in the scanner frame, or drops it
/// (the reconstructor's depth, support and incidence filters).
pub(super) struct Packer<'a> {
    pub(super) rec: &'a Reconstructor,
    pub(super) width: usize,
    /// The camera's focal length along x, in pixels.
    pub(super) fx: f32,
    pub(super) t_scanner_cam: nalgebra::Isometry3<f64>,
    pub(super) identity: bool,
    pub(super) proj_centre: nalgebra::Vector3<f32>,
    pub(super) camera: u8,
}

impl Packer<'_> {
    /// The point of pixel (column, row) `(x, y)` from `image`, the range image of rows
    /// `first_row..` decoded as `decoded`, with `normal` the normal at a pixel of `image` (its
    /// own rows).
    fn point(
        &self,
        image: &[[f32; 4]],
        decoded: &Decoded,
        first_row: usize,
        (x, y): (usize, usize),
        normal: impl Fn((usize, usize)) -> [f32; 4],
    ) -> Option<CloudPoint> {
        let rec = self.rec;
        let local = (x, y - first_row);
        let i = local.1 * self.width + x;
        let p = image[i];
        if p[3] <= 0.0 || !(rec.depth_range_mm.0..=rec.depth_range_mm.1).contains(&p[2]) {
            return None;
        }
        if rec.min_support > 0 && support(image, local, self.width, self.fx) < rec.min_support {
            return None;
        }
        let n = normal(local);
        if rec.min_incidence_cosine > 0.0 {
            let c = self.proj_centre;
            let to_proj = nalgebra::Vector3::new(c.x - p[0], c.y - p[1], c.z - p[2]);
            let cos = (n[0] * to_proj.x + n[1] * to_proj.y + n[2] * to_proj.z).abs()
                / to_proj.norm().max(1e-9);
            if n[3] > 0.0 && cos < rec.min_incidence_cosine {
                return None;
            }
        }
        let quality = match decoded.row {
            Some((_, r)) => decoded.col_quality[i].min(r[i]),
            None => decoded.col_quality[i],
        };
        let (position, normal) = if self.identity {
            ([p[0], p[1], p[2]], [n[0], n[1], n[2]])
        } else {
            let f = |v: f32| f64::from(v);
            let q = self.t_scanner_cam * Point3::new(f(p[0]), f(p[1]), f(p[2]));
            let m = self.t_scanner_cam.rotation * nalgebra::Vector3::new(f(n[0]), f(n[1]), f(n[2]));
            (
                [q.x as f32, q.y as f32, q.z as f32],
                [m.x as f32, m.y as f32, m.z as f32],
            )
        };
        Some(CloudPoint {
            position,
            normal,
            quality,
            u: x as u32,
            v: y as u32,
            camera: self.camera,
        })
    }

    /// The rows `r0..r1` of an image whose range image and decode hold rows `first_row..`:
    /// only pixels with a decoded column can hold a point, so only those are looked at.
    fn rows(
        &self,
        (image, decoded): (&[[f32; 4]], &Decoded),
        first_row: usize,
        (r0, r1): (usize, usize),
        normal: impl Fn((usize, usize)) -> [f32; 4],
        out: &mut Vec<CloudPoint>,
    ) {
        let w = self.width;
        let quality = &decoded.col_quality[(r0 - first_row) * w..(r1 - first_row) * w];
        for (dy, row) in quality.chunks(w).enumerate() {
            // Blocks of unlit pixels (most of an image) are passed whole.
            for (b, block) in row.chunks(PACK_SKIP_BLOCK).enumerate() {
                if !block.iter().any(|q| *q > 0.0) {
                    continue;
                }
                for (j, q) in block.iter().enumerate() {
                    if *q > 0.0 {
                        let pixel = (PACK_SKIP_BLOCK * b + j, r0 + dy);
                        out.extend(self.point(image, decoded, first_row, pixel, &normal));
                    }
                }
            }
        }
    }

    /// The GPU path: points from the whole decode, range image and dense normals, appended
    /// to `out`.
    pub(super) fn dense(
        &self,
        setup: &TriangulateSetup,
        (decoded, image, normals): (&Decoded, &[[f32; 4]], &[[f32; 4]]),
        workers: &mut [BandWorker<BandState, CloudPoint>],
        out: &mut Vec<CloudPoint>,
    ) {
        par_bands(
            setup.height as usize,
            PACK_BAND_ROWS,
            workers,
            |(r0, r1), _, out| {
                self.rows(
                    (image, decoded),
                    0,
                    (r0, r1),
                    |(x, y)| normals[y * self.width + x],
                    out,
                );
            },
            out,
        );
    }

    /// The CPU path: each band of rows decoded and triangulated (with the row above and
    /// below, which its normals and support read) into a band-sized range image, then packed;
    /// the points appended to `points`. Each worker tallies its bands' valid pixels per axis in
    /// [`BandState::valid`].
    pub(super) fn cpu_bands(
        &self,
        (setup, rays): (&TriangulateSetup, &[[f32; 2]]),
        input: &BandInput,
        workers: &mut [BandWorker<BandState, CloudPoint>],
        points: &mut Vec<CloudPoint>,
    ) {
        let (w, h) = (setup.width as usize, setup.height as usize);
        begin_pass(workers);
        let band = |(r0, r1): (usize, usize), st: &mut BandState, out: &mut Vec<CloudPoint>| {
            let (lo, hi) = (r0.saturating_sub(1), (r1 + 1).min(h));
            let decoded = input.band((lo, hi), &mut st.decode);
            let image = &mut st.image;
            image.resize((hi - lo) * w, [0.0; 4]);
            tri::triangulate_span(setup, &decoded, &rays[lo * w..hi * w], 0, image);
            let image_setup = TriangulateSetup {
                height: (hi - lo) as u32,
                ..*setup
            };
            let normal =
                |pixel| normals::normal_at(&image_setup, image, pixel, NORMAL_MAX_STEP_FOOTPRINTS);
            self.rows((image, &decoded), lo, (r0, r1), normal, out);
            // The band's own rows' decoded pixels, per axis.
            let own = (r0 - lo) * w..(r1 - lo) * w;
            let valid = |q: &[f32]| q[own.clone()].iter().filter(|q| **q > 0.0).count();
            let counts = [
                valid(decoded.col_quality),
                decoded.row.map_or(0, |(_, q)| valid(q)),
            ];
            for (total, n) in st.valid.iter_mut().zip(counts) {
                *total += n;
            }
        };
        par_bands(h, PACK_BAND_ROWS, workers, band, points);
    }
}

/// How many of the 8 neighbours of pixel (column, row) `(x, y)` of the range image `points`
/// hold a point within [`SUPPORT_FOOTPRINTS`] pixel footprints of its own.
fn support(points: &[[f32; 4]], (x, y): (usize, usize), width: usize, fx: f32) -> u32 {
    let p = points[y * width + x];
    let reach = SUPPORT_FOOTPRINTS * p[2].abs() / fx.max(1e-6);
    let (x, y) = (x as isize, y as isize);
    let height = (points.len() / width) as isize;
    let mut n = 0;
    for dy in -1..=1isize {
        for dx in -1..=1isize {
            let (qx, qy) = (x + dx, y + dy);
            if (dx, dy) == (0, 0) || qx < 0 || qy < 0 || qx >= width as isize || qy >= height {
                continue;
            }
            let q = points[qy as usize * width + qx as usize];
            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
            if q[3] > 0.0 && d2 <= reach * reach {
                n += 1;
            }
        }
    }
    n
}

/// Moves points (and their normals) by `t_target_scanner`, for example into the model frame
/// by a view's stage pose.
pub fn transform_points(points: &mut [CloudPoint], t_target_scanner: &nalgebra::Isometry3<f64>) {
    for p in points {
        let f = |v: f32| f64::from(v);
        let q =
            t_target_scanner * Point3::new(f(p.position[0]), f(p.position[1]), f(p.position[2]));
        let n = t_target_scanner.rotation
            * nalgebra::Vector3::new(f(p.normal[0]), f(p.normal[1]), f(p.normal[2]));
        p.position = [q.x as f32, q.y as f32, q.z as f32];
        p.normal = [n.x as f32, n.y as f32, n.z as f32];
    }
}
