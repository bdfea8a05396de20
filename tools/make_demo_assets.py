"""Generate the bundled demo assets in sdk/assets/ (run once; outputs are committed).

* ``demo_tshirt.obj``: a t-shirt from our synthetic garment generator (seed outside every
  training/validation range), A-pose, feet of its wearer on y=0, with its own UVs (cylindrical
  unwrap, seam at the back: per-corner UVs, so seam vertices carry two UVs), one OBJ group per
  piece, a material library reference.
* ``demo_character.glb``: a stylised character (big head, short thick legs, long arms, cartoon
  smoothing) in a relaxed walking pose, turned 20° to its left, skinned to a 24-joint skeleton
  (bind pose = this pose), so the demo exercises the rigged-output path.

    PYTHONPATH=. .venv/bin/python tools/make_demo_assets.py
"""
from __future__ import annotations

import os

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from tools.synth import garments as garment_synth  # noqa: E402
from tools.synth import bodies as synth  # noqa: E402

from sdk.body import load_default_body  # noqa: E402
from sdk.io import write_glb, write_text_atomic  # noqa: E402
from sdk.rig import top_k  # noqa: E402

GARMENT_SEED = 77_000_001     # data seeds: garments 1e6+i (train), 9e6+i (val); bodies < 1e7
CHARACTER_SEED = 77_000_002
OUT = os.path.join(ROOT, "sdk", "assets")


def cylindrical_uvs(V: np.ndarray, F: np.ndarray):
    """Per-corner UVs from a cylindrical unwrap about the y axis, seam at the back (-z).

    Returns (uvs (T,2), face_uvs (F,3)): faces straddling the seam get their own wrapped UVs.
    """
    c = V.mean(0)
    u = (np.arctan2(V[:, 0] - c[0], V[:, 2] - c[2]) / (2 * np.pi)) + 0.5  # 0.5 at the front
    v = (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])
    cu = u[F]
    wrap = (cu.max(1) - cu.min(1)) > 0.5
    cu = np.where(wrap[:, None] & (cu < 0.5), cu + 1.0, cu)
    corner = np.stack([cu.ravel(), v[F].ravel()], 1)
    uniq, inv = np.unique(np.round(corner, 7), axis=0, return_inverse=True)
    return uniq, inv.reshape(-1, 3)


def write_obj(path, V, F, uvs, fuv, piece, piece_names):
    rows = ["# LUIVITON demo garment: synthetic t-shirt (tools/make_demo_assets.py), metres, y up, faces +z",
            "mtllib demo_tshirt.mtl"]
    rows += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in V]
    rows += [f"vt {a:.6f} {b:.6f}" for a, b in uvs]
    fp = piece[F[:, 0]]
    order = np.argsort(fp, kind="stable")
    cur = None
    for fi in order:
        if fp[fi] != cur:
            cur = fp[fi]
            rows += [f"g {piece_names[cur]}", "usemtl cotton_red"]
        a, b, c = F[fi] + 1
        ta, tb, tc = fuv[fi] + 1
        rows.append(f"f {a}/{ta} {b}/{tb} {c}/{tc}")
    write_text_atomic(path, "\n".join(rows) + "\n")
    write_text_atomic(path.replace(".obj", ".mtl"), "newmtl cotton_red\nKd 0.80 0.30 0.25\n")


def make_garment(body):
    g = garment_synth.generate_garment(body, seed=GARMENT_SEED, category="tshirt", n_vertices=6000,
                                       overrides={"seam_mode": "welded", "style": "hex", "flatten": 0.0,
                                                  "pockets": False, "tsplit": False, "flip": False})
    V = g.vertices.astype(np.float64)
    V[:, 1] -= body.floor_y  # the wearer stands on y = 0
    F = g.faces.astype(np.int64)
    uvs, fuv = cylindrical_uvs(V, F)
    names = [f"piece_{i}" for i in range(int(g.piece.max()) + 1)]
    write_obj(os.path.join(OUT, "demo_tshirt.obj"), V, F, uvs, fuv, g.piece.astype(np.int64), names)
    return V, F, g.meta


def make_character(body):
    rng = np.random.default_rng(CHARACTER_SEED)
    betas = np.zeros(body.B)
    betas[:3] = (0.8, -0.6, 0.5)
    rest = body.forward(np.zeros((body.J, 3)), betas)
    rm = synth.RigMesh(rest.vertices, np.asarray(body.faces, np.int64), np.asarray(body.weights, np.float64),
                       rest.joints, np.asarray(body.canonical, np.float64), np.asarray(body.vertex_part24, np.uint8))
    length, thick = np.ones(24), np.ones(24)
    for j in (1, 2, 4, 5):        # short, thick legs
        length[j], thick[j] = 0.8, 1.35
    for j in (16, 17, 18, 19):    # long arms
        length[j] = 1.12
    for j in (3, 6, 9):           # a rounder torso
        thick[j] = 1.15
    rm = synth.scale_parts(rm, body.parents, length, thick, head=1.55)
    rm = synth.taubin_smooth(rm, 12)
    pose, _ = synth.sample_pose(rng, "walk")
    root = Rotation.from_euler("y", 20, degrees=True).as_matrix()
    v, joints = synth.lbs(rm, pose, body.parents, root)
    lift = -v[:, 1].min()
    v[:, 1] += lift
    # world frames of the joints in this pose (rotation = accumulated joint rotations)
    R = Rotation.from_rotvec(pose).as_matrix()
    G = np.zeros((24, 3, 3))
    for j in range(24):
        G[j] = (root if body.parents[j] < 0 else G[body.parents[j]]) @ R[j]
    world = np.tile(np.eye(4), (24, 1, 1))
    world[:, :3, :3] = G
    world[:, :3, 3] = joints + [0, lift, 0]
    J4, W4 = top_k(rm.weights, 4)
    write_glb(os.path.join(OUT, "demo_character.glb"),
              [{"name": "demo_character", "vertices": v, "faces": rm.faces, "joints": J4, "weights": W4,
                "rgba": (0.72, 0.72, 0.75, 1.0)}],
              skeleton={"names": list(body.joint_names), "parents": np.asarray(body.parents), "world": world})
    return v


def main():
    os.makedirs(OUT, exist_ok=True)
    body = load_default_body()
    V, F, meta = make_garment(body)
    print(f"demo_tshirt.obj: {len(V)} vertices, {len(F)} faces ({meta['category']}, seed {GARMENT_SEED})")
    v = make_character(body)
    print(f"demo_character.glb: {len(v)} vertices, height {np.ptp(v[:, 1]):.3f} m (seed {CHARACTER_SEED})")


if __name__ == "__main__":
    main()
