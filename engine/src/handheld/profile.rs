//! Profiles: each frame's laser line found by the line kernel (GPU or its CPU mirror), every
//! accepted sample's camera ray met with the laser plane (Eq. 1). A frame whose line is missing
//! is kept as an empty profile and named in the report; a capture where most frames have no
//! line is refused.

use std::path::Path;

use arch3d_kernels::laser_line::{
    laser_line_cpu, LaserLineKernel, LineImage, LineLimits, ScanAxis,
};
use arch3d_kernels::Compute;
use nalgebra::{Point2, Vector3};

use super::{HandheldCapture, LaserPlane};
use crate::camera::PinholeModel;
use crate::image::{read_png, Pixels};
use crate::scan::Cancel;
use crate::{Error, Result};

/// One frame's profile.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// The frame's index in the capture.
    pub frame: usize,
    /// Its time on the IMU's clock, s.
    pub t_s: f64,
    /// Points in the camera frame (mm) with the line's contrast (0..1) as the fourth value.
    pub points: Vec<[f32; 4]>,
}

/// Refuses an image at `path` of `size` pixels unless it is the rig camera's size.
pub(crate) fn check_camera_size(path: &Path, size: (u32, u32), model: &PinholeModel) -> Result<()> {
    if size == (model.width, model.height) {
        return Ok(());
    }
    Err(Error::invalid(
        path,
        "size",
        format!(
            "{}x{} pixels, the rig's camera is {}x{}",
            size.0, size.1, model.width, model.height
        ),
    ))
}

/// The frame's pixels as 0..1, refused unless the camera's size.
pub(crate) fn intensities(path: &Path, model: &PinholeModel) -> Result<Vec<f32>> {
    let image = read_png(path)?;
    check_camera_size(path, (image.width, image.height), model)?;
    Ok(match &image.pixels {
        Pixels::U8(p) => p.iter().map(|&v| f32::from(v) / 255.0).collect(),
        Pixels::U16(p) => p.iter().map(|&v| f32::from(v) / 65535.0).collect(),
    })
}

/// The profile of one frame's line centres (per scan line: centre or -1, contrast).
fn triangulate(
    centres: &[[f32; 2]],
    capture: &HandheldCapture,
    model: &PinholeModel,
    plane: &LaserPlane,
) -> Vec<[f32; 4]> {
    use arch3d_kernels::laser_line::ScanAxis;
    centres
        .iter()
        .enumerate()
        .filter(|(_, c)| c[0] >= 0.0)
        .filter_map(|(line, c)| {
            let pixel = match capture.axis {
                ScanAxis::Columns => Point2::new(line as f64, f64::from(c[0])),
                ScanAxis::Rows => Point2::new(f64::from(c[0]), line as f64),
            };
            let n = model.undistort_pixel(pixel);
            let x = plane.intersect_ray(&Vector3::new(n.x, n.y, 1.0))?;
            Some([x.x as f32, x.y as f32, x.z as f32, c[1].min(1.0)])
        })
        .collect()
}

/// The line kernel on `compute` over the images at `paths` (each refused unless the camera's
/// size), the line running across `axis`; `each(k, centres)` makes image `k`'s result from its
/// centres. On a GPU the images go one after another; on the CPU in parallel, one thread each
/// (an image is small, and most of it dark).
pub(crate) fn each_line<T: Send>(
    compute: &Compute,
    paths: &[&Path],
    model: &PinholeModel,
    axis: ScanAxis,
    limits: &LineLimits,
    each: &(dyn Fn(usize, &[[f32; 2]]) -> Result<T> + Sync),
) -> Result<Vec<T>> {
    fn image<'a>(model: &PinholeModel, axis: ScanAxis, pixels: &'a [f32]) -> LineImage<'a> {
        LineImage {
            width: model.width,
            height: model.height,
            pixels,
            axis,
        }
    }
    match compute {
        Compute::Gpu(ctx) => {
            let kernel = LaserLineKernel::new(ctx)?;
            let mut out = Vec::with_capacity(paths.len());
            for (k, path) in paths.iter().enumerate() {
                let pixels = intensities(path, model)?;
                out.push(each(
                    k,
                    &kernel.run(ctx, &image(model, axis, &pixels), limits)?,
                )?);
            }
            Ok(out)
        }
        Compute::Cpu { threads } => {
            let indices: Vec<usize> = (0..paths.len()).collect();
            arch3d_kernels::par::map(&indices, *threads, |&k| -> Result<T> {
                let pixels = intensities(paths[k], model)?;
                each(k, &laser_line_cpu(&image(model, axis, &pixels), limits, 1))
            })
            .into_iter()
            .collect()
        }
    }
}

/// Every frame's profile, on `compute`, calling `progress(done, total)`. Fails on a frame that
/// cannot be read or has the wrong size, and when more than half the frames show no line.
pub fn extract_profiles(
    compute: &Compute,
    capture: &HandheldCapture,
    model: &PinholeModel,
    plane: &LaserPlane,
    limits: &LineLimits,
    (progress, cancel): (&(dyn Fn(usize, usize) + Sync), &Cancel),
) -> Result<Vec<Profile>> {
    let total = capture.frame_paths.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let paths: Vec<&Path> = capture.frame_paths.iter().map(|p| p.as_path()).collect();
    let profiles = each_line(
        compute,
        &paths,
        model,
        capture.axis,
        limits,
        &|k, centres| {
            cancel.check()?;
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if n.is_multiple_of(100) || n == total {
                progress(n, total);
            }
            Ok(Profile {
                frame: k,
                t_s: capture.manifest.frames[k].t_s,
                points: triangulate(centres, capture, model, plane),
            })
        },
    )?;
    let empty: Vec<&Profile> = profiles.iter().filter(|p| p.points.is_empty()).collect();
    if empty.len() * 2 > total {
        return Err(Error::invalid(
            &capture.frame_paths[empty[0].frame],
            "laser line",
            format!(
                "no laser line in {} of {total} frames (this one the first): is the laser on and the plane in the rig right?",
                empty.len()
            ),
        ));
    }
    Ok(profiles)
}
