"""Accuracy metrics shared by tests, benchmarks and training tools.

Units follow the inputs (metres in the SDK). Correspondence errors are usually reported on the
height-normalised proxy: pass ``height`` to divide distances by it.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .geometry import InsideTester, SurfaceIndex


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance between point sets a (N,3) and b (M,3).

    Mean squared nearest-neighbour distance a→b plus b→a (units²). Sample surfaces densely
    (e.g. vertices of fine meshes) before calling, it is a point-set measure.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float((da ** 2).mean() + (db ** 2).mean())


def point_to_mesh(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) exact distance from each point to the triangle mesh surface (units)."""
    return SurfaceIndex.build(vertices, faces).query(points)[0]


def inside_mask(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                index: InsideTester | None = None) -> np.ndarray:
    """(N,) bool: points inside the mesh (:class:`sdk.geometry.InsideTester`).

    Generalized winding number (exact for closed, consistently wound meshes) OR a voxel
    flood-fill/enclosure test (open shells, inconsistent winding, two-sided sheets, many
    interpenetrating components — robots). Build the tester once to reuse it: ``index=``.
    """
    idx = index if index is not None else InsideTester.build(vertices, faces)
    return idx(points)


def interpenetration_ratio(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                           index: InsideTester | None = None) -> float:
    """Share of ``points`` (garment vertices) inside the body mesh (vertices, faces), in [0,1]."""
    return float(inside_mask(points, vertices, faces, index=index).mean())


def mean_euclidean_error(pred: np.ndarray, gt: np.ndarray, height: float = 1.0) -> float:
    """Mean ‖pred − gt‖ over rows, divided by ``height`` (MEE)."""
    return float(np.linalg.norm(np.asarray(pred) - np.asarray(gt), axis=-1).mean() / height)


class GeodesicOracle:
    """Approximate geodesic distances on a fixed mesh (e.g. the canonical proxy).

    Dijkstra on the 1-ring + 2-ring edge graph (2-ring shortcuts cut the zig-zag overestimate of
    plain edge paths to a few per cent). Distances between surface points use the nearest
    vertex of each point plus its offset, which is exact to within one edge length.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        V = np.asarray(vertices, np.float64)
        F = np.asarray(faces, np.int64)
        e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        e = np.unique(e, axis=0)
        n = len(V)
        A = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
        A = ((A + A.T) > 0).astype(np.float64)
        A2 = ((A @ A + A) > 0).tocoo()
        keep = A2.row < A2.col
        r, c = A2.row[keep], A2.col[keep]
        w = np.linalg.norm(V[r] - V[c], axis=1)
        self.graph = coo_matrix((w, (r, c)), shape=(n, n)).tocsr()
        self.vertices = V
        self.faces = F
        self._tree = cKDTree(V)

    def between(self, a_pts: np.ndarray, b_pts: np.ndarray) -> np.ndarray:
        """(N,) geodesic distance between surface points a_pts[i] and b_pts[i] (both (N,3))."""
        _, ia = self._tree.query(a_pts)
        _, ib = self._tree.query(b_pts)
        src, inv = np.unique(ib, return_inverse=True)
        out = np.empty(len(ia))
        for s in range(0, len(src), 256):  # bounded memory: 256 × V floats per block
            D = dijkstra(self.graph, directed=False, indices=src[s:s + 256])
            sel = (inv >= s) & (inv < s + 256)
            out[sel] = D[inv[sel] - s, ia[sel]]
        # a geodesic is never shorter than the straight segment (fixes same-vertex pairs)
        direct = np.linalg.norm(np.asarray(a_pts) - np.asarray(b_pts), axis=1)
        return np.maximum(out, direct)


def mean_geodesic_error(pred_pts: np.ndarray, gt_pts: np.ndarray, oracle: GeodesicOracle,
                        height: float = 1.0) -> float:
    """Mean geodesic distance between predicted and true surface points (MGE), / ``height``."""
    return float(oracle.between(pred_pts, gt_pts).mean() / height)


def edge_strain(vertices: np.ndarray, rest: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E,) signed strain (l − l0)/l0 per edge; positive = stretched."""
    l = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    l0 = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    return (l - l0) / np.maximum(l0, 1e-12)


def strain_stats(vertices: np.ndarray, rest: np.ndarray, edges: np.ndarray) -> dict:
    """Summary of :func:`edge_strain`: mean |strain|, p95 |strain|, max stretch, max compression."""
    s = edge_strain(vertices, rest, edges)
    a = np.abs(s)
    return {"mean_abs": float(a.mean()), "p95_abs": float(np.percentile(a, 95)),
            "max_stretch": float(s.max()), "max_compression": float(-s.min())}
