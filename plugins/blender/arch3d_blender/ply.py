"""The coloured PLY that the server's `mesh.export` writes (docs/protocol.md): binary
little-endian, `x y z` floats, `red green blue` bytes, triangles as `uchar`-counted `int` lists.
Any other layout is refused, naming the file and what differs. Pure Python (no bpy)."""

import struct

EXPECTED = [
    "property float x", "property float y", "property float z",
    "property uchar red", "property uchar green", "property uchar blue",
]


class PlyError(ValueError):
    """A PLY this reader does not take."""


def read_coloured_ply(path):
    """Positions (list of (x, y, z), mm), colours (list of (r, g, b) bytes) and triangles."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise PlyError(f"{path}: not a PLY file")
    lines = [l for l in data[:end].decode("ascii", "replace").splitlines()
             if l and not l.startswith("comment")]
    if lines[1] != "format binary_little_endian 1.0":
        raise PlyError(f"{path}: {lines[1]}: expected binary_little_endian")
    try:
        vi = next(i for i, l in enumerate(lines) if l.startswith("element vertex "))
        fi = next(i for i, l in enumerate(lines) if l.startswith("element face "))
        nv, nf = int(lines[vi].split()[2]), int(lines[fi].split()[2])
    except (StopIteration, ValueError, IndexError):
        raise PlyError(f"{path}: element vertex and element face are needed") from None
    if lines[vi + 1:fi] != EXPECTED or lines[fi + 1:] != ["property list uchar int vertex_indices"]:
        raise PlyError(f"{path}: properties {lines[vi + 1:]}: not the layout mesh.export writes")
    body = memoryview(data)[end + len(b"end_header\n"):]
    if len(body) != 15 * nv + 13 * nf:
        raise PlyError(f"{path}: {len(body)} bytes of data for {nv} vertices and {nf} faces")
    positions, colours = [], []
    for x, y, z, r, g, b in struct.iter_unpack("<3f3B", body[:15 * nv]):
        positions.append((x, y, z))
        colours.append((r, g, b))
    triangles = []
    for n, a, b_, c in struct.iter_unpack("<B3i", body[15 * nv:]):
        if n != 3 or not (0 <= a < nv and 0 <= b_ < nv and 0 <= c < nv):
            raise PlyError(f"{path}: face {len(triangles)}: not a triangle of the vertices")
        triangles.append((a, b_, c))
    return positions, colours, triangles
