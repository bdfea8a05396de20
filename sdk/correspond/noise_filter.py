"""Energy-based noise filter for vertex-to-proxy correspondences (as in the paper).

For every character vertex i and its K-ring neighbourhood N_K(i) (graph distance <= K over the
mesh edges), with p_j = v_j - v_i (character) and q_j = ṽ_j - ṽ_i (matched proxy points):

    R_i = argmin_R Σ_j ||q_j - R p_j||²        (rotation, by SVD of Σ_j p_j q_jᵀ)
    E_i = Σ_j ||q_j - R_i p_j||²

Vertices with E_i > mean(E) + 0.5 std(E) are dropped; the next iteration uses K = iter² and only
the remaining vertices (as centres and as neighbours). It stops when no vertex is dropped or
after 4 iterations. A left/right swap or any other jump breaks the local rigidity between v and
ṽ, so its vertices get large energies.

Both point sets are first divided by their heights (extent along y), so the energy compares
shapes, not sizes: characters are not proxy-sized. Everything else follows the paper.

Implementation: the per-vertex sums Σ_j p_j q_jᵀ, Σ_j ||p_j||², Σ_j ||q_j||² expand into sparse
K-ring reach matrices times per-vertex moments (1, v, ṽ, v ṽᵀ, |v|², |ṽ|²), so no neighbourhood
is ever enumerated; the 3x3 SVDs are batched.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidMeshError


@dataclass
class NoiseFilterResult:
    """valid (N,) bool kept vertices; energy (N,) E_i of the last iteration (0 where undefined);
    iterations int; kept_per_iteration list[int] (valid count after each iteration)."""

    valid: np.ndarray
    energy: np.ndarray
    iterations: int
    kept_per_iteration: list = field(default_factory=list)


def _adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = e[e[:, 0] != e[:, 1]]
    a = sp.coo_matrix((np.ones(2 * len(e), np.float32), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(n, n)).tocsr()
    a.data[:] = 1.0
    return a


def kring_rows(faces: np.ndarray, n: int, rows: np.ndarray, k: int,
               start: sp.csr_matrix | None = None, k_start: int = 0) -> sp.csr_matrix:
    """(len(rows), n) binary csr: for each vertex in ``rows``, the vertices within graph distance
    <= k (itself included). ``start`` (same rows) at distance ``k_start`` lets rings grow
    incrementally across filter iterations; only the rows still needed are grown."""
    a1 = (_adjacency(faces, n) + sp.identity(n, dtype=np.float32, format="csr")).tocsr()
    if start is None:
        r = sp.csr_matrix((np.ones(len(rows), np.float32), (np.arange(len(rows)), rows)), shape=(len(rows), n))
        k_start = 0
    else:
        r = start
    for _ in range(k - k_start):
        r = r @ a1
        r.data[:] = 1.0
    return r


def _unit_height(x: np.ndarray) -> np.ndarray:
    h = float(np.ptp(x[:, 1]))
    return (x - x.mean(0)) / (h if h > 0 else 1.0)


def rigidity_energy(reach: sp.csr_matrix, rows: np.ndarray, v: np.ndarray, t: np.ndarray,
                    valid: np.ndarray, relative: bool = False) -> np.ndarray:
    """E_i for the vertices ``rows`` (R,) over their valid neighbours; reach (R,N) from
    kring_rows (self included: its p = q = 0 adds nothing); v, t (N,3). Returns (R,)."""
    D = reach @ sp.diags(valid.astype(np.float64))
    n = np.asarray(D.sum(1)).ravel()
    vt = np.einsum("ni,nj->nij", v, t).reshape(-1, 9)
    mom = np.concatenate([v, t, vt, (v * v).sum(1, keepdims=True), (t * t).sum(1, keepdims=True)], axis=1)
    S = D @ mom
    Sv, St, Svt, Svv, Stt = S[:, :3], S[:, 3:6], S[:, 6:15].reshape(-1, 3, 3), S[:, 15], S[:, 16]
    vi, ti = v[rows], t[rows]
    # H_i = Σ (v_j - v_i)(t_j - t_i)ᵀ
    H = (Svt - np.einsum("ni,nj->nij", Sv, ti) - np.einsum("ni,nj->nij", vi, St)
         + n[:, None, None] * np.einsum("ni,nj->nij", vi, ti))
    pp = Svv - 2 * (vi * Sv).sum(1) + n * (vi * vi).sum(1)
    qq = Stt - 2 * (ti * St).sum(1) + n * (ti * ti).sum(1)
    U, _, Vt = np.linalg.svd(H)
    # R = V Uᵀ maximises tr(R H); flip the last axis if that would be a reflection
    V_ = np.transpose(Vt, (0, 2, 1)).copy()
    d = np.sign(np.linalg.det(V_ @ np.transpose(U, (0, 2, 1))))
    d[d == 0] = 1.0
    V_[:, :, 2] *= d[:, None]
    R = V_ @ np.transpose(U, (0, 2, 1))
    tr = np.einsum("nij,nji->n", R, H)
    e = np.maximum(pp + qq - 2 * tr, 0.0)
    if relative:  # residual relative to the neighbourhood's own spread (not in the paper)
        e = e / np.maximum(pp + qq, 1e-12)
    return e


def _representatives(v: np.ndarray, target: int) -> np.ndarray:
    """About ``target`` spatially uniform vertex indices: one per cell of a voxel grid."""
    lo, hi = v.min(0), v.max(0)
    vol = float(np.prod(np.maximum(hi - lo, 1e-9)))
    cell = (vol / target) ** (1 / 3)
    for _ in range(20):  # the surface fills few cells: shrink until enough are occupied
        key = np.floor((v - lo) / cell).astype(np.int64)
        _, first = np.unique(key, axis=0, return_index=True)
        if len(first) >= 0.8 * target:
            break
        cell *= 0.8
    return np.sort(first)


def noise_filter(vertices: np.ndarray, faces: np.ndarray, targets: np.ndarray,
                 valid: np.ndarray | None = None, max_iters: int = 4, sigma: float = 0.5,
                 floor: float = 1e-10, exact_max_vertices: int = 1500,
                 sampled_from_k: int = 9, relative: bool = False) -> NoiseFilterResult:
    """Filter correspondences vertices[i] -> targets[i] (both (N,3); faces (F,3) of the character).

    valid: (N,) initial set (default all). ``floor``: energies at or below it (unit-height
    units², i.e. exact local rigidity up to round-off) are never dropped, so a perfect match
    keeps every vertex.

    Speed (the one departure from the paper, named here): a 16-ring holds ~850 vertices, and
    growing exact 16-rings of every vertex of a 20k mesh takes several seconds. On meshes with
    more than ``exact_max_vertices`` vertices, rings with K >= ``sampled_from_k`` therefore use
    as neighbours only a spatially uniform subset of about ``exact_max_vertices`` vertices (one
    per voxel); membership is still the exact graph distance <= K (rings grown from the subset),
    and every vertex is still a centre with its own rotation and energy.

    ``relative=True`` (not in the paper, off by default) divides E_i by Σ_j (|p_j|² + |q_j|²):
    the paper's E_i grows with the physical size of the K-ring, so on meshes with uneven vertex
    density (dense face and hands, coarse limbs) it drops coarse regions first.
    """
    v = np.asarray(vertices, np.float64)
    t = np.asarray(targets, np.float64)
    if v.shape != t.shape or v.ndim != 2 or v.shape[1] != 3:
        raise InvalidMeshError(f"noise filter: vertices {v.shape} and targets {t.shape} must both be (N,3)")
    if not (np.isfinite(v).all() and np.isfinite(t).all()):
        raise InvalidMeshError("noise filter: vertices or targets contain NaN or inf")
    f = np.asarray(faces, np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or (len(f) and (f.min() < 0 or f.max() >= len(v))):
        raise InvalidMeshError("noise filter: faces must be (F,3) indices into the vertices")
    n = len(v)
    cur = np.ones(n, bool) if valid is None else np.asarray(valid, bool).copy()
    vn, tn = _unit_height(v), _unit_height(t)
    energy = np.zeros(n)
    kept = []
    rows = np.nonzero(cur)[0]
    reach, k_done = None, 0            # exact rings of the current centres
    reps = _representatives(v, exact_max_vertices) if n > exact_max_vertices else None
    rep_reach, rep_k = None, 0         # exact rings grown from the representatives
    it = 0
    for it in range(1, max_iters + 1):
        k = it * it
        if reps is None or k < sampled_from_k:
            reach = kring_rows(f, n, rows, k, reach, k_done)
            k_done = k
            D = reach
        else:
            rep_reach = kring_rows(f, n, reps, k, rep_reach, rep_k)
            rep_k = k
            # centre i's neighbours: representatives within distance k (the graph is undirected)
            sel = sp.csr_matrix((np.ones(len(reps)), (np.arange(len(reps)), reps)), shape=(len(reps), n))
            D = (rep_reach.T.tocsr()[rows] @ sel).tocsr()
        E = rigidity_energy(D, rows, vn, tn, cur, relative)
        if len(E) == 0:
            break
        drop = (E > E.mean() + sigma * E.std()) & (E > floor)
        energy[:] = 0.0
        energy[rows] = E
        cur[rows[drop]] = False
        kept.append(int(cur.sum()))
        if not drop.any():
            break
        if reach is not None and k_done == k:
            reach = reach[~drop]
        rows = rows[~drop]
    return NoiseFilterResult(cur, energy, it, kept)
