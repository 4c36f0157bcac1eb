"""The Blender add-on, headless: installed from a zip, a small simulated scan run through the
engine's server, its mesh imported with deviation colours and checked against the engine's own
STL (vertex count, triangle count, bounds), the views' poses and an implant plan shown and the
plan checked as it is moved, and one image rendered whose colours are checked.

    blender -b --factory-startup --python-exit-code 1 --python tests/blender/test_addon.py \
        -- --arch3d target/release/arch3d --out DIR
"""

import argparse
import json
import math
import os
import struct
import sys
import tempfile
import zipfile
from pathlib import Path

import bpy
from mathutils import Vector

ROOT = Path(__file__).resolve().parents[2]
args = argparse.ArgumentParser()
args.add_argument("--arch3d", required=True)
args.add_argument("--out", required=True)
args = args.parse_args(sys.argv[sys.argv.index("--") + 1:])
out = Path(args.out).resolve()
out.mkdir(parents=True, exist_ok=True)
os.environ["ARCH3D_BIN"] = str(Path(args.arch3d).resolve())
os.environ.setdefault("ARCH3D_COMPUTE", "cpu")


def say(line):
    print("arch3d-blender:", line, flush=True)


# Installed as a user would: from a zip of the package.
package = ROOT / "plugins" / "blender" / "arch3d_blender"
zipped = Path(tempfile.mkdtemp()) / "arch3d_blender.zip"
with zipfile.ZipFile(zipped, "w") as z:
    for f in package.rglob("*"):
        if f.is_file() and "__pycache__" not in f.parts:
            z.write(f, Path("arch3d_blender") / f.relative_to(package))
bpy.ops.preferences.addon_install(filepath=str(zipped), overwrite=True)
bpy.ops.preferences.addon_enable(module="arch3d_blender")
import arch3d_blender.core as core  # noqa: E402

say(f"Blender {bpy.app.version_string}, add-on installed from {zipped.name}")
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)

# A small scan through the server: the paper's small cameras, 8 views, 150 µm voxels.
folder = out / "scan"
if folder.exists():
    import shutil
    shutil.rmtree(folder)
progress = []
answer = core.run_scan(folder, views=8, preset="arch3d-paper", seed=3, voxel_um=150,
                       on_progress=progress.append)
assert Path(answer["folder"]) == folder, answer
assert progress and progress[-1]["kind"] == "end", progress[-3:]
say(f"scan.run: {answer['views']} views, {answer['triangles']} triangles, "
    f"{len(progress)} progress messages")

# Imported with deviation colours against the simulator's truth.
truth = folder / "truth" / "arch.stl"
range_um = 100.0
obj, exported = core.import_scan(folder, "deviation", truth, range_um)
mesh = obj.data


def stl(path):
    """The engine's STL: its triangles' corners welded where identical; vertex and triangle
    counts and bounds."""
    data = Path(path).read_bytes()
    n = struct.unpack_from("<I", data, 80)[0]
    seen = {}
    for k in range(n):
        corners = struct.unpack_from("<9f", data, 84 + 50 * k + 12)
        for c in range(3):
            seen.setdefault(corners[3 * c:3 * c + 3], None)
    xs = list(seen)
    lo = [min(p[i] for p in xs) for i in range(3)]
    hi = [max(p[i] for p in xs) for i in range(3)]
    return len(seen), n, lo, hi


vertices, triangles, lo, hi = stl(folder / "arch.stl")
blo = [min(v.co[i] for v in mesh.vertices) for i in range(3)]
bhi = [max(v.co[i] for v in mesh.vertices) for i in range(3)]
assert len(mesh.vertices) == vertices, (len(mesh.vertices), vertices)
assert len(mesh.polygons) == triangles, (len(mesh.polygons), triangles)
worst = max(abs(a - b) for a, b in zip(blo + bhi, lo + hi))
assert worst < 1e-4, (blo, bhi, lo, hi)
say(f"imported {len(mesh.vertices)} vertices, {len(mesh.polygons)} triangles: the engine's STL "
    f"has {vertices} and {triangles}; bounds agree to {worst:.1e} mm")

# The views' poses.
views = core.show_views(folder)
record = json.loads((folder / "scan.json").read_text())
assert len(views) == len(record["views"]) == answer["views"]
t = record["views"][0]["T_arch_scanner"]["translation"]
assert (views[0].matrix_world.translation - Vector(t)).length < 1e-4
say(f"{len(views)} view poses shown")

# An implant plan shown, moved deeper, checked by the engine.
plan = {"format": "arch3d-plan/1", "jaw": "lower", "implants": [
    {"fdi": 36, "entry_mm": [0, 0, 0], "apex_mm": [0, 0, -10], "diameter_mm": 4,
     "length_mm": 10}],
    "anatomy": {"canal_mm": [[-10, 0, -16], [10, 0, -16]], "canal_radius_mm": 1.5}}
implant = core.load_plan(plan)[0]
first = core.check_plan()
implant.location.z -= 2.0
bpy.context.view_layer.update()
moved = core.check_plan()
assert first["ok"] and abs(first["clearances"][0]["clearance_mm"] - 2.5) < 1e-3, first
assert not moved["ok"] and abs(moved["violations"][0]["clearance_mm"] - 0.5) < 1e-3, moved
say(f"plan.check: {first['clearances'][0]['clearance_mm']:.2f} mm to the canal as planned, "
    f"{moved['violations'][0]['clearance_mm']:.2f} mm once moved 2 mm deeper: refused")
bpy.data.objects.remove(implant)

# One image, from above: flat vertex colours, nothing blended, so a pixel is a vertex colour.
scene = bpy.context.scene
scene.render.engine = "BLENDER_WORKBENCH"
scene.display.shading.light = "FLAT"
scene.display.shading.color_type = "VERTEX"
scene.display.render_aa = "OFF"
scene.view_settings.view_transform = "Standard"
scene.render.film_transparent = True
scene.render.resolution_x, scene.render.resolution_y = 800, 500
scene.render.resolution_percentage = 100
scene.render.image_settings.file_format = "PNG"
scene.render.image_settings.color_mode = "RGBA"
for v in views:
    v.hide_render = True
bar_right = bhi[0] + 4.0 + 0.4 * (bhi[1] - blo[1])
centre = Vector(((blo[0] + bar_right) / 2, (blo[1] + bhi[1]) / 2, bhi[2] + 50))
camera_data = bpy.data.cameras.new("top")
camera_data.type = "ORTHO"
camera_data.ortho_scale = 1.05 * (bar_right - blo[0])
camera_data.clip_end = 1000
camera = bpy.data.objects.new("top", camera_data)
camera.location = centre
scene.collection.objects.link(camera)
scene.camera = camera
render = out / "render.png"
scene.render.filepath = str(render)
bpy.ops.render.render(write_still=True)
image = bpy.data.images.load(str(render))
w, h = image.size
px = list(image.pixels)


def world_x(i):
    return centre.x + (i + 0.5 - w / 2) / w * camera_data.ortho_scale


table = [(k, [c for c in core.deviation_colour(k, range_um)])
         for k in range(-int(range_um), int(range_um) + 1)]


def decode(rgb):
    """The deviation (µm) whose map colour is nearest, and the distance to it."""
    best = min(table, key=lambda e: sum((a - b) ** 2 for a, b in zip(rgb, e[1])))
    return best[0], math.sqrt(sum((a - b) ** 2 for a, b in zip(rgb, best[1])))


arch, off_map, bar = [], 0, []
for y in range(0, h, 2):
    for x in range(0, w, 2):
        k = 4 * (y * w + x)
        if px[k + 3] < 0.99:
            continue
        rgb = px[k:k + 3]
        if world_x(x) < bhi[0] + 1.0:
            d, dist = decode(rgb)
            if dist > 0.04:
                off_map += 1
            else:
                arch.append(d)
        elif world_x(x) < bhi[0] + 4.0 + 0.12 * (bhi[1] - blo[1]):
            bar.append((y, rgb))
assert len(arch) > 5000, len(arch)
on_map = len(arch) / (len(arch) + off_map)
# The share of arch pixels within ±25 µm against the share of the mesh's vertices.
colours = mesh.color_attributes["arch3d"].data
per_vertex = []
for c in colours:
    srgb = [(12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055) for v in c.color[:3]]
    per_vertex.append(decode(srgb)[0])
share_pixels = sum(abs(d) <= 25 for d in arch) / len(arch)
share_vertices = sum(abs(d) <= 25 for d in per_vertex) / len(per_vertex)
bar.sort()
bottom, top = bar[0][1], bar[-1][1]  # Blender's image rows run bottom to top
say(f"rendered {render} ({w}x{h}): {len(arch)} arch pixels sampled, {100 * on_map:.1f} % on the "
    f"deviation map; within ±25 µm: {100 * share_pixels:.1f} % of the pixels, "
    f"{100 * share_vertices:.1f} % of the vertices; colour bar top {[round(c, 2) for c in top]}, "
    f"bottom {[round(c, 2) for c in bottom]}")
assert on_map > 0.95, on_map
assert abs(share_pixels - share_vertices) < 0.1, (share_pixels, share_vertices)
assert top[0] > 0.9 and top[1] < 0.15 and top[2] < 0.1, top
assert bottom[2] > 0.9 and bottom[0] < 0.1 and bottom[1] < 0.15, bottom
core.stop_server()
say("passed")
