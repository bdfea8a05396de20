"""Synthetic stylised bodies and their per-pixel labels for the body->proxy network.

Torch-free (NumPy/SciPy/trimesh + sdk.render + sdk.body), so bench/ and tests can build the same
held-out bodies in the runtime environment. Everything is deterministic from a seed.

A body is built in its rest pose as a *rig mesh* (vertices, faces, skin weights, and per-vertex
labels: the proxy's canonical coordinate and sided 24-part id), stylised there (per-part scales,
smoothing, accessories, robot parts, remeshing), then posed by linear blend skinning. Labels
follow the geometry through every step, so a pixel's label is the canonical proxy point of the
surface it shows (accessories and robot parts take the label of the nearest body vertex).

Conventions: metres, y-up, facing +z, +x = the character's left (docs/contracts.md).
Left/right pose angles are written for the left side; the right side gets the mirrored rotation.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.transform import Rotation

from sdk.body.parts import LR_PAIRS, SMPL_JOINT_NAMES
from sdk.render import fit_rig
from sdk.render.cameras import Cameras
from sdk.render.netinput import left_in_cameras, relative_depth

# SMPL-24 layout (sdk.body joint order)
JOINTS = SMPL_JOINT_NAMES
MIRROR_PART = np.arange(24)
for _l, _r in LR_PAIRS:
    MIRROR_PART[_l], MIRROR_PART[_r] = _r, _l
LEFT_PARTS = np.array([l for l, _ in LR_PAIRS])
RIGHT_PARTS = np.array([r for _, r in LR_PAIRS])
CENTRAL_PARTS = np.array([0, 3, 6, 9, 12, 15])
BG_PART = 255

# part whose bone runs from joint j to this child (the segment part j covers)
PRIMARY_CHILD = {0: 3, 1: 4, 2: 5, 3: 6, 4: 7, 5: 8, 6: 9, 7: 10, 8: 11, 9: 12, 12: 15, 13: 16,
                 14: 17, 16: 18, 17: 19, 18: 20, 19: 21, 20: 22, 21: 23}
LIMB_PARTS = (1, 2, 4, 5, 16, 17, 18, 19)
TORSO_PARTS = (0, 3, 6, 9)

FAMILIES = ("plain", "proportions", "cartoon", "accessories", "remesh", "robot_hull", "robot_prim")
#: never used for training: validation measures generalisation to an unseen style
HELD_OUT_FAMILIES = ("robot_prim",)
TRAIN_FAMILIES = tuple(f for f in FAMILIES if f not in HELD_OUT_FAMILIES)
TRAIN_FAMILY_P = {"plain": 0.16, "proportions": 0.22, "cartoon": 0.14, "accessories": 0.16,
                  "remesh": 0.14, "robot_hull": 0.18}

# Joint limits, Euler 'xyz' (extrinsic, world-aligned rest frames), radians, left side.
# x: flexion (legs: negative = forward), y: twist / arm swing (negative = forward for the
# left arm), z: abduction (left arm: positive = up).
LIMITS = {
    0: ((-0.3, 0.3), (-0.3, 0.3), (-0.2, 0.2)),
    1: ((-2.2, 0.6), (-0.7, 0.7), (-0.4, 1.0)),
    3: ((-0.3, 0.7), (-0.4, 0.4), (-0.3, 0.3)),
    4: ((0.0, 2.4), (-0.1, 0.1), (-0.1, 0.1)),
    6: ((-0.2, 0.4), (-0.3, 0.3), (-0.2, 0.2)),
    7: ((-0.7, 0.8), (-0.3, 0.3), (-0.4, 0.4)),
    9: ((-0.2, 0.4), (-0.3, 0.3), (-0.2, 0.2)),
    10: ((-0.4, 0.5), (-0.1, 0.1), (-0.1, 0.1)),
    12: ((-0.5, 0.7), (-0.7, 0.7), (-0.4, 0.4)),
    13: ((-0.2, 0.2), (-0.3, 0.3), (-0.3, 0.5)),
    15: ((-0.4, 0.5), (-0.6, 0.6), (-0.3, 0.3)),
    16: ((-1.0, 1.0), (-1.6, 0.9), (-0.7, 2.3)),
    18: ((-0.6, 0.6), (-1.9, 0.75), (-0.1, 0.1)),
    20: ((-0.8, 0.8), (-0.5, 0.5), (-0.9, 0.9)),
    22: ((-0.3, 0.3), (-0.3, 0.3), (-0.5, 0.5)),
}
POSE_FAMILIES = ("A", "T", "stand", "sit", "crouch", "lift", "walk", "random")
POSE_P = (0.08, 0.08, 0.2, 0.1, 0.1, 0.12, 0.17, 0.15)


@dataclass
class RigMesh:
    """A skinned mesh with labels, in the rest pose.

    vertices (N,3) m; faces (F,3) i64; weights (N,24); joints (24,3) rest joints;
    canonical (N,3) m proxy canonical coordinate per vertex; part (N,) u8 sided part.
    """

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    joints: np.ndarray
    canonical: np.ndarray
    part: np.ndarray


@dataclass
class SynthBody:
    """A posed synthetic character: vertices (N,3) m, faces (F,3), canonical (N,3) m,
    part (N,) u8, plus how it was made."""

    vertices: np.ndarray
    faces: np.ndarray
    canonical: np.ndarray
    part: np.ndarray
    family: str
    pose_family: str
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- posing

def _mirror_euler(e: np.ndarray) -> np.ndarray:
    """Euler xyz of the rotation mirrored through the x=0 plane (S R S, S = diag(-1,1,1))."""
    return e * np.array([1.0, -1.0, -1.0])


def _u(rng, lo, hi):
    return rng.uniform(lo, hi)


def sample_pose(rng: np.random.Generator, family: str | None = None):
    """(24,3) axis-angle pose and its family name. Right-side joints get mirrored left-side
    angles, sampled independently per side (except where a family couples them)."""
    if family is None:
        family = POSE_FAMILIES[rng.choice(len(POSE_FAMILIES), p=POSE_P)]
    left = {j: np.zeros(3) for j in LIMITS}   # left / central joints
    right = {j: np.zeros(3) for j in LIMITS if j in LEFT_PARTS}
    sides = (left, right)

    def relaxed_arms():
        for s in sides:
            s[16] = np.array([_u(rng, -0.3, 0.3), _u(rng, -0.5, 0.4), _u(rng, -0.6, 0.5)])
            s[18] = np.array([0.0, _u(rng, -0.9, 0.7), 0.0])

    if family == "A":
        pass
    elif family == "T":
        for s in sides:
            s[16] = np.array([0.0, _u(rng, -0.2, 0.2), _u(rng, 0.7, 1.0)])
            s[18] = np.array([0.0, _u(rng, 0.4, 0.75), 0.0])
    elif family == "stand":
        relaxed_arms()
        for s in sides:
            s[1] = np.array([_u(rng, -0.3, 0.2), _u(rng, -0.2, 0.2), _u(rng, -0.1, 0.3)])
            s[4] = np.array([_u(rng, 0.0, 0.4), 0.0, 0.0])
    elif family == "sit":
        relaxed_arms()
        for s in sides:
            s[1] = np.array([_u(rng, -1.8, -1.2), _u(rng, -0.3, 0.3), _u(rng, -0.1, 0.5)])
            s[4] = np.array([_u(rng, 1.2, 2.0), 0.0, 0.0])
        left[3] = np.array([_u(rng, -0.1, 0.4), 0, 0])
    elif family == "crouch":
        relaxed_arms()
        for s in sides:
            s[1] = np.array([_u(rng, -2.2, -1.5), _u(rng, -0.3, 0.3), _u(rng, 0.0, 0.6)])
            s[4] = np.array([_u(rng, 1.8, 2.4), 0.0, 0.0])
            s[7] = np.array([_u(rng, -0.7, -0.2), 0.0, 0.0])
        left[3] = np.array([_u(rng, 0.2, 0.6), 0, 0])
    elif family == "lift":
        overhead = rng.random() < 0.4
        for s in sides:
            if overhead:
                s[16] = np.array([_u(rng, -0.3, 0.3), _u(rng, -0.6, 0.3), _u(rng, 1.5, 2.3)])
            else:
                s[16] = np.array([_u(rng, -0.4, 0.4), _u(rng, -1.6, -0.8), _u(rng, -0.3, 0.6)])
            s[18] = np.array([0.0, _u(rng, -1.6, 0.3), 0.0])
            s[1] = np.array([_u(rng, -1.3, -0.1), 0.0, _u(rng, 0.0, 0.4)])
            s[4] = np.array([_u(rng, 0.1, 1.4), 0.0, 0.0])
        left[3] = np.array([_u(rng, 0.0, 0.6), 0, 0])
    elif family == "walk":
        a = _u(rng, 0.2, 0.7)
        front_left = rng.random() < 0.5
        fl, bk = (left, right) if front_left else (right, left)
        fl[1] = np.array([-a, 0.0, _u(rng, 0.0, 0.15)])
        bk[1] = np.array([a * _u(rng, 0.3, 0.9), 0.0, _u(rng, 0.0, 0.15)])
        fl[4] = np.array([_u(rng, 0.0, 0.4), 0, 0])
        bk[4] = np.array([_u(rng, 0.2, 1.0), 0, 0])
        # arms swing opposite to the legs
        fl[16] = np.array([0.0, a * _u(rng, 0.3, 1.0), _u(rng, -0.5, 0.1)])
        bk[16] = np.array([0.0, -a * _u(rng, 0.5, 1.5), _u(rng, -0.5, 0.1)])
        for s in sides:
            s[18] = np.array([0.0, _u(rng, -1.2, 0.5), 0.0])
    elif family == "random":
        for s in sides:
            for j in s:
                lim = np.asarray(LIMITS[j])
                s[j] = rng.uniform(lim[:, 0], lim[:, 1])
    else:
        raise ValueError(f"unknown pose family {family!r}")

    noise = 0.08 if family != "random" else 0.0
    euler = np.zeros((24, 3))
    for j, e in left.items():
        lim = np.asarray(LIMITS[j])
        euler[j] = np.clip(e + rng.normal(0, noise, 3), lim[:, 0], lim[:, 1])
    for (l, r) in LR_PAIRS:
        if l in right:
            lim = np.asarray(LIMITS[l])
            euler[r] = _mirror_euler(np.clip(right[l] + rng.normal(0, noise, 3), lim[:, 0], lim[:, 1]))
    pose = Rotation.from_euler("xyz", euler).as_rotvec()
    return pose, family


def lbs(rm: RigMesh, pose: np.ndarray, parents: np.ndarray, root: np.ndarray | None = None):
    """Pose a rig mesh: (vertices (N,3), joints (24,3)). pose (24,3) axis-angle in world-aligned
    rest frames (as sdk.body); root (3,3) an extra world rotation about the pelvis joint."""
    R = Rotation.from_rotvec(pose).as_matrix()
    J = rm.joints
    G = np.zeros((24, 4, 4))
    for j in range(24):  # 24 joints: the tree walk is tiny, vertices below are vectorised
        T = np.eye(4)
        T[:3, :3] = R[j]
        p = parents[j]
        if p < 0:
            T[:3, 3] = J[j]
            G[j] = T
        else:
            T[:3, 3] = J[j] - J[p]
            G[j] = G[p] @ T
    if root is not None:
        Rt = np.eye(4)
        Rt[:3, :3] = root
        G = Rt[None] @ G
    A = G.copy()
    A[:, :3, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], J)
    M = np.einsum("nj,jab->nab", rm.weights, A[:, :3, :])
    v = np.einsum("nab,nb->na", M[:, :, :3], rm.vertices) + M[:, :, 3]
    return v, G[:, :3, 3]


# ----------------------------------------------------------------------------- stylisation

def _bone_frames(J: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(24,3,3) rotations whose first column is each part's bone axis."""
    frames = np.zeros((24, 3, 3))
    for j in range(24):
        if j in PRIMARY_CHILD:
            a = J[PRIMARY_CHILD[j]] - J[j]
        else:
            a = J[j] - J[parents[j]]
        a = a / max(np.linalg.norm(a), 1e-9)
        ref = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        b = np.cross(a, ref)
        b /= np.linalg.norm(b)
        frames[j] = np.stack([a, b, np.cross(a, b)], axis=1)
    return frames


def scale_parts(rm: RigMesh, parents, length: np.ndarray, thick: np.ndarray, head: float) -> RigMesh:
    """Per-part affine scaling in the rest pose: ``length`` along each bone, ``thick`` across it
    (24,), the head uniformly by ``head`` about the neck-head joint. Children joints follow their
    parent's map; vertices blend the per-part maps with their skin weights (smooth joints)."""
    J = rm.joints
    Fr = _bone_frames(J, parents)
    S = np.zeros((24, 3, 3))
    for j in range(24):
        if j == 15:
            S[j] = np.eye(3) * head
        else:
            S[j] = Fr[j] @ np.diag([length[j], thick[j], thick[j]]) @ Fr[j].T
    Jn = J.copy()
    for j in range(1, 24):
        p = parents[j]
        Jn[j] = Jn[p] + S[p] @ (J[j] - J[p])
    rel = rm.vertices[:, None, :] - J[None]                      # (N,24,3)
    mapped = Jn[None] + np.einsum("jab,njb->nja", S, rel)        # (N,24,3)
    v = np.einsum("nj,nja->na", rm.weights, mapped)
    return replace(rm, vertices=v, joints=Jn)


def random_part_scales(rng, strength: float):
    """Length and thickness scales (24,), head scale; strength 0..1 widens the ranges
    towards head 0.8-2.5x, limb length 0.6-1.4x, thickness 0.7-2x."""
    def span(lo, hi):
        c = 1.0
        return c + (lo - c) * strength, c + (hi - c) * strength
    length = np.ones(24)
    thick = np.ones(24)
    arm_len = rng.uniform(*span(0.6, 1.4))
    leg_len = rng.uniform(*span(0.6, 1.4))
    arm_th = np.exp(rng.uniform(*np.log(span(0.7, 2.0))))
    leg_th = np.exp(rng.uniform(*np.log(span(0.7, 2.0))))
    for side in (0, 1):
        asym = rng.normal(1.0, 0.03 * strength)
        for j in (16, 18):
            length[j + side] = arm_len * asym * rng.normal(1.0, 0.05 * strength)
            thick[j + side] = arm_th * rng.normal(1.0, 0.05 * strength)
        for j in (1, 4):
            length[j + side] = leg_len * asym * rng.normal(1.0, 0.05 * strength)
            thick[j + side] = leg_th * rng.normal(1.0, 0.05 * strength)
        for j in (20, 22, 7, 10):  # hands and feet: uniform-ish
            s = rng.uniform(*span(0.7, 1.6))
            length[j + side] = thick[j + side] = s
    torso_th = np.exp(rng.uniform(*np.log(span(0.75, 1.6))))
    torso_len = rng.uniform(*span(0.8, 1.25))
    for j in TORSO_PARTS:
        thick[j] = torso_th * rng.normal(1.0, 0.04 * strength)
        length[j] = torso_len
    length[12] = rng.uniform(*span(0.6, 1.6))
    head = float(np.exp(rng.uniform(np.log(span(0.8, 2.5)[0]), np.log(span(0.8, 2.5)[1]))))
    return length, thick, head


def _adjacency(faces, n):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(np.float64)
    deg = np.asarray(a.sum(1)).ravel()
    return sp.diags(1.0 / np.maximum(deg, 1)) @ a


def taubin_smooth(rm: RigMesh, iters: int, lam=0.5, mu=-0.53) -> RigMesh:
    """Cartoon look: low-pass the rest shape (Taubin keeps the volume roughly)."""
    W = _adjacency(rm.faces, len(rm.vertices))
    v = rm.vertices.copy()
    for _ in range(iters):
        v = v + lam * (W @ v - v)
        v = v + mu * (W @ v - v)
    return replace(rm, vertices=v)


def _label_from(points, ref_vertices, ref_canon, ref_part, ref_weights=None):
    _, nn = cKDTree(ref_vertices).query(points)
    w = None if ref_weights is None else ref_weights[nn]
    return ref_canon[nn], ref_part[nn], w


def _merge(rm: RigMesh, pieces) -> RigMesh:
    """Append pieces [(verts, faces, weights, canonical, part)] to a rig mesh."""
    v, f, w, c, p = [rm.vertices], [rm.faces], [rm.weights], [rm.canonical], [rm.part]
    off = len(rm.vertices)
    for pv, pf, pw, pc, pp in pieces:
        v.append(pv)
        f.append(pf + off)
        w.append(pw)
        c.append(pc)
        p.append(pp)
        off += len(pv)
    return RigMesh(np.concatenate(v), np.concatenate(f), np.concatenate(w), rm.joints,
                   np.concatenate(c), np.concatenate(p).astype(np.uint8))


def _rigid(n, joint):
    w = np.zeros((n, 24))
    w[:, joint] = 1.0
    return w


def _piece(rm, mesh: trimesh.Trimesh, joint, label_mask=None):
    pv = np.asarray(mesh.vertices, np.float64)
    sel = np.ones(len(rm.vertices), bool) if label_mask is None else label_mask
    c, p, _ = _label_from(pv, rm.vertices[sel], rm.canonical[sel], rm.part[sel])
    return pv, np.asarray(mesh.faces, np.int64), _rigid(len(pv), joint), c, p


def _tube(points: np.ndarray, radii: np.ndarray, sections: int = 10) -> trimesh.Trimesh:
    """A capped tube along a polyline (K,3) with radii (K,)."""
    t = np.gradient(points, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    ref = np.where(np.abs(t[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    b1 = np.cross(t, ref)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(t, b1)
    ang = 2 * np.pi * np.arange(sections) / sections
    ring = (np.cos(ang)[None, :, None] * b1[:, None] + np.sin(ang)[None, :, None] * b2[:, None])
    v = points[:, None] + radii[:, None, None] * ring                       # (K,S,3)
    K = len(points)
    idx = np.arange(K * sections).reshape(K, sections)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    c, d = idx[1:], np.roll(idx[1:], -1, axis=1)
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])
    verts = np.concatenate([v.reshape(-1, 3), points[[0, -1]]])
    s0, s1 = len(verts) - 2, len(verts) - 1
    cap0 = np.stack([np.full(sections, s0), idx[0, 1:].tolist() + [idx[0, 0]], idx[0]], -1)
    cap1 = np.stack([np.full(sections, s1), idx[-1], np.roll(idx[-1], -1)], -1)
    return trimesh.Trimesh(verts, np.concatenate([faces, cap0, cap1]), process=False)


def add_accessories(rm: RigMesh, rng, kinds=None) -> RigMesh:
    """Helmet, horns, tail, backpack: rigid to one bone, labelled by the nearest body vertex."""
    if kinds is None:
        pool = ["helmet", "horns", "tail", "backpack"]
        kinds = list(rng.choice(pool, size=rng.integers(1, 4), replace=False))
    v, part = rm.vertices, rm.part
    pieces = []
    head = part == 15
    hv = v[head] if head.any() else v[part == 12]
    hlo, hhi = hv.min(0), hv.max(0)
    hc, hr = 0.5 * (hlo + hhi), 0.5 * (hhi - hlo)
    for k in kinds:
        if k == "helmet":
            m = trimesh.creation.icosphere(int(rng.integers(1, 4)))
            m.vertices *= hr * rng.uniform(1.08, 1.4, 3)
            m.vertices += hc + np.array([0, hr[1] * rng.uniform(0.0, 0.25), 0])
            keep = m.vertices[:, 1] > hc[1] - hr[1] * rng.uniform(0.0, 0.7)
            m.update_faces(keep[m.faces].all(1))
            m.remove_unreferenced_vertices()
            pieces.append(_piece(rm, m, 15, head))
        elif k == "horns":
            L = hr[1] * rng.uniform(0.4, 1.4)
            for sgn in (1, -1):
                m = trimesh.creation.cone(radius=hr[0] * rng.uniform(0.12, 0.3), height=L,
                                          sections=int(rng.integers(6, 16)))
                tilt = Rotation.from_euler("xz", [-np.pi / 2 + rng.uniform(-0.4, 0.4),
                                                  -sgn * rng.uniform(0.2, 0.9)]).as_matrix()
                m.vertices = m.vertices @ tilt.T
                m.vertices += hc + np.array([sgn * hr[0] * 0.55, hr[1] * 0.6, 0])
                pieces.append(_piece(rm, m, 15, head))
        elif k == "tail":
            pel = v[part == 0]
            start = np.array([0.0, pel[:, 1].mean() - 0.02, pel[:, 2].min() + 0.02])
            L = rng.uniform(0.3, 1.0)
            t = np.linspace(0, 1, 12)[:, None]
            bend = rng.uniform(-0.6, 0.3)
            path = start + L * np.c_[rng.uniform(-0.1, 0.1) * t, bend * t ** 2, -t]
            r0 = rng.uniform(0.02, 0.07)
            m = _tube(path, r0 * (1 - 0.8 * t[:, 0]) + 0.005, int(rng.integers(6, 12)))
            pieces.append(_piece(rm, m, 0, np.isin(part, (0, 3))))
        elif k == "backpack":
            torso = np.isin(part, (6, 9))
            tv = v[torso]
            w = (tv[:, 0].max() - tv[:, 0].min()) * rng.uniform(0.5, 0.9)
            h = (tv[:, 1].max() - tv[:, 1].min()) * rng.uniform(0.8, 1.5)
            d = rng.uniform(0.08, 0.25)
            m = trimesh.creation.box((w, h, d))
            m.vertices += np.array([0.0, tv[:, 1].mean(), tv[:, 2].min() - d / 2 + 0.01])
            pieces.append(_piece(rm, m, 9, torso))
    return _merge(rm, pieces)


def vertex_cluster(rm: RigMesh, cell: float) -> RigMesh:
    """Remesh by vertex clustering on a grid of ``cell`` metres (faceted, new topology).
    Labels: weights and canonical averaged per cluster; part = the most common one."""
    key = np.floor((rm.vertices - rm.vertices.min(0)) / cell).astype(np.int64)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    n = len(cnt)

    def mean(x):
        out = np.zeros((n,) + x.shape[1:])
        np.add.at(out, inv, x)
        return out / cnt.reshape((-1,) + (1,) * (x.ndim - 1))
    onehot = np.zeros((len(rm.part), 24))
    onehot[np.arange(len(rm.part)), rm.part] = 1.0
    part = mean(onehot).argmax(1).astype(np.uint8)
    f = inv[rm.faces]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    f = np.unique(f[ok], axis=0)
    return RigMesh(mean(rm.vertices), f, mean(rm.weights), rm.joints, mean(rm.canonical), part)


def robotize(rm: RigMesh, rng, mode: str) -> RigMesh:
    """Replace every part by a rigid convex hull ('hull') or a fitted box / cylinder ('prim');
    parts are separate, interpenetrating components (like concatenated robot link meshes)."""
    J = rm.joints
    pieces = []   # _merge's (verts, faces, weights, canonical, part) of every rigid part

    def add(v, f, j, ref):
        """A rigid part on joint j, labelled from the reference points ref of its body part."""
        pieces.append((v, np.asarray(f, np.int64), _rigid(len(v), j), _label_from(v, *ref)[0],
                       np.full(len(v), j, np.uint8)))
    frames = _bone_frames(J, _PARENTS)
    for j in range(24):
        sel = rm.part == j
        if sel.sum() < 8:
            continue
        pv = rm.vertices[sel]
        if mode == "hull":
            c = pv.mean(0)
            try:
                hull = ConvexHull(pv)
            except Exception:
                continue
            hv = c + (pv[hull.vertices] - c) * rng.uniform(0.95, 1.12)
            m = trimesh.Trimesh(hv, ConvexHull(hv).simplices, process=False)
        else:
            Fr = frames[j]
            loc = (pv - J[j]) @ Fr                                   # axis, then two radial
            lo, hi = np.percentile(loc, 2, axis=0), np.percentile(loc, 98, axis=0)
            if j in LIMB_PARTS + (12,) and rng.random() < 0.8:
                rad = np.percentile(np.linalg.norm(loc[:, 1:] - 0.5 * (lo[1:] + hi[1:]), axis=1), 90)
                rad *= rng.uniform(0.85, 1.2)
                length = (hi[0] - lo[0]) * rng.uniform(0.85, 1.05)
                m = trimesh.creation.cylinder(radius=rad, height=length, sections=int(rng.integers(5, 20)))
                # trimesh cylinders run along z: turn z onto the bone axis
                m.vertices = m.vertices[:, [2, 0, 1]]
                m.vertices += 0.5 * (lo + hi)
            else:
                ext = (hi - lo) * rng.uniform(0.85, 1.15, 3)
                m = trimesh.creation.box(ext)
                m.vertices += 0.5 * (lo + hi)
            m.vertices = m.vertices @ Fr.T + J[j]
        ref = (pv, rm.canonical[sel], rm.part[sel])
        add(np.asarray(m.vertices), m.faces, j, ref)
        if mode == "prim" and j in (4, 5, 18, 19) and rng.random() < 0.5:  # exposed joint balls
            s = trimesh.creation.icosphere(1, radius=0.7 * np.percentile(np.abs(loc[:, 1:]), 80))
            add(np.asarray(s.vertices) + J[j], s.faces, j, ref)
    empty = RigMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 24)), J,
                    np.zeros((0, 3), rm.canonical.dtype), np.zeros(0, np.uint8))
    return _merge(empty, pieces)


_PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21])


# ----------------------------------------------------------------------------- bodies

def sample_betas(rng, B: int) -> np.ndarray:
    """Shape coefficients (B,), N(0,1) population units; a third of the bodies are extremes."""
    scale = rng.choice([1.0, 2.0, 3.0], p=[0.45, 0.35, 0.2])
    return np.clip(rng.normal(0.0, scale, B) * np.r_[1.0, np.full(B - 1, 0.8)], -4.5, 4.5)


def make_body(body, seed: int, family: str | None = None, pose_family: str | None = None,
              yaw_deg: float | None = None) -> SynthBody:
    """One posed stylised body, deterministic from ``seed``. ``family`` defaults to a draw from
    the training families (never the held-out ones). Yaw is uniform over 360 degrees, or within
    +-yaw_deg of facing +z (as characters are delivered) when given."""
    rng = np.random.default_rng(seed)
    if family is None:
        names = list(TRAIN_FAMILY_P)
        family = names[rng.choice(len(names), p=np.array(list(TRAIN_FAMILY_P.values())))]
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}")
    betas = sample_betas(rng, body.B)
    rest = body.forward(np.zeros((body.J, 3)), betas)
    rm = RigMesh(rest.vertices, np.asarray(body.faces, np.int64), np.asarray(body.weights, np.float64),
                 rest.joints, np.asarray(body.canonical, np.float64), np.asarray(body.vertex_part24, np.uint8))
    info = {"seed": int(seed), "betas": betas.tolist()}
    strength = {"plain": 0.15, "proportions": 1.0, "cartoon": 0.8, "accessories": 0.5, "remesh": 0.4,
                "robot_hull": 0.6, "robot_prim": 0.6}[family]
    length, thick, head = random_part_scales(rng, strength)
    rm = scale_parts(rm, body.parents, length, thick, head)
    info.update(head_scale=head)
    if family == "cartoon":
        rm = taubin_smooth(rm, int(rng.integers(5, 40)))
        if rng.random() < 0.3:
            rm = add_accessories(rm, rng)
    if family == "accessories":
        rm = add_accessories(rm, rng)
    if family == "robot_hull":
        rm = robotize(rm, rng, "hull")
    if family == "robot_prim":
        rm = robotize(rm, rng, "prim")
    if family == "remesh":
        rm = vertex_cluster(rm, float(rng.uniform(0.012, 0.045)))
    elif family not in ("robot_hull", "robot_prim") and rng.random() < 0.15:
        rm = vertex_cluster(rm, float(rng.uniform(0.008, 0.02)))
    pose, pf = sample_pose(rng, pose_family)
    yaw = rng.uniform(0, 2 * np.pi) if yaw_deg is None else np.radians(rng.uniform(-yaw_deg, yaw_deg))
    root = Rotation.from_euler("yxz", [yaw, rng.normal(0, 0.1), rng.normal(0, 0.06)])
    v, _ = lbs(rm, pose, body.parents, root.as_matrix())
    info.update(pose=pose.tolist(), root=root.as_rotvec().tolist())
    return SynthBody(v, rm.faces, rm.canonical, rm.part, family, pf, info)


# ----------------------------------------------------------------------------- rendering

def random_cameras(vertices: np.ndarray, rng, n: int, p_ortho: float = 0.8) -> Cameras:
    """n random views (azimuth 0-360, elevation -25..45 deg), one projection kind per batch;
    orthographic views are mostly framed tightly (as at runtime)."""
    ortho = bool(rng.random() < p_ortho)
    tight = bool(rng.random() < 0.75)
    az = rng.uniform(0, 360, n)
    el = rng.uniform(-25, 45, n)
    fov = float(rng.uniform(25, 60))
    margin = float(rng.uniform(1.02, 1.2))
    cams = [fit_rig(vertices, 1, (el[k],), orthographic_proj=ortho, fov_deg=fov, margin=margin,
                    azimuth_offset_deg=az[k], tight=tight) for k in range(n)]
    return Cameras(np.concatenate([c.view for c in cams]), np.concatenate([c.proj for c in cams]),
                   ortho, np.concatenate([c.near for c in cams]), np.concatenate([c.far for c in cams]),
                   cams[0].center, cams[0].radius)


def pixel_labels(render, faces, canonical, part, height: float):
    """Per-pixel labels: canonical (n,H,W,3) f32 normalised by the proxy height, part (n,H,W)
    u8 (255 on background) from the vertex nearest the pixel's surface point."""
    tri = render.tri_id
    fg = tri >= 0
    t = tri[fg]
    b = render.bary[fg].astype(np.float64)
    fv = faces[t]
    can = np.zeros(tri.shape + (3,), np.float32)
    can[fg] = np.einsum("mk,mkc->mc", b, canonical[fv]) / height
    prt = np.full(tri.shape, BG_PART, np.uint8)
    prt[fg] = part[fv[np.arange(len(t)), b.argmax(1)]]
    return can, prt


def render_training_views(renderer, sb: SynthBody, rng, n_views: int, size: int, height: float):
    """Render n views of a synthetic body: dict of compact arrays (see gen_data.py)."""
    cams = random_cameras(sb.vertices, rng, n_views)
    g = renderer.render(sb.vertices, sb.faces, cams, size)
    can, prt = pixel_labels(g, sb.faces, sb.canonical, sb.part, height)
    dn = relative_depth(g, cams)
    nrm = np.where(g.mask[..., None], g.normals, 0.0)
    # the character's true left (its root rotation applied to +x) in each camera
    left = left_in_cameras(cams, Rotation.from_rotvec(sb.info["root"]).apply([1.0, 0.0, 0.0]))
    return {
        "left": left.astype(np.float32),
        "depth": dn.astype(np.float16),
        "normal": np.clip(np.rint(nrm * 127), -127, 127).astype(np.int8),
        "canon": can.astype(np.float16),
        "part": prt,
    }
