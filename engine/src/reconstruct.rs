//! From a capture and a rig to a point cloud: decode every axis, triangulate, estimate normals.
//! Kernels are compiled once per [`Reconstructor`], so repeated views (and benchmarks) pay for
//! compilation once.

use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use arch3d_kernels::decode::{self, AxisDecode, AxisPlan, DecodeKernel, FrameView};
use arch3d_kernels::triangulate::{self as tri, Decoded, TriangulateKernel, TriangulateSetup};
use arch3d_kernels::Compute;
use nalgebra::Point3;
use serde_json::{json, Value};

use crate::capture::{CaptureManifest, FrameStack};
use crate::error::{Error, Result};
use crate::opencv::{self, FileStorage, SizeOverrides};
use crate::patterns::Axis;
use crate::ply::CloudPoint;
use crate::rig::Rig;

/// Largest distance between range-image neighbours used for a normal, in pixel footprints.
const NORMAL_MAX_STEP_FOOTPRINTS: f32 = 8.0;

/// Reads a rig: `arch3d-rig/1` JSON, or an OpenCV FileStorage calibration (XML/YAML) whose
/// layout is detected from its keys.
pub fn load_rig(path: &Path, sizes: SizeOverrides) -> Result<Rig> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    if text.trim_start().starts_with('{') {
        return Rig::from_json_text(path, &text);
    }
    let fs = FileStorage::parse(path, &text)?;
    let layout = opencv::detect_layout(&fs)?;
    opencv::import_procam(&fs, &layout, sizes, "mm")
}

/// Seconds spent in each stage of one view.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Decoding every axis.
    pub decode_s: f64,
    /// Triangulation.
    pub triangulate_s: f64,
    /// Normals and packing into points.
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
    /// Per decoded axis, in codec order.
    decoded: Vec<AxisDecode>,
    /// Range image: (x, y, z, valid) per pixel.
    points: Vec<[f32; 4]>,
    /// Normals: (nx, ny, nz, valid) per pixel.
    normals: Vec<[f32; 4]>,
    /// The CPU path's camera-ray table and the setup it was made for.
    rays: Option<(TriangulateSetup, Vec<[f32; 2]>)>,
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
    gpu: Option<(DecodeKernel, TriangulateKernel)>,
    scratch: Mutex<Scratch>,
}

impl Reconstructor {
    /// Compiles the kernels for `compute`.
    pub fn new(compute: Compute) -> Result<Self> {
        let gpu = match &compute {
            Compute::Gpu(ctx) => Some((DecodeKernel::new(ctx)?, TriangulateKernel::new(ctx)?)),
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

    fn decode_into(
        &self,
        view: &FrameView,
        plans: &[AxisPlan],
        out: &mut Vec<AxisDecode>,
    ) -> Result<()> {
        match (&self.compute, &self.gpu) {
            (Compute::Gpu(ctx), Some((k, _))) => *out = k.run(ctx, view, plans)?,
            (Compute::Cpu { threads }, _) => decode::decode_cpu_into(view, plans, *threads, out)?,
            (c, _) => *out = decode::decode(c, view, plans)?,
        }
        Ok(())
    }

    fn triangulate_into(
        &self,
        setup: &TriangulateSetup,
        input: &Decoded,
        rays: &mut Option<(TriangulateSetup, Vec<[f32; 2]>)>,
        out: &mut Vec<[f32; 4]>,
    ) -> Result<()> {
        match (&self.compute, &self.gpu) {
            (Compute::Gpu(ctx), Some((_, k))) => *out = k.triangulate(ctx, setup, input)?,
            (Compute::Cpu { threads }, _) => {
                if rays.as_ref().is_none_or(|(s, _)| s != setup) {
                    *rays = Some((*setup, tri::camera_rays(setup, *threads)));
                }
                let table = rays.as_ref().map(|(_, r)| &r[..]).unwrap_or_default();
                tri::triangulate_cpu_into(setup, input, table, *threads, out)
            }
            (c, _) => *out = tri::triangulate(c, setup, input)?,
        }
        Ok(())
    }

    /// Dense normals from the GPU kernel into `out`; `false` on the CPU path, which computes
    /// each kept point's normal while packing (one pass over the range image, not two).
    fn gpu_normals_into(
        &self,
        setup: &TriangulateSetup,
        points: &[[f32; 4]],
        out: &mut Vec<[f32; 4]>,
    ) -> Result<bool> {
        match (&self.compute, &self.gpu) {
            (Compute::Cpu { .. }, _) => return Ok(false),
            (Compute::Gpu(ctx), Some((_, k))) => {
                *out = k.normals(ctx, setup, points, NORMAL_MAX_STEP_FOOTPRINTS)?
            }
            (c, _) => *out = tri::normals(c, setup, points, NORMAL_MAX_STEP_FOOTPRINTS)?,
        }
        Ok(true)
    }

    /// Decodes, triangulates and packs one camera's view into points in the scanner frame.
    pub fn reconstruct_camera(
        &self,
        rig: &Rig,
        camera: usize,
        stack: &FrameStack,
        manifest: &CaptureManifest,
    ) -> Result<(Vec<CloudPoint>, CameraCounts, StageTimes)> {
        let mut guard = self
            .scratch
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let scratch = &mut *guard;
        let mut times = StageTimes::default();

        let t = Instant::now();
        let (pw, ph) = manifest.projector_size;
        let axes_plans = manifest.codec.plans(pw, ph, &manifest.decode);
        let plans: Vec<AxisPlan> = axes_plans.iter().map(|(_, p)| *p).collect();
        self.decode_into(&stack.view(), &plans, &mut scratch.decoded)?;
        times.decode_s = t.elapsed().as_secs_f64();

        let axis = |want: Axis| {
            axes_plans
                .iter()
                .position(|(a, _)| *a == want)
                .map(|i| &scratch.decoded[i])
        };
        let (column, row) = (axis(Axis::Column), axis(Axis::Row));
        let col = column.ok_or_else(|| {
            Error::Usage("triangulation needs projector columns; the codec codes rows only".into())
        })?;
        let input = Decoded {
            col: &col.coord,
            col_quality: &col.quality,
            row: row.map(|r| (&r.coord[..], &r.quality[..])),
        };
        let t = Instant::now();
        let setup = setup_for(rig, camera)?;
        self.triangulate_into(&setup, &input, &mut scratch.rays, &mut scratch.points)?;
        times.triangulate_s = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let dense = self.gpu_normals_into(&setup, &scratch.points, &mut scratch.normals)?;
        let (range_image, normals) = (&scratch.points, &scratch.normals);
        let normal = |i: usize| {
            if dense {
                normals[i]
            } else {
                tri::normal_at(&setup, range_image, i, NORMAL_MAX_STEP_FOOTPRINTS)
            }
        };
        let t_scanner_cam = rig.cameras[camera].t_scanner_device;
        let identity = t_scanner_cam == nalgebra::Isometry3::identity();
        let width = stack.width as usize;
        // The projector's centre in this camera's frame.
        let proj_centre = rig
            .t_proj_cam(camera)
            .map(|t| t.inverse().translation.vector.cast::<f32>())
            .unwrap_or_default();
        let pack = |i: usize| -> Option<CloudPoint> {
            let p = range_image[i];
            if p[3] <= 0.0 || !(self.depth_range_mm.0..=self.depth_range_mm.1).contains(&p[2]) {
                return None;
            }
            if self.min_support > 0
                && support(range_image, i, width, setup.camera.fx) < self.min_support
            {
                return None;
            }
            let n = normal(i);
            if self.min_incidence_cosine > 0.0 {
                let to_proj = nalgebra::Vector3::new(
                    proj_centre.x - p[0],
                    proj_centre.y - p[1],
                    proj_centre.z - p[2],
                );
                let cos = (n[0] * to_proj.x + n[1] * to_proj.y + n[2] * to_proj.z).abs()
                    / to_proj.norm().max(1e-9);
                if n[3] > 0.0 && cos < self.min_incidence_cosine {
                    return None;
                }
            }
            let quality = match row {
                Some(r) => col.quality[i].min(r.quality[i]),
                None => col.quality[i],
            };
            let (position, normal) = if identity {
                ([p[0], p[1], p[2]], [n[0], n[1], n[2]])
            } else {
                let f = |v: f32| f64::from(v);
                let q = t_scanner_cam * Point3::new(f(p[0]), f(p[1]), f(p[2]));
                let m = t_scanner_cam.rotation * nalgebra::Vector3::new(f(n[0]), f(n[1]), f(n[2]));
                (
                    [q.x as f32, q.y as f32, q.z as f32],
                    [m.x as f32, m.y as f32, m.z as f32],
                )
            };
            Some(CloudPoint {
                position,
                normal,
                quality,
                u: (i % width) as u32,
                v: (i / width) as u32,
                camera: camera as u8,
            })
        };
        let decoded = |i: usize| col.quality[i] > 0.0;
        let points = par_filter_map(range_image.len(), self.threads(), decoded, pack);
        times.normals_s = t.elapsed().as_secs_f64();

        let valid = |d: &AxisDecode| d.quality.iter().filter(|q| **q > 0.0).count();
        let mut decoded = Vec::new();
        if let Some(c) = column {
            decoded.push(("columns".to_string(), valid(c)));
        }
        if let Some(r) = row {
            decoded.push(("rows".to_string(), valid(r)));
        }
        let counts = CameraCounts {
            name: rig.cameras[camera].name.clone(),
            pixels: scratch.points.len(),
            decoded,
            points: points.len(),
        };
        Ok((points, counts, times))
    }
}

/// The kernels' view of camera `camera` of `rig`.
pub fn setup_for(rig: &Rig, camera: usize) -> Result<TriangulateSetup> {
    let cam = &rig.cameras[camera].model;
    let (Some(projector), Some(t)) = (&rig.projector, rig.t_proj_cam(camera)) else {
        return Err(Error::Usage(
            "the rig has no projector: it cannot triangulate".into(),
        ));
    };
    let r = t.rotation.to_rotation_matrix();
    let m = r.matrix();
    let v = t.translation.vector;
    Ok(TriangulateSetup {
        camera: cam.to_lens_f32(),
        projector: projector.model.to_lens_f32(),
        r_proj_cam: [
            [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
            [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
            [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
        ],
        t_proj_cam: [v.x as f32, v.y as f32, v.z as f32],
        width: cam.width,
        height: cam.height,
    })
}

/// Checks that the rig fits the capture: every capture camera is a rig camera of the frames'
/// size, and the projectors agree. Returns the rig index of each capture camera.
pub fn match_cameras(manifest: &CaptureManifest, rig_path: &Path, rig: &Rig) -> Result<Vec<usize>> {
    let (pw, ph) = manifest.projector_size;
    let Some(projector) = &rig.projector else {
        return Err(Error::invalid(
            rig_path,
            "projector",
            "missing: a rig of cameras only cannot reconstruct",
        ));
    };
    let pm = &projector.model;
    if (pm.width, pm.height) != (pw, ph) {
        return Err(Error::invalid(
            rig_path,
            "projector.model.width/height",
            format!(
                "{}x{}, but the capture {} was made with a {pw}x{ph} projector",
                pm.width,
                pm.height,
                manifest.path.display()
            ),
        ));
    }
    manifest
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            rig.cameras
                .iter()
                .position(|d| d.name == c.name)
                .ok_or_else(|| {
                    Error::invalid(
                        &manifest.path,
                        format!("cameras[{i}].name"),
                        format!("'{}' is not a camera of rig {}", c.name, rig_path.display()),
                    )
                })
        })
        .collect()
}

/// Checks that frames have the size of their rig camera.
pub fn check_frame_size(
    stack: &FrameStack,
    rig_path: &Path,
    rig: &Rig,
    camera: usize,
    first_frame: &Path,
) -> Result<()> {
    let m = &rig.cameras[camera].model;
    if (m.width, m.height) != (stack.width, stack.height) {
        return Err(Error::invalid(
            first_frame,
            "size",
            format!(
                "{}x{}, but camera '{}' of rig {} is {}x{}",
                stack.width,
                stack.height,
                rig.cameras[camera].name,
                rig_path.display(),
                m.width,
                m.height
            ),
        ));
    }
    Ok(())
}

/// The JSON report of a reconstruction.
pub fn report_json(
    manifest: &CaptureManifest,
    rig_path: &Path,
    compute: &Compute,
    cams: &[CameraCounts],
    load_s: f64,
    times: &StageTimes,
    write_s: f64,
) -> Value {
    let total: usize = cams.iter().map(|c| c.points).sum();
    json!({
        "format": "arch3d-reconstruct-report/1",
        "capture": manifest.path.display().to_string(),
        "rig": rig_path.display().to_string(),
        "codec": manifest.codec.name(),
        "compute": compute.describe(),
        "points": total,
        "cameras": cams.iter().map(|c| json!({
            "name": c.name,
            "pixels": c.pixels,
            "decoded": c.decoded.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "points": c.points,
        })).collect::<Vec<_>>(),
        "timings_s": {
            "load_frames": load_s,
            "decode": times.decode_s,
            "triangulate": times.triangulate_s,
            "normals": times.normals_s,
            "write": write_s,
            "total": load_s + times.decode_s + times.triangulate_s + times.normals_s + write_s,
        },
    })
}

/// How many of the 8 neighbours of pixel `i` have a valid point within
/// [`SUPPORT_FOOTPRINTS`] footprints of pixel `i`'s point.
/// `f` over the indices in 0..n that pass the cheap test `candidate`, on `threads` threads,
/// keeping the `Some` results in index order. The range is cut into a few chunks per thread,
/// dealt round-robin, so that a lit region in one part of the image is shared out. (A point
/// needs a decoded column: testing its quality reads a quarter of the bytes of the range image
/// over the unlit pixels, and calls `f` only where there may be a point.)
fn par_filter_map<T: Send>(
    n: usize,
    threads: usize,
    candidate: impl Fn(usize) -> bool + Sync,
    f: impl Fn(usize) -> Option<T> + Sync,
) -> Vec<T> {
    let chunks = 4 * threads.max(1);
    let size = n.div_ceil(chunks).max(1);
    let mut parts: Vec<(usize, Vec<T>)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads.max(1))
            .map(|w| {
                let (f, candidate) = (&f, &candidate);
                s.spawn(move || {
                    (w..chunks)
                        .step_by(threads.max(1))
                        .map(|c| {
                            let range = (c * size).min(n)..((c + 1) * size).min(n);
                            let part: Vec<T> =
                                range.filter(|&i| candidate(i)).filter_map(f).collect();
                            (c, part)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(parts) => parts,
                Err(panic) => std::panic::resume_unwind(panic),
            })
            .collect()
    });
    parts.sort_by_key(|(c, _)| *c);
    let mut out = Vec::with_capacity(parts.iter().map(|(_, v)| v.len()).sum());
    for (_, v) in parts {
        out.extend(v);
    }
    out
}

fn support(points: &[[f32; 4]], i: usize, width: usize, fx: f32) -> u32 {
    let p = points[i];
    let reach = SUPPORT_FOOTPRINTS * p[2].abs() / fx.max(1e-6);
    let (x, y) = ((i % width) as isize, (i / width) as isize);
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
