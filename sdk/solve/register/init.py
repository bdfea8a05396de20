"""Initialisation from correspondences: a robust similarity transform (root rotation, uniform
scale, translation), then per-part Procrustes down the kinematic tree (each joint's global
rotation from the matched points of its own part, about its posed joint position)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def weighted_kabsch(X: np.ndarray, Y: np.ndarray, w: np.ndarray, with_scale: bool):
    """Minimise sum w |c R X + t - Y|^2 (Umeyama). X, Y (M,3), w (M,). Returns (R, c, t)."""
    w = w / w.sum()
    mx, my = w @ X, w @ Y
    Xc, Yc = X - mx, Y - my
    C = (Yc * w[:, None]).T @ Xc
    U, S, Vt = np.linalg.svd(C)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ D @ Vt
    var = float(w @ np.einsum("ij,ij->i", Xc, Xc))
    c = float(np.sum(S * np.diag(D)) / var) if with_scale and var > 0 else 1.0
    t = my - c * R @ mx
    return R, c, t


def robust_similarity(X, Y, w, with_scale=True, iters=4):
    """Kabsch/Umeyama with iterative trimming (drop pairs beyond 3x the weighted median residual),
    so planted swaps and outliers do not tilt the initial alignment."""
    keep = w > 0
    R, c, t = weighted_kabsch(X[keep], Y[keep], w[keep], with_scale)
    for _ in range(iters):
        r = np.linalg.norm(c * X @ R.T + t - Y, axis=1)
        med = np.median(r[w > 0])
        keep = (w > 0) & (r <= max(3.0 * med, 1e-6))
        if keep.sum() < 4:
            break
        R, c, t = weighted_kabsch(X[keep], Y[keep], w[keep], with_scale)
    return R, c, t


def root_alignment(X, Y, w, part, scale: float, root_parts=(0, 3), min_points: int = 30):
    """Root rotation and translation from the points on the pelvis / lower-spine parts only
    (the whole-body similarity is biased by the limbs' poses). X rest points, Y targets,
    ``scale`` the uniform scale from the whole-body similarity. Returns (R, t) with
    Y ~ scale * R X + t, or None when too few root points are matched."""
    sel = np.isin(part, root_parts) & (w > 0)
    if sel.sum() < min_points:
        return None
    R, _, t = robust_similarity(scale * X[sel], Y[sel], w[sel], with_scale=False)
    return R, t


def init_pose_by_parts(body, betas, X_rest, part, Y_model, w, root_R, lo=None, hi=None,
                       min_points: int = 12):
    """Per-part Procrustes pose initialisation.

    X_rest (M,3): matched proxy points in the rest shape for ``betas``; part (M,) the joint whose
    part each point lies on; Y_model (M,3): the matched target points brought into the model's
    unscaled, untranslated frame ((y - transl) / s). Returns pose (J,3) axis-angle; joints with
    fewer than ``min_points`` matches (or a degenerate spread) keep their parent's orientation.
    The local rotations are clipped to the joint limits ``lo``/``hi`` when given.
    """
    Jr = body.J_template + np.einsum("jcb,b->jc", body.J_shapedirs, betas)
    J = body.J
    par = body.parents
    Rg = np.empty((J, 3, 3))
    t = np.empty((J, 3))
    pose = np.zeros((J, 3))
    Rg[0], t[0] = root_R, Jr[0]
    pose[0] = Rotation.from_matrix(root_R).as_rotvec()
    for j in range(1, J):
        p = par[j]
        t[j] = Rg[p] @ (Jr[j] - Jr[p]) + t[p]
        sel = (part == j) & (w > 0)
        Rj = Rg[p]
        if sel.sum() >= min_points:
            A = X_rest[sel] - Jr[j]
            B = Y_model[sel] - t[j]
            ww = w[sel]
            sv = np.linalg.svd((A - ww @ A / ww.sum()) * np.sqrt(ww)[:, None], compute_uv=False)
            if sv[1] > 1e-3 * max(sv[0], 1e-12):          # not all on a line
                # rotation about the joint only (no translation): Kabsch on vectors from it
                C = (B * ww[:, None]).T @ A
                U, _, Vt = np.linalg.svd(C)
                D = np.eye(3)
                D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
                Rj = U @ D @ Vt
        loc = Rotation.from_matrix(Rg[p].T @ Rj).as_rotvec()
        if lo is not None:
            loc = np.clip(loc, lo[j], hi[j])
        pose[j] = loc
        Rg[j] = Rg[p] @ Rotation.from_rotvec(loc).as_matrix()
    return pose
