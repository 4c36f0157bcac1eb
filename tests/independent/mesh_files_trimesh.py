"""The fused mesh files read by an independent reader (trimesh): arch.ply and arch.stl must load
with the face and vertex counts and the bounds arch3d wrote. Usage: mesh_files_trimesh.py DIR
(a demo output folder). The counts arch3d wrote are read from the PLY header and the STL's
triangle count; the bounds from the PLY's vertex records, parsed here with numpy."""
import struct
import sys

import numpy as np
import trimesh


def ply_header(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode("ascii").splitlines()
    vertices = int(next(l for l in head if l.startswith("element vertex")).split()[2])
    faces = int(next(l for l in head if l.startswith("element face")).split()[2])
    props = [l.split()[2] for l in head if l.startswith("property float")]
    rec = np.frombuffer(data[end:end + 4 * len(props) * vertices], dtype="<f4").reshape(vertices, len(props))
    xyz = rec[:, :3].astype(np.float64)
    return vertices, faces, xyz.min(axis=0), xyz.max(axis=0)


def main(folder):
    ok = True
    v, f, lo, hi = ply_header(f"{folder}/arch.ply")
    ply = trimesh.load(f"{folder}/arch.ply", process=False)
    stl = trimesh.load(f"{folder}/arch.stl", process=False)
    stl_count = struct.unpack("<I", open(f"{folder}/arch.stl", "rb").read()[80:84])[0]
    rows = [
        ("arch.ply vertices", v, len(ply.vertices)),
        ("arch.ply faces", f, len(ply.faces)),
        ("arch.stl faces", stl_count, len(stl.faces)),
        ("arch.stl faces = arch.ply faces", f, stl_count),
    ]
    for name, ours, theirs in rows:
        same = ours == theirs
        ok &= same
        print(f"{name}: arch3d {ours}, trimesh {theirs} {'ok' if same else 'DIFFER'}")
    for name, mesh in (("arch.ply", ply), ("arch.stl", stl)):
        d = max(np.abs(mesh.bounds[0] - lo).max(), np.abs(mesh.bounds[1] - hi).max())
        # f32 coordinates of about 50 mm: an ulp is 4e-6 mm.
        same = d < 1e-4
        ok &= same
        print(f"{name} bounds: trimesh {mesh.bounds.tolist()} vs arch3d [{lo.tolist()}, {hi.tolist()}], largest difference {d:.2e} mm {'ok' if same else 'DIFFER'}")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main(sys.argv[1])
