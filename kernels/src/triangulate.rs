//! Triangulation kernel (`shaders/triangulate.wgsl`): decoded pixels to 3D points in the camera
//! frame, and range-image normals; GPU dispatch and CPU mirror.
//!
//! Column only: the camera ray meets the projector column surface. With a distortion-free
//! projector that surface is the plane of Arch3D's Eq. 12; with distortion, Newton steps on the
//! depth along the ray, from that plane's point (at most six, until a step moves the depth by
//! less than 1e-6 of itself), reach the point whose distorted projection has exactly the
//! decoded column. Column and row: the
//! midpoint of the two rays, refined by three Gauss–Newton steps on the reprojection error in
//! both devices (in pixels). Normals: cross product of the range image's central differences
//! (one-sided at holes and at steps longer than `max_step_footprints` pixel footprints),
//! oriented towards the camera.

use crate::context::{Compute, GpuContext};
use crate::{gpu, Error};

/// A pinhole lens with OpenCV's k1 k2 p1 p2 k3 distortion, in f32 for the kernels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LensF32 {
    /// Focal length in pixels along x.
    pub fx: f32,
    /// Focal length in pixels along y.
    pub fy: f32,
    /// Principal point column.
    pub cx: f32,
    /// Principal point row.
    pub cy: f32,
    /// k1 k2 p1 p2 k3.
    pub dist: [f32; 5],
}

/// Everything the triangulation needs besides the decoded coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulateSetup {
    /// The camera.
    pub camera: LensF32,
    /// The projector (an inverse camera).
    pub projector: LensF32,
    /// Rotation of `T_proj_cam` (maps camera coordinates into the projector frame), row-major.
    pub r_proj_cam: [[f32; 3]; 3],
    /// Translation of `T_proj_cam`, in the rig's length unit.
    pub t_proj_cam: [f32; 3],
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// Per pixel: projector column and its quality, and optionally the row and its quality.
#[derive(Debug, Clone, Copy)]
pub struct Decoded<'a> {
    /// Projector column per camera pixel (NaN where invalid).
    pub col: &'a [f32],
    /// Quality of the column (0 where invalid).
    pub col_quality: &'a [f32],
    /// Projector row and its quality, when rows were decoded.
    pub row: Option<(&'a [f32], &'a [f32])>,
}

/// Decoded axes already on the device, as the decode kernel leaves them: per axis a coordinate
/// and a quality buffer of one f32 per pixel.
#[derive(Clone, Copy)]
pub struct DeviceDecoded<'a> {
    /// Projector columns and their quality.
    pub col: (&'a wgpu::Buffer, &'a wgpu::Buffer),
    /// Projector rows and their quality, when decoded (then the two-view point is used).
    pub row: Option<(&'a wgpu::Buffer, &'a wgpu::Buffer)>,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct TriParams {
    v: [[f32; 4]; 9],
    info: [u32; 4],
}

impl TriangulateSetup {
    fn params(&self, first_pixel: u32, count: u32, use_rows: bool) -> TriParams {
        let c = &self.camera;
        let p = &self.projector;
        let r = &self.r_proj_cam;
        let t = &self.t_proj_cam;
        TriParams {
            v: [
                [c.fx, c.fy, c.cx, c.cy],
                [c.dist[0], c.dist[1], c.dist[2], c.dist[3]],
                [c.dist[4], 0.0, 0.0, 0.0],
                [p.fx, p.fy, p.cx, p.cy],
                [p.dist[0], p.dist[1], p.dist[2], p.dist[3]],
                [p.dist[4], 0.0, 0.0, 0.0],
                [r[0][0], r[0][1], r[0][2], t[0]],
                [r[1][0], r[1][1], r[1][2], t[1]],
                [r[2][0], r[2][1], r[2][2], t[2]],
            ],
            info: [self.width, first_pixel, count, u32::from(use_rows)],
        }
    }
}

/// Triangulates every pixel; the result holds (x, y, z, 1) for a point and zeros for none.
pub fn triangulate(
    compute: &Compute,
    setup: &TriangulateSetup,
    decoded: &Decoded,
) -> Result<Vec<[f32; 4]>, Error> {
    check_lengths(setup, decoded)?;
    match compute {
        Compute::Gpu(ctx) => TriangulateKernel::new(ctx)?.triangulate(ctx, setup, decoded),
        Compute::Cpu { threads } => Ok(triangulate_cpu(setup, decoded, *threads)),
    }
}

/// Normals of a range image of points from [`triangulate`]: (nx, ny, nz, 1), or zeros.
pub fn normals(
    compute: &Compute,
    setup: &TriangulateSetup,
    points: &[[f32; 4]],
    max_step_footprints: f32,
) -> Result<Vec<[f32; 4]>, Error> {
    if points.len() != setup.width as usize * setup.height as usize {
        return Err(Error::Input(format!(
            "{} points for a {}x{} range image",
            points.len(),
            setup.width,
            setup.height
        )));
    }
    match compute {
        Compute::Gpu(ctx) => {
            TriangulateKernel::new(ctx)?.normals(ctx, setup, points, max_step_footprints)
        }
        Compute::Cpu { threads } => Ok(normals_cpu(setup, points, max_step_footprints, *threads)),
    }
}

fn check_lengths(setup: &TriangulateSetup, d: &Decoded) -> Result<(), Error> {
    let n = setup.width as usize * setup.height as usize;
    let mut lens = vec![d.col.len(), d.col_quality.len()];
    if let Some((r, q)) = d.row {
        lens.extend([r.len(), q.len()]);
    }
    if lens.iter().any(|&l| l != n) {
        return Err(Error::Input(format!(
            "decoded arrays of lengths {lens:?} for {n} pixels"
        )));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// CPU mirror (same operations as the shader, in f32)

type V3 = [f32; 3];

fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn det3(c0: V3, c1: V3, c2: V3) -> f32 {
    dot(c0, cross(c1, c2))
}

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
        let dh = det3(h[0], h[1], h[2]);
        let step = [
            det3(g, h[1], h[2]) / dh,
            det3(h[0], g, h[2]) / dh,
            det3(h[0], h[1], g) / dh,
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

fn par_chunks<O: Send>(
    out: &mut [O],
    chunk: usize,
    threads: usize,
    f: impl Fn(usize, &mut [O]) + Sync,
) {
    let band = out
        .len()
        .div_ceil(threads.max(1))
        .div_ceil(chunk.max(1))
        .max(1)
        * chunk.max(1);
    std::thread::scope(|s| {
        for (i, c) in out.chunks_mut(band).enumerate() {
            let f = &f;
            s.spawn(move || f(i * band, c));
        }
    });
}

/// The CPU mirror of the `triangulate` entry point, over the whole image (the reconstruction
/// triangulates band by band with [`triangulate_span`] instead).
pub fn triangulate_cpu(
    setup: &TriangulateSetup,
    decoded: &Decoded,
    threads: usize,
) -> Vec<[f32; 4]> {
    let rays = camera_rays(setup, threads);
    let mut out = vec![[0.0; 4]; decoded.col.len()];
    par_chunks(&mut out, 1, threads, |start, chunk| {
        triangulate_span(setup, decoded, &rays, start, chunk);
    });
    out
}

/// The undistorted normalised ray (x/z, y/z) of every camera pixel, as the shader computes it
/// first: a rig's table, computed once and reused for every view.
pub fn camera_rays(setup: &TriangulateSetup, threads: usize) -> Vec<[f32; 2]> {
    let g = Geometry { setup: *setup };
    let mut rays = vec![[0.0f32; 2]; setup.width as usize * setup.height as usize];
    par_chunks(&mut rays, setup.width as usize, threads, |start, chunk| {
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
    par_chunks(&mut out, w, threads, |start, chunk| {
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

// ---------------------------------------------------------------------------------------------
// GPU dispatch

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct NormalParams {
    info: [u32; 4],
    limits: [f32; 4],
}

/// The compiled triangulation and normal pipelines for one device.
pub struct TriangulateKernel {
    tri_layout: wgpu::BindGroupLayout,
    normal_layout: wgpu::BindGroupLayout,
    triangulate: wgpu::ComputePipeline,
    normals: wgpu::ComputePipeline,
}

impl TriangulateKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling triangulate.wgsl", || Self::build(ctx))
    }

    fn build(ctx: &GpuContext) -> Self {
        use wgpu::BufferBindingType as B;
        let module = ctx
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("triangulate.wgsl"),
                source: wgpu::ShaderSource::Wgsl(
                    include_str!("../shaders/triangulate.wgsl").into(),
                ),
            });
        // Bindings from `first`: a uniform, `inputs` read-only buffers, one output.
        let make_layout = |first: u32, inputs: u32| {
            let mut entries = vec![gpu::layout_entry(first, B::Uniform)];
            entries.extend(
                (1..=inputs).map(|k| gpu::layout_entry(first + k, B::Storage { read_only: true })),
            );
            entries.push(gpu::layout_entry(
                first + inputs + 1,
                B::Storage { read_only: false },
            ));
            ctx.device
                .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                    label: Some("triangulate"),
                    entries: &entries,
                })
        };
        let tri_layout = make_layout(0, 4);
        let normal_layout = make_layout(6, 1);
        let pipeline_for = |layout: &wgpu::BindGroupLayout, entry: &str| {
            let pl = ctx
                .device
                .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                    label: Some(entry),
                    bind_group_layouts: &[Some(layout)],
                    immediate_size: 0,
                });
            gpu::pipeline(ctx, &pl, &module, entry)
        };
        Self {
            triangulate: pipeline_for(&tri_layout, "triangulate"),
            normals: pipeline_for(&normal_layout, "normals"),
            tri_layout,
            normal_layout,
        }
    }

    fn bind(
        &self,
        ctx: &GpuContext,
        layout: &wgpu::BindGroupLayout,
        first: u32,
        bufs: &[&wgpu::Buffer],
    ) -> wgpu::BindGroup {
        let entries: Vec<_> = bufs
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: first + i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout,
            entries: &entries,
        })
    }

    /// GPU version of [`triangulate_cpu`], in tiles of pixels under the binding limit.
    pub fn triangulate(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        decoded: &Decoded,
    ) -> Result<Vec<[f32; 4]>, Error> {
        check_lengths(setup, decoded)?;
        ctx.checked("triangulating on the GPU", || {
            self.triangulate_tiles(ctx, setup, decoded)
        })?
    }

    fn triangulate_tiles(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        decoded: &Decoded,
    ) -> Result<Vec<[f32; 4]>, Error> {
        let n = decoded.col.len();
        let per_tile = ((ctx.max_binding_bytes() / 16) as usize)
            .min(u32::MAX as usize / 2)
            .max(1);
        let mut out = Vec::with_capacity(n);
        let mut start = 0usize;
        while start < n {
            let count = per_tile.min(n - start);
            let range = start..start + count;
            let upload = |v: &[f32], label| {
                gpu::storage_init(ctx, bytemuck::cast_slice(&v[range.clone()]), label)
            };
            let col = (
                upload(decoded.col, "columns"),
                upload(decoded.col_quality, "column quality"),
            );
            let row = decoded
                .row
                .map(|(r, q)| (upload(r, "rows"), upload(q, "row quality")));
            let inputs = DeviceDecoded {
                col: (&col.0, &col.1),
                row: row.as_ref().map(|(r, q)| (r, q)),
            };
            let points = self.triangulate_on_device(ctx, setup, inputs, start, count);
            out.extend(gpu::read_back::<[f32; 4]>(ctx, &points, count)?);
            start += count;
        }
        Ok(out)
    }

    /// Submits the triangulation of the `count` pixels from image pixel `first_pixel`, whose
    /// decoded axes are already on the device (one f32 per pixel, from `first_pixel`), and
    /// returns the buffer the points go to (`count` × (x, y, z, valid)). `count` × 16 bytes
    /// must fit the device's binding limit.
    pub fn triangulate_on_device<'c>(
        &self,
        ctx: &'c GpuContext,
        setup: &TriangulateSetup,
        decoded: DeviceDecoded,
        first_pixel: usize,
        count: usize,
    ) -> gpu::Pooled<'c> {
        let params = setup.params(first_pixel as u32, count as u32, decoded.row.is_some());
        let ubuf = gpu::uniform(ctx, &params, "triangulate params");
        let points = gpu::storage(ctx, (count * 16) as u64, "points");
        // Without rows the row bindings repeat the columns (the kernel does not read them).
        let (row, row_quality) = decoded.row.unwrap_or(decoded.col);
        let bufs = [
            &ubuf,
            decoded.col.0,
            decoded.col.1,
            row,
            row_quality,
            &points,
        ];
        let bind = self.bind(ctx, &self.tri_layout, 0, &bufs);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu::dispatch(ctx, &mut encoder, &self.triangulate, &bind, count as u32);
        ctx.queue.submit([encoder.finish()]);
        points
    }

    /// GPU version of [`normals_cpu`], in row tiles with one row of halo.
    pub fn normals(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        points: &[[f32; 4]],
        max_step_footprints: f32,
    ) -> Result<Vec<[f32; 4]>, Error> {
        ctx.checked("normals on the GPU", || {
            self.normal_tiles(ctx, setup, points, max_step_footprints)
        })?
    }

    fn normal_tiles(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        points: &[[f32; 4]],
        max_step_footprints: f32,
    ) -> Result<Vec<[f32; 4]>, Error> {
        let w = setup.width as usize;
        let h = setup.height as usize;
        let max_rows = (ctx.max_binding_bytes() as usize / (16 * w.max(1)))
            .saturating_sub(2)
            .max(1);
        let mut out = Vec::with_capacity(points.len());
        let mut row = 0usize;
        while row < h {
            let rows = max_rows.min(h - row);
            let t0 = row.saturating_sub(1);
            let t1 = (row + rows + 1).min(h);
            let ibuf = gpu::storage_init(
                ctx,
                bytemuck::cast_slice(&points[t0 * w..t1 * w]),
                "range points",
            );
            let tile = (t1 - t0, row - t0, rows);
            let obuf = self.normals_of(ctx, setup, &ibuf, tile, max_step_footprints);
            out.extend(gpu::read_back::<[f32; 4]>(ctx, &obuf, rows * w)?);
            row += rows;
        }
        Ok(out)
    }

    /// Submits the normals of the whole range image `points`, already on the device (one
    /// binding), and returns the buffer they go to (one (nx, ny, nz, valid) per pixel).
    pub fn normals_on_device<'c>(
        &self,
        ctx: &'c GpuContext,
        setup: &TriangulateSetup,
        points: &wgpu::Buffer,
        max_step_footprints: f32,
    ) -> gpu::Pooled<'c> {
        let h = setup.height as usize;
        self.normals_of(ctx, setup, points, (h, 0, h), max_step_footprints)
    }

    /// Submits the normals of `out_rows` rows from row `first_out_row` of a range-image tile of
    /// `tile_rows` rows in `points`, and returns the buffer they go to.
    fn normals_of<'c>(
        &self,
        ctx: &'c GpuContext,
        setup: &TriangulateSetup,
        points: &wgpu::Buffer,
        (tile_rows, first_out_row, out_rows): (usize, usize, usize),
        max_step_footprints: f32,
    ) -> gpu::Pooled<'c> {
        let w = setup.width as usize;
        let params = NormalParams {
            info: [
                setup.width,
                tile_rows as u32,
                first_out_row as u32,
                out_rows as u32,
            ],
            limits: [
                max_step_footprints,
                0.5 * (setup.camera.fx + setup.camera.fy),
                0.0,
                0.0,
            ],
        };
        let ubuf = gpu::uniform(ctx, &params, "normal params");
        let obuf = gpu::storage(ctx, (out_rows * w * 16) as u64, "normals");
        let bind = self.bind(ctx, &self.normal_layout, 6, &[&ubuf, points, &obuf]);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu::dispatch(
            ctx,
            &mut encoder,
            &self.normals,
            &bind,
            (out_rows * w) as u32,
        );
        ctx.queue.submit([encoder.finish()]);
        obuf
    }
}
