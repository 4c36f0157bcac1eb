"""OpenCV's side of scripts/bench_calibration.sh: the same job with the same settings as the
reference corners (findChessboardCorners, cornerSubPix with a 5x5 half-window, calibrateCamera
with the 5-coefficient model), median of 5 timed runs after one warm-up."""
import sys
import time

import cv2
import numpy as np

images = sys.argv[1:]
pattern = (9, 6)
obj = np.zeros((54, 3), np.float32)
obj[:, :2] = 25.0 * np.mgrid[0:9, 0:6].T.reshape(-1, 2)
criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def job():
    objs, pts, size = [], [], None
    for name in images:
        img = cv2.imread(name, cv2.IMREAD_GRAYSCALE)
        size = img.shape[::-1]
        ok, corners = cv2.findChessboardCorners(img, pattern)
        if ok:
            corners = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), criteria)
            objs.append(obj)
            pts.append(corners)
    rms, *_ = cv2.calibrateCamera(objs, pts, size, None, None)
    return rms


job()
times = []
for _ in range(5):
    t = time.perf_counter()
    rms = job()
    times.append(time.perf_counter() - t)
times.sort()
print(f"OpenCV {cv2.__version__} detect + calibrate, {len(images)} images: {times[2] * 1e3:.1f} ms (median of 5), RMS {rms:.6f} px")
print(f"opencv_seconds {times[2]:.6f}")
