//! x-io Technologies' CSV IMU log (`../shared/data/imu/xio-fusion-sensor-data/`): time (s),
//! gyroscope (deg/s), accelerometer (g), magnetometer (µT), one sample per row after a header.

use std::path::Path;

use super::{check_clock, ImuLog, ImuSample};
use crate::{fsutil, Error, Result};

/// The longest gap between two samples taken as the sensor's own jitter (the log's largest is
/// 30 ms at 100 Hz); more is lost samples.
pub const MAX_GAP_S: f64 = 0.1;

/// Reads the log at `path`; a row that is not ten numbers, a clock that does not increase or
/// a gap over [`MAX_GAP_S`] is refused, naming the row.
pub fn read_log(path: &Path) -> Result<ImuLog> {
    let text = fsutil::read_to_string_limited(path, 256 << 20)?;
    let mut samples = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f64>| v.len() == 10 && v.iter().all(|x| x.is_finite()))
            .ok_or_else(|| Error::invalid(path, format!("line {}", k + 1), "not ten numbers"))?;
        samples.push(ImuSample {
            t_s: v[0],
            gyro_rad_s: [v[1].to_radians(), v[2].to_radians(), v[3].to_radians()],
            acc: [v[4], v[5], v[6]],
            mag_ut: [v[7], v[8], v[9]],
        });
    }
    if samples.len() < 2 {
        return Err(Error::invalid(path, "rows", "fewer than two samples"));
    }
    let log = ImuLog {
        samples,
        gravity: 1.0,
    };
    check_clock(path, &log, MAX_GAP_S)?;
    Ok(log)
}
