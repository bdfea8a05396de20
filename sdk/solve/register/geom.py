"""Mesh helpers specific to the registration: unit face normals, the uniform Laplacian and open
boundary vertices. Units follow the inputs (metres).

Closest points come from :class:`sdk.geometry.SurfaceIndex` (rebuilt for a moving proxy: ~25 ms
for the 13k-vertex proxy, once per ICP round) and normals from :mod:`sdk.mesh`. The registration
fixes *which* triangle each point is paired with for one inner NLopt solve (see terms.py); the
squared distance to a fixed triangle is C1 in both the point and the triangle corners, so the
inner objective is smooth.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ...mesh import face_normals


def unit_face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit face normals (F,3) (right-hand winding); zero for degenerate faces."""
    n = face_normals(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)


def surface_pairs(index, points: np.ndarray):
    """Closest surface points of ``points`` (M,3) on a :class:`sdk.geometry.SurfaceIndex`.

    Returns (face (M,), bary (M,3), point (M,3), squared distance (M,))."""
    d, q, f, b = index.query(points)
    return f, b, q, d * d


def neighbour_mean(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """M = D^-1 A over the mesh edges (V,V), so (M x)_i = mean of vertex i's neighbours (0 for
    a vertex on no face)."""
    f = np.asarray(faces, dtype=np.int64)
    i = f[:, [0, 1, 2, 1, 2, 0]].reshape(-1)
    j = f[:, [1, 2, 0, 0, 1, 2]].reshape(-1)
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices)).tocsr()
    A.data[:] = 1.0                       # duplicate edges count once
    deg = np.asarray(A.sum(1)).ravel()
    return sp.diags(1.0 / np.where(deg > 0, deg, 1.0)) @ A


def uniform_laplacian(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """L = I - D^-1 A over the mesh edges (V,V), so (L x)_i = x_i - mean of its neighbours."""
    return (sp.eye(n_vertices) - neighbour_mean(faces, n_vertices)).tocsr()


def boundary_vertices(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) bool: vertices on an open boundary edge (edge used by exactly one face)."""
    e = np.sort(np.asarray(faces)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    u, cnt = np.unique(e, axis=0, return_counts=True)
    out = np.zeros(n_vertices, dtype=bool)
    out[u[cnt == 1].reshape(-1)] = True
    return out


def coarse_basis(vertices: np.ndarray, faces: np.ndarray, n_coarse: int, smooth_steps: int = 6,
                 seed: int = 0):
    """A smooth, sparse partition of unity U (V,K) over K coarse vertices: d = U @ d_coarse.

    Coarse vertices by farthest-point sampling (mesh vertices, Euclidean, seeded start); every
    vertex is assigned to its nearest coarse vertex along the mesh graph (so fingers or thighs
    that touch in space do not share), and the one-hot assignment is smoothed ``smooth_steps``
    times by neighbour averaging (rows keep summing to one). Returns (U csr (V,K), ids (K,))."""
    from scipy.sparse.csgraph import dijkstra

    V = len(vertices)
    K = int(min(max(n_coarse, 1), V))
    rng = np.random.default_rng(seed)
    ids = np.empty(K, dtype=np.int64)
    ids[0] = rng.integers(V)
    dmin = np.linalg.norm(vertices - vertices[ids[0]], axis=1)
    for k in range(1, K):                       # K iterations of a vectorised distance update
        ids[k] = int(np.argmax(dmin))
        dmin = np.minimum(dmin, np.linalg.norm(vertices - vertices[ids[k]], axis=1))
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    w = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    G = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(V, V)).tocsr()
    _, _, src = dijkstra(G, directed=False, indices=ids, min_only=True, return_predecessors=True)
    owner = np.searchsorted(np.sort(ids), src)            # coarse column of each vertex's source
    order = np.argsort(ids)
    col = order[np.clip(owner, 0, K - 1)]
    U = sp.csr_matrix((np.ones(V), (np.arange(V), col)), shape=(V, K))
    A = (G > 0).astype(np.float64) + sp.identity(V)
    S = sp.diags(1.0 / np.asarray(A.sum(1)).ravel()) @ A
    for _ in range(smooth_steps):
        U = (S @ U).tocsr()
    U.eliminate_zeros()
    return U, ids
