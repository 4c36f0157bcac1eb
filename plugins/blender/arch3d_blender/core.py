"""What the add-on does, as functions the operators and the headless test call: start the
engine's server, run a scan or open a scan folder, import its mesh with vertex colours (quality
or the signed deviation from a reference, with a colour bar in µm), show the views' poses, and
load an implant plan as objects that are moved and sent back to `plan.check`."""

import json
import os
import shutil
import tempfile
from pathlib import Path

import bpy
from mathutils import Matrix, Vector

from .colours import deviation_colour, srgb_to_linear
from .ply import read_coloured_ply
from .rpc import Server

COLLECTION = "arch3d"
_server = None


def arch3d_binary():
    """The engine: the add-on's preference, else ARCH3D_BIN, else `arch3d` on the PATH."""
    addon = bpy.context.preferences.addons.get(__package__)
    chosen = getattr(addon.preferences, "binary", "") if addon else ""
    return chosen or os.environ.get("ARCH3D_BIN") or shutil.which("arch3d") or "arch3d"


def server():
    """The running server, started (and initialised) on first use."""
    global _server
    if _server is None or _server.process.poll() is not None:
        _server = Server([arch3d_binary(), "serve", "--stdio"])
        _server.request("initialize", {"client_name": "blender " + bpy.app.version_string})
    return _server


def stop_server():
    """Shuts the server down, if it runs."""
    global _server
    if _server is not None and _server.process.poll() is None:
        _server.close()
    _server = None


def collection():
    """The scene's `arch3d` collection (made when missing)."""
    c = bpy.data.collections.get(COLLECTION)
    if c is None:
        c = bpy.data.collections.new(COLLECTION)
        bpy.context.scene.collection.children.link(c)
    return c


def use_millimetres():
    """Scene lengths in mm: the engine's unit, so coordinates come in as they are."""
    units = bpy.context.scene.unit_settings
    units.system = "METRIC"
    units.scale_length = 0.001
    units.length_unit = "MILLIMETERS"


def mesh_object(name, positions, triangles, colours):
    """A mesh object of `positions` (mm) and `triangles` with a per-vertex colour attribute
    `arch3d` (`colours` as sRGB bytes, stored linear as Blender's float colours are)."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(positions))
    mesh.vertices.foreach_set("co", [c for p in positions for c in p])
    mesh.loops.add(3 * len(triangles))
    mesh.loops.foreach_set("vertex_index", [i for t in triangles for i in t])
    mesh.polygons.add(len(triangles))
    mesh.polygons.foreach_set("loop_start", range(0, 3 * len(triangles), 3))
    try:
        mesh.polygons.foreach_set("loop_total", [3] * len(triangles))
    except (AttributeError, RuntimeError, TypeError):
        pass  # Blender 4: derived from loop_start.
    attribute = mesh.color_attributes.new("arch3d", "FLOAT_COLOR", "POINT")
    linear = [srgb_to_linear(v / 255.0) for c in colours for v in c]
    attribute.data.foreach_set(
        "color", [v for k in range(len(colours)) for v in (*linear[3 * k:3 * k + 3], 1.0)])
    mesh.update()
    mesh.validate()
    if hasattr(mesh.color_attributes, "active_color"):
        mesh.color_attributes.active_color = attribute
    obj = bpy.data.objects.new(name, mesh)
    collection().objects.link(obj)
    return obj


def colour_bar(range_um, at, height_mm):
    """The deviation colour bar (−range to +range µm, bottom to top) standing at `at` (mm),
    with its labels as text objects."""
    steps = 32
    width = 0.12 * height_mm
    positions, triangles, colours = [], [], []
    for k in range(steps + 1):
        y = at[1] + height_mm * k / steps
        positions += [(at[0], y, at[2]), (at[0] + width, y, at[2])]
        rgb = deviation_colour((2.0 * k / steps - 1.0) * range_um, range_um)
        colours += [tuple(round(255 * c) for c in rgb)] * 2
    for k in range(steps):
        a = 2 * k
        triangles += [(a, a + 1, a + 3), (a, a + 3, a + 2)]
    bar = mesh_object("deviation colour bar", positions, triangles, colours)
    for frac, value in [(0.0, -range_um), (0.5, 0.0), (1.0, range_um)]:
        label = f"{value:+.0f} µm"
        curve = bpy.data.curves.new(label, "FONT")
        curve.body = label
        curve.size = 0.06 * height_mm
        text = bpy.data.objects.new(label, curve)
        collection().objects.link(text)
        # As a mesh with a vertex colour: shown when the view is coloured by vertex colours.
        depsgraph = bpy.context.evaluated_depsgraph_get()
        mesh = bpy.data.meshes.new_from_object(text.evaluated_get(depsgraph))
        bpy.data.objects.remove(text)
        bpy.data.curves.remove(curve)
        ink = mesh.color_attributes.new("arch3d", "FLOAT_COLOR", "POINT")
        ink.data.foreach_set("color", [0.02, 0.02, 0.02, 1.0] * len(mesh.vertices))
        obj = bpy.data.objects.new(label, mesh)
        obj.location = (at[0] + 1.3 * width, at[1] + frac * height_mm - 0.02 * height_mm, at[2])
        collection().objects.link(obj)
    return bar


def import_scan(folder, colours="quality", reference=None, range_um=50.0):
    """The scan folder's mesh exported by the server (`mesh.export`) with `colours`, imported;
    with `deviation` also the colour bar. The object and the server's answer."""
    use_millimetres()
    out = Path(tempfile.mkdtemp(prefix="arch3d-")) / "mesh.ply"
    params = {"input": str(folder), "output": str(out), "colours": colours, "range_um": range_um}
    if reference:
        params["reference"] = str(reference)
    answer = server().request("mesh.export", params)
    positions, rgb, triangles = read_coloured_ply(out)
    shutil.rmtree(out.parent, ignore_errors=True)
    obj = mesh_object(Path(folder).name + " (" + colours + ")", positions, triangles, rgb)
    obj["arch3d_source"] = answer["source"]
    if colours == "deviation":
        lo, hi = answer["bounds_mm"]["min"], answer["bounds_mm"]["max"]
        colour_bar(range_um, (hi[0] + 4.0, lo[1], hi[2]), hi[1] - lo[1])
    return obj, answer


def run_scan(output, views=8, preset="arch3d-paper", seed=1, voxel_um=None, on_progress=None):
    """A simulated scan through the server (`scan.run`); its answer."""
    params = {"plugin": "sim", "views": views, "preset": preset, "seed": seed,
              "output": str(output)}
    if voxel_um:
        params["voxel_um"] = voxel_um
    return server().request("scan.run", params, on_progress=on_progress)


def show_views(folder):
    """An arrow empty per view at the pose its points were fused at (the scan's `scan.json`),
    its z axis the scanner's viewing direction."""
    record = json.loads((Path(folder) / "scan.json").read_text())
    shown = []
    for k, view in enumerate(record["views"]):
        pose = view["T_arch_scanner"]
        m = Matrix([list(pose["rotation"][r]) + [pose["translation"][r]] for r in range(3)]
                   + [[0, 0, 0, 1]])
        empty = bpy.data.objects.new(f"view_{k:03}", None)
        empty.empty_display_type = "ARROWS"
        empty.empty_display_size = 5.0
        empty.matrix_world = m
        empty["arch3d_manifest"] = view["manifest"]
        collection().objects.link(empty)
        shown.append(empty)
    return shown


def load_plan(plan):
    """Each implant of `plan` (an `arch3d-plan/1` dict) as a cylinder from its entry to its
    apex, to be moved; the plan is kept on the scene for `check_plan`."""
    bpy.context.scene["arch3d_plan"] = json.dumps(plan)
    objects = []
    for i, im in enumerate(plan["implants"]):
        entry, apex = Vector(im["entry_mm"]), Vector(im["apex_mm"])
        axis = apex - entry
        bpy.ops.mesh.primitive_cylinder_add(
            vertices=24, radius=im["diameter_mm"] / 2, depth=axis.length)
        obj = bpy.context.active_object
        obj.name = f"implant {im['fdi']}"
        # The cylinder's local −z runs from its top (the entry) to its bottom (the apex).
        rotation = Vector((0, 0, -1)).rotation_difference(axis.normalized()).to_matrix().to_4x4()
        obj.matrix_world = Matrix.Translation((entry + apex) / 2) @ rotation
        obj["arch3d_implant"] = i
        for c in obj.users_collection:
            c.objects.unlink(obj)
        collection().objects.link(obj)
        objects.append(obj)
    return objects


def edited_plan():
    """The plan with each implant's entry and apex where its object now stands."""
    plan = json.loads(bpy.context.scene["arch3d_plan"])
    for obj in collection().objects:
        if "arch3d_implant" not in obj:
            continue
        im = plan["implants"][obj["arch3d_implant"]]
        half = im["length_mm"] / 2
        m = obj.matrix_world
        im["entry_mm"] = list(m @ Vector((0, 0, half)))
        im["apex_mm"] = list(m @ Vector((0, 0, -half)))
        im["length_mm"] = (Vector(im["apex_mm"]) - Vector(im["entry_mm"])).length
    return plan


def check_plan():
    """The edited plan checked by the engine (`plan.check`); its answer."""
    return server().request("plan.check", {"plan": edited_plan()})
