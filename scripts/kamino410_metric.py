"""kamino410's capture_0 with its step-2 calibration, checked independently of arch3d's tests.

Decodes the Gray code the OpenCV way (integer pattern pixels: bit = pattern > inverse, an error
where |pattern - inverse| < 5 on any bit, a shadow where white - black <= 40; then x 2, the
Gray-code step of calibration_result.xml), triangulates it with cv2.undistortPoints and
cv2.triangulatePoints, and compares it with arch3d's cloud of the same capture (given as a PLY):
inside the convex hull of the 9x7 chessboard corners, the RMS residual to a least-squares plane
and to a quadric height field, and the chessboard squares measured at the detected corners (each
corner's camera ray against the plane of the points within 8 pixels of it).

usage: python kamino410_metric.py CAPTURE_DIR CALIBRATION_XML ARCH3D_CLOUD.ply
"""

import sys

import cv2
import numpy as np

STEP = 2
BOARD = (9, 7)
SQUARE = 75.0


def read_frames(folder):
    return [cv2.imread(f"{folder}/graycode_{i:02d}.png", cv2.IMREAD_GRAYSCALE).astype(np.int32)
            for i in range(42)]


def opencv_rule_decode(frames):
    """Integer pattern coordinates (x, y) and a validity mask, as getProjPixel decides them."""
    white, black = frames[40], frames[41]
    valid = (white - black) > 40
    coords = []
    for axis in range(2):
        code = np.zeros(white.shape, np.int64)
        for bit in range(10):
            p, inv = frames[20 * axis + 2 * bit], frames[20 * axis + 2 * bit + 1]
            valid &= np.abs(p - inv) >= 5
            code = (code << 1) | (p > inv)
        binary = code.copy()
        shift = code >> 1
        while shift.any():
            binary ^= shift
            shift >>= 1
        coords.append(binary)
    x, y = coords
    valid &= (x < 1024) & (y < 768)
    return x, y, valid


def read_calibration(path):
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    get = lambda k: fs.getNode(k).mat()
    return get("cam_int"), get("cam_dist"), get("proj_int"), get("proj_dist"), get("roration"), get("translation")


def triangulate(cam_px, proj_px, cal):
    k_c, d_c, k_p, d_p, r, t = cal
    uc = cv2.undistortPoints(cam_px.reshape(-1, 1, 2).astype(np.float64), k_c, d_c).reshape(-1, 2)
    up = cv2.undistortPoints(proj_px.reshape(-1, 1, 2).astype(np.float64), k_p, d_p).reshape(-1, 2)
    p_c = np.hstack([np.eye(3), np.zeros((3, 1))])
    p_p = np.hstack([r, t.reshape(3, 1)])
    h = cv2.triangulatePoints(p_c, p_p, uc.T, up.T)
    return (h[:3] / h[3]).T


def read_cloud(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    props = [l.split()[2] for l in header.splitlines() if l.startswith("property")]
    types = {"float": "<f4", "int": "<i4", "uchar": "u1"}
    kinds = [types[l.split()[1]] for l in header.splitlines() if l.startswith("property")]
    rec = np.dtype([(n, k) for n, k in zip(props, kinds)])
    v = np.frombuffer(data[end:], rec)
    return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64), v["u"], v["v"]


def plane_and_quadric_rms(p):
    mean = p.mean(0)
    d = p - mean
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    n = vt[2]
    h = d @ n
    plane = np.sqrt(np.mean(h ** 2))
    a, b = vt[0], vt[1]
    s, t = d @ a / 100.0, d @ b / 100.0
    x = np.stack([np.ones_like(s), s, t, s * s, s * t, t * t], 1)
    c, *_ = np.linalg.lstsq(x, h, rcond=None)
    quadric = np.sqrt(np.mean((h - x @ c) ** 2))
    return plane, quadric


def squares(points_at):
    """Mean and spread of the distances between neighbouring corners (mm of the board)."""
    grid = points_at.reshape(BOARD[1], BOARD[0], 3)
    d = np.concatenate([np.linalg.norm(grid[:, 1:] - grid[:, :-1], axis=2).ravel(),
                        np.linalg.norm(grid[1:] - grid[:-1], axis=2).ravel()])
    d = d[np.isfinite(d)]
    return d.mean(), d.std(), len(d)


def at_corners(image_xyz, valid, corners, cal, half=8):
    """The surface point under each corner: the camera ray through the corner (undistorted)
    meets the plane fitted to the points within `half` pixels of it; NaN with fewer than 20."""
    k_c, d_c = cal[0], cal[1]
    rays = cv2.undistortPoints(corners.reshape(-1, 1, 2).astype(np.float64), k_c, d_c).reshape(-1, 2)
    out = []
    for (u, v), (rx, ry) in zip(corners, rays):
        u0, v0 = int(round(u)), int(round(v))
        win = (slice(max(v0 - half, 0), v0 + half + 1), slice(max(u0 - half, 0), u0 + half + 1))
        p = image_xyz[win][valid[win]]
        if len(p) < 20:
            out.append(np.full(3, np.nan))
            continue
        c = p.mean(0)
        n = np.linalg.svd(p - c, full_matrices=False)[2][2]
        ray = np.array([rx, ry, 1.0])
        out.append(ray * (c @ n) / (ray @ n))
    return np.array(out)


def main():
    folder, xml, cloud_path = sys.argv[1:4]
    frames = read_frames(folder)
    white = frames[40].astype(np.uint8)
    found, corners = cv2.findChessboardCorners(white, BOARD)
    assert found, "the 9x7 board in graycode_40"
    corners = cv2.cornerSubPix(white, corners, (11, 11), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)).reshape(-1, 2)
    hull = cv2.convexHull(corners.astype(np.float32))
    cal = read_calibration(xml)
    h, w = white.shape

    x, y, valid = opencv_rule_decode(frames)
    vs, us = np.nonzero(valid)
    pts = triangulate(np.stack([us, vs], 1), STEP * np.stack([x[vs, us], y[vs, us]], 1), cal)
    inside = np.array([cv2.pointPolygonTest(hull, (float(u), float(v)), False) >= 0 for u, v in zip(us, vs)])
    int_plane, int_quadric = plane_and_quadric_rms(pts[inside])
    int_img = np.full((h, w, 3), np.nan)
    int_img[vs, us] = pts
    int_sq = squares(at_corners(int_img, valid, corners, cal))

    ours, cu, cv_ = read_cloud(cloud_path)
    ours_inside = np.array([cv2.pointPolygonTest(hull, (float(u), float(v)), False) >= 0 for u, v in zip(cu, cv_)])
    our_plane, our_quadric = plane_and_quadric_rms(ours[ours_inside])
    our_img = np.full((h, w, 3), np.nan)
    our_valid = np.zeros((h, w), bool)
    our_img[cv_, cu] = ours
    our_valid[cv_, cu] = True
    our_sq = squares(at_corners(our_img, our_valid, corners, cal))

    print(f"integer decode (OpenCV rule, x{STEP}): {inside.sum()} points in the corner hull, "
          f"plane RMS {int_plane:.3f}, quadric RMS {int_quadric:.3f} units; squares {int_sq[0]:.2f} "
          f"± {int_sq[1]:.2f} units over {int_sq[2]} edges")
    print(f"arch3d: {ours_inside.sum()} points in the corner hull, plane RMS {our_plane:.3f}, "
          f"quadric RMS {our_quadric:.3f} units; squares {our_sq[0]:.2f} ± {our_sq[1]:.2f} units "
          f"over {our_sq[2]} edges")
    print(f"ratios arch3d / integer: plane {our_plane / int_plane:.3f} (goal <= 0.7), "
          f"quadric {our_quadric / int_quadric:.3f} (goal <= 0.4); squares {our_sq[0] / SQUARE - 1:+.2%} "
          f"from {SQUARE} (goal within 1 %)")
    ok = our_plane <= 0.7 * int_plane and our_quadric <= 0.4 * int_quadric and abs(our_sq[0] / SQUARE - 1) <= 0.01
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
