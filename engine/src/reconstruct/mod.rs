//! From a capture and a rig to a point cloud: decode every axis, triangulate, estimate normals.
//! Kernels are compiled once per [`Reconstructor`], so repeated views (and benchmarks) pay for
//! compilation once. Here: the [`Reconstructor`] and its two paths; `inputs.rs` what a
//! reconstruction reads (rig, camera matching, plans); `bands.rs` the CPU path's band
//! workers; `packing.rs` range images into points (support filter); `report.rs` its report;
//! `maps.rs` a view's decoded maps as images (for the viewer).

use std::sync::Mutex;
use std::time::Instant;

use arch3d_kernels::context::GpuContext;
use arch3d_kernels::decode::AxisDecode;
use arch3d_kernels::triangulate::{self as tri, TriangulateSetup};
use arch3d_kernels::view::{self as kernel_view, ViewKernels};
use arch3d_kernels::Compute;

use crate::capture::{CaptureManifest, FrameStack};
use crate::error::Result;
use crate::patterns::Axis;
use crate::ply::CloudPoint;
use crate::rig::Rig;

mod bands;
mod capture;
mod inputs;
mod maps;
mod packing;
mod report;

use bands::{begin_pass, par_bands, workers, BandInput, BandState, BandWorker};
pub use capture::{
    load_capture_inputs, reconstruct_capture, CaptureCloud, CaptureInputs, CaptureStep,
};
pub(crate) use inputs::axes_and_plans;
pub use inputs::{check_frame_size, load_rig, match_cameras, setup_for};
use inputs::{decoded_input, no_columns};
pub use maps::{decode_maps, DecodedMaps};
pub use packing::transform_points;
use packing::{Packer, PACK_BAND_ROWS};
pub use report::{CameraRecord, ReconstructReport, Timings};

/// Largest distance between range-image neighbours used for a normal, in pixel footprints.
const NORMAL_MAX_STEP_FOOTPRINTS: f32 = 8.0;

/// Seconds spent in each stage of one view.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Decoding every axis. On the CPU path, which decodes, triangulates and packs each band
    /// of rows in one pass, the threads' time decoding over their number.
    pub decode_s: f64,
    /// Triangulation (on the CPU path the rest of the pass: with the normals and the packing
    /// into points).
    pub triangulate_s: f64,
    /// Normals and packing into points (GPU path; 0 on the CPU path).
    pub normals_s: f64,
}

/// Counts for one camera of a view.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCounts {
    /// Camera name.
    pub name: String,
    /// Camera pixels.
    pub pixels: usize,
    /// Pixels with a valid projector column (or the first axis decoded).
    pub decoded: Vec<(String, usize)>,
    /// Points triangulated.
    pub points: usize,
}

/// Buffers reused from view to view, so that a scanner reconstructing view after view allocates
/// (and page-faults) nothing after the first.
#[derive(Default)]
struct Scratch {
    /// The GPU path's decode of a whole view: per axis, in codec order.
    decoded: Vec<AxisDecode>,
    /// Range image: (x, y, z, valid) per pixel.
    points: Vec<[f32; 4]>,
    /// Normals: (nx, ny, nz, valid) per pixel.
    normals: Vec<[f32; 4]>,
    /// The CPU path's camera-ray table and the setup it was made for.
    rays: Option<(TriangulateSetup, Vec<[f32; 2]>)>,
    /// The CPU path's band workers, kept so that their buffers are not allocated and
    /// page-faulted again for every view.
    packers: Vec<BandWorker<BandState, CloudPoint>>,
    /// The band workers of [`Reconstructor::decode_and_triangulate`] (point counts).
    counters: Vec<BandWorker<BandState, usize>>,
}

/// How far, in pixel footprints (depth / focal length), a neighbouring pixel's point may lie
/// and still support a point (a wall seen at 75° spreads neighbours ~4 footprints apart).
pub const SUPPORT_FOOTPRINTS: f32 = 8.0;

/// cos 75°: a scanner's usual limit on the projector's incidence angle, beyond which points
/// are dropped when [`Reconstructor::with_min_incidence_cosine`] is given it.
pub const GRAZING_LIMIT_COSINE: f32 = 0.2588;

/// Compiled kernels on one compute path, with their reusable buffers.
pub struct Reconstructor {
    compute: Compute,
    /// Least |cos| of the angle between a point's normal and its ray to the projector; points
    /// lit more obliquely are dropped (0 keeps all). See [`Reconstructor::with_min_incidence_cosine`].
    min_incidence_cosine: f32,
    /// Camera-frame depths (z, mm) outside which points are dropped: the working volume.
    depth_range_mm: (f32, f32),
    /// Least number of the 8 neighbouring pixels' points near a point for it to be kept
    /// (0 keeps all). See [`Reconstructor::with_min_support`].
    min_support: u32,
    gpu: Option<ViewKernels>,
    scratch: Mutex<Scratch>,
}

impl Reconstructor {
    /// Compiles the kernels for `compute`.
    pub fn new(compute: Compute) -> Result<Self> {
        let gpu = match &compute {
            Compute::Gpu(ctx) => Some(ViewKernels::new(ctx)?),
            Compute::Cpu { .. } => None,
        };
        Ok(Self {
            compute,
            min_incidence_cosine: 0.0,
            depth_range_mm: (0.0, f32::INFINITY),
            min_support: 0,
            gpu,
            scratch: Mutex::new(Scratch::default()),
        })
    }

    /// Drops points whose surface the projector lights more obliquely than `acos(cosine)`:
    /// at grazing incidence each camera pixel spans many projector pixels, and defocus and
    /// translucency shift the decoded coordinate by a large fraction of them.
    pub fn with_min_incidence_cosine(mut self, cosine: f32) -> Self {
        self.min_incidence_cosine = cosine.clamp(0.0, 1.0);
        self
    }

    /// Keeps only points whose camera-frame depth lies in `[near_mm, far_mm]`: a scanner's
    /// working volume, outside which a decoded point can only be a wrong code.
    pub fn with_depth_range(mut self, near_mm: f32, far_mm: f32) -> Self {
        self.depth_range_mm = (near_mm, far_mm);
        self
    }

    /// Keeps only points with at least `neighbours` of their 8 neighbouring pixels' points
    /// within [`SUPPORT_FOOTPRINTS`] pixel footprints: a Gray code read wrongly throws its
    /// pixel a whole period off, far from the surface its neighbours agree on.
    pub fn with_min_support(mut self, neighbours: u32) -> Self {
        self.min_support = neighbours.min(8);
        self
    }

    /// With the filters a capture's manifest calls for (those it leaves unset keep theirs).
    pub fn with_filters(mut self, filters: &crate::capture::Filters) -> Self {
        if let Some(c) = filters.min_incidence_cosine {
            self = self.with_min_incidence_cosine(c);
        }
        if let Some([near, far]) = filters.depth_range_mm {
            self = self.with_depth_range(near, far);
        }
        if let Some(k) = filters.min_support {
            self = self.with_min_support(k);
        }
        self
    }

    /// The filters this reconstructor applies, as a manifest or a scan record writes them.
    pub fn filters(&self) -> crate::capture::Filters {
        let (near, far) = self.depth_range_mm;
        crate::capture::Filters {
            min_incidence_cosine: (self.min_incidence_cosine > 0.0)
                .then_some(self.min_incidence_cosine),
            depth_range_mm: (near > 0.0 || far.is_finite()).then_some([near, far]),
            min_support: (self.min_support > 0).then_some(self.min_support),
        }
    }

    /// The reusable buffers (still good after a panic elsewhere: every use overwrites them).
    fn scratch(&self) -> std::sync::MutexGuard<'_, Scratch> {
        self.scratch
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The compute path, for reports.
    pub fn compute(&self) -> &Compute {
        &self.compute
    }

    /// CPU threads for the host-side passes (the CPU path's count, else every core).
    fn threads(&self) -> usize {
        match self.compute {
            Compute::Cpu { threads } => threads.max(1),
            Compute::Gpu(_) => std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }

    /// The GPU path's decode, triangulation and (for a whole view) normals of camera `setup`'s
    /// view `stack`, chained on the device: the dense range image into `scratch.points`, and with `whole_view` the decoded
    /// axes (codec order) into `scratch.decoded` and the normals into `scratch.normals`. The
    /// axes decoded, in codec order, and the stage times.
    fn gpu_view(
        &self,
        (ctx, kernels): (&GpuContext, &ViewKernels),
        stack: &FrameStack,
        manifest: &CaptureManifest,
        setup: &TriangulateSetup,
        scratch: &mut Scratch,
        whole_view: bool,
    ) -> Result<(Vec<Axis>, StageTimes)> {
        let (axes, plans) = axes_and_plans(manifest);
        let position = |want: Axis| axes.iter().position(|a| *a == want);
        let col = position(Axis::Column).ok_or_else(no_columns)?;
        let view = kernel_view::decode_and_triangulate(
            ctx,
            kernels,
            &stack.view(),
            &plans,
            (col, position(Axis::Row)),
            setup,
            kernel_view::Extras {
                decoded: whole_view,
                normals_max_step_footprints: whole_view.then_some(NORMAL_MAX_STEP_FOOTPRINTS),
            },
            ctx.max_binding_bytes(),
        )?;
        (scratch.points, scratch.decoded, scratch.normals) =
            (view.points, view.decoded, view.normals);
        let times = StageTimes {
            decode_s: view.decode_s,
            triangulate_s: view.triangulate_s,
            normals_s: view.normals_s,
        };
        Ok((axes, times))
    }

    /// The GPU path's device and kernels (`None` on the CPU path).
    fn gpu(&self) -> Option<(&GpuContext, &ViewKernels)> {
        match (&self.compute, &self.gpu) {
            (Compute::Gpu(ctx), Some(kernels)) => Some((ctx, kernels)),
            _ => None,
        }
    }

    /// The decode and triangulation kernels alone on one camera's view, without normals or
    /// points: what the speed benchmark times. The CPU path decodes and triangulates as
    /// [`Self::reconstruct_camera`] does, band by band into band-sized buffers; the GPU path
    /// decodes and triangulates tile by tile on the device and reads back the dense range
    /// image (not the decoded axes). The number of triangulated pixels, and the stage times.
    pub fn decode_and_triangulate(
        &self,
        rig: &Rig,
        camera: usize,
        stack: &FrameStack,
        manifest: &CaptureManifest,
    ) -> Result<(usize, StageTimes)> {
        let mut guard = self.scratch();
        let scratch = &mut *guard;
        let setup = setup_for(rig, camera)?;
        if let Some(gpu) = self.gpu() {
            let (_, times) = self.gpu_view(gpu, stack, manifest, &setup, scratch, false)?;
            let points = scratch.points.iter().filter(|p| p[3] > 0.0).count();
            return Ok((points, times));
        }
        // As `reconstruct_camera` runs: decoded and triangulated band by band.
        let threads = self.threads();
        let t = Instant::now();
        let input = BandInput::new(stack, manifest, threads, &mut scratch.decoded)?;
        let rays = ray_table(&mut scratch.rays, &setup, threads);
        let w = setup.width as usize;
        let workers = workers(&mut scratch.counters, threads);
        begin_pass(workers);
        let mut counts = Vec::new();
        par_bands(
            setup.height as usize,
            PACK_BAND_ROWS,
            workers,
            |rows, st, out| {
                let decoded = input.band(rows, &mut st.decode);
                st.image.resize((rows.1 - rows.0) * w, [0.0; 4]);
                let rays = &rays[rows.0 * w..rows.1 * w];
                out.push(tri::triangulate_span(
                    &setup,
                    &decoded,
                    rays,
                    0,
                    &mut st.image,
                ));
            },
            &mut counts,
        );
        let times = input.times(t.elapsed().as_secs_f64(), workers);
        Ok((counts.iter().sum(), times))
    }

    /// Decodes, triangulates and packs one camera's view into points in the scanner frame.
    pub fn reconstruct_camera(
        &self,
        rig: &Rig,
        camera: usize,
        stack: &FrameStack,
        manifest: &CaptureManifest,
    ) -> Result<(Vec<CloudPoint>, CameraCounts, StageTimes)> {
        let mut points = Vec::new();
        let (counts, times) =
            self.reconstruct_camera_into(rig, camera, stack, manifest, &mut points)?;
        Ok((points, counts, times))
    }

    /// As [`Self::reconstruct_camera`], appending the points to `points`: a caller that
    /// gathers view after view into one cloud (or reuses one buffer) then allocates, and
    /// page-faults, no fresh cloud per view.
    pub fn reconstruct_camera_into(
        &self,
        rig: &Rig,
        camera: usize,
        stack: &FrameStack,
        manifest: &CaptureManifest,
        points: &mut Vec<CloudPoint>,
    ) -> Result<(CameraCounts, StageTimes)> {
        let start = points.len();
        let mut guard = self.scratch();
        let scratch = &mut *guard;
        let setup = setup_for(rig, camera)?;
        let t_scanner_cam = rig.cameras[camera].t_scanner_device;
        let packer = Packer {
            rec: self,
            width: stack.width as usize,
            fx: setup.camera.fx,
            t_scanner_cam,
            identity: t_scanner_cam == nalgebra::Isometry3::identity(),
            // The projector's centre in this camera's frame.
            proj_centre: rig
                .t_proj_cam(camera)
                .map(|t| t.inverse().translation.vector.cast::<f32>())
                .unwrap_or_default(),
            camera: camera as u8,
        };
        let (decoded, times) = if let Some(gpu) = self.gpu() {
            let (axes, mut times) = self.gpu_view(gpu, stack, manifest, &setup, scratch, true)?;
            let input = decoded_input(&axes, &scratch.decoded)?;
            let t = Instant::now();
            let workers = workers(&mut scratch.packers, self.threads());
            let dense = (&input, &scratch.points[..], &scratch.normals[..]);
            packer.dense(&setup, dense, workers, points);
            times.normals_s += t.elapsed().as_secs_f64();
            let valid = |quality: &[f32]| quality.iter().filter(|q| **q > 0.0).count();
            let mut decoded = vec![("columns".to_string(), valid(input.col_quality))];
            if let Some((_, q)) = input.row {
                decoded.push(("rows".to_string(), valid(q)));
            }
            (decoded, times)
        } else {
            let threads = self.threads();
            // Decoding, triangulation, normals and packing in one pass over bands of rows,
            // each band's decode and range image staying in cache.
            let t = Instant::now();
            let input = BandInput::new(stack, manifest, threads, &mut scratch.decoded)?;
            let rays = ray_table(&mut scratch.rays, &setup, threads);
            let workers = workers(&mut scratch.packers, threads);
            packer.cpu_bands((&setup, rays), &input, workers, points);
            let times = input.times(t.elapsed().as_secs_f64(), workers);
            let valid = |axis: usize| workers.iter().map(|w| w.state.valid[axis]).sum();
            (
                input
                    .axis_names()
                    .map(|(axis, name)| (name, valid(axis)))
                    .collect(),
                times,
            )
        };
        let counts = CameraCounts {
            name: rig.cameras[camera].name.clone(),
            pixels: stack.width as usize * stack.height as usize,
            decoded,
            points: points.len() - start,
        };
        Ok((counts, times))
    }
}

/// The CPU path's camera-ray table for `setup`, made when the cached one (in `cache`, with
/// the setup it was made for) is for another.
fn ray_table<'a>(
    cache: &'a mut Option<(TriangulateSetup, Vec<[f32; 2]>)>,
    setup: &TriangulateSetup,
    threads: usize,
) -> &'a [[f32; 2]] {
    if cache.as_ref().is_none_or(|(s, _)| s != setup) {
        *cache = Some((*setup, tri::camera_rays(setup, threads)));
    }
    cache.as_ref().map(|(_, r)| &r[..]).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use arch3d_kernels::normals;
    use arch3d_kernels::triangulate::{Decoded, LensF32};

    const W: usize = 64;
    /// Not a multiple of the band height, so that the last band is short.
    const H: usize = 75;

    fn setup() -> TriangulateSetup {
        let (c, s) = (0.3f32.cos(), 0.3f32.sin());
        TriangulateSetup {
            camera: LensF32 {
                fx: 500.0,
                fy: 502.0,
                cx: 31.5,
                cy: 37.0,
                dist: [0.0; 5],
            },
            projector: LensF32 {
                fx: 600.0,
                fy: 600.0,
                cx: 400.0,
                cy: 300.0,
                dist: [-0.1, 0.05, 0.001, -0.002, 0.0],
            },
            // The projector 60 mm beside the camera, turned 0.3 rad towards it.
            r_proj_cam: [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]],
            t_proj_cam: [-60.0, 0.0, 5.0],
            width: W as u32,
            height: H as u32,
        }
    }

    /// Columns of a wavy surface z = 300 + 8 sin(x / 6) mm, with an unlit corner and holes.
    fn columns(setup: &TriangulateSetup, rays: &[[f32; 2]]) -> (Vec<f32>, Vec<f32>) {
        let (mut col, mut quality) = (vec![f32::NAN; W * H], vec![0.0; W * H]);
        for (i, r) in rays.iter().enumerate() {
            let (u, v) = (i % W, i / W);
            if u + v < 12 || (u * 7 + v * 3) % 23 == 0 {
                continue;
            }
            // Depth along the ray by fixed-point iteration on the surface.
            let mut z = 300.0f32;
            for _ in 0..20 {
                z = 300.0 + 8.0 * (r[0] * z / 6.0).sin();
            }
            let x = [r[0] * z, r[1] * z, z];
            let m = &setup.r_proj_cam;
            let t = setup.t_proj_cam;
            let xp: Vec<f32> = (0..3)
                .map(|k| m[k][0] * x[0] + m[k][1] * x[1] + m[k][2] * x[2] + t[k])
                .collect();
            let p = &setup.projector;
            let d = tri::distort_f32([xp[0] / xp[2], xp[1] / xp[2]], &p.dist);
            col[i] = d[0] * p.fx + p.cx;
            quality[i] = 0.5 + 0.5 * ((u + v) % 2) as f32;
        }
        (col, quality)
    }

    #[test]
    fn banded_cpu_packing_equals_the_dense_kernels_and_packing() {
        let setup = setup();
        let rays = tri::camera_rays(&setup, 2);
        let (col, quality) = columns(&setup, &rays);
        let decoded = Decoded {
            col: &col,
            col_quality: &quality,
            row: None,
        };
        let rec = Reconstructor::new(Compute::Cpu { threads: 2 })
            .expect("cpu")
            .with_min_support(4)
            .with_min_incidence_cosine(0.3);
        let packer = Packer {
            rec: &rec,
            width: W,
            fx: setup.camera.fx,
            t_scanner_cam: nalgebra::Isometry3::translation(1.0, 2.0, 3.0),
            identity: false,
            proj_centre: nalgebra::Vector3::new(60.0, 0.0, 10.0),
            camera: 0,
        };
        let image = tri::triangulate_cpu(&setup, &decoded, 2);
        let normals = normals::normals_cpu(&setup, &image, NORMAL_MAX_STEP_FOOTPRINTS, 2);
        let mut pool = Vec::new();
        let mut dense = Vec::new();
        let whole = (&decoded, &image[..], &normals[..]);
        packer.dense(&setup, whole, workers(&mut pool, 2), &mut dense);
        let lit = quality.iter().filter(|q| **q > 0.0).count();
        // Most lit pixels give a point; the support and incidence tests drop some.
        assert!(
            dense.len() > lit / 2 && dense.len() < lit,
            "{} of {lit}",
            dense.len()
        );
        // Each pool size twice, so that reused workers are tested too.
        let input = BandInput::Whole {
            decoded,
            width: W,
            decode_s: 0.0,
        };
        for threads in [1, 3, 3, 1] {
            let workers = workers(&mut pool, threads);
            // Appended after what the buffer holds already.
            let mut banded = dense[..3].to_vec();
            packer.cpu_bands((&setup, &rays), &input, workers, &mut banded);
            assert_eq!(banded[..3], dense[..3], "{threads} threads");
            assert_eq!(banded[3..], dense, "{threads} threads");
            let tallied: usize = workers.iter().map(|w| w.state.valid[0]).sum();
            assert_eq!(tallied, lit, "{threads} threads");
        }
    }
}
