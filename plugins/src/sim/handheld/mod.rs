//! The simulated Tele-3D handheld scanner: a camera and a laser-plane projector on one body
//! with an IMU, swept by hand over a generated arch. `simulate_handheld` writes a capture folder
//! the engine reads (`handheld.json`, `arch3d-handheld/1`; 8-bit PNG frames; the IMU log as
//! x-io CSV) and the truth beside it (`truth/handheld_truth.json`, `truth/rig.json`).

pub mod calib;
pub mod imu;
pub mod motion;
pub mod render;

use std::path::Path;

use arch3d_engine::attitude::accelerometer::AccelerometerCalibration;
use arch3d_engine::attitude::magnetometer::MagnetometerCalibration;
use arch3d_engine::camera::PinholeModel;
use arch3d_engine::formats::{self, PoseRowMajor, Versioned};
use arch3d_engine::handheld::{HandheldFrame, HandheldManifest, LaserPlane};
use arch3d_engine::rig::{HandheldMount, Rig, RigDevice};
use arch3d_engine::{Error, Result};
use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use self::imu::{ImuErrors, ImuModel, G};
use self::motion::{HandMotion, HandNoise};
use self::render::LaserOptics;
use super::arch::{self, ArchParams, Jaw};
use super::bvh::Bvh;

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct HandheldConfig {
    /// The jaw.
    pub jaw: Jaw,
    /// Seed of the arch, the hand and the sensors.
    pub seed: u64,
    /// Length of the recording, s (the first 2 s at rest).
    pub seconds: f64,
    /// Camera frames per second.
    pub fps: f64,
    /// IMU samples per second.
    pub imu_hz: f64,
    /// The camera above the crowns, mm.
    pub working_distance_mm: f64,
    /// The hand.
    pub hand: HandNoise,
    /// The IMU's errors.
    pub imu: ImuErrors,
    /// The laser and the exposure.
    pub optics: LaserOptics,
}

impl HandheldConfig {
    /// Defaults: 60 frames/s, a 200 Hz IMU, the camera 20 mm above the crowns.
    pub fn new(jaw: Jaw, seconds: f64, seed: u64) -> Self {
        Self {
            jaw,
            seed,
            seconds,
            fps: 60.0,
            imu_hz: 200.0,
            working_distance_mm: 20.0,
            hand: HandNoise::default(),
            imu: ImuErrors::default(),
            optics: LaserOptics::default(),
        }
    }

    fn validate(&self) -> Result<()> {
        if !(self.seconds >= motion::REST_S + 4.0 && self.seconds <= 600.0) {
            return Err(Error::Usage(format!(
                "--seconds {}: between {} and 600 (the first {} s are at rest)",
                self.seconds,
                motion::REST_S + 4.0,
                motion::REST_S
            )));
        }
        if !(self.fps >= 10.0 && self.fps <= 1000.0) || !(self.imu_hz >= self.fps) {
            return Err(Error::Usage(format!(
                "{} frames/s and {} IMU samples/s: 10..1000 frames/s and at least as many IMU samples",
                self.fps, self.imu_hz
            )));
        }
        Ok(())
    }
}

/// The handheld camera: 640 × 480, f = 800 px (a 16 mm wide field at 20 mm), mild barrel
/// distortion.
pub fn camera_model() -> PinholeModel {
    PinholeModel {
        width: 640,
        height: 480,
        fx: 800.0,
        fy: 800.0,
        cx: 319.5,
        cy: 239.5,
        dist: [-0.04, 0.0, 0.0, 0.0, 0.0],
    }
}

/// Where the IMU sits: its axes turned from the camera's (90° about the optical axis, then a
/// 1.5° mounting error) and its centre 30 mm behind the lens along the handle.
pub fn imu_mount() -> (UnitQuaternion<f64>, Point3<f64>) {
    let r_camera_sensor = UnitQuaternion::from_scaled_axis(Vector3::z() * 90f64.to_radians())
        * UnitQuaternion::from_scaled_axis(Vector3::new(0.6, -0.8, 0.0) * 1.5f64.to_radians());
    (r_camera_sensor, Point3::new(0.0, 30.0, -10.0))
}

/// The arch frame in Earth's (ENU): the patient reclined 35°, facing 40° east of north.
pub fn r_earth_world() -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::z() * 40f64.to_radians())
        * UnitQuaternion::from_scaled_axis(Vector3::x() * (-35f64).to_radians())
}

/// The true rig: the camera, its laser plane (crossing the optical axis at the working
/// distance) and the IMU's rotation.
pub fn true_rig(config: &HandheldConfig) -> Rig {
    let (r_camera_sensor, offset) = imu_mount();
    Rig {
        cameras: vec![RigDevice {
            name: "cam0".into(),
            model: camera_model(),
            t_scanner_device: Isometry3::identity(),
        }],
        projector: None,
        length_unit: "mm".into(),
        handheld: Some(HandheldMount {
            laser_plane: config.optics.plane(config.working_distance_mm),
            r_sensor_camera: Some(r_camera_sensor.inverse()),
            sensor_offset_mm: offset.coords.into(),
            magnetometer: Some(true_magnetometer_correction(config)),
            accelerometer: Some(accelerometer_correction(&ImuModel::new(
                config.imu,
                config.seed,
            ))),
        }),
    }
}

/// The exact inverse of the sensor's drawn hard and soft iron (its soft iron is symmetric):
/// what a perfect `calibrate imu` would find.
pub fn true_magnetometer_correction(config: &HandheldConfig) -> MagnetometerCalibration {
    let (hard, soft) = ImuModel::new(config.imu, config.seed).magnetometer_errors();
    let inverse = soft.try_inverse().unwrap_or_else(Matrix3::identity);
    MagnetometerCalibration {
        hard_iron_ut: hard.into(),
        soft_iron_row_major: std::array::from_fn(|k| inverse[(k / 3, k % 3)]),
    }
}

/// The exact inverse of the accelerometer's drawn scale and bias, for readings in g.
pub fn accelerometer_correction(sensor: &ImuModel) -> AccelerometerCalibration {
    let (scale_error, bias) = sensor.accelerometer_errors();
    let scale = scale_error.map(|e| 1.0 / (1.0 + e));
    AccelerometerCalibration {
        scale: scale.into(),
        bias: (bias.component_mul(&scale) / G).into(),
    }
}

/// `arch3d-handheld-truth/1`: what the simulated capture was made from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandheldTruth {
    /// `arch3d-handheld-truth/1`.
    pub format: String,
    /// The jaw.
    pub jaw: Jaw,
    /// The seed.
    pub seed: u64,
    /// The arch frame in Earth's (ENU), as a rotation.
    #[serde(rename = "R_earth_world")]
    pub r_earth_world: PoseRowMajor,
    /// The laser plane, camera frame.
    pub laser_plane: LaserPlane,
    /// The magnetometer's hard-iron offset, µT.
    pub hard_iron_ut: [f64; 3],
    /// Its soft-iron matrix, row-major.
    pub soft_iron_row_major: [f64; 9],
    /// The gyro's bias at switch-on, rad/s.
    pub gyro_bias_rad_s: [f64; 3],
    /// The disturbed field's window, s.
    pub disturbance_s: [f64; 2],
    /// Each frame's true `T_world_camera` (arch frame).
    #[serde(rename = "T_world_camera")]
    pub t_world_camera: Vec<PoseRowMajor>,
}

impl Versioned for HandheldTruth {
    const FORMAT: &'static str = "arch3d-handheld-truth/1";
}

/// The hand's motion over `arch` that `config` describes.
pub fn hand_motion(arch: &arch::Arch, config: &HandheldConfig) -> HandMotion {
    HandMotion::new(
        arch,
        config.seconds,
        config.working_distance_mm,
        &config.hand,
        config.seed,
    )
}

/// The IMU's recording of a hand's motion.
#[derive(Debug, Clone)]
pub struct ImuRecording {
    /// The samples.
    pub samples: Vec<arch3d_engine::attitude::ImuSample>,
    /// The true sensor-to-Earth rotation at each sample.
    pub r_earth_sensor: Vec<UnitQuaternion<f64>>,
    /// The gyro's bias at switch-on, rad/s.
    pub gyro_bias_start: Vector3<f64>,
    /// The magnetometer's hard-iron offset (µT) and soft-iron matrix.
    pub magnetometer_errors: (Vector3<f64>, Matrix3<f64>),
    /// The disturbed field's window, s.
    pub disturbance_s: [f64; 2],
}

/// The IMU's samples over `motion`, sample by sample (its bias walks in order).
pub fn record_imu(config: &HandheldConfig, motion: &HandMotion) -> ImuRecording {
    let (d0, d1) = config.imu.disturbance_window;
    let sensor = ImuModel::new(config.imu, config.seed);
    record_imu_along(
        &|t| motion.t_world_camera(t),
        (config.seconds, config.imu_hz),
        sensor,
        &r_earth_world(),
        [d0 * config.seconds, d1 * config.seconds],
    )
}

/// The samples of `sensor` (on the scanner's mount, [`imu_mount`]) over `seconds` at `imu_hz`
/// of the camera's motion `t_world_camera`, the world turned into Earth's frame by
/// `r_earth_world`, its field disturbed over `window` (s; it rises and falls over a second at
/// each end).
pub fn record_imu_along(
    t_world_camera: &dyn Fn(f64) -> Isometry3<f64>,
    (seconds, imu_hz): (f64, f64),
    mut sensor: ImuModel,
    r_earth_world: &UnitQuaternion<f64>,
    window: [f64; 2],
) -> ImuRecording {
    let (r_camera_sensor, lever) = imu_mount();
    let dt = 1.0 / imu_hz;
    let count = (seconds * imu_hz).floor() as usize + 1;
    let gyro_bias_start = sensor.gyro_bias();
    let mut samples = Vec::with_capacity(count);
    let mut truth = Vec::with_capacity(count);
    for k in 0..count {
        let t = k as f64 * dt;
        let (omega_camera, acc_world_mm) =
            motion::derivatives_of(t_world_camera, t, dt, 1e-4, &lever);
        let r_world_camera = t_world_camera(t).rotation;
        let r_earth_sensor = r_earth_world * r_world_camera * r_camera_sensor;
        let omega_sensor = r_camera_sensor.inverse() * omega_camera;
        let acc_earth = r_earth_world * (acc_world_mm / 1000.0) + Vector3::z() * G;
        let force_sensor = r_earth_sensor.inverse() * acc_earth;
        let rise = ((t - window[0]).min(window[1] - t)).clamp(0.0, 1.0);
        samples.push(sensor.sample(t, dt, &omega_sensor, &force_sensor, &r_earth_sensor, rise));
        truth.push(r_earth_sensor);
    }
    ImuRecording {
        samples,
        r_earth_sensor: truth,
        gyro_bias_start,
        magnetometer_errors: sensor.magnetometer_errors(),
        disturbance_s: window,
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct HandheldOutput {
    /// Frames.
    pub frames: usize,
    /// IMU samples.
    pub imu_samples: usize,
    /// Frames in which the camera saw some of the line.
    pub frames_with_line: usize,
    /// Length of the sweep's path along the arch, mm.
    pub path_mm: f64,
}

/// Simulates `config` into `out` (created; `frames/`, `imu.csv`, `handheld.json`, `truth/`),
/// on `threads` threads, calling `progress(done, total)` as frames are written.
pub fn simulate_handheld(
    config: &HandheldConfig,
    out: &Path,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<HandheldOutput> {
    config.validate()?;
    let arch = arch::generate(&ArchParams::new(config.jaw, config.seed));
    let bvh = Bvh::new(&arch.mesh);
    let motion = hand_motion(&arch, config);
    let rig = true_rig(config);
    let plane = config.optics.plane(config.working_distance_mm);
    let model = camera_model();
    for dir in [out.to_path_buf(), out.join("frames"), out.join("truth")] {
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    }

    let recording = record_imu(config, &motion);
    let samples = &recording.samples;
    let dt = 1.0 / config.imu_hz;
    imu::write_xio_csv(&out.join("imu.csv"), samples)?;

    // The frames, in parallel.
    let frame_times: Vec<f64> = (0..)
        .map(|j| 0.5 * dt + j as f64 / config.fps)
        .take_while(|t| *t <= config.seconds - dt)
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = frame_times.len();
    let indexed: Vec<(usize, f64)> = frame_times.iter().copied().enumerate().collect();
    let results = arch3d_engine::kernels::par::map(&indexed, threads, |&(j, t)| -> Result<bool> {
        let pose = motion.t_world_camera(t);
        let (pixels, truth) = render::render_frame(
            &arch,
            &bvh,
            &model,
            &plane,
            &config.optics,
            &pose,
            config.seed,
            j as u64,
        );
        let file = out.join(format!("frames/frame_{j:05}.png"));
        arch3d_engine::image::write_png_u8(&file, model.width, model.height, &pixels)?;
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        if n % 50 == 0 || n == total {
            progress(n, total);
        }
        Ok(truth.iter().any(|v| v.is_finite()))
    });
    let mut frames_with_line = 0;
    for r in results {
        frames_with_line += usize::from(r?);
    }

    let manifest = HandheldManifest {
        format: HandheldManifest::FORMAT.into(),
        imu_log: "imu.csv".into(),
        frames: frame_times
            .iter()
            .enumerate()
            .map(|(j, &t)| HandheldFrame {
                file: format!("frames/frame_{j:05}.png"),
                t_s: t,
            })
            .collect(),
        line_axis: "columns".into(),
    };
    let (hard, soft): (Vector3<f64>, Matrix3<f64>) = recording.magnetometer_errors;
    let r_ew = r_earth_world();
    let truth = HandheldTruth {
        format: HandheldTruth::FORMAT.into(),
        jaw: config.jaw,
        seed: config.seed,
        r_earth_world: PoseRowMajor::of(&Isometry3::from_parts(Default::default(), r_ew)),
        laser_plane: plane,
        hard_iron_ut: hard.into(),
        soft_iron_row_major: std::array::from_fn(|k| soft[(k / 3, k % 3)]),
        gyro_bias_rad_s: recording.gyro_bias_start.into(),
        disturbance_s: recording.disturbance_s,
        t_world_camera: frame_times
            .iter()
            .map(|&t| PoseRowMajor::of(&motion.t_world_camera(t)))
            .collect(),
    };
    formats::write(&out.join("truth/handheld_truth.json"), &truth)?;
    rig.save(&out.join("truth/rig.json"))?;
    formats::write(
        &out.join(arch3d_engine::handheld::capture::MANIFEST),
        &manifest,
    )?;
    Ok(HandheldOutput {
        frames: total,
        imu_samples: samples.len(),
        frames_with_line,
        path_mm: motion.path_length_mm(),
    })
}

/// How a reconstruction of a simulated capture compares with the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct HandheldEvaluation {
    /// Trueness of the mesh's vertices after a best fit to the arch, mm RMS.
    pub trueness_rms_mm: f64,
    /// Its 95th percentile, mm.
    pub trueness_p95_mm: f64,
    /// The share of the simulated arch's whole surface (the unseen sides included) with a
    /// vertex of the mesh within 0.1 mm after the best fit: what the trueness is of (a stretch
    /// placed far off falls outside the fusion volume and is in neither).
    pub arch_covered: f64,
    /// Strips registered whose middle camera lies within 0.1 mm and 0.3° of the truth (after
    /// the best fit), of all strips registered.
    pub strips_true: usize,
    /// Strips registered.
    pub strips_registered: usize,
    /// Attitude error at the frames (the IMU's orientation through `R_T_C` against the true
    /// camera, heading included, after one constant rotation that relates Earth to the arch
    /// frame is removed), degrees RMS.
    pub attitude_rms_deg: f64,
}

/// Compares `result` with the truth of the capture in `dir` (written by
/// [`simulate_handheld`]).
pub fn evaluate(
    dir: &Path,
    result: &arch3d_engine::handheld::HandheldResult,
    r_sensor_camera: &UnitQuaternion<f64>,
) -> Result<HandheldEvaluation> {
    use arch3d_engine::handheld::register::StripStatus;
    use arch3d_engine::report::{trueness, TruenessOptions};
    let truth: HandheldTruth = formats::read(&dir.join("truth/handheld_truth.json"))?;
    let arch = arch::generate(&ArchParams::new(truth.jaw, truth.seed));
    let pose = |k: usize| -> Result<Isometry3<f64>> {
        truth.t_world_camera[k]
            .to_isometry()
            .map_err(|e| Error::invalid(dir.join("truth/handheld_truth.json"), "T_world_camera", e))
    };
    let registered: Vec<_> = result
        .strips
        .iter()
        .filter(|s| matches!(s.status, StripStatus::Registered | StripStatus::Anchor))
        .collect();
    let anchor = registered
        .iter()
        .find(|s| s.status == StripStatus::Anchor)
        .ok_or_else(|| Error::Usage("no anchor strip: nothing was registered".into()))?;
    // The start of the best fit: the anchor's middle camera, estimated and true.
    let mid = anchor.profiles.len() / 2;
    let (r, c) = anchor.camera_pose(mid, &result.motion, &result.profiles);
    let estimated = Isometry3::from_parts(c.into(), r);
    let start = pose(result.profiles[anchor.profiles[mid]].frame)? * estimated.inverse();
    let points: Vec<Point3<f64>> = result
        .surface
        .mesh
        .vertices
        .iter()
        .map(|v| start * v)
        .collect();
    let fit = trueness(
        &points,
        &arch.mesh,
        &TruenessOptions {
            best_fit: true,
            ..TruenessOptions::default()
        },
    );
    let to_world = fit.alignment * start;
    let mut strips_true = 0;
    for s in &registered {
        let mid = s.profiles.len() / 2;
        let (r, c) = s.camera_pose(mid, &result.motion, &result.profiles);
        let est = to_world * Isometry3::from_parts(c.into(), r);
        let t = pose(result.profiles[s.profiles[mid]].frame)?;
        let d = est.inverse() * t;
        if d.translation.vector.norm() < 0.1 && d.rotation.angle() < 0.3f64.to_radians() {
            strips_true += 1;
        }
    }
    // Attitude: camera rotations by the IMU against the truth, through the true Earth-to-arch
    // rotation (the filter's Earth is ENU with magnetic north, as the simulator's).
    let r_world_earth = truth
        .r_earth_world
        .to_isometry()
        .map_err(|e| Error::invalid(dir.join("truth/handheld_truth.json"), "R_earth_world", e))?
        .rotation
        .inverse();
    let mut sq = 0.0;
    for p in &result.profiles {
        let est = r_world_earth * result.motion.orientation(p.t_s) * r_sensor_camera;
        let e = (est.inverse() * pose(p.frame)?.rotation).angle();
        sq += e * e;
    }
    Ok(HandheldEvaluation {
        trueness_rms_mm: fit.rms_mm,
        trueness_p95_mm: fit.abs_percentiles_mm[2],
        arch_covered: fit.coverage,
        strips_true,
        strips_registered: registered.len(),
        attitude_rms_deg: (sq / result.profiles.len().max(1) as f64)
            .sqrt()
            .to_degrees(),
    })
}
