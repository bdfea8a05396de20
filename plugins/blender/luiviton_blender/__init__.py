"""LUIVITON for Blender: dress selected garments onto a character, and resize them.

The add-on never imports the SDK: it exports the selection (garments as OBJ, the character
with its armature as GLB) to a temporary folder, runs the ``luiviton`` CLI of the SDK
environment set in the add-on preferences in a subprocess with ``--progress json``, shows its
progress, and imports the dressed garment(s) parented to the character's armature with their
vertex groups (one per bone) and materials. Errors become one-line Blender reports.

Panel: 3D View > Sidebar (N) > LUIVITON.
"""
from __future__ import annotations

import os
import queue
import re
import shutil
import tempfile
import threading

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from .runner import CLIError, dress_command, progress_text, run_cli

bl_info = {
    "name": "LUIVITON",
    "author": "LUIVITON SDK",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "View3D > Sidebar > LUIVITON",
    "description": "Dress garments onto posed characters with the LUIVITON SDK (runs its CLI)",
    "category": "Object",
}

KEY = "luiviton"   # custom property on dressed objects: what Resize needs to re-run


def _prefs(context):
    return context.preferences.addons[__package__].preferences


class LuivitonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    cli: StringProperty(name="luiviton CLI", subtype="FILE_PATH",
                        description="the SDK environment's luiviton executable, e.g. <sdk>/.venv/bin/luiviton",
                        default=shutil.which("luiviton") or "")
    cache_dir: StringProperty(name="Cache folder", subtype="DIR_PATH", default="",
                              description="stage cache of the SDK (empty: its default, ~/.cache/luiviton)")
    extra_args: StringProperty(name="Extra arguments", default="",
                               description="more CLI options, e.g. --material denim")

    def draw(self, context):
        self.layout.prop(self, "cli")
        self.layout.prop(self, "cache_dir")
        self.layout.prop(self, "extra_args")


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "mesh"


def _character_parts(obj):
    """(armature or None, character meshes) for the active object (an armature or a mesh)."""
    if obj.type == "ARMATURE":
        meshes = [c for c in obj.children_recursive if c.type == "MESH"]
        return obj, meshes
    arm = obj.find_armature() if obj.type == "MESH" else None
    return arm, [obj]


def _select_only(objs):
    for o in list(bpy.context.view_layer.objects):
        if o is not None:
            o.select_set(False)
    for o in objs:
        o.select_set(True)


def export_inputs(context, garments, character, folder):
    """Write garments (OBJ, y-up, one file each) and the character (GLB with its armature)."""
    arm, body = _character_parts(character)
    if not body:
        raise CLIError(f"{character.name}: the character has no mesh")
    paths = []
    for g in garments:
        _select_only([g])
        context.view_layer.objects.active = g
        p = os.path.join(folder, f"{_safe(g.name)}.obj")
        bpy.ops.wm.obj_export(filepath=p, export_selected_objects=True, apply_modifiers=True, export_materials=True,
                              export_uv=True, export_normals=True, forward_axis="NEGATIVE_Z", up_axis="Y")
        paths.append(p)
    _select_only(([arm] if arm else []) + body)
    cp = os.path.join(folder, f"{_safe(character.name)}.glb")
    bpy.ops.export_scene.gltf(filepath=cp, use_selection=True, export_format="GLB", export_yup=True,
                              export_animations=False, export_skins=True, export_apply=False)
    return paths, cp, arm


def import_result(context, glb, garments, arm, inputs):
    """Import the dressed GLB; keep the garment meshes, bound to ``arm`` (the user's armature)
    with the GLB's vertex groups, and give them the source garments' materials."""
    before = set(bpy.data.objects)
    mats_before = {m.name: m for m in bpy.data.materials}
    bpy.ops.import_scene.gltf(filepath=glb)
    new = [o for o in bpy.data.objects if o not in before]
    wanted = {_safe(g.name): g for g in garments}
    dressed, drop = [], []
    for o in new:
        src = wanted.get(o.name.split(".")[0]) if o.type == "MESH" else None
        (dressed if src is not None else drop).append((o, src))
    if not dressed:
        raise CLIError("the result holds no garment mesh")
    keep_rig = arm is None   # no armature of our own: keep the proxy skeleton the SDK rigged to
    out = []
    for o, src in dressed:
        mw = o.matrix_world.copy()
        target = arm if arm is not None else next((x for x, _ in drop if x.type == "ARMATURE"), None)
        o.parent = target
        if target is not None:
            o.matrix_parent_inverse = target.matrix_world.inverted()
        o.matrix_world = mw
        mod = next((m for m in o.modifiers if m.type == "ARMATURE"), None)
        if target is not None:
            mod = mod or o.modifiers.new("Armature", "ARMATURE")
            mod.object = target
        _take_materials(o, src, mats_before)
        o.name = f"{src.name}.dressed"
        o[KEY] = {"garments": [src.name], "inputs": inputs}
        out.append(o)
    for o, _ in drop:
        if keep_rig and o.type == "ARMATURE":
            o.name = "luiviton_proxy_rig"
            continue
        bpy.data.objects.remove(o, do_unlink=True)
    return out


def _take_materials(o, src, mats_before):
    """Slots named like a material that existed before the import get that material back; a
    single-material garment keeps its material whatever the result called it."""
    slots = o.data.materials
    src_mats = [m for m in src.data.materials if m is not None]
    for i, m in enumerate(list(slots)):
        if m is not None and m.name.split(".")[0] in mats_before and m.name not in mats_before:
            slots[i] = mats_before[m.name.split(".")[0]]
    if len(src_mats) == 1:
        slots.clear()
        slots.append(src_mats[0])


class _Job:
    """A CLI run on a worker thread; events are passed to the UI thread through a queue."""

    def __init__(self, cmd, env):
        self.events = queue.Queue()
        self.result = self.error = None
        self.cancel = False
        self.thread = threading.Thread(target=self._run, args=(cmd, env), daemon=True)
        self.thread.start()

    def _run(self, cmd, env):
        try:
            self.result = run_cli(cmd, self.events.put, env, lambda: self.cancel)
        except CLIError as e:
            self.error = str(e)


class _RunBase:
    """Shared by Dress and Resize: start the CLI, follow its events, import the result."""

    _job = _timer = None

    def _env(self, context):
        env = dict(os.environ)
        cache = bpy.path.abspath(_prefs(context).cache_dir) if _prefs(context).cache_dir else ""
        if cache:
            env["LUIVITON_CACHE"] = cache
        return env

    def _settings(self, context):
        s = context.scene.luiviton
        return dict(quality=s.quality, frames=s.frames, static_frames=s.static_frames,
                    correspondence=s.correspondence, material=s.material,
                    extra=_prefs(context).extra_args.split())

    def execute(self, context):
        """Blocking run (background mode, scripts and tests)."""
        try:
            self._prepare(context)
            result = run_cli(self._cmd, lambda ev: self._show(context, ev), self._env(context))
            return self._finish(context, result)
        except CLIError as e:
            return self._fail(str(e))

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            self._prepare(context)
        except CLIError as e:
            return self._fail(str(e))
        self._job = _Job(self._cmd, self._env(context))
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel = True
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        while not self._job.events.empty():
            self._show(context, self._job.events.get())
        if self._job.thread.is_alive():
            return {"RUNNING_MODAL"}
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        if self._job.error:
            return self._fail(self._job.error)
        return self._finish(context, self._job.result)

    def _show(self, context, ev):
        text = progress_text(ev)
        if text is None:
            return
        context.scene.luiviton.status = text
        if bpy.app.background:
            print(text, flush=True)   # scripts and CI logs see the progress too
        if ev.get("event") == "frames":
            context.window_manager.progress_update(int(100 * ev["fraction"]))
        if context.workspace is not None and not bpy.app.background:
            context.workspace.status_text_set(text)

    def _fail(self, message):
        self.report({"ERROR"}, message.splitlines()[0] if message else "LUIVITON failed")
        bpy.context.scene.luiviton.status = f"LUIVITON: {message}"
        return {"CANCELLED"}


class LUIVITON_OT_dress(_RunBase, bpy.types.Operator):
    """Dress the selected garment mesh(es) onto the active character (mesh or armature)"""

    bl_idname = "luiviton.dress"
    bl_label = "Dress"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        a = context.active_object
        return a is not None and a.type in ("MESH", "ARMATURE") and len(context.selected_objects) >= 2

    def _prepare(self, context):
        character = context.active_object
        arm, body = _character_parts(character)
        garments = [o for o in context.selected_objects if o.type == "MESH" and o is not character
                    and o not in body]
        if not garments:
            raise CLIError("select the garment mesh(es), then the character (active) last")
        folder = tempfile.mkdtemp(prefix="luiviton-")
        gpaths, cpath, arm = export_inputs(context, garments, character, folder)
        self._garments, self._arm = garments, arm
        self._inputs = {"garments": gpaths, "character": cpath, "folder": folder,
                        "armature": arm.name if arm else "", "sources": [g.name for g in garments]}
        self._cmd = dress_command(_prefs(context).cli, gpaths, cpath, os.path.join(folder, "out"),
                                  **self._settings(context))

    def _finish(self, context, result):
        glb = result.get("outputs", {}).get("glb")
        if not glb:
            return self._fail("the result has no GLB output")
        dressed = import_result(context, glb, self._garments, self._arm, self._inputs)
        for g in self._garments:
            g.hide_set(True)   # the dressed copy replaces it in the view; the source is kept
        _select_only(dressed)
        context.view_layer.objects.active = dressed[0]
        ip = result.get("metrics", {}).get("interpenetration_ratio")
        msg = f"dressed {len(dressed)} garment(s)" + (f", interpenetration {100 * ip:.2f} %" if ip is not None else "")
        context.scene.luiviton.status = f"LUIVITON: {msg}"
        self.report({"INFO"}, msg)
        return {"FINISHED"}


class LUIVITON_OT_resize(_RunBase, bpy.types.Operator):
    """Re-fit the active dressed garment with the Size slider (only the cloth stage re-runs)"""

    bl_idname = "luiviton.resize"
    bl_label = "Resize"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        a = context.active_object
        return a is not None and KEY in a

    def _prepare(self, context):
        self._old = context.active_object
        inputs = self._old[KEY]["inputs"].to_dict()
        missing = [p for p in inputs["garments"] + [inputs["character"]] if not os.path.isfile(p)]
        if missing:
            raise CLIError(f"Resize needs the files of the Dress run: {missing[0]} is gone; Dress again")
        self._inputs = inputs
        self._garments = [bpy.data.objects[n] for n in inputs["sources"] if n in bpy.data.objects]
        if len(self._garments) != len(inputs["sources"]):
            raise CLIError("a source garment of this result was deleted; Dress again")
        self._arm = bpy.data.objects.get(inputs["armature"]) if inputs["armature"] else None
        out = os.path.join(inputs["folder"], f"resize_{context.scene.luiviton.size:.3f}")
        self._cmd = dress_command(_prefs(context).cli, inputs["garments"], inputs["character"], out,
                                  resize=context.scene.luiviton.size, **self._settings(context))

    def _finish(self, context, result):
        glb = result.get("outputs", {}).get("glb")
        if not glb:
            return self._fail("the result has no GLB output")
        old = [o for o in bpy.data.objects if KEY in o and o[KEY]["inputs"]["folder"] == self._inputs["folder"]]
        dressed = import_result(context, glb, self._garments, self._arm, self._inputs)
        for o in old:
            bpy.data.objects.remove(o, do_unlink=True)
        context.view_layer.update()
        for o in dressed:
            o[KEY + "_size"] = context.scene.luiviton.size
        _select_only(dressed)
        context.view_layer.objects.active = dressed[0]
        self.report({"INFO"}, f"resized to {context.scene.luiviton.size:.2f}")
        return {"FINISHED"}


class LuivitonSettings(bpy.types.PropertyGroup):
    size: FloatProperty(name="Size", default=1.0, min=0.5, max=2.0, soft_min=0.8, soft_max=1.3, step=1,
                        description="garment size factor for Resize (1.05 = 5 % larger)")
    quality: EnumProperty(name="Quality", default="standard",
                          items=[("draft", "Draft", "about half the solver work"), ("standard", "Standard", ""),
                                 ("high", "High", "")])
    frames: IntProperty(name="Frames", default=30, min=2, max=500, description="transition frames (the SDK's default)")
    static_frames: IntProperty(name="Static frames", default=10, min=0, max=500, description="settling frames")
    correspondence: EnumProperty(name="Correspondence", default="auto",
                                 items=[("auto", "Networks", "the SDK's correspondence networks"),
                                        ("nearest", "Nearest point", "baseline without the networks (fast)")])
    material: StringProperty(name="Material", default="", description="fabric preset (empty: from the garment)")
    status: StringProperty(name="Status", default="")


class LUIVITON_PT_panel(bpy.types.Panel):
    bl_label = "LUIVITON"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "LUIVITON"

    def draw(self, context):
        s = context.scene.luiviton
        col = self.layout.column()
        col.label(text="Select garment(s), then the character")
        col.prop(s, "quality")
        col.prop(s, "frames")
        col.prop(s, "static_frames")
        col.prop(s, "correspondence")
        col.prop(s, "material")
        col.operator(LUIVITON_OT_dress.bl_idname, icon="MOD_CLOTH")
        col.separator()
        col.prop(s, "size", slider=True)
        col.operator(LUIVITON_OT_resize.bl_idname, icon="FULLSCREEN_ENTER")
        if s.status:
            col.label(text=s.status)


CLASSES = (LuivitonPreferences, LuivitonSettings, LUIVITON_OT_dress, LUIVITON_OT_resize, LUIVITON_PT_panel)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.luiviton = bpy.props.PointerProperty(type=LuivitonSettings)


def unregister():
    del bpy.types.Scene.luiviton
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
