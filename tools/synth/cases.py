"""Synthetic registration cases with known answers, built from the proxy body itself (NumPy only,
deterministic from a seed): posed / shaped / scaled characters with optional stylisation, and
simple garments made by offsetting part of the posed proxy surface along its normals. Used by the
tests and benches; never shipped data.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sdk.mesh import vertex_normals
from sdk.solve.register.limits import joint_limits

TOPS = ("shirt", "longsleeve", "dress")
GARMENT_PARTS = {
    "shirt": ["pelvis", "spine1", "spine2", "spine3", "left_collar", "right_collar",
              "left_shoulder", "right_shoulder"],
    "longsleeve": ["pelvis", "spine1", "spine2", "spine3", "left_collar", "right_collar",
                   "left_shoulder", "right_shoulder", "left_elbow", "right_elbow"],
    "shorts": ["pelvis", "left_hip", "right_hip"],
    "trousers": ["pelvis", "left_hip", "right_hip", "left_knee", "right_knee"],
    "dress": ["pelvis", "spine1", "spine2", "spine3", "left_hip", "right_hip"],
}


@dataclass
class SyntheticCase:
    """A target mesh with known proxy parameters and ground-truth correspondences.

    vertices (N,3), faces (F,3); corr_index (M,) target vertex ids; face_id (M,), bary (M,3)
    proxy surface points; params: the generating parameters (pose, betas, transl, scale,
    displacement); source_vertex (N,) proxy vertex each target vertex came from (-1 if none)."""
    vertices: np.ndarray
    faces: np.ndarray
    corr_index: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray
    params: dict
    source_vertex: np.ndarray
    info: dict = field(default_factory=dict)


def vertex_surface_points(body, vidx):
    """(face_id, bary) placing each proxy vertex vidx (M,) on one of its faces (one-hot bary)."""
    # the lowest-numbered face of each vertex (first occurrence in the face-major corner list)
    _, first = np.unique(np.asarray(body.faces).reshape(-1), return_index=True)
    fid = (first // 3)[vidx]
    corner = np.argmax(body.faces[fid] == np.asarray(vidx)[:, None], axis=1)
    bary = np.zeros((len(vidx), 3))
    bary[np.arange(len(vidx)), corner] = 1.0
    return fid, bary


def random_pose(body, rng, amount: float = 0.35, root_yaw: float = np.pi):
    """A pose inside the joint limits: per-joint normal noise (rad) clipped to the limits, with a
    random root yaw in [-root_yaw, root_yaw] and small root tilt."""
    lo, hi = joint_limits(body.joint_names)
    pose = rng.normal(scale=amount, size=(body.J, 3))
    pose = np.clip(pose, np.where(np.isfinite(lo), lo, -3), np.where(np.isfinite(hi), hi, 3))
    pose[0] = [rng.normal(scale=0.1), rng.uniform(-root_yaw, root_yaw), rng.normal(scale=0.1)]
    # fingers/toes barely observable: keep them quiet
    for n in ("left_hand", "right_hand", "left_foot", "right_foot"):
        pose[body.joint_names.index(n)] *= 0.3
    return pose


def stylise_displacement(body, betas, kind: str, strength: float = 1.0):
    """Rest-frame displacement (V,3) for a stylised body: 'big_head' (head scaled 1.35x about the
    head joint), 'short_legs' (everything below the hips compressed 20 % towards hip height),
    'long_arms' (forearms and hands pushed 15 % further from the shoulder): cartoon proportions
    that pose, shape and scale alone cannot reach."""
    Jr = body.J_template + np.einsum("jcb,b->jc", body.J_shapedirs, betas)
    v = body.v_template + body.shapedirs @ betas
    W = body.weights
    names = body.joint_names
    d = np.zeros_like(v)
    if kind == "big_head":
        j = names.index("head")
        k = 0.35 * strength
        wh = W[:, j] + W[:, names.index("neck")] * 0.3
        d = wh[:, None] * k * (v - Jr[j])
    elif kind == "short_legs":
        # compress y below the hips by 20 % towards the hip height
        hy = Jr[names.index("left_hip"), 1]
        below = np.clip((hy - v[:, 1]) / 0.1, 0, 1)
        d[:, 1] = below * 0.2 * strength * (hy - v[:, 1])
    elif kind == "long_arms":
        for side in ("left", "right"):
            js = [names.index(f"{side}_{p}") for p in ("elbow", "wrist", "hand")]
            sh = Jr[names.index(f"{side}_shoulder")]
            wa = W[:, js].sum(1)
            d += wa[:, None] * 0.15 * strength * (v - sh)
    else:
        raise ValueError(f"unknown stylisation {kind!r}")
    return d


def make_character(body, seed: int, pose_amount: float = 0.25, beta_std: float = 1.0,
                   scale_range: tuple = (0.85, 1.2), stylise: str | None = None,
                   noise: float = 0.0, drop_frac: float = 0.0) -> SyntheticCase:
    """A posed, shaped, per-axis scaled (optionally stylised) proxy as the 'character'. Its
    topology is the proxy's, with a share ``drop_frac`` of faces removed (holes, as in real
    meshes) and vertex noise ``noise`` (m). Correspondences: every kept vertex."""
    rng = np.random.default_rng(seed)
    pose = random_pose(body, rng, pose_amount)
    betas = rng.normal(scale=beta_std, size=body.B)
    scale = rng.uniform(*scale_range, size=3)
    transl = rng.normal(scale=0.3, size=3)
    disp = None if stylise is None else stylise_displacement(body, betas, stylise)
    out = body.forward(pose, betas, transl, disp, scale)
    verts = out.vertices + rng.normal(scale=noise, size=out.vertices.shape) if noise else out.vertices
    faces = body.faces
    if drop_frac:
        faces = faces[rng.random(len(faces)) >= drop_frac]
    used = np.unique(faces)
    fid, bary = vertex_surface_points(body, used)
    return SyntheticCase(vertices=verts, faces=faces, corr_index=used, face_id=fid, bary=bary,
                         params=dict(pose=pose, betas=betas, transl=transl, scale=scale,
                                     displacement=disp),
                         source_vertex=np.arange(body.V), info=dict(seed=seed, stylise=stylise))


def make_garment(body, seed: int, kind: str = "shirt", ease: tuple = (0.008, 0.025),
                 beta_std: float = 0.8, arm_abduction: tuple = (-0.1, 0.9)) -> SyntheticCase:
    """A rest-posed synthetic garment: the faces of the proxy parts of ``kind`` (see
    GARMENT_PARTS), posed in an A/T-like garment pose (random shoulder abduction in
    ``arm_abduction`` rad above the proxy's A-pose, small noise elsewhere) on a random shape,
    offset outward along the vertex normals by a smoothly varying ease in ``ease`` (m).
    Correspondences: each garment vertex -> its source proxy vertex. Open mesh (cut at the part
    boundaries)."""
    rng = np.random.default_rng(seed)
    names = body.joint_names
    parts = [names.index(n) for n in GARMENT_PARTS[kind]]
    betas = rng.normal(scale=beta_std, size=body.B)
    pose = np.zeros((body.J, 3))
    ab = rng.uniform(*arm_abduction)
    pose[names.index("left_shoulder"), 2] = ab
    pose[names.index("right_shoulder"), 2] = -ab
    for j in range(1, body.J):
        pose[j] += rng.normal(scale=0.03, size=3)
    transl = np.array([0.0, 1.0, 0.0]) + rng.normal(scale=0.02, size=3)
    out = body.forward(pose, betas, transl)
    keepf = np.isin(body.vertex_part24[body.faces], parts).all(1)
    if kind in TOPS:
        # tops end above the crotch: drop rest-pose faces below the hip joints + 4 cm
        hip_y = body.J_template[names.index("left_hip"), 1]
        keepf &= body.v_template[body.faces][:, :, 1].min(1) > hip_y + 0.04
    faces_full = body.faces[keepf]
    used = np.unique(faces_full)
    remap = np.full(body.V, -1)
    remap[used] = np.arange(len(used))
    n = vertex_normals(out.vertices, body.faces)
    # smooth ease field: a few random low-frequency waves over the canonical body
    c = body.canonical[used]
    phase = rng.uniform(0, 2 * np.pi, size=3)
    freq = rng.uniform(2, 6, size=3)
    wave = np.mean([np.sin(freq[i] * c[:, i] + phase[i]) for i in range(3)], axis=0)
    e = ease[0] + (ease[1] - ease[0]) * (0.5 + 0.5 * wave)
    # the crotch is concave at a few cm radius: a full normal offset there folds the synthetic
    # surface through itself, so ease fades to 2 mm between the legs (rest-pose coordinates)
    hip_y = body.J_template[names.index("left_hip"), 1]
    rc = body.v_template[used]
    crotch = np.clip((hip_y + 0.02 - rc[:, 1]) / 0.05, 0, 1) * np.clip(1 - np.abs(rc[:, 0]) / 0.08, 0, 1)
    e = e * (1 - crotch) + 0.002 * crotch
    fid, bary = vertex_surface_points(body, used)
    faces_g = remap[faces_full]
    # offsetting along normals folds the surface through itself in tight concave spots (gluteal
    # fold, crotch, armpit), which would leave the generating body "outside" its own garment:
    # halve the ease around such spots until the generating body is fully inside
    from scipy.spatial import cKDTree
    from sdk.solve.register.fit import _orient_normals, proxy_outside_garment
    from sdk.solve.register.geom import boundary_vertices
    from sdk.solve.register.terms import bary_matrix
    Sg = bary_matrix(body.faces, fid, bary, body.V)
    dcov, _ = cKDTree(Sg @ body.canonical).query(body.canonical)
    covered = np.where(dcov <= 0.03)[0]
    bnd = boundary_vertices(faces_g, len(used))
    for _ in range(6):
        gv = out.vertices[used] + e[:, None] * n[used]
        outward, _ = _orient_normals(gv, faces_g, out.vertices[used])
        sd, valid, _ = proxy_outside_garment(out.vertices, body.faces, covered, gv, faces_g,
                                             outward, boundary_tree=cKDTree(gv[bnd]))
        bad = covered[valid & (sd > -0.001)]
        if len(bad) == 0:
            break
        near = cKDTree(out.vertices[bad]).query(out.vertices[used])[0] < 0.04
        e = np.where(near, 0.5 * e, e)
    return SyntheticCase(vertices=gv, faces=faces_g, corr_index=np.arange(len(used)),
                         face_id=fid, bary=bary,
                         params=dict(pose=pose, betas=betas, transl=transl, scale=None,
                                     displacement=None),
                         source_vertex=used, info=dict(seed=seed, kind=kind, arm_abduction=ab,
                                                       ease_mean=float(e.mean())))


def corrupt_correspondences(body, face_id, bary, seed: int, swap_frac: float = 0.0,
                            outlier_frac: float = 0.0, jitter: float = 0.0):
    """Simulated prediction errors on (face_id, bary): a share ``swap_frac`` of points swapped to
    their left/right mirror (the typical failure of correspondence networks), ``outlier_frac``
    moved to random proxy points, and barycentric jitter of the rest moved to a random nearby
    face (``jitter`` = probability). Returns new (face_id, bary, corrupted mask)."""
    rng = np.random.default_rng(seed)
    fid = face_id.copy()
    b = bary.copy()
    M = len(fid)
    bad = np.zeros(M, dtype=bool)
    if swap_frac:
        sel = rng.random(M) < swap_frac
        # mirror the dominant corner vertex and re-place it on one of its faces
        v = body.faces[fid[sel], np.argmax(b[sel], axis=1)]
        f2, b2 = vertex_surface_points(body, body.mirror[v])
        fid[sel], b[sel] = f2, b2
        bad |= sel
    if outlier_frac:
        sel = (rng.random(M) < outlier_frac) & ~bad
        fid[sel] = rng.integers(0, len(body.faces), sel.sum())
        r = rng.dirichlet(np.ones(3), sel.sum())
        b[sel] = r
        bad |= sel
    if jitter:
        sel = (rng.random(M) < jitter) & ~bad
        v = body.faces[fid[sel], rng.integers(0, 3, sel.sum())]
        f2, b2 = vertex_surface_points(body, v)
        fid[sel], b[sel] = f2, b2
    return fid, b, bad


# limb parts whose cross-sections are unrolled around their own bone (part -> child joint);
# every other covered part is unrolled around the vertical axis through the pelvis
_LIMB_CHILD = {"left_hip": "left_knee", "right_hip": "right_knee", "left_knee": "left_ankle",
               "right_knee": "right_ankle", "left_shoulder": "left_elbow",
               "right_shoulder": "right_elbow", "left_elbow": "left_wrist",
               "right_elbow": "right_wrist"}


def make_box_garment(body, seed: int, kind: str = "shirt", front: float = 0.25,
                     back: float = 0.20, widen: float = 1.4, beta_std: float = 0.5,
                     arm_abduction: tuple = (0.0, 0.3)) -> SyntheticCase:
    """A synthetic *box mesh* with a known body: :func:`make_garment`'s garment with every
    cross-section flattened onto two panels, as GarmentCode lays out patterns before sewing.

    Each garment vertex is split, relative to the axis of its body part (a limb's bone, or the
    vertical axis through the pelvis for the torso), into its position along the axis (kept),
    its depth (replaced by the front panel plane ``front`` m in front of the axis, or the back
    plane ``back`` m behind it, by the side its offset faces) and its sideways offset in the
    panel plane (stretched by ``widen``, as an unrolled panel is wider than the body). Faces
    joining the front and back halves become the long seam slivers of a box mesh. The garment
    keeps make_garment's topology, correspondences and generating parameters."""
    g = make_garment(body, seed, kind, beta_std=beta_std, arm_abduction=arm_abduction)
    p = g.params
    out = body.forward(p["pose"], p["betas"], p["transl"])
    J = out.joints
    names = body.joint_names
    part = np.asarray(body.vertex_part24, dtype=np.int64)[g.source_vertex]
    a = np.zeros((len(part), 3))
    a[:, 1] = 1.0
    c0 = np.broadcast_to(J[0], (len(part), 3)).copy()
    for pn, cn in _LIMB_CHILD.items():
        sel = part == names.index(pn)
        if sel.any():
            d = J[names.index(cn)] - J[names.index(pn)]
            a[sel] = d / np.linalg.norm(d)
            c0[sel] = J[names.index(pn)]
    v = g.vertices
    t = np.einsum("ij,ij->i", v - c0, a)
    axis_pt = c0 + t[:, None] * a
    o = v - axis_pt
    ez = np.array([0.0, 0.0, 1.0])
    # in-plane sideways direction: perpendicular to the axis within the panel (xy) plane
    side = np.cross(a, ez)
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
    s = np.einsum("ij,ij->i", o, side)
    depth = np.where(o[:, 2] >= 0, front, -back)
    box = axis_pt + widen * s[:, None] * side
    box[:, 2] = axis_pt[:, 2] + depth
    info = dict(g.info, box=dict(front=front, back=back, widen=widen))
    return SyntheticCase(vertices=box, faces=g.faces, corr_index=g.corr_index, face_id=g.face_id,
                         bary=g.bary, params=g.params, source_vertex=g.source_vertex, info=info)
