"""Writing a dressing result: seam-faithful OBJ, GLB (optionally rigged), preview PNG, manifest.

Dressed garments are written in the **character's** frame (its units and up axis), since that
is where they now sit. OBJ output re-emits the garment's own file with only positions (and
normals) changed; GLB output splits UV seams and stores ``_SOURCE_INDEX`` per vertex.
"""
from __future__ import annotations

import json
import os
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from .io import save_mesh, split_seams, write_glb, write_text_atomic
from .io.paths import check_not_input, check_writable_dir
from .mesh import vertex_normals
from .preview import BODY_RGB, GARMENT_RGB, preview_sheet, save_png
from .rig import GarmentSkin, dense_weights, transfer_weights


def rig_garments(result) -> tuple[list, dict, str]:
    """Skin every dressed garment. Returns (skins, skeleton dict for write_glb, source).

    With a character skin: closest-point transfer from the character + inpainting, skeleton =
    the character's joints. Without one: the same transfer from the fitted proxy+D, skeleton =
    the proxy's 24 joints in the fitted pose (named as such in the result's fallbacks).
    """
    ch = result.character.mesh
    frame = ch.frame
    allv = np.concatenate(result.vertices)
    allf = np.concatenate([g.faces + o for g, o in zip(result.garments, np.cumsum([0] + [len(v) for v in result.vertices])[:-1])])
    if ch.skin is not None:
        sk = ch.skin
        W = dense_weights(sk.joints, sk.weights, len(sk.joint_names))
        skin = transfer_weights(allv, allf, ch.vertices, ch.faces, W, sk.joint_names, source="character")
        skeleton = {"names": sk.joint_names, "parents": sk.joint_parents, "world": sk.joint_world_rest}
    else:
        body = result.state["body"]
        fit = result.state["character_fit"]
        out = body.forward(fit.theta_b, fit.beta_b, fit.transl, fit.d, fit.s)
        W = sp.csr_matrix(body.weights)
        skin = transfer_weights(allv, allf, out.vertices, body.faces, W, list(body.joint_names), source="proxy")
        # joint frames of the fitted proxy, mapped to the character's file frame
        T = np.asarray(out.transforms, np.float64).copy()
        S = np.diag(np.append(np.asarray(fit.s, np.float64), 1.0))
        T = S @ T
        T[:, :3, 3] += fit.transl
        F = np.eye(4)
        F[:3, :3] = frame.R.T / frame.scale
        skeleton = {"names": list(body.joint_names), "parents": np.asarray(body.parents), "world": F @ T}
    skins, o = [], 0
    for v in result.vertices:
        n = len(v)
        skins.append(GarmentSkin(skin.joints[o:o + n], skin.weights[o:o + n], skin.reliable[o:o + n],
                                 skin.source, skin.joint_names))
        o += n
    return skins, skeleton, skin.source


def write_outputs(result, out_dir: str, formats=("obj", "glb"), rigged: bool = True,
                  preview: str | bool = True, stem: str | None = None) -> dict:
    """Write the result under ``out_dir``; returns {kind: path} (also in result.json)."""
    check_writable_dir(out_dir, "output")  # a file or read-only folder: OptionsError, not OSError
    ch = result.character.mesh
    stem = stem or f"{'+'.join(g.mesh.name for g in result.garments)}_on_{ch.name}"
    inputs = [g.mesh.source for g in result.garments] + [ch.source]  # never written over (real paths)
    if isinstance(preview, str):
        check_not_input(preview, inputs, "preview")  # before anything is written
    outputs = {}
    meshes = [replace(g.mesh, frame=ch.frame) for g in result.garments]
    if "obj" in formats:
        for i, (m, v) in enumerate(zip(meshes, result.vertices)):
            p = os.path.join(out_dir, f"{stem}.{m.name}.obj" if len(meshes) > 1 else f"{stem}.obj")
            check_not_input(p, inputs)
            outputs[f"obj:{m.name}" if len(meshes) > 1 else "obj"] = save_mesh(m, p, vertices=v)
    if "glb" in formats:
        skins = skeleton = None
        if rigged:
            skins, skeleton, src = rig_garments(result)
            if src == "proxy":
                result.log.fallbacks.append("rig: character has no skin; garment skinned to the fitted proxy skeleton")
        parts = []
        if rigged and ch.skin is not None:
            P = ch.frame.to_file(ch.vertices)
            # the character itself, bound to its own skeleton in the current pose
            parts.append({"name": ch.name, "vertices": P, "faces": ch.faces, "rgba": BODY_RGB + (1.0,),
                          "normals": ch.frame.directions_to_file(vertex_normals(ch.vertices, ch.faces)),
                          "joints": ch.skin.joints, "weights": ch.skin.weights})
        for i, (m, v) in enumerate(zip(meshes, result.vertices)):
            src_idx, faces, uv = split_seams(m)
            part = {"name": m.name, "vertices": ch.frame.to_file(v)[src_idx], "faces": faces, "uvs": uv,
                    "normals": ch.frame.directions_to_file(vertex_normals(v, m.faces))[src_idx],
                    "source_index": src_idx, "rgba": GARMENT_RGB[i % len(GARMENT_RGB)] + (1.0,)}
            if skins is not None:
                part["joints"], part["weights"] = skins[i].joints[src_idx], skins[i].weights[src_idx]
            parts.append(part)
        # bind pose = the current pose: inverse bind matrices from the joints' world frames
        p = os.path.join(out_dir, f"{stem}.glb")
        check_not_input(p, inputs)
        write_glb(p, parts, skeleton=skeleton)
        outputs["glb"] = p
    if preview:
        p = preview if isinstance(preview, str) else os.path.join(out_dir, f"{stem}.preview.png")
        outputs["preview"] = save_png(render_preview(result), p)
    manifest = result.manifest(outputs)
    mp = os.path.join(out_dir, f"{stem}.result.json")
    check_not_input(mp, inputs)
    outputs["manifest"] = mp
    manifest["outputs"] = outputs
    write_text_atomic(mp, json.dumps(manifest, indent=1))
    return outputs


def render_preview(result, size: int = 320) -> np.ndarray:
    """Row 1: the garments as given, around the proxy fitted inside them (what the SDK understood).
    Row 2: the dressed character."""
    body = result.state["body"]
    gfit = result.state["garment_fit"]
    proxy_in = gfit.vertices(body)
    before = [(proxy_in, body.faces, BODY_RGB)] + [
        (g.vertices, g.faces, GARMENT_RGB[i % len(GARMENT_RGB)]) for i, g in enumerate(result.garments)]
    ch = result.character
    after = [(ch.vertices, ch.faces, BODY_RGB)] + [
        (v, g.faces, GARMENT_RGB[i % len(GARMENT_RGB)]) for i, (g, v) in enumerate(zip(result.garments, result.vertices))]
    top = preview_sheet([before], size)
    bottom = preview_sheet([after], size)
    return np.concatenate([top, bottom], axis=0)
