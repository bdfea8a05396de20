"""Studio-style test assets, generated from the bundled demo assets (run in the tests, no files
committed):

* ``studio_character.glb``: the demo character re-rigged the way studios ship characters: bound
  in its rest pose (every joint's local rotation zeroed except the root's turn: a T-pose) and
  posed by its joint nodes (TRS) into the demo's walking pose, so its bind pose differs from
  its scene pose by up to ~0.4 m at the hands. Two primitives with two materials (``skin`` on
  head, neck and hands, ``suit`` elsewhere), each with its own embedded PNG texture, an
  ``Armature`` node above the joints, extras on nodes, mesh, skin and asset, and a 2-key
  animation on the left shoulder. Skinned at its scene pose it shows the demo character, so the
  demo drape (``tests/data/demo_drape.npz``) is a drape of it.
* ``studio_tshirt.obj`` (+ ``.mtl`` + ``textures/``): the demo t-shirt (same vertices, same
  order) with two OBJ groups (``body``, ``sleeves``) and two materials: ``print_cotton`` (Kd,
  Ns, ``map_Kd`` and ``map_Bump -bm``) and ``trim_rib`` (Kd only).
"""
from __future__ import annotations

import io
import os

import numpy as np
from PIL import Image
from scipy.spatial.transform import Rotation

from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT
from sdk.io.gltf import _local_matrix, read_gltf
from sdk.io.gltf_write import GltfBuilder, read_source
from sdk.rig import unskin

DRAPE = os.path.join(os.path.dirname(__file__), "data", "demo_drape.npz")
SKIN_JOINTS = (12, 15, 20, 21, 22, 23)  # neck, head, wrists, hands (SMPL order)


def png(rgb_fn, size: int = 64) -> bytes:
    """A small PNG whose pixel (x, y) colour is rgb_fn(x, y) (0-255)."""
    y, x = np.mgrid[0:size, 0:size]
    im = Image.fromarray(np.clip(rgb_fn(x, y), 0, 255).astype(np.uint8), "RGB")
    buf = io.BytesIO()
    im.save(buf, format="PNG")
    return buf.getvalue()


def checker(a, b, n=8):
    return lambda x, y: np.where((((x // n) + (y // n)) % 2)[..., None] == 0, a, b)


def _cyl_uv(V):
    c = V.mean(0)
    u = np.arctan2(V[:, 0] - c[0], V[:, 2] - c[2]) / (2 * np.pi) + 0.5
    v = 1.0 - (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])
    return np.stack([u, v], 1)


def studio_rig():
    """(joint node names, parents, scene locals (J,4,4), bind world (J,4,4), scene world) from the demo."""
    src = read_source(DEMO_CHARACTER)
    m = read_gltf(DEMO_CHARACTER)
    sk = m.skin
    nodes = src.js["nodes"]
    locals_ = np.stack([_local_matrix(nodes[j]) for j in src.js["skins"][0]["joints"]])
    bind_local = locals_.copy()
    bind_local[sk.joint_parents >= 0, :3, :3] = np.eye(3)  # rest pose: no joint rotation but the root's
    bind = np.zeros_like(bind_local)
    for j, p in enumerate(sk.joint_parents):  # parents come before children in this skeleton
        bind[j] = bind_local[j] if p < 0 else bind[p] @ bind_local[j]
    return m, locals_, bind


def make_studio_character(path: str) -> dict:
    """Write the studio character GLB; returns what the tests compare against (IBMs, bind-space
    positions per primitive, texture bytes, joint names)."""
    m, locals_, bind_world = studio_rig()
    sk = m.skin
    ibm = np.linalg.inv(bind_world).astype(np.float32)
    # bind-space vertices: the demo (scene pose) un-skinned with the new inverse bind matrices
    bind_v, _ = unskin(m.vertices, sk.joints, sk.weights, sk.joint_world_rest @ ibm.astype(np.float64))
    b = GltfBuilder()
    b.js["asset"]["copyright"] = "LUIVITON test asset"
    b.js["asset"]["extras"] = {"pipeline": "studio"}
    arm = b.add_root({"name": "Armature", "extras": {"rig": "demo24"}})
    base = len(b.js["nodes"])
    for j, name in enumerate(sk.joint_names):
        L = locals_[j]
        b.js["nodes"].append({"name": name, "translation": L[:3, 3].tolist(),
                              "rotation": Rotation.from_matrix(L[:3, :3]).as_quat().tolist(),
                              "extras": {"joint_id": j}})
    for j, p in enumerate(sk.joint_parents):
        b.js["nodes"][arm if p < 0 else base + p].setdefault("children", []).append(base + j)
    b.js["skins"] = [{"name": "studio_rig", "joints": list(range(base, base + len(sk.joint_names))),
                      "skeleton": base, "extras": {"bind": "rest"},
                      "inverseBindMatrices": b.add_accessor(ibm.transpose(0, 2, 1).reshape(-1, 16), "MAT4", 5126)}]
    dom = sk.joints[np.arange(len(sk.joints)), np.argmax(sk.weights, 1)]
    is_skin = np.isin(dom[m.faces[:, 0]], SKIN_JOINTS)
    textures = {"skin": png(lambda x, y: np.stack([200 + 0 * x, 150 + y, 120 + x // 2], -1)),
                "suit": png(checker((40, 60, 150), (230, 230, 240)))}
    prims, out = [], {"ibm": ibm, "joint_names": list(sk.joint_names), "textures": textures, "bind": {}}
    for k, (name, sel) in enumerate((("suit", ~is_skin), ("skin", is_skin))):
        F = m.faces[sel]
        used, inv = np.unique(F, return_inverse=True)
        P = bind_v[used].astype(np.float32)
        attrs = b.add_attributes(P, None, _cyl_uv(m.vertices[used]), None, sk.joints[used], sk.weights[used])
        mat = b.add_material({"name": name, "pbrMetallicRoughness": {
            "baseColorTexture": {"index": b.add_texture(textures[name], f"{name}.png")},
            "metallicFactor": 0.0, "roughnessFactor": 0.8}, "extras": {"shader": f"studio_{name}"}})
        prims.append({"attributes": attrs, "indices": b.add_indices(inv.reshape(-1, 3)), "material": mat, "mode": 4})
        out["bind"][k] = P
    b.add_mesh("studio_character", prims, skin=0, extras={"lod": 0})
    b.js["meshes"][0]["extras"] = {"asset_id": "char-001"}
    # a short animation: the left shoulder lifts by 20 degrees over one second
    j = sk.joint_names.index("left_shoulder") if "left_shoulder" in sk.joint_names else 16
    q0 = Rotation.from_matrix(locals_[j][:3, :3])
    q1 = q0 * Rotation.from_euler("z", 20, degrees=True)
    t = b.add_accessor(np.array([[0.0], [1.0]], np.float32), "SCALAR", 5126, minmax=True)
    q = b.add_accessor(np.stack([q0.as_quat(), q1.as_quat()]).astype(np.float32), "VEC4", 5126)
    b.js["animations"] = [{"name": "shrug", "samplers": [{"input": t, "output": q, "interpolation": "LINEAR"}],
                           "channels": [{"sampler": 0, "target": {"node": base + j, "path": "rotation"}}]}]
    b.write(path)
    out["bind_vs_scene_max_m"] = float(np.linalg.norm(bind_v - m.vertices, axis=1).max())
    return out


def make_studio_garment(folder: str) -> str:
    """Write studio_tshirt.obj/.mtl/textures into ``folder``; returns the OBJ path."""
    lines = open(DEMO_GARMENT).read().splitlines()
    V = np.array([[float(x) for x in ln.split()[1:4]] for ln in lines if ln.startswith("v ")])
    cx = V[:, 0].mean()
    half = 0.16  # |x - centre| beyond this: the sleeves
    out, cur = [], None
    for ln in lines:
        if ln.startswith("mtllib"):
            out.append("mtllib studio_tshirt.mtl")
        elif ln.startswith(("g ", "usemtl")):
            continue
        elif ln.startswith("f "):
            vi = [int(c.split("/")[0]) - 1 for c in ln.split()[1:]]
            part = "sleeves" if np.abs(V[vi, 0] - cx).mean() > half else "body"
            if part != cur:
                out += [f"g {part}", f"usemtl {'trim_rib' if part == 'sleeves' else 'print_cotton'}"]
                cur = part
            out.append(ln)
        else:
            out.append(ln)
    os.makedirs(os.path.join(folder, "textures"), exist_ok=True)
    with open(os.path.join(folder, "textures", "print.png"), "wb") as f:
        f.write(png(checker((200, 40, 40), (250, 220, 90), 4)))
    with open(os.path.join(folder, "textures", "weave_n.png"), "wb") as f:
        f.write(png(lambda x, y: np.stack([128 + 40 * np.sin(x), 128 + 40 * np.sin(y), 255 + 0 * x], -1)))
    with open(os.path.join(folder, "studio_tshirt.mtl"), "w") as f:
        f.write("# two materials, one textured\n"
                "newmtl print_cotton\nKd 0.9 0.9 0.9\nNs 60\nmap_Kd textures/print.png\n"
                "map_Bump -bm 0.7 textures/weave_n.png\n\n"
                "newmtl trim_rib\nKd 0.15 0.25 0.6\nNs 10\nd 1.0\n")
    p = os.path.join(folder, "studio_tshirt.obj")
    with open(p, "w") as f:
        f.write("\n".join(out) + "\n")
    return p


def writer_result(garments: list, vertices: list, character, metrics: dict | None = None):
    """A DressResult holding only what the writer reads for a character with a skin (garments,
    drape, character); the stage results stay empty."""
    from sdk.cache import StageLog
    from sdk.pipeline import DressOptions, DressResult

    return DressResult(garments=garments, vertices=vertices, character=character, log=StageLog(),
                       metrics=dict(metrics or {}), garment_corr=None, garment_fit=None, body_corr=None,
                       character_fit=None, cloth=None, cloth_key="", body=None, options=DressOptions(cache_dir=None))


def make_drape(path: str = DRAPE) -> None:
    """The demo t-shirt dressed on the demo character with the demo's options (float32)."""
    import sdk

    res = sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, sdk.DressOptions(quiet=True, cache_dir=None))
    np.savez_compressed(path, vertices=res.vertices[0].astype(np.float32))


if __name__ == "__main__":
    make_drape()
