"""Import a glTF/GLB in real Blender (the ``bpy`` module of .venv-blender) and report what came
through, as JSON on stdout. Run by tests/test_studio_outputs.py in a subprocess:

    .venv-blender/bin/python tests/blender_import.py FILE.glb

Reported per armature: bone rest heads (armature space x world, Blender's z-up frame); per mesh
object: vertex groups, modifiers (type, target object), materials (name, image textures that
feed them, with their pixel sizes), rest vertex positions (world, no modifiers) and posed
positions (world, modifiers evaluated at frame 0 of the scene).
"""
import json
import sys

import bpy


def material_report(mat):
    images = []
    if mat is not None and mat.use_nodes:
        for n in mat.node_tree.nodes:
            if n.type == "TEX_IMAGE" and n.image is not None:
                images.append({"name": n.image.name, "size": list(n.image.size),
                               "linked": any(link.is_valid for o in n.outputs for link in o.links)})
    return {"name": None if mat is None else mat.name, "images": images}


def main(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_scene.gltf(filepath=path)
    bpy.context.scene.frame_set(0)
    dg = bpy.context.evaluated_depsgraph_get()
    out = {"result": sorted(result), "armatures": {}, "meshes": {}, "actions": sorted(a.name for a in bpy.data.actions)}
    for ob in bpy.data.objects:
        if ob.type == "ARMATURE":
            out["armatures"][ob.name] = {
                "bones": {b.name: list(ob.matrix_world @ b.head_local) for b in ob.data.bones}}
        elif ob.type == "MESH":
            mw = ob.matrix_world
            ev = ob.evaluated_get(dg)
            em = ev.to_mesh()
            out["meshes"][ob.name] = {
                "vertex_groups": [g.name for g in ob.vertex_groups],
                "modifiers": [[m.type, getattr(getattr(m, "object", None), "name", None)] for m in ob.modifiers],
                "materials": [material_report(s.material) for s in ob.material_slots],
                "uv_layers": [u.name for u in ob.data.uv_layers],
                "rest": [list(mw @ v.co) for v in ob.data.vertices],
                "posed": [list(ev.matrix_world @ v.co) for v in em.vertices],
            }
            ev.to_mesh_clear()
    print("BLENDER_REPORT " + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
