"""Geometry helpers of the registration: exact point-triangle projection, candidate search,
vertex normals, uniform Laplacian. Units follow the inputs (metres).

The registration fixes *which* triangle each point is paired with for one inner NLopt solve and
re-projects onto that triangle at every evaluation; the squared distance to a fixed triangle is
C1 in both the point and the triangle corners, so the inner objective is smooth (envelope
theorem: its gradient is the fixed-barycentre gradient).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


def _dot(x, y):
    return x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1] + x[:, 2] * y[:, 2]


def _cross(x, y):
    return np.stack([x[:, 1] * y[:, 2] - x[:, 2] * y[:, 1],
                     x[:, 2] * y[:, 0] - x[:, 0] * y[:, 2],
                     x[:, 0] * y[:, 1] - x[:, 1] * y[:, 0]], axis=1)


def _seg_t(p, a, ab):
    """Parameter t in [0,1] of the closest point on segments a + t ab."""
    den = _dot(ab, ab)
    return np.clip(_dot(p - a, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0)


def project_to_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Closest points of p (M,3) on triangles (a,b,c) (M,3 each), pairwise.

    Returns (q (M,3), bary (M,3), dist2 (M,)). The plane projection is used when it falls inside
    the triangle, else the best of the three edge projections. Degenerate triangles fall back to
    their edges."""
    ab, ac = b - a, c - a
    n = _cross(ab, ac)
    nn = _dot(n, n)
    ok = nn > 1e-30
    ap = p - a
    inv = 1.0 / np.where(ok, nn, 1.0)
    v = _dot(_cross(ap, ac), n) * inv
    w = _dot(_cross(ab, ap), n) * inv
    u = 1.0 - v - w
    bary = np.stack([u, v, w], axis=1)
    out = ~(ok & (u >= 0) & (v >= 0) & (w >= 0))
    if out.any():
        po, ao, bo, co = p[out], a[out], b[out], c[out]
        t0 = _seg_t(po, ao, bo - ao)
        t1 = _seg_t(po, bo, co - bo)
        t2 = _seg_t(po, co, ao - co)
        q0 = ao + t0[:, None] * (bo - ao)
        q1 = bo + t1[:, None] * (co - bo)
        q2 = co + t2[:, None] * (ao - co)
        d = np.stack([_dot(po - q0, po - q0), _dot(po - q1, po - q1), _dot(po - q2, po - q2)], 1)
        k = np.argmin(d, axis=1)
        z = np.zeros_like(t0)
        b0 = np.stack([1 - t0, t0, z], 1)
        b1 = np.stack([z, 1 - t1, t1], 1)
        b2 = np.stack([t2, z, 1 - t2], 1)
        bary[out] = np.where((k == 0)[:, None], b0, np.where((k == 1)[:, None], b1, b2))
    q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:3] * c
    dd = p - q
    return q, bary, _dot(dd, dd)


def vertex_faces(faces: np.ndarray, n_vertices: int, max_deg: int | None = None) -> np.ndarray:
    """(V, D) incident face ids per vertex, padded with -1."""
    f = np.asarray(faces, dtype=np.int64)
    vid = f.reshape(-1)
    fid = np.repeat(np.arange(len(f)), 3)
    order = np.argsort(vid, kind="stable")
    vid, fid = vid[order], fid[order]
    counts = np.bincount(vid, minlength=n_vertices)
    D = int(counts.max()) if max_deg is None else max_deg
    start = np.r_[0, np.cumsum(counts)[:-1]]
    slot = np.arange(len(vid)) - np.repeat(start, counts)
    keep = slot < D
    out = np.full((n_vertices, D), -1, dtype=np.int64)
    out[vid[keep], slot[keep]] = fid[keep]
    return out


class MeshProjector:
    """Closest triangle of query points on a (possibly moving) mesh of fixed topology.

    Candidates are the faces around the ``k`` nearest vertices (KD-tree over the current
    vertex positions, rebuilt by :meth:`update`); the exact projection picks the best. The
    nearest-vertex shortcut can miss the true closest face only on meshes with very uneven
    triangle sizes — fine for the proxy and for typical garment / character meshes; use
    ``dense=True`` to add face-centroid samples to the tree for long thin triangles."""

    def __init__(self, vertices, faces, k: int = 3, dense: bool = False):
        self.faces = np.asarray(faces, dtype=np.int64)
        self.k = k
        self.dense = dense
        self.vf = vertex_faces(self.faces, len(vertices), max_deg=12)
        self.update(vertices)

    def update(self, vertices):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        pts = self.vertices
        if self.dense:
            pts = np.concatenate([pts, self.vertices[self.faces].mean(1)])
        self.tree = cKDTree(pts)

    def query(self, points: np.ndarray):
        """Returns (face (M,), bary (M,3), q (M,3), dist2 (M,)) for points (M,3)."""
        P = np.asarray(points, dtype=np.float64)
        M = len(P)
        k = min(self.k, self.tree.n)
        _, idx = self.tree.query(P, k=k)
        idx = idx.reshape(M, k)
        nv = len(self.vertices)
        cand = self.vf[np.minimum(idx, nv - 1)]                    # (M,k,D)
        cand = np.where((idx < nv)[:, :, None], cand, -1).reshape(M, -1)
        if self.dense:
            cand = np.concatenate([cand, np.where(idx >= nv, idx - nv, -1)], axis=1)
        # project only the valid (point, face) pairs, then a segmented argmin per point
        row, col = np.nonzero(cand >= 0)
        fc = cand[row, col]
        tri = self.vertices[self.faces[fc]]
        q, bary, d2 = project_to_triangles(P[row], tri[:, 0], tri[:, 1], tri[:, 2])
        order = np.lexsort((d2, row))                              # by point, then distance
        first = order[np.r_[0, np.nonzero(np.diff(row[order]))[0] + 1]]
        return fc[first], bary[first], q[first], d2[first]


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit face normals (F,3) (right-hand winding); zero for degenerate faces."""
    t = vertices[faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 0, ln, 1.0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V,3)."""
    t = vertices[faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    idx = np.asarray(faces).reshape(-1)
    vn = np.stack([np.bincount(idx, weights=np.repeat(n[:, c], 3), minlength=len(vertices))
                   for c in range(3)], axis=1)
    ln = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(ln > 0, ln, 1.0)


def uniform_laplacian(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """L = I - D^-1 A over the mesh edges (V,V), so (L x)_i = x_i - mean of its neighbours."""
    f = np.asarray(faces, dtype=np.int64)
    i = f[:, [0, 1, 2, 1, 2, 0]].reshape(-1)
    j = f[:, [1, 2, 0, 0, 1, 2]].reshape(-1)
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices)).tocsr()
    A.data[:] = 1.0                       # duplicate edges count once
    deg = np.asarray(A.sum(1)).ravel()
    Dinv = sp.diags(1.0 / np.where(deg > 0, deg, 1.0))
    return (sp.eye(n_vertices) - Dinv @ A).tocsr()


def boundary_vertices(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) bool: vertices on an open boundary edge (edge used by exactly one face)."""
    e = np.sort(np.asarray(faces)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    u, cnt = np.unique(e, axis=0, return_counts=True)
    out = np.zeros(n_vertices, dtype=bool)
    out[u[cnt == 1].reshape(-1)] = True
    return out
