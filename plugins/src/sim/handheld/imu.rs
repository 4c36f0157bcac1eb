//! The handheld scanner's inertial and magnetic sensor: gyroscope, accelerometer and
//! magnetometer with white noise, a bias that walks, scale errors, the magnetometer's hard- and
//! soft-iron errors, and a field disturbed near metal (a steel instrument brought close).
//! Samples are written as x-io's CSV (deg/s, g, µT), which `engine::attitude::xio` reads.

use std::path::Path;

use arch3d_engine::attitude::ImuSample;
use arch3d_engine::{fsutil, Result};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::sim::rng::Rng;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

/// The sensor's errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuErrors {
    /// Gyro white noise, rad/s/√Hz.
    pub gyro_noise: f64,
    /// Gyro bias at switch-on, rad/s per axis (drawn within ±).
    pub gyro_bias: f64,
    /// Gyro bias random walk, rad/s/√s.
    pub gyro_walk: f64,
    /// Gyro scale error per axis (drawn within ±).
    pub gyro_scale: f64,
    /// Accelerometer white noise, m/s²/√Hz.
    pub acc_noise: f64,
    /// Accelerometer bias per axis, m/s² (drawn within ±).
    pub acc_bias: f64,
    /// Accelerometer scale error per axis (drawn within ±).
    pub acc_scale: f64,
    /// Magnetometer white noise, µT per sample.
    pub mag_noise_ut: f64,
    /// Hard-iron offset per axis, µT (drawn within ±).
    pub hard_iron_ut: f64,
    /// Soft-iron distortion: the matrix's entries depart from the identity by up to this.
    pub soft_iron: f64,
    /// The disturbance's peak, µT (added along east, Earth frame), and its window as shares
    /// of the recording.
    pub disturbance_ut: f64,
    /// Start and end of the disturbance, shares of the recording.
    pub disturbance_window: (f64, f64),
}

impl Default for ImuErrors {
    /// A consumer MEMS part (BMI270 / LIS3MDL class): gyro 0.007 °/s/√Hz, bias up to 0.3 °/s
    /// walking 0.002 °/s/√s, 0.5 % scale; accelerometer 160 µg/√Hz, 2 mg bias (what is left
    /// after a six-position calibration; raw parts have ten times more), 0.5 % scale;
    /// magnetometer 0.15 µT noise, 8 µT hard iron and 4 % soft iron (a raw part on a body with
    /// a battery and screws: `arch3d calibrate imu` fits them); a 25 µT disturbance over 6 % of
    /// the recording.
    fn default() -> Self {
        Self {
            gyro_noise: 0.007f64.to_radians(),
            gyro_bias: 0.3f64.to_radians(),
            gyro_walk: 0.002f64.to_radians(),
            gyro_scale: 0.005,
            acc_noise: 160e-6 * G,
            acc_bias: 0.002 * G,
            acc_scale: 0.005,
            mag_noise_ut: 0.15,
            hard_iron_ut: 8.0,
            soft_iron: 0.04,
            disturbance_ut: 25.0,
            disturbance_window: (0.55, 0.61),
        }
    }
}

/// One sensor's drawn errors.
#[derive(Debug, Clone)]
pub struct ImuModel {
    errors: ImuErrors,
    gyro_scale: Vector3<f64>,
    acc_scale: Vector3<f64>,
    acc_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    hard_iron: Vector3<f64>,
    soft_iron: Matrix3<f64>,
    rng: Rng,
}

/// Earth's field where the clinic is, ENU: 48 µT at a dip of 64°.
pub fn earth_field_ut() -> Vector3<f64> {
    let (total, dip) = (48.0, 64f64.to_radians());
    Vector3::new(0.0, total * dip.cos(), -total * dip.sin())
}

impl ImuModel {
    /// A sensor with errors drawn from `errors` by `seed`.
    pub fn new(errors: ImuErrors, seed: u64) -> Self {
        let mut rng = Rng::stream(seed, &[0x1A0]);
        let mut within = |x: f64| Vector3::from_fn(|_, _| rng.range(-x, x));
        let gyro_scale = within(errors.gyro_scale);
        let acc_scale = within(errors.acc_scale);
        let acc_bias = within(errors.acc_bias);
        let gyro_bias = within(errors.gyro_bias);
        let hard_iron = within(errors.hard_iron_ut);
        let s = within(errors.soft_iron);
        let o = within(errors.soft_iron / 2.0);
        let soft_iron = Matrix3::new(
            1.0 + s.x,
            o.x,
            o.y,
            o.x,
            1.0 + s.y,
            o.z,
            o.y,
            o.z,
            1.0 + s.z,
        );
        Self {
            errors,
            gyro_scale,
            acc_scale,
            acc_bias,
            gyro_bias,
            hard_iron,
            soft_iron,
            rng: Rng::stream(seed, &[0x1A1]),
        }
    }

    /// The hard-iron offset and soft-iron matrix drawn (what `calibrate imu` should find).
    pub fn magnetometer_errors(&self) -> (Vector3<f64>, Matrix3<f64>) {
        (self.hard_iron, self.soft_iron)
    }

    /// The accelerometer's per-axis scale error and bias (m/s²).
    pub fn accelerometer_errors(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.acc_scale, self.acc_bias)
    }

    /// The gyro bias now, rad/s.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.gyro_bias
    }

    /// One sample at `t_s` (`dt_s` after the last) of a sensor turning at `omega` (rad/s, its
    /// axes) with specific force `specific_force` (m/s², its axes), oriented by `r_earth_sensor`,
    /// in a field disturbed by `disturbance` (share 0..1 of the peak).
    pub fn sample(
        &mut self,
        t_s: f64,
        dt_s: f64,
        omega: &Vector3<f64>,
        specific_force: &Vector3<f64>,
        r_earth_sensor: &UnitQuaternion<f64>,
        disturbance: f64,
    ) -> ImuSample {
        let e = self.errors;
        let rate = 1.0 / dt_s;
        let mut noise = |density: f64| {
            let s = density * (rate / 2.0).sqrt();
            Vector3::new(
                s * self.rng.normal(),
                s * self.rng.normal(),
                s * self.rng.normal(),
            )
        };
        let gyro_noise = noise(e.gyro_noise);
        let acc_noise = noise(e.acc_noise);
        let walk = Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal())
            * e.gyro_walk
            * dt_s.sqrt();
        self.gyro_bias += walk;
        let gyro = omega.component_mul(&(Vector3::repeat(1.0) + self.gyro_scale))
            + self.gyro_bias
            + gyro_noise;
        let acc = specific_force.component_mul(&(Vector3::repeat(1.0) + self.acc_scale))
            + self.acc_bias
            + acc_noise;
        let field_earth = earth_field_ut() + Vector3::x() * (e.disturbance_ut * disturbance);
        let field = r_earth_sensor.inverse_transform_vector(&field_earth);
        let mag = self.soft_iron * field
            + self.hard_iron
            + Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal())
                * e.mag_noise_ut;
        ImuSample {
            t_s,
            gyro_rad_s: gyro.into(),
            acc: (acc / G).into(),
            mag_ut: mag.into(),
        }
    }
}

/// Writes `samples` as x-io's CSV (a header, then time s, gyroscope deg/s, accelerometer g,
/// magnetometer µT), atomically.
pub fn write_xio_csv(path: &Path, samples: &[ImuSample]) -> Result<()> {
    fsutil::write_atomic(path, |w| {
        writeln!(w, "Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT)")?;
        for s in samples {
            let g = s.gyro_rad_s.map(f64::to_degrees);
            writeln!(
                w,
                "{:.6},{:.6},{:.6},{:.6},{:.7},{:.7},{:.7},{:.4},{:.4},{:.4}",
                s.t_s,
                g[0],
                g[1],
                g[2],
                s.acc[0],
                s.acc[1],
                s.acc[2],
                s.mag_ut[0],
                s.mag_ut[1],
                s.mag_ut[2]
            )?;
        }
        Ok(())
    })
}
