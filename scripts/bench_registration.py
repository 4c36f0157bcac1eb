"""Open3D's point-to-plane ICP beside arch3d's on the Stanford Bunny (bun045 onto bun000).

`disturb DATA OUT`: writes the reference pose of bun045 disturbed by 10 deg about a random axis
through the scan's centroid and 10 mm along a random direction (seed 7), as arch3d-pose/1.
`compare DATA DISTURBED OURS`: runs Open3D from the identity and from that pose (the same
10 -> 3 -> 1 mm schedule, 30 iterations a level, normals estimated once and not timed), reads
arch3d's arch3d-bench-register/1 figures, and prints time and point RMS error against bun.conf
(its quaternions conjugated, see the data's SOURCE.md) for both.
"""
import json
import sys
import time

import numpy as np
import open3d as o3d

SCHEDULE_MM = [10.0, 3.0, 1.0]
REPEATS = 5


def conf_pose(data, scan):
    """T_bun000_scan from bun.conf in mm: p = R(conj(q)) p_scan + t."""
    for line in open(f"{data}/bun.conf"):
        w = line.split()
        if len(w) == 9 and w[0] == "bmesh" and w[1] == f"{scan}.ply":
            tx, ty, tz, qx, qy, qz, qw = map(float, w[2:])
            x, y, z, s = -qx, -qy, -qz, qw
            r = np.array([
                [1 - 2 * (y * y + z * z), 2 * (x * y - s * z), 2 * (x * z + s * y)],
                [2 * (x * y + s * z), 1 - 2 * (x * x + z * z), 2 * (y * z - s * x)],
                [2 * (x * z - s * y), 2 * (y * z + s * x), 1 - 2 * (x * x + y * y)],
            ])
            t = np.eye(4)
            t[:3, :3] = r
            t[:3, 3] = np.array([tx, ty, tz]) * 1000.0
            return t
    raise SystemExit(f"{scan} not in bun.conf")


def cloud(data, scan):
    pcd = o3d.io.read_point_cloud(f"{data}/{scan}.ply")
    pcd.scale(1000.0, center=(0.0, 0.0, 0.0))
    return pcd


def rotation(axis, angle):
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def point_rms(points, a, b):
    pa = points @ a[:3, :3].T + a[:3, 3]
    pb = points @ b[:3, :3].T + b[:3, 3]
    return float(np.sqrt(np.mean(np.sum((pa - pb) ** 2, axis=1))))


def disturb(data, out):
    rng = np.random.default_rng(7)
    truth = conf_pose(data, "bun045")
    pts = np.asarray(cloud(data, "bun045").points)
    c = truth[:3, :3] @ pts.mean(axis=0) + truth[:3, 3]
    turn = np.eye(4)
    turn[:3, :3] = rotation(rng.normal(size=3), np.radians(10.0))
    turn[:3, 3] = c - turn[:3, :3] @ c
    shift = np.eye(4)
    d = rng.normal(size=3)
    shift[:3, 3] = 10.0 * d / np.linalg.norm(d)
    t = shift @ turn @ truth
    json.dump({
        "format": "arch3d-pose/1", "source": "bun045.ply", "target": "bun000.ply",
        "metric": "point-to-plane", "iterations": 0, "rms_mm": 0.0, "overlap": 0.0,
        "t_target_source": {"rotation": t[:3, :3].tolist(), "translation": t[:3, 3].tolist()},
    }, open(out, "w"), indent=2)


def pose_of(p):
    t = np.eye(4)
    t[:3, :3] = np.array(p["rotation"])
    t[:3, 3] = np.array(p["translation"])
    return t


def compare(data, disturbed, ours):
    src, dst = cloud(data, "bun045"), cloud(data, "bun000")
    t0 = time.perf_counter()
    dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.0, max_nn=30))
    normals_s = time.perf_counter() - t0
    truth = conf_pose(data, "bun045")
    pts = np.asarray(src.points)
    starts = {"identity": np.eye(4), "disturbed 10 deg / 10 mm": pose_of(json.load(open(disturbed))["t_target_source"])}
    method = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=30)

    def icp(init):
        t = init
        for r in SCHEDULE_MM:
            t = o3d.pipelines.registration.registration_icp(src, dst, r, t, method, criteria).transformation
        return t

    print(f"Open3D {o3d.__version__}: target normals {normals_s:.3f} s (not timed below)")
    rows = []
    for name, init in starts.items():
        icp(init)
        times = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            t = icp(init)
            times.append(time.perf_counter() - t0)
        rows.append(("open3d (CPU)", name, float(np.median(times)), point_rms(pts, t, truth)))
    b = json.load(open(ours))
    for r in b["runs"]:
        start = "identity" if r["start"] == "identity" else "disturbed 10 deg / 10 mm"
        rows.append(("arch3d " + r["path"], start, r["median_s"], point_rms(pts, pose_of(r["t_target_source"]), truth)))
    print(f"{'path':<58} {'start':<26} {'median':>10} {'error vs bun.conf':>18}")
    for p, s, sec, err in rows:
        print(f"{p:<58} {s:<26} {1e3 * sec:>8.1f}ms {err:>16.4f}mm")
    for start in starts:
        base = next(r for r in rows if r[0].startswith("open3d") and r[1] == start)
        for r in rows:
            if r[0].startswith("arch3d") and r[1] == start:
                print(f"{start}: {r[0]} takes {r[2] / base[2]:.2f}x Open3D's time, error {r[3]:.4f} vs {base[3]:.4f} mm")


if __name__ == "__main__":
    if sys.argv[1] == "disturb":
        disturb(sys.argv[2], sys.argv[3])
    else:
        compare(sys.argv[2], sys.argv[3], sys.argv[4])
