"""Write the fuzzers' seed corpus (small valid files) to tools/fuzz/seeds/<target>/.

Deterministic: the same bytes every run. Small on purpose (libFuzzer's speed scales with input
size): a 4x4-vertex 0.6 m sheet, with UVs, groups and (glTF) a two-joint skin.

    PYTHONPATH=. .venv/bin/python tools/fuzz/make_seeds.py
"""
from __future__ import annotations

import base64
import json
import os

import numpy as np

from sdk.io.gltf import write_glb

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "seeds")


def sheet(n: int = 4, size: float = 0.6):
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    V = np.stack([u.ravel() * size, v.ravel() * size + 1.0, np.zeros(n * n)], 1)
    q = np.arange(n * n).reshape(n, n)
    a, b, c, d = q[:-1, :-1].ravel(), q[:-1, 1:].ravel(), q[1:, 1:].ravel(), q[1:, :-1].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F, np.stack([u.ravel(), v.ravel()], 1)


def obj_seeds(V, F, UV) -> dict:
    lines = ["# seed", "mtllib x.mtl", "o sheet"] + [f"v {x:g} {y:g} {z:g}" for x, y, z in V]
    lines += [f"vt {a:g} {b:g}" for a, b in UV] + ["vn 0 0 1", "g front", "usemtl cloth"]
    half = len(F) // 2
    lines += [f"f {a + 1}/{a + 1}/1 {b + 1}/{b + 1}/1 {c + 1}/{c + 1}/1" for a, b, c in F[:half]]
    lines += ["g back"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F[half:]]
    quads = [f"v {x:g} {y:g} {z:g}" for x, y, z in V] + ["f 1 2 6 5", "f -3 -2 -1", "f 2/1 3/2 7/3"]
    return {"sheet.obj": "\n".join(lines) + "\n", "quads.obj": "vt 0 0\nvt 1 0\nvt 1 1\n" + "\r\n".join(quads) + "\r\n"}


def gltf_seed(V, F, UV, skinned: bool) -> dict:
    parts = [{"name": "sheet", "vertices": V, "faces": F, "uvs": UV}]
    skel = None
    if skinned:
        parts[0]["joints"] = np.tile([0, 1, 0, 0], (len(V), 1))
        w = np.stack([V[:, 0] / V[:, 0].max(), 1 - V[:, 0] / V[:, 0].max()], 1)
        parts[0]["weights"] = np.concatenate([w, np.zeros((len(V), 2))], 1)
        world = np.tile(np.eye(4), (2, 1, 1))
        world[1, :3, 3] = [0.3, 1.0, 0.0]
        skel = {"names": ["root", "arm"], "parents": [-1, 0], "world": world}
    return write_glb(None, parts, skeleton=skel)


def glb_to_gltf(glb: bytes) -> bytes:
    """The same asset as a .gltf with its buffer as a data: URI."""
    jlen = int.from_bytes(glb[12:16], "little")
    js = json.loads(glb[20:20 + jlen])
    blen = int.from_bytes(glb[20 + jlen:24 + jlen], "little")
    binary = glb[28 + jlen:28 + jlen + blen]
    js["buffers"] = [{"byteLength": len(binary),
                      "uri": "data:application/octet-stream;base64," + base64.b64encode(binary).decode()}]
    return json.dumps(js, separators=(",", ":")).encode()


def ply_seeds(V, F) -> dict:
    head = ["ply", "format ascii 1.0", "comment seed", f"element vertex {len(V)}", "property float x",
            "property float y", "property float z", f"element face {len(F)}", "property list uchar int vertex_indices",
            "end_header"]
    body = [f"{x:g} {y:g} {z:g}" for x, y, z in V] + [f"3 {a} {b} {c}" for a, b, c in F]
    ascii_ = ("\n".join(head + body) + "\n").encode()
    rec = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"], rec["i"] = 3, F
    bhead = "\n".join(["ply", "format binary_little_endian 1.0", f"element vertex {len(V)}", "property float x",
                       "property float y", "property float z", "property float s", "property float t",
                       f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]) + "\n"
    verts = np.concatenate([V, np.zeros((len(V), 2))], 1).astype("<f4")
    return {"sheet_ascii.ply": ascii_, "sheet_binary.ply": bhead.encode() + verts.tobytes() + rec.tobytes()}


def job_seeds() -> dict:
    full = {"version": 1, "output_dir": "out", "cache_dir": "cache",
            "characters": [{"path": "c.glb", "name": "hero", "units": "cm", "up": "z"}],
            "outfits": [{"name": "casual", "garments": [{"path": "g.obj", "units": "auto", "up": "y", "layer": 0,
                                                         "material": "denim", "materials": {"sleeve": "silk"}}]}],
            "options": {"size": [1.0, 1.1, 1.0], "frames": 20, "static_frames": 5, "formats": ["obj", "glb"],
                        "rigged": True, "preview": False, "seed": 3, "quality": "draft"}}
    small = {"output_dir": "o", "characters": [{"path": "c.obj"}], "outfits": [{"garments": [{"path": "g.obj"}]}]}
    return {"full.json": json.dumps(full, indent=1), "small.json": json.dumps(small)}


def main() -> None:
    V, F, UV = sheet()
    glb = gltf_seed(V, F, UV, skinned=True)
    sets = {"obj": obj_seeds(V, F, UV), "ply": ply_seeds(V, F), "job": job_seeds(),
            "gltf": {"sheet_skinned.glb": glb, "sheet.glb": gltf_seed(V, F, UV, skinned=False),
                     "sheet_skinned.gltf": glb_to_gltf(glb)}}
    for kind, files in sets.items():
        os.makedirs(os.path.join(HERE, kind), exist_ok=True)
        for name, data in files.items():
            with open(os.path.join(HERE, kind, name), "wb") as f:
                f.write(data.encode() if isinstance(data, str) else data)
    print(f"seeds written to {HERE}")


if __name__ == "__main__":
    main()
