//! The handheld pipeline, from a capture folder to a mesh: profiles (line kernel + Eq. 1),
//! the IMU's attitude and short dead reckoning, strips registered with the attitude's help,
//! and every registered strip fused into the full-arch pipeline's TSDF volume and meshed.

use std::path::Path;
use std::time::Instant;

use arch3d_kernels::laser_line::LineLimits;
use arch3d_kernels::Compute;
use nalgebra::{Isometry3, Point3, Translation3};
use serde::{Deserialize, Serialize};

use super::motion::ImuMotion;
use super::profile::{extract_profiles, Profile};
use super::register::{
    build_strips, register_strips, RegisterProgress, ScannerGeometry, Strip, StripOptions,
    StripStatus,
};
use super::trajectory::TrajectoryOptions;
use super::HandheldCapture;
use crate::attitude::FilterParams;
use crate::camera::PinholeModel;
use crate::fuse::{self, FuseOptions, FuseProgress, FusionView, SurfaceMesh};
use crate::ply::CloudPoint;
use crate::rig::{Rig, RigDevice};
use crate::scan::Cancel;
use crate::{formats, Error, Result};

/// How a handheld capture is reconstructed.
#[derive(Debug, Clone, PartialEq)]
pub struct HandheldOptions {
    /// The line kernel's limits.
    pub line: LineLimits,
    /// The attitude filter; `None`: [`FilterParams::calibrated_magnetometer`] when the rig
    /// carries the magnetometer's calibration, else the defaults.
    pub filter: Option<FilterParams>,
    /// Whether the filter uses the magnetometer.
    pub use_compass: bool,
    /// Strips and their registration (`solve.rotation_prior_deg: None` registers without the
    /// attitude: the strips' rotations then come from the gyro alone).
    pub strips: StripOptions,
    /// Fusion.
    pub fuse: FuseOptions,
}

impl Default for HandheldOptions {
    /// The defaults of each part; fusion at 50 µm.
    fn default() -> Self {
        Self {
            line: LineLimits::default(),
            filter: None,
            use_compass: true,
            strips: StripOptions::default(),
            fuse: FuseOptions::default(),
        }
    }
}

/// What the pipeline has done, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HandheldProgress {
    /// Frames whose profile is extracted.
    Profiles {
        /// Done.
        done: usize,
        /// Frames.
        total: usize,
    },
    /// Strips registered.
    Register(RegisterProgress),
    /// Fusion.
    Fuse(FuseProgress),
}

/// `arch3d-handheld-report/1`: what a handheld reconstruction did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandheldReport {
    /// `arch3d-handheld-report/1`.
    pub format: String,
    /// The compute path.
    pub device: String,
    /// Frames.
    pub frames: usize,
    /// Frames with no laser line (the first 20 named).
    pub frames_without_line: usize,
    /// Their files.
    pub frames_without_line_first: Vec<String>,
    /// Profile points.
    pub points: usize,
    /// Strips made.
    pub strips: usize,
    /// Strips registered (the anchor included).
    pub strips_registered: usize,
    /// Strips whose matches left a direction free.
    pub strips_not_crossing: usize,
    /// Strips with too few matches (the scanner at rest or turning, or off the arch).
    pub strips_no_overlap: usize,
    /// Strips whose own pairs fit but whose stretch of the scan nothing but the IMU ties to
    /// the one holding most registered strips (the solve lost track between them).
    #[serde(default)]
    pub strips_detached: usize,
    /// Whether the strips' rotations were held towards the attitude.
    pub attitude_prior: bool,
    /// IMU samples where the compass was left out (the field disturbed).
    pub compass_disturbed_samples: usize,
    /// Seconds: profiles (read + line kernel + Eq. 1), attitude and strips, registration,
    /// fusion.
    pub seconds: [f64; 4],
    /// Milliseconds per frame, all stages.
    pub ms_per_frame: f64,
    /// Triangles of the mesh.
    pub triangles: usize,
}

impl formats::Versioned for HandheldReport {
    const FORMAT: &'static str = "arch3d-handheld-report/1";
}

/// A reconstruction.
#[derive(Debug)]
pub struct HandheldResult {
    /// The mesh (Earth's axes at the anchor strip's place, mm).
    pub surface: SurfaceMesh,
    /// The profiles.
    pub profiles: Vec<Profile>,
    /// The strips as registered.
    pub strips: Vec<Strip>,
    /// The IMU's motion.
    pub motion: ImuMotion,
    /// The report.
    pub report: HandheldReport,
}

/// The virtual camera each strip is fused through: half the real camera's resolution (a 50 µm
/// footprint at 20 mm, the voxel's size; neighbouring profiles fall within the fusion's hole
/// filling), no distortion.
fn strip_camera(model: &PinholeModel) -> PinholeModel {
    PinholeModel {
        width: model.width / 2,
        height: model.height / 2,
        fx: model.fx / 2.0,
        fy: model.fy / 2.0,
        cx: (model.cx + 0.5) / 2.0 - 0.5,
        cy: (model.cy + 0.5) / 2.0 - 0.5,
        dist: [0.0; 5],
    }
}

/// One strip's points as a view of the virtual camera at its middle profile's pose: each
/// pixel keeps its nearest point.
fn strip_view(
    strip: &Strip,
    camera: &PinholeModel,
    motion: &ImuMotion,
    profiles: &[Profile],
) -> (Vec<CloudPoint>, Isometry3<f64>) {
    let (rotation, centre) = strip.camera_pose(strip.profiles.len() / 2, motion, profiles);
    let pose = Isometry3::from_parts(Translation3::from(centre), rotation);
    let inverse = pose.inverse();
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut best: Vec<Option<(f32, CloudPoint)>> = vec![None; w * h];
    for i in 0..strip.local.len() {
        let x = strip.world(i);
        let xc = inverse * Point3::from(x);
        let Some(px) = camera.project(&xc) else {
            continue;
        };
        let (u, v) = (px.x.round(), px.y.round());
        if !(u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64) {
            continue;
        }
        let slot = &mut best[v as usize * w + u as usize];
        let z = xc.z as f32;
        if slot.is_none_or(|(z0, _)| z < z0) {
            *slot = Some((
                z,
                CloudPoint {
                    position: [x.x as f32, x.y as f32, x.z as f32],
                    normal: [0.0; 3],
                    quality: strip.local[i][3],
                    u: u as u32,
                    v: v as u32,
                    camera: 0,
                },
            ));
        }
    }
    (best.into_iter().flatten().map(|(_, p)| p).collect(), pose)
}

/// Reconstructs `capture` with `rig` (read from `rig_path`, named in its errors): it must
/// carry the laser plane and `R_T_C`.
pub fn reconstruct_handheld(
    compute: &Compute,
    capture: &HandheldCapture,
    rig: &Rig,
    rig_path: &Path,
    options: &HandheldOptions,
    (progress, cancel): (&(dyn Fn(HandheldProgress) + Sync), &Cancel),
) -> Result<HandheldResult> {
    let mount = rig.handheld.as_ref().ok_or_else(|| {
        Error::invalid(
            rig_path,
            "handheld",
            "no laser plane: not a handheld scanner's rig (arch3d calibrate laser writes one)",
        )
    })?;
    let r_sensor_camera = mount.r_sensor_camera.ok_or_else(|| {
        Error::invalid(
            rig_path,
            "handheld.R_sensor_camera",
            "the IMU's place on the scanner is not calibrated (arch3d calibrate imu)",
        )
    })?;
    let model = &rig.cameras[0].model;
    let started = Instant::now();
    let profiles = extract_profiles(
        compute,
        capture,
        model,
        &mount.laser_plane,
        &options.line,
        (
            &|done, total| progress(HandheldProgress::Profiles { done, total }),
            cancel,
        ),
    )?;
    let profiles_s = started.elapsed().as_secs_f64();

    let started = Instant::now();
    // Without the attitude prior the strips turn with the gyro alone (no gravity, no compass).
    let chosen = options.filter.unwrap_or_else(|| match mount.magnetometer {
        Some(_) => FilterParams::calibrated_magnetometer(),
        None => FilterParams::default(),
    });
    let filter = if options.strips.solve.rotation_prior_deg.is_some() {
        chosen
    } else {
        FilterParams {
            kp_gravity: 0.0,
            kp_heading: 0.0,
            ki: 0.0,
            ..chosen
        }
    };
    // The magnetometer's hard and soft iron and the accelerometer's scale and bias taken out
    // before the filter sees them.
    let imu = match &mount.magnetometer {
        Some(m) => m.apply_log(&capture.imu),
        None => capture.imu.clone(),
    };
    let imu = match &mount.accelerometer {
        Some(a) => a.apply_log(&imu),
        None => imu,
    };
    let motion = ImuMotion::new(&imu, filter, options.use_compass);
    let geometry = ScannerGeometry {
        r_sensor_camera,
        sensor_offset_mm: nalgebra::Vector3::from(mount.sensor_offset_mm),
        laser_normal_camera: mount.laser_plane.n(),
    };
    let mut strips = build_strips(&profiles, &motion, &geometry, &options.strips);
    let strips_s = started.elapsed().as_secs_f64();

    let started = Instant::now();
    let strip_options = StripOptions {
        solve: TrajectoryOptions {
            threads: compute.host_threads(),
            ..options.strips.solve.clone()
        },
        ..options.strips.clone()
    };
    register_strips(
        &mut strips,
        &motion,
        &strip_options,
        (&mut |p| progress(HandheldProgress::Register(p)), cancel),
    )?;
    let register_s = started.elapsed().as_secs_f64();

    let started = Instant::now();
    let camera = strip_camera(model);
    let virtual_rig = Rig {
        cameras: vec![RigDevice {
            name: "strip".into(),
            model: camera.clone(),
            t_scanner_device: Isometry3::identity(),
        }],
        projector: None,
        length_unit: "mm".into(),
        handheld: None,
    };
    let registered: Vec<&Strip> = strips
        .iter()
        .filter(|s| matches!(s.status, StripStatus::Registered | StripStatus::Anchor))
        .collect();
    let views: Vec<(Vec<CloudPoint>, Isometry3<f64>)> = registered
        .iter()
        .map(|s| strip_view(s, &camera, &motion, &profiles))
        .collect();
    let fusion_views: Vec<FusionView> = views
        .iter()
        .map(|(points, pose)| FusionView {
            points,
            t_arch_scanner: *pose,
        })
        .collect();
    if fusion_views.is_empty() {
        return Err(Error::invalid(
            &capture.dir,
            "strips",
            "no strip could be registered: the profiles never cross one another (sweep over the arch more than once, at another angle)",
        ));
    }
    let surface = fuse::fuse(
        compute,
        &virtual_rig,
        &fusion_views,
        &options.fuse,
        (&mut |p| progress(HandheldProgress::Fuse(p)), cancel),
    )?;
    let fuse_s = started.elapsed().as_secs_f64();

    let count = |status: StripStatus| strips.iter().filter(|s| s.status == status).count();
    let empty: Vec<&Profile> = profiles.iter().filter(|p| p.points.is_empty()).collect();
    let seconds = [profiles_s, strips_s, register_s, fuse_s];
    let report = HandheldReport {
        format: <HandheldReport as formats::Versioned>::FORMAT.into(),
        device: compute.describe(),
        frames: profiles.len(),
        frames_without_line: empty.len(),
        frames_without_line_first: empty
            .iter()
            .take(20)
            .map(|p| capture.manifest.frames[p.frame].file.clone())
            .collect(),
        points: profiles.iter().map(|p| p.points.len()).sum(),
        strips: strips.len(),
        strips_registered: registered.len(),
        strips_not_crossing: count(StripStatus::NotCrossing),
        strips_no_overlap: count(StripStatus::NoOverlap),
        strips_detached: count(StripStatus::Detached),
        attitude_prior: options.strips.solve.rotation_prior_deg.is_some(),
        compass_disturbed_samples: motion.disturbed_samples,
        seconds,
        ms_per_frame: 1000.0 * seconds.iter().sum::<f64>() / profiles.len().max(1) as f64,
        triangles: surface.mesh.triangles.len(),
    };
    Ok(HandheldResult {
        surface,
        profiles,
        strips,
        motion,
        report,
    })
}
