//! The GPU path over one camera's view: the decode, triangulation and normals kernels chained
//! on the device, tile by tile, so that the decoded axes and the range image do not travel to
//! the host and back between kernels (on a discrete GPU each trip crosses the bus and costs a
//! host copy). The CPU path decodes and triangulates band by band instead (see the engine's
//! reconstruction).

use std::time::Instant;

use crate::context::GpuContext;
use crate::decode::{resize_outputs, AxisDecode, AxisPlan, DecodeKernel, FrameView};
use crate::gpu;
use crate::normals::NormalsKernel;
use crate::triangulate::{DeviceDecoded, TriangulateKernel, TriangulateSetup};
use crate::Error;

/// The three kernels of a view, compiled for one device.
pub struct ViewKernels {
    /// Decoding.
    pub decode: DecodeKernel,
    /// Triangulation.
    pub triangulate: TriangulateKernel,
    /// Range-image normals.
    pub normals: NormalsKernel,
}

impl ViewKernels {
    /// Compiles the three kernels for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        Ok(Self {
            decode: DecodeKernel::new(ctx)?,
            triangulate: TriangulateKernel::new(ctx)?,
            normals: NormalsKernel::new(ctx)?,
        })
    }
}

/// What [`decode_and_triangulate`] reads back besides the range image.
#[derive(Debug, Clone, Copy, Default)]
pub struct Extras {
    /// The decoded axes.
    pub decoded: bool,
    /// The range image's normals, each from neighbours at most this many pixel footprints
    /// away.
    pub normals_max_step_footprints: Option<f32>,
}

/// What [`decode_and_triangulate`] gives for a view.
pub struct ViewOnDevice {
    /// Per plan, the decoded coordinates and qualities over the whole image, when asked for
    /// (else empty).
    pub decoded: Vec<AxisDecode>,
    /// The dense range image: per pixel (x, y, z, 1) for a point, zeros for none.
    pub points: Vec<[f32; 4]>,
    /// The range image's normals when asked for (else empty): per pixel (nx, ny, nz, 1)
    /// towards the camera, zeros for none.
    pub normals: Vec<[f32; 4]>,
    /// Seconds spent decoding: the frames' upload, the decode kernels, and the decoded axes'
    /// read-back when asked for.
    pub decode_s: f64,
    /// Seconds spent triangulating: the kernel and the points' read-back.
    pub triangulate_s: f64,
    /// Seconds spent on the normals: the kernel and their read-back.
    pub normals_s: f64,
}

/// Decodes `plans` over `view` and triangulates with `setup` on the device, tile by tile:
/// the columns from plan `col`, and the rows from plan `row` when given (the two-view point).
/// The decoded axes and the normals are read back when `extras` asks for them. Where the whole
/// image is one tile, the normals are computed from the range image on the device; otherwise
/// from the one read back (tiles of their own, with a row of halo). Tiles fit bindings of
/// `budget_bytes` (the device's limit, [`GpuContext::max_binding_bytes`], or less to test the
/// tiling). The same results as [`DecodeKernel::run`] followed by
/// [`TriangulateKernel::triangulate`] and [`NormalsKernel::normals`] on what they read back.
#[allow(clippy::too_many_arguments)]
pub fn decode_and_triangulate(
    ctx: &GpuContext,
    kernels: &ViewKernels,
    view: &FrameView,
    plans: &[AxisPlan],
    (col, row): (usize, Option<usize>),
    setup: &TriangulateSetup,
    extras: Extras,
    budget_bytes: u64,
) -> Result<ViewOnDevice, Error> {
    if (setup.width, setup.height) != (view.width, view.height) {
        return Err(Error::Input(format!(
            "frames of {}x{} for a camera of {}x{}",
            view.width, view.height, setup.width, setup.height
        )));
    }
    if let Some(bad) = [Some(col), row]
        .into_iter()
        .flatten()
        .find(|&k| k >= plans.len())
    {
        return Err(Error::Input(format!(
            "axis {bad} of {} decode plans",
            plans.len()
        )));
    }
    let (width, pixels) = (view.width as usize, view.pixels());
    let mut out = ViewOnDevice {
        decoded: Vec::new(),
        points: Vec::with_capacity(pixels),
        normals: Vec::new(),
        decode_s: 0.0,
        triangulate_s: 0.0,
        normals_s: 0.0,
    };
    if extras.decoded {
        resize_outputs(&mut out.decoded, plans.len(), pixels);
    }
    ctx.checked("decoding and triangulating on the GPU", || {
        let mut t = Instant::now();
        let mut whole_image = None;
        // A tile's points take 16 bytes a pixel, the largest of its outputs.
        kernels
            .decode
            .for_each_tile(ctx, view, plans, budget_bytes, 16, |tile| {
                let (at, n) = (tile.first_row * width, tile.rows * width);
                if extras.decoded {
                    tile.read_back_into(ctx, width, &mut out.decoded)?;
                } else {
                    // Only so that the decode's time is the decode's: the triangulation would wait
                    // for it anyway.
                    gpu::wait(ctx)?;
                }
                out.decode_s += t.elapsed().as_secs_f64();
                t = Instant::now();
                let pair = |k: usize| (&*tile.axes[k].0, &*tile.axes[k].1);
                let decoded = DeviceDecoded {
                    col: pair(col),
                    row: row.map(pair),
                };
                let points = kernels
                    .triangulate
                    .triangulate_on_device(ctx, setup, decoded, at, n);
                out.points
                    .extend(gpu::read_back::<[f32; 4]>(ctx, &points, n)?);
                out.triangulate_s += t.elapsed().as_secs_f64();
                t = Instant::now();
                // The whole image in one tile: its range image stays for the normals.
                if tile.rows == view.height as usize {
                    whole_image = Some(points);
                }
                Ok(())
            })?;
        if let Some(max_step) = extras.normals_max_step_footprints {
            let t = Instant::now();
            out.normals = match &whole_image {
                Some(points) => {
                    let normals = kernels
                        .normals
                        .normals_on_device(ctx, setup, points, max_step);
                    gpu::read_back::<[f32; 4]>(ctx, &normals, pixels)?
                }
                None => kernels.normals.normals(ctx, setup, &out.points, max_step)?,
            };
            out.normals_s = t.elapsed().as_secs_f64();
        }
        Ok::<_, Error>(())
    })??;
    Ok(out)
}
