"""imufusion (x-io's Fusion, PyPI 1.3.3) beside arch3d's attitude filter on the same log.

`python bench_attitude.py LOG OURS_JSON`: runs imufusion's AHRS with its gyro-offset
correction (`Bias`, the analogue of arch3d's rest-bias estimate) over LOG (a BROAD .mat trial or
x-io's CSV), one sample per call as its own examples do, the fastest of three runs; reads
arch3d's arch3d-bench-attitude/1 figures from OURS_JSON; prints both rates and, for BROAD, both
errors over the motion phases with BROAD's metric (see ../shared/data/imu/broad-laidig/SOURCE.md).
Settings as in that SOURCE.md: ENU, gain 0.5, gyroscope range 2000 deg/s, rejection 10 deg with
a 5 s timeout.
"""
import json
import sys
import time

import imufusion
import numpy as np

REPEATS = 3


def read_log(path):
    """(t s, gyro deg/s, acc g, mag uT, reference wxyz or None, moving or None)."""
    if path.endswith(".mat"):
        import scipy.io

        m = scipy.io.loadmat(path)
        rate = float(m["sampling_rate"].squeeze())
        gyr = np.degrees(m["imu_gyr"])
        n = len(gyr)
        return (np.arange(n) / rate, gyr, m["imu_acc"] / 9.81, m["imu_mag"],
                m["opt_quat"], m["movement"].squeeze().astype(bool))
    d = np.loadtxt(path, delimiter=",", skiprows=1)
    return d[:, 0], d[:, 1:4], d[:, 4:7], d[:, 7:10], None, None


def run(t, gyr, acc, mag):
    rate = 1.0 / float(np.median(np.diff(t)))
    settings = imufusion.AhrsSettings()
    settings.convention = imufusion.CONVENTION_ENU  # set after construction (see SOURCE.md)
    settings.gain = 0.5
    settings.gyroscope_range = 2000.0
    settings.acceleration_rejection = 10.0
    settings.magnetic_rejection = 10.0
    settings.rejection_timeout = int(5 * rate)
    settings.sample_rate = rate
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    bias_settings = imufusion.BiasSettings()
    bias_settings.sample_rate = rate
    bias = imufusion.Bias()
    bias.set_settings(bias_settings)
    out = np.empty((len(t), 4))
    for k in range(len(t)):
        ahrs.update(bias.update(gyr[k]), acc[k], mag[k])
        out[k] = ahrs.get_quaternion()
    return out


def errors(est, ref, moving):
    """BROAD's total / heading / inclination RMS, degrees (e = q_est * conj(q_ref))."""
    ok = moving & np.all(np.isfinite(ref), axis=1)
    a, b = est[ok], ref[ok]
    aw, av = a[:, 0], a[:, 1:]
    bw, bv = b[:, 0], -b[:, 1:]
    w = aw * bw - np.sum(av * bv, axis=1)
    v = aw[:, None] * bv + bw[:, None] * av + np.cross(av, bv)
    w, z = np.abs(w), np.abs(v[:, 2])
    total = 2 * np.arccos(np.minimum(w, 1))
    heading = 2 * np.arctan(z / np.maximum(w, 1e-300))
    incl = 2 * np.arccos(np.minimum(np.sqrt(w * w + z * z), 1))
    rms = lambda x: float(np.degrees(np.sqrt(np.mean(x * x))))
    return rms(total), rms(heading), rms(incl)


def main():
    path, ours_path = sys.argv[1], sys.argv[2]
    t, gyr, acc, mag, ref, moving = read_log(path)
    best = float("inf")
    for _ in range(REPEATS):
        start = time.perf_counter()
        est = run(t, gyr, acc, mag)
        best = min(best, time.perf_counter() - start)
    ours = json.load(open(ours_path))
    theirs_rate = len(t) / best
    print(f"{path}: {len(t)} samples, one thread, same machine, same run")
    print(f"  imufusion 1.3.3 (AHRS + Bias, Python loop)  {theirs_rate / 1e6:8.3f} M samples/s")
    print(f"  arch3d, gyro + acc + compass                {ours['samples_per_s_compass'] / 1e6:8.3f} M samples/s"
          f"  ({ours['samples_per_s_compass'] / theirs_rate:.0f}x)")
    if ref is not None:
        e = errors(est, ref, moving)
        print(f"  imufusion error: total {e[0]:.3f}, heading {e[1]:.3f}, inclination {e[2]:.3f} deg RMS")
        o = ours["errors_deg"]
        print(f"  arch3d error:    total {o[0]:.3f}, heading {o[1]:.3f}, inclination {o[2]:.3f} deg RMS")


if __name__ == "__main__":
    main()
