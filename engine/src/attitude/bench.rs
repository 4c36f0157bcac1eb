//! Samples per second through the attitude filter on a log, with and without the compass, and
//! the orientation error where the log has a reference (`arch3d bench attitude`;
//! `scripts/bench_attitude.sh` runs it beside `imufusion` on the same log).

use std::time::Instant;

use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};

use super::{broad::BroadTrial, errors, AttitudeFilter, FilterParams, ImuLog};

/// The figures of one benchmark (`arch3d-bench-attitude/1`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchAttitude {
    /// `arch3d-bench-attitude/1`.
    pub format: String,
    /// Samples in the log.
    pub samples: usize,
    /// Runs over the whole log; the fastest is reported.
    pub repeats: usize,
    /// Samples per second, one thread, gyro + accelerometer + magnetometer.
    pub samples_per_s_compass: f64,
    /// Samples per second, one thread, gyro + accelerometer.
    pub samples_per_s_gyro_acc: f64,
    /// Total, heading and inclination RMS over the reference's motion phases, degrees (with
    /// the compass), where the log has a reference.
    pub errors_deg: Option<[f64; 3]>,
}

impl crate::formats::Versioned for BenchAttitude {
    const FORMAT: &'static str = "arch3d-bench-attitude/1";
}

/// Runs the filter (default parameters) over `log` `repeats` times each way; `reference`, a
/// BROAD trial of the same log, adds the errors.
pub fn bench_filter(log: &ImuLog, reference: Option<&BroadTrial>, repeats: usize) -> BenchAttitude {
    let repeats = repeats.max(1);
    let run = |compass: bool| {
        let mut fastest_s = f64::INFINITY;
        let mut estimates = Vec::new();
        for _ in 0..repeats {
            let started = Instant::now();
            let mut filter = AttitudeFilter::new(FilterParams::default(), log.gravity, compass);
            estimates = log
                .samples
                .iter()
                .map(|s| filter.update(s).orientation)
                .collect::<Vec<UnitQuaternion<f64>>>();
            fastest_s = fastest_s.min(started.elapsed().as_secs_f64());
        }
        (log.samples.len() as f64 / fastest_s, estimates)
    };
    let (samples_per_s_compass, estimates) = run(true);
    let (samples_per_s_gyro_acc, _) = run(false);
    BenchAttitude {
        format: <BenchAttitude as crate::formats::Versioned>::FORMAT.into(),
        samples: log.samples.len(),
        repeats,
        samples_per_s_compass,
        samples_per_s_gyro_acc,
        errors_deg: reference.map(|trial| {
            let e = errors(&estimates, &trial.reference, &trial.moving);
            [e.total_deg, e.heading_deg, e.inclination_deg]
        }),
    }
}
