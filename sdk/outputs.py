"""Writing a dressing result: seam-faithful OBJ, glTF scenes (GLB or .gltf), preview, manifest.

Dressed garments are written in the **character's** frame (its units and up axis), since that
is where they now sit.

* ``obj``: the garment's own file with only positions (and normals) changed; its material
  libraries and their textures are copied beside it, so ``mtllib`` still resolves.
* ``glb`` / ``gltf``: the character's glTF re-emitted as it was (nodes, meshes, materials,
  textures, skins, animations, extras) with each garment added as a mesh node bound to the
  character's own skin: same joint nodes, same inverse bind matrices. The garment's bind-space
  positions are the drape un-skinned with its transferred weights at the scene pose, so the
  skinned garment shows the drape and the rest pose puts it on the rest-pose character.
  One primitive per (OBJ group, material); MTL materials become glTF PBR materials.
* ``garment.glb`` / ``garment.gltf``: the garment alone, skinned to a copy of the character's
  skeleton (joint names, hierarchy, inverse bind matrices, the animations that drive it).
* ``rest_obj``: the garment in the character's bind pose, as OBJ.

A character without a skin gets the garment skinned to the fitted proxy's 24 joints in the
scene pose (named in the result's fallbacks).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from .errors import InvalidMeshError, OptionsError
from .io import save_mesh, write_bytes_atomic, write_text_atomic
from .io.gltf_write import GltfBuilder, read_source, simple_material, split_seams, uv_to_gltf
from .io.mtl import obj_material_library
from .io.paths import check_not_input, check_writable_dir
from .geometry import turned_y
from .mesh import vertex_normals
from .preview import BODY_RGB, GARMENT_RGB, preview_sheet, save_png
from .rig import GarmentSkin, dense_weights, transfer_weights, unskin

SCENE_FORMATS = ("glb", "gltf", "garment.glb", "garment.gltf")
FORMATS = ("obj",) + SCENE_FORMATS


@dataclass
class GarmentRig:
    """One garment's skin and its bind-space positions (file frame; residual in metres)."""

    skin: GarmentSkin
    bind: np.ndarray
    residual: np.ndarray


@dataclass
class Rig:
    """How the garments are rigged: to the character's skin ``skin_index`` of its glTF, or to
    the fitted proxy's ``skeleton`` (names, parents, world (J,4,4) in the file frame)."""

    source: str
    garments: list
    joint_names: list
    skin_index: int | None = None
    skeleton: dict | None = None


def _is_gltf(path: str | None) -> bool:
    return bool(path) and path.lower().endswith((".glb", ".gltf"))


def _rigid_frames(world: np.ndarray) -> np.ndarray:
    """Joint frames (J,4,4) an engine can read as translation/rotation/scale: the fit's per-axis
    scale s sheared the joints' local matrices, which glTF forbids (NODE_MATRIX_NON_TRS). Each
    frame keeps its origin and gets the nearest rotation times the frames' common uniform scale;
    the bind pose is the current pose, so skinned at bind the garment is unchanged."""
    out = np.array(world, np.float64)
    u, _, vt = np.linalg.svd(out[:, :3, :3])
    r = u @ vt
    r[np.linalg.det(r) < 0] *= -1.0
    out[:, :3, :3] = r * np.cbrt(np.abs(np.linalg.det(out[:, :3, :3])))[:, None, None]
    return out


def rig_garments(result) -> Rig:
    """Skin every dressed garment and un-skin its drape into the skeleton's bind space.

    With a character skin: closest-point transfer from the character + inpainting, skeleton =
    the character's joints, bind pose = the character's (its inverse bind matrices). Without one:
    the same transfer from the fitted proxy+D, skeleton = the proxy's 24 joints, bind pose =
    the scene pose.
    """
    ch = result.character.mesh
    frame = ch.frame
    allv = np.concatenate(result.vertices)
    offs = np.cumsum([0] + [len(v) for v in result.vertices])
    allf = np.concatenate([g.faces + o for g, o in zip(result.garments, offs[:-1])])
    skeleton = None
    if ch.skin is not None:
        sk = ch.skin
        W = dense_weights(sk.joints, sk.weights, len(sk.joint_names))
        skin = transfer_weights(allv, allf, ch.vertices, ch.faces, W, sk.joint_names, source="character")
        # bind space -> scene, as an engine computes it from the file
        mats = sk.joint_world_rest @ sk.inverse_bind
    else:
        body = result.body
        fit = result.character_fit
        out = body.forward(fit.theta_b, fit.beta_b, fit.transl, fit.d, fit.s)
        skin = transfer_weights(allv, allf, out.vertices, body.faces, sp.csr_matrix(body.weights),
                                list(body.joint_names), source="proxy")
        # joint frames of the fitted proxy, mapped to the character's file frame
        T = np.diag(np.append(np.asarray(fit.s, np.float64), 1.0)) @ np.asarray(out.transforms, np.float64)
        T[:, :3, 3] += fit.transl
        F = np.eye(4)
        # the fit is in the frame the stages saw: the character turned to +z (DressResult.facing_yaw_deg)
        F[:3, :3] = frame.R.T / frame.scale @ turned_y(np.eye(3), result.facing_yaw_deg).T
        world = _rigid_frames(F @ T)
        skeleton = {"names": list(body.joint_names), "parents": np.asarray(body.parents), "world": world}
        mats = world @ np.linalg.inv(world).astype(np.float32)
    rigs = []
    for v, a, b in zip(result.vertices, offs[:-1], offs[1:]):
        gs = GarmentSkin(skin.joints[a:b], skin.weights[a:b], skin.reliable[a:b], skin.source, skin.joint_names)
        bind, res = unskin(frame.to_file(v), gs.joints, gs.weights, mats)
        rigs.append(GarmentRig(skin=gs, bind=bind, residual=res * frame.scale))
    return Rig(source=skin.source, garments=rigs, joint_names=list(skin.joint_names),
               skin_index=ch.skin.index if ch.skin is not None else None, skeleton=skeleton)


class _Materials:
    """glTF materials for one mesh's ``material_names``, created on first use."""

    def __init__(self, builder: GltfBuilder, mesh, rgba, textured: bool, warnings: list):
        self.b, self.mesh, self.rgba, self.textured = builder, mesh, rgba, textured
        self.cache: dict = {}
        self.gltf = read_source(mesh.source) if _is_gltf(mesh.source) and mesh.material_names else None
        self.lib = None
        if self.gltf is None and mesh.material_names:
            self.lib = obj_material_library(mesh)
            _warn(warnings, self.lib.warnings)

    def __call__(self, k: int) -> int:
        if k in self.cache:
            return self.cache[k]
        if self.gltf is not None and k >= 0:
            idx = self.b.copy_material(self.gltf, k, self.cache) if self.textured else \
                self.b.add_material(_untextured(self.gltf.js["materials"][k]))
        else:
            name = self.mesh.material_names[k] if k >= 0 else self.mesh.name
            spec = self.lib.materials.get(name) if self.lib is not None and k >= 0 else None
            idx = self.b.add_material(self._pbr(spec) if spec is not None else simple_material(name, self.rgba))
        self.cache[k] = idx
        return idx

    def _pbr(self, spec) -> dict:
        pbr = {"baseColorFactor": [float(c) for c in spec.base_color],
               "metallicFactor": float(spec.metallic), "roughnessFactor": float(spec.roughness)}
        m = {"name": spec.name, "pbrMetallicRoughness": pbr, "doubleSided": True}
        if spec.base_color_texture and self.textured:
            pbr["baseColorTexture"] = {"index": self._texture(spec.base_color_texture)}
        if spec.normal_texture and self.textured:
            m["normalTexture"] = {"index": self._texture(spec.normal_texture)}
            if spec.normal_scale != 1.0:
                m["normalTexture"]["scale"] = float(spec.normal_scale)
        if spec.base_color[3] < 1.0:
            m["alphaMode"] = "BLEND"
        return m

    def _texture(self, path: str) -> int:
        with open(path, "rb") as f:
            return self.b.add_texture(f.read(), os.path.basename(path))


def _untextured(mat: dict) -> dict:
    """A material without texture references (for a primitive that has no UVs)."""
    m = json.loads(json.dumps(mat))
    for k in ("normalTexture", "occlusionTexture", "emissiveTexture", "extensions"):
        m.pop(k, None)
    for k in ("baseColorTexture", "metallicRoughnessTexture"):
        m.get("pbrMetallicRoughness", {}).pop(k, None)
    return m


def add_surface(b: GltfBuilder, mesh, P: np.ndarray, rgba, warnings: list, skin: int | None = None,
                gskin: GarmentSkin | None = None) -> int:
    """``mesh`` at file-frame positions ``P`` as one mesh node: UV seams split, one primitive
    per (group, material) in order of first use (the group name in the primitive's extras),
    ``_SOURCE_INDEX`` mapping every written vertex to its input vertex."""
    src, faces, uv = split_seams(mesh)
    uv = uv_to_gltf(mesh, uv)
    mats = _Materials(b, mesh, rgba, uv is not None, warnings)
    g = mesh.face_group if mesh.face_group is not None else np.zeros(mesh.n_faces, np.int64)
    m = mesh.face_material if mesh.face_material is not None else np.full(mesh.n_faces, -1, np.int64)
    key = g.astype(np.int64) * (len(mesh.material_names) + 1) + (m.astype(np.int64) + 1)
    _, first = np.unique(key, return_index=True)
    first = np.sort(first)
    material = [mats(int(m[f0])) for f0 in first]
    N = vertex_normals(P, mesh.faces)[src]
    # normal maps need a tangent frame; engines would each generate their own otherwise
    bumpy = any("normalTexture" in b.js["materials"][k] for k in material)
    T = uv_tangents(P[src], N, uv, faces) if bumpy else None
    prims = []
    for f0, mat in zip(first, material):
        # each primitive its own vertices (as exporters write them; border vertices repeat)
        used, local = np.unique(faces[key == key[f0]], return_inverse=True)
        sub = lambda a: None if a is None else a[used]  # noqa: E731
        attrs = b.add_attributes(P[src[used]], N[used], sub(uv), src[used],
                                 None if gskin is None else gskin.joints[src[used]],
                                 None if gskin is None else gskin.weights[src[used]], tangents=sub(T))
        prim = {"attributes": attrs, "indices": b.add_indices(local.reshape(-1, 3)), "material": mat, "mode": 4}
        if mesh.face_group is not None and mesh.group_names:
            prim["extras"] = {"group": mesh.group_names[int(g[f0])]}
        prims.append(prim)
    return b.add_mesh(mesh.name, prims, skin=skin)


def uv_tangents(P: np.ndarray, N: np.ndarray, uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(M,4) unit tangents along +u with the bitangent sign in w (glTF: B = w · N × T), from
    area-weighted per-face UV derivatives; where UVs are degenerate any unit vector ⟂ N."""
    e1, e2 = P[faces[:, 1]] - P[faces[:, 0]], P[faces[:, 2]] - P[faces[:, 0]]
    d1, d2 = uv[faces[:, 1]] - uv[faces[:, 0]], uv[faces[:, 2]] - uv[faces[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    r = np.where(np.abs(det) > 1e-20, 1.0 / np.where(det == 0, 1.0, det), 0.0)[:, None]
    ft, fb = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r, (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r
    T, B = np.zeros_like(P), np.zeros_like(P)
    for k in range(3):
        np.add.at(T, faces[:, k], ft)
        np.add.at(B, faces[:, k], fb)
    n = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-30)
    T -= n * (n * T).sum(1, keepdims=True)
    weak = np.linalg.norm(T, axis=1) < 1e-12
    if weak.any():  # any direction perpendicular to the normal
        axis = np.where(np.abs(n[weak, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        T[weak] = np.cross(n[weak], axis)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    w = np.where((np.cross(n, T) * B).sum(1) < 0, -1.0, 1.0)
    return np.concatenate([T, w[:, None]], axis=1)


def build_scene(result, rig: Rig | None, garment_only: bool, warnings: list) -> GltfBuilder:
    """The dressed scene (or the garments alone) as a glTF document, in the character's frame."""
    ch = result.character.mesh
    src = read_source(ch.source) if _is_gltf(ch.source) else None
    if src is not None and ch.skin is not None:
        sks = src.js.get("skins", [])
        if ch.skin.index >= len(sks) or len(sks[ch.skin.index]["joints"]) != len(ch.skin.joint_names):
            raise InvalidMeshError(f"{ch.source}: the character file changed since it was loaded")
    b = GltfBuilder(None if garment_only else src)
    if src is None and not garment_only:  # a character from OBJ/PLY: as a static mesh
        add_surface(b, ch, ch.frame.to_file(ch.vertices), BODY_RGB + (1.0,), warnings)
    skin = None
    if rig is not None and rig.source == "character":
        skin = rig.skin_index
        if garment_only:
            skin, remap = b.copy_skin(src, rig.skin_index)
            b.copy_animations(src, remap)
    elif rig is not None:
        skin = b.add_skeleton(rig.skeleton["names"], rig.skeleton["parents"], rig.skeleton["world"])
    for i, (g, v) in enumerate(zip(result.garments, result.vertices)):
        mesh = replace(g.mesh, frame=ch.frame)
        gr = rig.garments[i] if rig is not None else None
        P = gr.bind if gr is not None else ch.frame.to_file(v)
        add_surface(b, mesh, P, GARMENT_RGB[i % len(GARMENT_RGB)] + (1.0,), warnings, skin,
                    gr.skin if gr is not None else None)
    return b


def _copy_sidecars(mesh, out_dir: str, warnings: list) -> list:
    """Copy an OBJ's material libraries and textures beside its output (same relative paths,
    so the re-emitted ``mtllib`` line and the .mtl's texture names resolve)."""
    lib = obj_material_library(mesh)
    _warn(warnings, lib.warnings)
    out = []
    for rel, p in lib.files:
        dst = os.path.join(out_dir, rel)
        if os.path.realpath(dst) == os.path.realpath(p):
            continue  # writing into the garment's own folder: the file is already there
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        with open(p, "rb") as f:
            write_bytes_atomic(dst, f.read())
        out.append(dst)
    return out


def _warn(warnings: list, new: list) -> None:
    warnings.extend(w for w in new if w not in warnings)


def _resolve_formats(formats, garment_only: bool) -> tuple:
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise OptionsError(f"formats: {bad} not among {list(FORMATS)}")
    if garment_only:  # the scene formats hold the garment alone
        formats = [f if f not in ("glb", "gltf") else f"garment.{f}" for f in formats]
    return tuple(dict.fromkeys(formats))


def rig_report(result, rig: Rig | None) -> dict:
    """What the manifest says about the output's frame and rig."""
    ch = result.character.mesh
    rep = {"units": ch.frame.unit, "up_axis": ch.frame.up}
    if rig is None:
        return rep
    res = np.concatenate([g.residual for g in rig.garments])
    rep["rig"] = {
        "skeleton": rig.source, "joints": len(rig.joint_names),
        "bind_pose": "the character's (its inverse bind matrices)" if rig.source == "character"
        else "the scene pose (fitted proxy skeleton)",
        "skin": (ch.source if rig.source == "character" else "proxy") + (
            f"#skins/{rig.skin_index}" if rig.skin_index is not None else ""),
        "unskin_residual_max_m": float(res.max()) if len(res) else 0.0,
        "unskin_residual_mean_m": float(res.mean()) if len(res) else 0.0,
    }
    return rep


def write_outputs(result, out_dir: str, formats=("obj", "glb"), rigged: bool = True,
                  preview: str | bool = True, stem: str | None = None, garment_only: bool = False,
                  rest_obj: bool = False) -> dict:
    """Write the result under ``out_dir``; returns {kind: path} (also in result.json).

    formats: any of ``obj``, ``glb``, ``gltf`` (dressed scene), ``garment.glb``,
    ``garment.gltf`` (garment alone on the character's skeleton). garment_only: write the
    scene formats as their garment-only kind. rest_obj: also the garment in the bind pose
    (``<stem>.rest.obj``). rigged=False: garments static in the scene pose, no skin.
    """
    formats = _resolve_formats(formats, garment_only)
    check_writable_dir(out_dir, "output")  # a file or read-only folder: OptionsError, not OSError
    ch = result.character.mesh
    stem = stem or f"{'+'.join(g.mesh.name for g in result.garments)}_on_{ch.name}"
    many = len(result.garments) > 1
    inputs = [g.mesh.source for g in result.garments] + [ch.source]  # never written over (real paths)
    if isinstance(preview, str):
        check_not_input(preview, inputs, "preview")  # before anything is written
    outputs, fallbacks, warnings = {}, [], []  # the outputs' own, added to the manifest only
    meshes = [replace(g.mesh, frame=ch.frame) for g in result.garments]
    if "obj" in formats:
        for m, v in zip(meshes, result.vertices):
            p = os.path.join(out_dir, f"{stem}.{m.name}.obj" if many else f"{stem}.obj")
            check_not_input(p, inputs)
            outputs[f"obj:{m.name}" if many else "obj"] = save_mesh(m, p, vertices=v)
            _copy_sidecars(m, out_dir, warnings)
    scenes = [f for f in formats if f in SCENE_FORMATS]
    rig = None
    if rigged and (scenes or rest_obj):
        rig = rig_garments(result)
        if rig.source == "proxy":
            fallbacks.append("rig: character has no skin; garment skinned to the fitted proxy skeleton")
    for f in scenes:
        b = build_scene(result, rig, f.startswith("garment."), warnings)
        p = os.path.join(out_dir, f"{stem}.{f}")
        check_not_input(p, inputs)
        b.write(p)
        outputs[f] = p
    if rest_obj and rig is not None:
        for m, gr in zip(meshes, rig.garments):
            p = os.path.join(out_dir, f"{stem}.{m.name}.rest.obj" if many else f"{stem}.rest.obj")
            check_not_input(p, inputs)
            outputs[f"rest_obj:{m.name}" if many else "rest_obj"] = save_mesh(m, p, vertices=ch.frame.to_internal(gr.bind))
    if preview:
        p = preview if isinstance(preview, str) else os.path.join(out_dir, f"{stem}.preview.png")
        outputs["preview"] = save_png(render_preview(result), p)
    manifest = result.manifest(outputs, fallbacks)
    manifest["warnings"] += [w for w in warnings if w not in manifest["warnings"]]
    manifest.update(rig_report(result, rig))
    mp = os.path.join(out_dir, f"{stem}.result.json")
    check_not_input(mp, inputs)
    outputs["manifest"] = mp
    manifest["outputs"] = outputs
    write_text_atomic(mp, json.dumps(manifest, indent=1))
    return outputs


def render_preview(result, size: int = 320) -> np.ndarray:
    """Row 1: the garments as given, around the proxy fitted inside them (what the SDK understood).
    Row 2: the dressed character."""
    body = result.body
    gfit = result.garment_fit
    proxy_in = gfit.vertices(body)
    before = [(proxy_in, body.faces, BODY_RGB)] + [
        (g.vertices, g.faces, GARMENT_RGB[i % len(GARMENT_RGB)]) for i, g in enumerate(result.garments)]
    ch = result.character
    after = [(ch.vertices, ch.faces, BODY_RGB)] + [
        (v, g.faces, GARMENT_RGB[i % len(GARMENT_RGB)]) for i, (g, v) in enumerate(zip(result.garments, result.vertices))]
    top = preview_sheet([before], size)
    bottom = preview_sheet([after], size)
    return np.concatenate([top, bottom], axis=0)
