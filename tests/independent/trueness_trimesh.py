"""Independent check of `arch3d report trueness` with trimesh's closest-point query.

Usage: trueness_trimesh.py SIM_DIR CLOUD_PLY REPORT_JSON OUT_SUBSET_PLY

SIM_DIR is an `arch3d sim scan` output (its truth/arch.stl and truth/stage_poses.json),
CLOUD_PLY view 0 reconstructed in the scanner frame. The script moves the cloud into the arch
frame by the view's true pose, keeps an evenly strided subset, writes it for arch3d to report
on, and prints both programs' RMS and mean |d| once REPORT_JSON exists. Outside the Rust test
run on purpose: it needs Python, numpy and trimesh (scripts/check_trueness_trimesh.sh installs
them into target/).
"""
import json
import os
import sys

import numpy as np
import trimesh


def read_cloud(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    props = [l.split()[-1] for l in header.splitlines() if l.startswith("property")]
    types = {"float": "<f4", "int": "<i4", "uchar": "u1"}
    kinds = [l.split()[1] for l in header.splitlines() if l.startswith("property")]
    dt = np.dtype([(n, types[k]) for n, k in zip(props, kinds)])
    v = np.frombuffer(data[end:], dtype=dt)
    return np.stack([v["x"], v["y"], v["z"]], axis=1).astype(float)


def write_points(path, pts):
    with open(path, "wb") as f:
        f.write(
            b"ply\nformat binary_little_endian 1.0\nelement vertex %d\n"
            b"property float x\nproperty float y\nproperty float z\nend_header\n" % len(pts)
        )
        f.write(pts.astype("<f4").tobytes())


def main():
    sim, cloud, report, subset = sys.argv[1:5]
    pose = json.load(open(os.path.join(sim, "truth", "stage_poses.json")))["views"][0]
    t = pose["T_arch_scanner_true"]
    r = np.array(t["rotation_row_major"]).reshape(3, 3)
    pts = read_cloud(cloud) @ r.T + np.array(t["translation"])
    pts = pts[:: max(1, len(pts) // 20000)]
    if not os.path.exists(report):
        write_points(subset, pts)
        print(f"wrote {len(pts)} points to {subset}")
        return
    # The same f32 coordinates arch3d read.
    pts = pts.astype("<f4").astype(float)
    mesh = trimesh.load(os.path.join(sim, "truth", "arch.stl"))
    _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
    ours = json.load(open(report))
    rms, mean_abs = float(np.sqrt(np.mean(dist**2))), float(np.mean(np.abs(dist)))
    print(f"{len(pts)} points")
    print(f"RMS      arch3d {1e3 * ours['rms_mm']:.4f} µm  trimesh {1e3 * rms:.4f} µm")
    print(f"mean |d| arch3d {1e3 * ours['mean_abs_mm']:.4f} µm  trimesh {1e3 * mean_abs:.4f} µm")
    worst = max(abs(ours["rms_mm"] - rms), abs(ours["mean_abs_mm"] - mean_abs))
    print(f"largest difference {1e3 * worst:.5f} µm")
    sys.exit(0 if worst < 1e-3 else 1)


if __name__ == "__main__":
    main()
