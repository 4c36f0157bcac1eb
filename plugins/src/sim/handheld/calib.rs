//! The handheld scanner's calibration session, simulated: the scanner rests, is tumbled through
//! every direction for the magnetometer's fit (as a technician waves a compass in figures of
//! eight), pausing a second at each turn for the accelerometer's, then held still over a chessboard on the table at several tilts, rolls and heights;
//! at each station the camera takes the board under room light and the laser line on it with
//! the room light dimmed. The IMU records throughout. Written as an `arch3d-handheld-calib/1`
//! folder with the truth beside it. The same seed is the same scanner as `sim handheld`'s:
//! the same IMU errors drawn, the same laser plane and mount.

use std::path::Path;

use arch3d_engine::attitude::accelerometer::AccelerometerCalibration;
use arch3d_engine::camera::PinholeModel;
use arch3d_engine::formats::{self, PoseRowMajor, Versioned};
use arch3d_engine::handheld::calib_capture::{
    CalibBoard, CalibStation, HandheldCalibManifest, CALIB_MANIFEST, STILL_HALF_S,
};
use arch3d_engine::handheld::LaserPlane;
use arch3d_engine::rig::{Rig, RigDevice};
use arch3d_engine::{Error, Result};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::imu::{self, ImuErrors, ImuModel};
use super::render::{expose, LaserOptics};
use super::{accelerometer_correction, camera_model, imu_mount, record_imu_along, ImuRecording};
use crate::sim::rng::Rng;

/// Reflectance of the board's white and black print and of the table around it.
const WHITE: f64 = 0.8;
const BLACK: f64 = 0.04;
const TABLE: f64 = 0.3;
/// Room light on the board (share of full well on white) and with the laser on.
const ROOM: f64 = 0.7;
const DIMMED: f64 = 0.02;
/// The rest at the start, the tumble's keyframes, the turn between them and the hold at each
/// (the accelerometer's rests), s.
const REST_S: f64 = 2.0;
const TUMBLE_KEYS: usize = 24;
const TUMBLE_STEP_S: f64 = 0.8;
const TUMBLE_HOLD_S: f64 = 1.0;
/// A move between stations and the hold at each, s; the frames are taken this long into it.
const MOVE_S: f64 = 1.5;
const HOLD_S: f64 = 2.0;
const FRAMES_AT_S: f64 = 1.5;
// The station's still window (what `calibrate imu` averages over) lies within the hold.
const _: () = assert!(FRAMES_AT_S + STILL_HALF_S <= HOLD_S && FRAMES_AT_S >= STILL_HALF_S);

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibConfig {
    /// Seed of the scanner (as `sim handheld`'s) and of the stations.
    pub seed: u64,
    /// Stations over the board.
    pub stations: usize,
    /// Inner corners of the board.
    pub board: (u32, u32),
    /// Square side, mm.
    pub square_mm: f64,
    /// The camera above the board at the middle station, mm (the scanner's working distance).
    pub working_distance_mm: f64,
    /// IMU samples per second.
    pub imu_hz: f64,
    /// The IMU's errors (no disturbance: the session is held away from metal).
    pub imu: ImuErrors,
    /// The laser and the exposure.
    pub optics: LaserOptics,
    /// Sensor noise and speckle on (off: the images as the optics alone make them).
    pub noise: bool,
}

impl CalibConfig {
    /// Ten stations over an 8 × 6 board of 1 mm squares (40 px each at 20 mm), 200 Hz, the
    /// default IMU and optics, with noise.
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            stations: 10,
            board: (8, 6),
            square_mm: 1.0,
            working_distance_mm: 20.0,
            imu_hz: 200.0,
            imu: ImuErrors {
                disturbance_ut: 0.0,
                ..ImuErrors::default()
            },
            optics: LaserOptics::default(),
            noise: true,
        }
    }

    fn validate(&self) -> Result<()> {
        if !(3..=40).contains(&self.stations) {
            return Err(Error::Usage(format!(
                "{} stations: between 3 and 40",
                self.stations
            )));
        }
        if self.board.0 < 3 || self.board.1 < 3 || !(self.square_mm > 0.2 && self.square_mm < 5.0) {
            return Err(Error::Usage(format!(
                "a {}x{} board of {} mm squares: at least 3x3 corners, 0.2..5 mm squares",
                self.board.0, self.board.1, self.square_mm
            )));
        }
        Ok(())
    }

    /// Length of the session, s.
    pub fn seconds(&self) -> f64 {
        REST_S
            + TUMBLE_KEYS as f64 * (TUMBLE_STEP_S + TUMBLE_HOLD_S)
            + self.stations as f64 * (MOVE_S + HOLD_S)
    }
}

/// `arch3d-handheld-calib-truth/1`: what the simulated session was made from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandheldCalibTruth {
    /// `arch3d-handheld-calib-truth/1`.
    pub format: String,
    /// The seed.
    pub seed: u64,
    /// The laser plane, camera frame.
    pub laser_plane: LaserPlane,
    /// `R_T_C`'s rotation, camera axes into the sensor's.
    #[serde(rename = "R_sensor_camera")]
    pub r_sensor_camera: PoseRowMajor,
    /// The board's frame (world) in Earth's (ENU).
    #[serde(rename = "R_earth_world")]
    pub r_earth_world: PoseRowMajor,
    /// The magnetometer's hard-iron offset, µT.
    pub hard_iron_ut: [f64; 3],
    /// Its soft-iron matrix, row-major.
    pub soft_iron_row_major: [f64; 9],
    /// The accelerometer's exact correction (for readings in g).
    pub accelerometer: AccelerometerCalibration,
    /// Each station's `T_world_camera` (board frame).
    #[serde(rename = "T_world_camera")]
    pub t_world_camera: Vec<PoseRowMajor>,
}

impl Versioned for HandheldCalibTruth {
    const FORMAT: &'static str = "arch3d-handheld-calib-truth/1";
}

/// The board on the table: its frame's z points down into the table (the camera looks along
/// +z from above), turned 25° about the vertical from Earth's east.
pub fn r_earth_board() -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::z() * 25f64.to_radians())
        * UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI)
}

/// The session's motion: keyframes of `T_world_camera` joined by eased moves.
#[derive(Debug, Clone)]
pub struct CalibMotion {
    keys: Vec<(f64, Isometry3<f64>)>,
    /// Station times (frames taken) and poses.
    pub stations: Vec<(f64, Isometry3<f64>)>,
}

impl CalibMotion {
    /// The motion for `config`.
    pub fn new(config: &CalibConfig) -> Self {
        let (r_camera_sensor, lever) = imu_mount();
        let s = config.square_mm;
        let centre = Point3::new(
            f64::from(config.board.0 - 1) * s / 2.0,
            f64::from(config.board.1 - 1) * s / 2.0,
            0.0,
        );
        let mut rng = Rng::stream(config.seed, &[0xCA1B]);
        // The tumble: the sensor's centre still 60 mm above the board, its z axis turned to
        // directions spread over the sphere (a Fibonacci lattice), each rolled on by 1.1 rad
        // (not the lattice's golden angle, which would undo its spread in the sensor's axes).
        let pivot = centre - Vector3::z() * 60.0;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let tumble_pose = |k: usize| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / TUMBLE_KEYS as f64;
            let r = (1.0 - z * z).sqrt();
            let dir = Vector3::new(
                r * (golden * k as f64).cos(),
                r * (golden * k as f64).sin(),
                z,
            );
            let r_world_sensor =
                UnitQuaternion::rotation_between(&Vector3::z(), &dir).unwrap_or_else(|| {
                    UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI)
                }) * UnitQuaternion::from_scaled_axis(Vector3::z() * (1.1 * k as f64));
            let rotation = r_world_sensor * r_camera_sensor.inverse();
            let position = pivot - rotation * lever.coords;
            Isometry3::from_parts(Translation3::from(position.coords), rotation)
        };
        let mut keys = vec![(0.0, tumble_pose(0))];
        let mut t = REST_S;
        for k in 0..TUMBLE_KEYS {
            keys.push((t, tumble_pose(k)));
            t += TUMBLE_HOLD_S;
            keys.push((t, tumble_pose(k)));
            t += TUMBLE_STEP_S;
        }
        let mut stations = Vec::with_capacity(config.stations);
        for k in 0..config.stations {
            let turn = 2.0 * std::f64::consts::PI * k as f64 / config.stations as f64
                + rng.range(-0.3, 0.3);
            let tilt = rng.range(12.0, 28.0).to_radians();
            let roll = rng.range(-30.0, 30.0).to_radians();
            let distance = config.working_distance_mm + rng.range(-2.5, 2.5);
            let rotation =
                UnitQuaternion::from_scaled_axis(Vector3::new(turn.cos(), turn.sin(), 0.0) * tilt)
                    * UnitQuaternion::from_scaled_axis(Vector3::z() * roll);
            let position = centre - rotation * Vector3::z() * distance;
            let pose = Isometry3::from_parts(Translation3::from(position.coords), rotation);
            t += MOVE_S;
            keys.push((t, pose));
            stations.push((t + FRAMES_AT_S, pose));
            t += HOLD_S;
            keys.push((t, pose));
        }
        Self { keys, stations }
    }

    /// `T_world_camera` at `t`: between keyframes the rotation turns along the shortest arc
    /// and the position moves straight, both eased (smoothstep) so the hand stops at each.
    pub fn t_world_camera(&self, t: f64) -> Isometry3<f64> {
        let next = self.keys.partition_point(|(tk, _)| *tk <= t);
        if next == 0 {
            return self.keys[0].1;
        }
        if next == self.keys.len() {
            return self.keys[next - 1].1;
        }
        let ((t0, a), (t1, b)) = (self.keys[next - 1], self.keys[next]);
        let f = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        let e = f * f * (3.0 - 2.0 * f);
        let rotation = a.rotation.slerp(&b.rotation, e);
        let position = a.translation.vector.lerp(&b.translation.vector, e);
        Isometry3::from_parts(Translation3::from(position), rotation)
    }
}

/// How a board image is lit.
#[derive(Debug, Clone, Copy)]
enum Lighting<'a> {
    Room,
    Laser(&'a LaserPlane),
}

/// The board's reflectance at `(x, y)` (board frame, mm): the squares, a one-square white
/// margin, the table beyond.
fn albedo(config: &CalibConfig, x: f64, y: f64) -> f64 {
    let s = config.square_mm;
    let (w, h) = (f64::from(config.board.0) * s, f64::from(config.board.1) * s);
    if x > -s && x < w && y > -s && y < h {
        let parity = ((x / s).floor() as i64 + (y / s).floor() as i64).rem_euclid(2);
        if parity == 0 {
            BLACK
        } else {
            WHITE
        }
    } else if x > -2.0 * s && x < w + s && y > -2.0 * s && y < h + s {
        WHITE
    } else {
        TABLE
    }
}

/// Speckle's multiplicative grain at board point `(x, y)`: value noise on a lattice of
/// `grain_mm`, mean 1, σ `contrast`.
fn speckle(seed: u64, station: u64, x: f64, y: f64, grain_mm: f64, contrast: f64) -> f64 {
    let (gx, gy) = (x / grain_mm, y / grain_mm);
    let (ix, iy) = (gx.floor(), gy.floor());
    let (fx, fy) = (gx - ix, gy - iy);
    let node = |dx: i64, dy: i64| {
        let key = [station, (ix as i64 + dx) as u64, (iy as i64 + dy) as u64];
        Rng::stream(seed ^ 0x5BEC, &key).normal()
    };
    let v = node(0, 0) * (1.0 - fx) * (1.0 - fy)
        + node(1, 0) * fx * (1.0 - fy)
        + node(0, 1) * (1.0 - fx) * fy
        + node(1, 1) * fx * fy;
    // Bilinear mixing of unit normals shrinks σ by at most 2: scale back on average.
    (1.0 + contrast * 1.5 * v).max(0.0)
}

/// Renders one station's image (3 × 3 samples a pixel).
fn render_station(
    config: &CalibConfig,
    model: &PinholeModel,
    t_world_camera: &Isometry3<f64>,
    lighting: Lighting,
    station: u64,
    threads: usize,
) -> Vec<u8> {
    let (w, h) = (model.width as usize, model.height as usize);
    let optics = &config.optics;
    let centre = t_world_camera * Point3::origin();
    let apex = t_world_camera * Point3::from(optics.apex_mm);
    let rows: Vec<usize> = (0..h).collect();
    let light_rows = arch3d_engine::kernels::par::map(&rows, threads, |&row| {
        let mut out = vec![0f32; w];
        for (col, o) in out.iter_mut().enumerate() {
            let mut sum = 0.0;
            for sy in 0..3 {
                for sx in 0..3 {
                    let pixel = nalgebra::Point2::new(
                        col as f64 + (sx as f64 - 1.0) / 3.0,
                        row as f64 + (sy as f64 - 1.0) / 3.0,
                    );
                    let n = model.undistort_pixel(pixel);
                    let ray = t_world_camera.rotation * Vector3::new(n.x, n.y, 1.0);
                    if ray.z <= 1e-9 {
                        continue;
                    }
                    let x = centre + ray * (-centre.z / ray.z);
                    let a = albedo(config, x.x, x.y);
                    sum += match lighting {
                        Lighting::Room => ROOM * a,
                        Lighting::Laser(plane) => {
                            let xc = t_world_camera.inverse() * x;
                            let d = plane.distance(&xc) / optics.sheet_sigma_mm;
                            let mut l = DIMMED * a;
                            if d.abs() < 5.0 {
                                let incidence = (x - apex).normalize().z.abs();
                                let grain = if config.noise {
                                    let grain_mm = optics.speckle_px * xc.z / model.fx;
                                    speckle(
                                        config.seed,
                                        station,
                                        x.x,
                                        x.y,
                                        grain_mm,
                                        optics.speckle_contrast,
                                    )
                                } else {
                                    1.0
                                };
                                l += optics.peak * a * incidence * grain * (-0.5 * d * d).exp();
                            }
                            l
                        }
                    };
                }
            }
            *o = (sum / 9.0) as f32;
        }
        out
    });
    let light: Vec<f32> = light_rows.into_iter().flatten().collect();
    if config.noise {
        let mut rng = Rng::stream(
            config.seed,
            &[0xCA1C, station, matches!(lighting, Lighting::Room) as u64],
        );
        expose(&light, optics, &mut rng)
    } else {
        light
            .iter()
            .map(|l| (f64::from(*l) * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect()
    }
}

/// The IMU's samples over the session `motion` of `config` (no disturbance).
pub fn record_calib_imu(config: &CalibConfig, motion: &CalibMotion) -> ImuRecording {
    let seconds = config.seconds();
    record_imu_along(
        &|t| motion.t_world_camera(t),
        (seconds, config.imu_hz),
        ImuModel::new(config.imu, config.seed),
        &r_earth_board(),
        [seconds + 1.0, seconds + 1.0],
    )
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibOutput {
    /// Stations.
    pub stations: usize,
    /// IMU samples.
    pub imu_samples: usize,
    /// Length of the session, s.
    pub seconds: f64,
}

/// Simulates the session into `out` (created): `handheld_calib.json`, `station_NN/board.png`
/// and `line.png`, `imu.csv`, `rig.json` (the camera, as `calibrate camera` found it: its true
/// model) and `truth/handheld_calib_truth.json`.
pub fn simulate_handheld_calib(
    config: &CalibConfig,
    out: &Path,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<CalibOutput> {
    config.validate()?;
    let model = camera_model();
    let motion = CalibMotion::new(config);
    let plane = config.optics.plane(config.working_distance_mm);
    for dir in [out.to_path_buf(), out.join("truth")] {
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    }
    let seconds = config.seconds();
    let recording = record_calib_imu(config, &motion);
    imu::write_xio_csv(&out.join("imu.csv"), &recording.samples)?;
    let mut stations = Vec::with_capacity(motion.stations.len());
    for (k, (t, pose)) in motion.stations.iter().enumerate() {
        let dir = out.join(format!("station_{k:02}"));
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        for (name, lighting) in [
            ("board.png", Lighting::Room),
            ("line.png", Lighting::Laser(&plane)),
        ] {
            let pixels = render_station(config, &model, pose, lighting, k as u64, threads);
            arch3d_engine::image::write_png_u8(
                &dir.join(name),
                model.width,
                model.height,
                &pixels,
            )?;
        }
        stations.push(CalibStation {
            board_image: format!("station_{k:02}/board.png"),
            line_image: format!("station_{k:02}/line.png"),
            t_s: *t,
        });
        progress(k + 1, motion.stations.len());
    }
    let (r_camera_sensor, _) = imu_mount();
    let (hard, soft) = recording.magnetometer_errors;
    let rotation =
        |r: UnitQuaternion<f64>| PoseRowMajor::of(&Isometry3::from_parts(Default::default(), r));
    let truth = HandheldCalibTruth {
        format: HandheldCalibTruth::FORMAT.into(),
        seed: config.seed,
        laser_plane: plane,
        r_sensor_camera: rotation(r_camera_sensor.inverse()),
        r_earth_world: rotation(r_earth_board()),
        hard_iron_ut: hard.into(),
        soft_iron_row_major: std::array::from_fn(|k| soft[(k / 3, k % 3)]),
        accelerometer: accelerometer_correction(&ImuModel::new(config.imu, config.seed)),
        t_world_camera: motion
            .stations
            .iter()
            .map(|(_, p)| PoseRowMajor::of(p))
            .collect(),
    };
    formats::write(&out.join("truth/handheld_calib_truth.json"), &truth)?;
    let rig = Rig {
        cameras: vec![RigDevice {
            name: "cam0".into(),
            model,
            t_scanner_device: Isometry3::identity(),
        }],
        projector: None,
        length_unit: "mm".into(),
        handheld: None,
    };
    rig.save(&out.join("rig.json"))?;
    formats::write(
        &out.join(CALIB_MANIFEST),
        &HandheldCalibManifest {
            format: HandheldCalibManifest::FORMAT.into(),
            board: CalibBoard {
                cols: config.board.0,
                rows: config.board.1,
                square_mm: config.square_mm,
            },
            imu_log: "imu.csv".into(),
            stations,
        },
    )?;
    Ok(CalibOutput {
        stations: motion.stations.len(),
        imu_samples: recording.samples.len(),
        seconds,
    })
}
