"""arch3d for Blender: scan a dental arch with the arch3d engine (through `arch3d serve
--stdio`), import its fused mesh with quality or deviation colours, show the views' poses, and
check an implant plan moved in the viewport. Blender 3.4 (Debian 12) and 4.x (as an extension,
`blender_manifest.toml`)."""

bl_info = {
    "name": "arch3d",
    "author": "arch3d developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar > arch3d",
    "description": "Scan a dental arch with arch3d and check it and its implant plan",
    "category": "Import-Export",
}

import json  # noqa: E402

import bpy  # noqa: E402

from . import core  # noqa: E402


class Arch3dPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__
    binary: bpy.props.StringProperty(
        name="arch3d binary", subtype="FILE_PATH",
        description="The engine (default: ARCH3D_BIN, else arch3d on the PATH)")


class ARCH3D_OT_scan(bpy.types.Operator):
    """Run a simulated scan through the engine and import its mesh"""
    bl_idname = "arch3d.scan"
    bl_label = "Scan (simulator)"
    output: bpy.props.StringProperty(name="Folder", subtype="DIR_PATH")
    views: bpy.props.IntProperty(name="Views", default=8, min=2, max=32)
    preset: bpy.props.EnumProperty(name="Rig", items=[
        ("arch3d-paper", "Arch3D paper", "The paper's small cameras: quick"),
        ("modern", "Modern", "Today's cameras")])

    def execute(self, context):
        try:
            answer = core.run_scan(self.output, self.views, self.preset)
            core.import_scan(answer["folder"])
            core.show_views(answer["folder"])
        except Exception as e:  # the server's errors name the field or the file
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{answer['triangles']} triangles from {answer['views']} views")
        return {"FINISHED"}


class ARCH3D_OT_open_scan(bpy.types.Operator):
    """Import a scan folder's mesh, coloured by quality or by its deviation from a reference"""
    bl_idname = "arch3d.open_scan"
    bl_label = "Open scan folder"
    directory: bpy.props.StringProperty(subtype="DIR_PATH")
    colours: bpy.props.EnumProperty(name="Colours", items=[
        ("quality", "Quality", ""), ("deviation", "Deviation", "")])
    reference: bpy.props.StringProperty(name="Reference mesh", subtype="FILE_PATH")
    range_um: bpy.props.FloatProperty(name="Range (µm)", default=50.0, min=1.0)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            core.import_scan(self.directory, self.colours, self.reference or None, self.range_um)
            core.show_views(self.directory)
        except Exception as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class ARCH3D_OT_load_plan(bpy.types.Operator):
    """Load an implant plan (arch3d-plan/1) as objects to move"""
    bl_idname = "arch3d.load_plan"
    bl_label = "Load plan"
    filepath: bpy.props.StringProperty(subtype="FILE_PATH")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            with open(self.filepath) as f:
                core.load_plan(json.load(f))
        except (OSError, ValueError, KeyError) as e:
            self.report({"ERROR"}, f"{self.filepath}: {e}")
            return {"CANCELLED"}
        return {"FINISHED"}


class ARCH3D_OT_check_plan(bpy.types.Operator):
    """Send the plan, as its implants now stand, to the engine's safety check"""
    bl_idname = "arch3d.check_plan"
    bl_label = "Check plan"

    def execute(self, context):
        try:
            answer = core.check_plan()
        except Exception as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for v in answer["violations"]:
            self.report({"WARNING"}, f"implant {v['fdi']}: {v['clearance_mm']:.2f} mm from the "
                        f"{v['structure']} (margin {v['margin_mm']:.2f} mm)")
        if answer["ok"]:
            self.report({"INFO"}, "every margin kept")
        return {"FINISHED"}


class ARCH3D_PT_panel(bpy.types.Panel):
    bl_label = "arch3d"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "arch3d"

    def draw(self, context):
        col = self.layout.column()
        col.operator(ARCH3D_OT_scan.bl_idname)
        col.operator(ARCH3D_OT_open_scan.bl_idname)
        col.separator()
        col.operator(ARCH3D_OT_load_plan.bl_idname)
        col.operator(ARCH3D_OT_check_plan.bl_idname)


CLASSES = (Arch3dPreferences, ARCH3D_OT_scan, ARCH3D_OT_open_scan, ARCH3D_OT_load_plan,
           ARCH3D_OT_check_plan, ARCH3D_PT_panel)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)


def unregister():
    core.stop_server()
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
