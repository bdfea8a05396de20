"""Headless check of the add-on in Blender-as-a-module (bpy from PyPI):

    .venv-blender/bin/python plugins/blender/tests/headless.py LUIVITON_CLI OUT_JSON [CLI options]

Installs the add-on from its zip, enables it, imports the bundled demo character (GLB) and
garment (OBJ), runs Dress (the given fast CLI options), checks the new object (parented to the
armature, Armature modifier, one vertex group per bone, a material), then Resize with the Size
slider at 1.1. Writes what it saw to OUT_JSON; exits non-zero on the first failed check.
"""
import json
import os
import sys
import tempfile

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))

def _build_zip_module():
    # by file, not sys.path: the add-on must come from the installed zip, not the source folder
    import importlib.util

    spec = importlib.util.spec_from_file_location("luiviton_build_zip", os.path.join(HERE, "..", "build_zip.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


build = _build_zip_module().build

cli, out_json = sys.argv[1], sys.argv[2]
quality, frames, static, corr = sys.argv[3:7]
seen = {}


def check(cond, what):
    seen.setdefault("checks", []).append(what)
    if not cond:
        seen["failed"] = what
        json.dump(seen, open(out_json, "w"), indent=1)
        sys.exit(f"FAILED: {what}")


bpy.ops.wm.read_factory_settings(use_empty=True)
zip_path = build(os.path.join(tempfile.mkdtemp(), "luiviton_blender.zip"))
bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="luiviton_blender")
import luiviton_blender  # noqa: E402

seen["addon_file"] = luiviton_blender.__file__
check(os.path.realpath(luiviton_blender.__file__).startswith(os.path.realpath(bpy.utils.user_resource("SCRIPTS"))),
      "the add-on runs from its installed zip")
prefs = bpy.context.preferences.addons["luiviton_blender"].preferences
prefs.cli = cli

bpy.ops.import_scene.gltf(filepath=os.path.join(ROOT, "sdk", "assets", "demo_character.glb"))
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
bpy.ops.wm.obj_import(filepath=os.path.join(ROOT, "sdk", "assets", "demo_tshirt.obj"), forward_axis="NEGATIVE_Z",
                      up_axis="Y")
shirt = next(o for o in bpy.data.objects if o.type == "MESH" and "tshirt" in o.name.lower())
seen["bones"] = len(arm.data.bones)

s = bpy.context.scene.luiviton
s.quality, s.frames, s.static_frames, s.correspondence = quality, int(frames), int(static), corr
for o in bpy.context.view_layer.objects:
    o.select_set(False)
shirt.select_set(True)
arm.select_set(True)
bpy.context.view_layer.objects.active = arm
before = set(bpy.data.objects)
r = bpy.ops.luiviton.dress()
seen["dress"] = sorted(r)
seen["status"] = s.status
check(r == {"FINISHED"}, f"Dress finished ({s.status})")
new = [o for o in bpy.data.objects if o not in before]
seen["new_objects"] = [o.name for o in new]
check(len(new) == 1 and new[0].type == "MESH", "exactly one new mesh object (the dressed shirt)")
d = new[0]
mod = [m for m in d.modifiers if m.type == "ARMATURE"]
check(d.parent is arm, "parented to the character's armature")
check(len(mod) == 1 and mod[0].object is arm, "Armature modifier on the character's armature")
groups = {g.name for g in d.vertex_groups}
seen["vertex_groups"] = len(groups)
check(len(groups) >= 10 and groups <= {b.name for b in arm.data.bones}, "vertex groups named after its bones")
check(len(d.data.vertices) >= len(shirt.data.vertices), "all garment vertices (seams split, none lost)")
check(len(d.data.materials) >= 1 and d.data.materials[0] is shirt.data.materials[0], "the garment's own material")


def world_box(obj):
    """World bounding box of the evaluated (deformed) mesh."""
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    pts = [ev.matrix_world @ v.co for v in ev.to_mesh().vertices]
    lo = [min(p[i] for p in pts) for i in range(3)]
    hi = [max(p[i] for p in pts) for i in range(3)]
    ev.to_mesh_clear()
    return lo, hi


body = next(o for o in bpy.data.objects if o.type == "MESH" and o.parent is arm and "luiviton" not in o.keys())
(dlo, dhi), (blo, bhi) = world_box(d), world_box(body)
seen["dressed_box"], seen["character_box"] = [dlo, dhi], [blo, bhi]
check(all(blo[i] - 0.1 <= dlo[i] and dhi[i] <= bhi[i] + 0.1 for i in range(3)),
      "the dressed garment sits on the character (within its bounding box + 10 cm)")

s.size = 1.1
bpy.context.view_layer.objects.active = d
r = bpy.ops.luiviton.resize()
seen["resize"] = sorted(r)
check(r == {"FINISHED"}, f"Resize finished ({s.status})")
dressed = [o for o in bpy.data.objects if "luiviton" in o.keys()]
check(len(dressed) == 1, "Resize replaced the dressed object")
e = dressed[0]
seen["resized_size"] = e.get("luiviton_size")
check(abs(e.get("luiviton_size", 0) - 1.1) < 1e-6 and e.parent is arm, "resized object, still on the armature")
check(any(m.type == "ARMATURE" and m.object is arm for m in e.modifiers), "resized object keeps its Armature modifier")

# a bad option comes back as one error report, nothing imported
shirt.hide_set(False)
for o in bpy.context.view_layer.objects:
    o.select_set(False)
shirt.select_set(True)
arm.select_set(True)
bpy.context.view_layer.objects.active = arm
n = len(bpy.data.objects)
prefs.extra_args = "--material unobtainium"
try:
    r = bpy.ops.luiviton.dress()
except RuntimeError as err:       # operators that report ERROR raise in background mode
    r = {"CANCELLED"}
    seen["error_report"] = str(err).strip().splitlines()[-1]
check(r == {"CANCELLED"} and len(bpy.data.objects) == n, "a failing CLI run imports nothing")
seen["ok"] = True
json.dump(seen, open(out_json, "w"), indent=1)
print("headless add-on test: OK")
