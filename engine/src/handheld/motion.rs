//! The scanner's motion as the IMU tells it: the attitude filter's orientation at any time
//! (smoothed forward and backward, `AttitudeFilter::smooth`, since a scan is reconstructed
//! after it is recorded; slerped between samples), and the accelerometer's specific force
//! turned into Earth's axes, gravity removed, integrated twice (dead reckoning). Dead
//! reckoning drifts by metres a minute; the trajectory solve (`handheld::trajectory`) corrects
//! it from the surface.

use nalgebra::{UnitQuaternion, Vector3};

use crate::attitude::{AttitudeFilter, FilterParams, ImuLog};

/// Standard gravity, mm/s².
const G_MM_S2: f64 = 9806.65;

/// Standard gravity in Earth's axes (up), mm/s².
pub(crate) const GRAVITY_UP: Vector3<f64> = Vector3::new(0.0, 0.0, G_MM_S2);

/// The IMU's motion over a log.
#[derive(Debug, Clone)]
pub struct ImuMotion {
    t_s: Vec<f64>,
    /// Sensor to Earth at each sample.
    orientation: Vec<UnitQuaternion<f64>>,
    /// Dead-reckoned velocity (mm/s) and position (mm) from rest at the first sample.
    velocity: Vec<Vector3<f64>>,
    position: Vec<Vector3<f64>>,
    /// Samples where the compass was left out (the field disturbed).
    pub disturbed_samples: usize,
    /// The rest the recording starts with, if it does.
    pub rest: Option<Rest>,
}

/// The rest a recording starts with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rest {
    /// Its last still sample, s: the scanner's velocity is zero there.
    pub end_s: f64,
}

/// The shortest still stretch taken for a rest, s.
pub const REST_MIN_S: f64 = 0.5;

impl ImuMotion {
    /// Runs the attitude filter with `params` (the compass used when `use_compass`) over `log`
    /// forward and backward and integrates its accelerometer.
    pub fn new(log: &ImuLog, params: FilterParams, use_compass: bool) -> Self {
        let states = AttitudeFilter::smooth(params, log, use_compass);
        let n = log.samples.len();
        let mut t_s = Vec::with_capacity(n);
        let mut orientation = Vec::with_capacity(n);
        let mut velocity = Vec::with_capacity(n);
        let mut position = Vec::with_capacity(n);
        let (mut v, mut p) = (Vector3::zeros(), Vector3::zeros());
        let mut last_acc: Option<(f64, Vector3<f64>)> = None;
        for (s, state) in log.samples.iter().zip(&states) {
            let force = Vector3::from(s.acc) * (G_MM_S2 / log.gravity);
            let acc = state.orientation * force - GRAVITY_UP;
            if let Some((t0, a0)) = last_acc {
                let dt = s.t_s - t0;
                let v_next = v + (a0 + acc) * (dt / 2.0);
                p += (v + v_next) * (dt / 2.0);
                v = v_next;
            }
            last_acc = Some((s.t_s, acc));
            t_s.push(s.t_s);
            orientation.push(state.orientation);
            velocity.push(v);
            position.push(p);
        }
        let rest = leading_rest(log, &params);
        Self {
            t_s,
            orientation,
            velocity,
            position,
            disturbed_samples: states.iter().filter(|s| s.field_disturbed).count(),
            rest,
        }
    }

    /// The sample before `t` and the share of the way to the next.
    fn locate(&self, t: f64) -> (usize, f64) {
        let n = self.t_s.len();
        let k = self.t_s.partition_point(|&x| x <= t).clamp(1, n.max(2) - 1) - 1;
        let span = self.t_s[k + 1] - self.t_s[k];
        (k, ((t - self.t_s[k]) / span).clamp(0.0, 1.0))
    }

    /// Sensor to Earth at `t`.
    pub fn orientation(&self, t: f64) -> UnitQuaternion<f64> {
        let (k, f) = self.locate(t);
        self.orientation[k].slerp(&self.orientation[k + 1], f)
    }

    fn at(&self, series: &[Vector3<f64>], t: f64) -> Vector3<f64> {
        let (k, f) = self.locate(t);
        series[k] + (series[k + 1] - series[k]) * f
    }

    /// Dead-reckoned velocity at `t` (from rest at the first sample), mm/s.
    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        self.at(&self.velocity, t)
    }

    /// Dead-reckoned position change from `t_ref` to `t`, mm (Earth axes).
    pub fn position_change(&self, t: f64, t_ref: f64) -> Vector3<f64> {
        self.at(&self.position, t) - self.at(&self.position, t_ref)
    }

    /// Dead-reckoned velocity change from `t_ref` to `t`, mm/s.
    pub fn velocity_change(&self, t: f64, t_ref: f64) -> Vector3<f64> {
        self.at(&self.velocity, t) - self.at(&self.velocity, t_ref)
    }

    /// Displacement from `t_ref` to `t` (mm, Earth axes) of a sensor at rest at `t_ref`: the
    /// dead reckoning with `t_ref`'s velocity taken out.
    pub fn displacement(&self, t: f64, t_ref: f64) -> Vector3<f64> {
        self.at(&self.position, t)
            - self.at(&self.position, t_ref)
            - self.at(&self.velocity, t_ref) * (t - t_ref)
    }
}

/// The still stretch `log` starts with (the filter's rest test: rate and force), when it lasts
/// at least [`REST_MIN_S`].
fn leading_rest(log: &ImuLog, params: &FilterParams) -> Option<Rest> {
    let still = log
        .samples
        .iter()
        .take_while(|s| params.is_still(s, log.gravity))
        .count();
    let first = log.samples.first()?;
    let end_s = log.samples.get(still.checked_sub(1)?)?.t_s;
    (end_s - first.t_s >= REST_MIN_S).then_some(Rest { end_s })
}
