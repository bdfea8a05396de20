"""Skin-weight transfer from a character (or the fitted proxy) to a dressed garment.

In the spirit of Robust Skin Weights Transfer (Abdrashitov et al. 2023): garment vertices close
to the body surface, with a compatible normal, copy the interpolated weights of their closest
body point; the others (loose hems, skirts between the legs, collars) get weights by harmonic
inpainting over the garment — a Laplace solve with the reliable vertices as boundary conditions.
The normal test uses |cos| because character meshes often have inconsistent winding.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from .geometry import SurfaceIndex
from .mesh import vertex_normals


@dataclass
class GarmentSkin:
    """Per-garment-vertex skin: top-4 joint indices (N,4) and weights (N,4) summing to 1.

    ``reliable`` (N,) marks vertices whose weights were copied (the rest were inpainted);
    ``source`` says whose skeleton the joints index ('character' or 'proxy').
    """

    joints: np.ndarray
    weights: np.ndarray
    reliable: np.ndarray
    source: str
    joint_names: list


def dense_weights(joints: np.ndarray, weights: np.ndarray, n_joints: int) -> sp.csr_matrix:
    """(N, n_joints) sparse weight matrix from (N,K) joint indices and weights."""
    n, k = joints.shape
    rows = np.repeat(np.arange(n), k)
    return sp.csr_matrix((weights.ravel(), (rows, joints.ravel())), shape=(n, n_joints))


def _laplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Cotangent-like Laplacian robust to non-manifold garments (tufted cover)."""
    import robust_laplacian

    L, _ = robust_laplacian.mesh_laplacian(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    return sp.csr_matrix(L)


def top_k(W: np.ndarray, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Keep the k largest weights per row, renormalised: (N,k) joints, (N,k) weights."""
    W = np.clip(W, 0.0, None)
    if W.shape[1] < k:  # glTF wants exactly 4 influences: pad with zero-weight joint 0
        W = np.hstack([W, np.zeros((len(W), k - W.shape[1]))])
    idx = np.argsort(-W, axis=1)[:, :k]
    w = np.take_along_axis(W, idx, axis=1)
    s = w.sum(1, keepdims=True)
    w = np.where(s > 0, w / np.maximum(s, 1e-30), np.eye(1, k).repeat(len(W), 0))
    idx = np.where(w > 0, idx, 0)
    return idx.astype(np.int64), w


def transfer_weights(garment_vertices: np.ndarray, garment_faces: np.ndarray,
                     body_vertices: np.ndarray, body_faces: np.ndarray, body_weights: sp.spmatrix,
                     joint_names: list, source: str, max_distance: float | None = None,
                     max_angle_deg: float = 35.0) -> GarmentSkin:
    """Transfer per-vertex body weights (Nb, J) to the garment (dressed positions, metres).

    max_distance defaults to 5 % of the body's bounding-box diagonal (the paper's choice).
    """
    Vg = np.asarray(garment_vertices, np.float64)
    Fg = np.asarray(garment_faces, np.int64)
    Vb = np.asarray(body_vertices, np.float64)
    Fb = np.asarray(body_faces, np.int64)
    Wb = sp.csr_matrix(body_weights)
    if max_distance is None:
        max_distance = 0.05 * float(np.linalg.norm(np.ptp(Vb, axis=0)))
    d, q, f, bary = SurfaceIndex.build(Vb, Fb).query(Vg)
    tri = Vb[Fb[f]]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    gn = vertex_normals(Vg, Fg)
    cos = np.abs(np.einsum("ij,ij->i", fn, gn))
    reliable = (d <= max_distance) & (cos >= np.cos(np.radians(max_angle_deg)))
    # barycentric blend of the three corner weights (sparse rows -> dense (N,J))
    W = np.zeros((len(Vg), Wb.shape[1]))
    for k in range(3):
        W += bary[:, k:k + 1] * Wb[Fb[f, k]].toarray()
    if (~reliable).any() and reliable.any():
        L = _laplacian(Vg, Fg)
        u = np.flatnonzero(~reliable)
        kn = np.flatnonzero(reliable)
        Luu = L[u][:, u].tocsc()
        rhs = -(L[u][:, kn] @ W[kn])
        # a tiny diagonal keeps pieces with no reliable vertex solvable; they then keep their
        # closest-point weights through the regularised right-hand side
        eps = 1e-8 * abs(L.diagonal()).mean()
        Wu = spsolve(Luu + eps * sp.identity(len(u), format="csc"), rhs + eps * W[u])
        W[u] = np.asarray(Wu).reshape(len(u), -1)
    joints, weights = top_k(W, 4)
    return GarmentSkin(joints=joints, weights=weights, reliable=reliable, source=source,
                       joint_names=list(joint_names))


def skinning_matrices(joints: np.ndarray, weights: np.ndarray, joint_matrices: np.ndarray) -> np.ndarray:
    """(N,4,4) linear-blend matrices Σ_k w_k M_{j_k}; ``joint_matrices`` (J,4,4) map bind space
    to the posed scene (glTF: joint world matrix @ inverse bind matrix)."""
    return np.einsum("nk,nkab->nab", np.asarray(weights, np.float64), np.asarray(joint_matrices, np.float64)[joints])


def unskin(posed: np.ndarray, joints: np.ndarray, weights: np.ndarray, joint_matrices: np.ndarray,
           min_det: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Inverse LBS: bind-space positions that, skinned with (joints, weights), land on ``posed``.

    Per vertex the blended matrix is inverted exactly; where the blend nearly collapses
    (joints rotated against each other, |det| < min_det) the dominant joint's matrix is
    inverted instead and the miss shows in the residual. Returns (bind (N,3) float32-exact,
    residual (N,): distance between the float32 bind position skinned again and ``posed``),
    both in the units of ``posed``.
    """
    P = np.asarray(posed, np.float64)
    M = skinning_matrices(joints, weights, joint_matrices)
    A, t = M[:, :3, :3], M[:, :3, 3]
    bad = np.abs(np.linalg.det(A)) < min_det
    if bad.any():
        dom = joints[np.arange(len(P)), np.argmax(weights, 1)]
        A[bad] = np.asarray(joint_matrices, np.float64)[dom[bad], :3, :3]
        t[bad] = np.asarray(joint_matrices, np.float64)[dom[bad], :3, 3]
    bind = np.linalg.solve(A, (P - t)[..., None])[..., 0].astype(np.float32).astype(np.float64)
    M = skinning_matrices(joints, weights, joint_matrices)
    again = np.einsum("nab,nb->na", M[:, :3, :3], bind) + M[:, :3, 3]
    return bind, np.linalg.norm(again - P, axis=1)
