"""Body collider: closest points on a (possibly moving) triangle surface.

Two levels, so the per-frame and per-substep work stay small:

* :class:`SurfaceTopology` - everything that depends only on the faces: degenerate and
  duplicate faces removed (a duplicate with either winding marks a two-sided sheet, the
  usual artefact of concatenated robot / game meshes), and the barycentric sample pattern
  used for the coarse search.  Built once per topology (the proxy along the whole
  transition, the real character mesh once).
* :class:`SurfaceFrame` - the surface at one frame: vertex normals and a ``cKDTree`` over
  surface samples.  ``candidates`` returns, for every cloth vertex, a few nearby faces.
  The solver then calls :func:`project` every substep with the body positions of that
  substep (linear between frames, same faces), which runs the exact point-triangle test
  only over those candidates.

Sign: a point is inside when ``dot(p - closest, n)`` < 0, with ``n`` the barycentric blend
of area-weighted vertex normals at the closest point (a pseudo-normal that is right on
edges and corners, where a face normal can be wrong).  Faces marked two-sided are never
"inside"; they push cloth away on whichever side it is.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ...errors import InvalidMeshError
from ...geometry import closest_point_on_triangles_soa
from ...mesh import vertex_normals
from .topology import face_areas, nondegenerate_faces, validate_faces, validate_vertices

_EPS = 1e-12


class SurfaceTopology:
    """Face-only precomputation of a collider surface.

    faces (F,3) int; ref_vertices (V,3) m (any frame, used to size the sample pattern);
    sample_spacing m: target distance between surface samples of the coarse search.
    Attributes: faces (F',3) cleaned, two_sided (F',) bool, sample_face (S,), sample_bary (S,3).
    """

    def __init__(self, faces, ref_vertices, sample_spacing: float = 0.01, name: str = "body"):
        v = validate_vertices(ref_vertices, f"{name} vertices")
        f = validate_faces(faces, len(v), name)
        f = f[nondegenerate_faces(f)]
        if len(f) == 0:
            raise InvalidMeshError(f"{name} has only degenerate faces")
        key = np.sort(f, axis=1)
        _, first, inv, cnt = np.unique(key, axis=0, return_index=True, return_inverse=True,
                                       return_counts=True)
        keep = np.sort(first)
        self.faces = f[keep]
        self.two_sided = (cnt[inv.reshape(-1)] > 1)[keep]
        self.n_vertices = len(v)
        self.n_duplicates_removed = len(f) - len(keep)
        area = face_areas(v, self.faces)
        self.faces = self.faces[area > 1e-14] if np.any(area > 1e-14) else self.faces
        self.two_sided = self.two_sided[area > 1e-14] if np.any(area > 1e-14) else self.two_sided
        self._build_samples(v, sample_spacing)
        # optional voxel signed-distance field (sdf.VoxelSDF) deciding inside/outside for
        # meshes whose normals cannot (set by the solver for real character meshes)
        self.sdf = None
        self.closed = False     # one closed, consistently wound surface (set by the solver)

    def _build_samples(self, v, spacing):
        tri = v[self.faces]
        emax = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
        n = np.clip(np.ceil(emax / max(spacing, 1e-6)).astype(np.int64), 1, 12)
        faces_idx, barys = [], []
        for k in np.unique(n):                      # loop over subdivision levels (<= 12)
            sel = np.nonzero(n == k)[0]
            # centroids of the k*k sub-triangles of a k-subdivided triangle
            i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
            up = (i + j) <= k - 1
            pts = [np.stack([i[up] + 1 / 3, j[up] + 1 / 3], 1)]
            dn = (i + j) <= k - 2
            pts.append(np.stack([i[dn] + 2 / 3, j[dn] + 2 / 3], 1))
            uv = np.concatenate(pts) / k
            b = np.stack([1 - uv.sum(1), uv[:, 0], uv[:, 1]], 1)
            faces_idx.append(np.repeat(sel, len(b)))
            barys.append(np.tile(b, (len(sel), 1)))
        self.sample_face = np.concatenate(faces_idx)
        self.sample_bary = np.concatenate(barys)


class SurfaceFrame:
    """A collider surface at one frame: vertices (V,3) m on a SurfaceTopology."""

    def __init__(self, topo: SurfaceTopology, vertices: np.ndarray):
        self.topo = topo
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.normals = vertex_normals(self.vertices, topo.faces)
        # a vertex whose face normals cancel has none: give it a fixed unit one so blended
        # contact normals never collapse to zero
        self.normals[~np.any(self.normals != 0, axis=1)] = (0.0, 1.0, 0.0)
        self.vertices_T = np.ascontiguousarray(self.vertices.T)
        tri = self.vertices[topo.faces[topo.sample_face]]
        self._samples = np.einsum("sk,skj->sj", topo.sample_bary, tri)
        self._tree = cKDTree(self._samples)

    def candidates(self, points: np.ndarray, k_faces: int = 6, k_samples: int = 12,
                   max_distance: float = np.inf):
        """Nearby faces per point: (N,k_faces) int64 face ids (rows padded with their first
        entry) and the distance to the nearest sample (N,) m.  Beyond max_distance only the
        single nearest face is returned (the bounded search prunes far points early)."""
        S = len(self._samples)
        k_samples = min(k_samples, S)
        d, idx = self._tree.query(points, k=k_samples, distance_upper_bound=max_distance)
        if k_samples == 1:
            d, idx = d[:, None], idx[:, None]
        lost = idx[:, 0] >= S
        if np.any(lost):
            # nothing within max_distance: the single nearest sample, found without a bound
            # (slower per point, but such points are few and may be deep inside the body)
            d0, i0 = self._tree.query(points[lost], k=1)
            d[lost, 0], idx[lost, 0] = d0, i0
        # pad misses with the row's nearest sample
        idx = np.where(idx >= S, idx[:, :1], idx)
        f = self.topo.sample_face[idx]
        # keep the first k_faces distinct faces per row, in order of sample distance
        order = np.argsort(f, axis=1, kind="stable")
        fs = np.take_along_axis(f, order, 1)
        dup = np.zeros_like(fs, dtype=bool)
        dup[:, 1:] = fs[:, 1:] == fs[:, :-1]
        first_pos = np.where(dup, k_samples + 1, order)
        rank = np.sort(first_pos, axis=1)[:, :k_faces]
        valid = rank <= k_samples
        rank = np.where(valid, rank, rank[:, :1])
        out = np.take_along_axis(f, np.minimum(rank, k_samples - 1), 1)
        if out.shape[1] < k_faces:
            out = np.concatenate([out, np.repeat(out[:, :1], k_faces - out.shape[1], 1)], 1)
        return out.astype(np.int64), d[:, 0]


@dataclass
class Projection:
    """Closest points of query points on a surface (all (M,...) arrays).

    face (M,) id into topology faces; bary (M,3); closest (M,3) m; dist (M,) signed m
    (negative inside); normal (M,3) unit contact normal pointing to the outside.
    """
    face: np.ndarray
    bary: np.ndarray
    closest: np.ndarray
    dist: np.ndarray
    normal: np.ndarray
    cand_d2: np.ndarray | None = None     # (M,K) squared distance to every candidate
    cand_sub: np.ndarray | None = None    # (M,k) nearest few candidates (set by the solver)
    cand_sub_d2: np.ndarray | None = None  # (M,k) their squared distances (inf: not queried)

    def nearest_candidates(self, cand: np.ndarray, k: int) -> np.ndarray:
        """The k candidates of each row closest at projection time (M,k)."""
        if cand.shape[1] <= k:
            return cand
        o = np.argsort(self.cand_d2, axis=1)[:, :k]
        return np.take_along_axis(cand, o, 1)

    def nearest_d2(self, cand: np.ndarray, k: int) -> np.ndarray:
        """Squared distances (M,k) to the candidates :meth:`nearest_candidates` keeps."""
        if cand.shape[1] <= k:
            return self.cand_d2
        return np.sort(self.cand_d2, axis=1)[:, :k]


def full_projection(n: int, idx: np.ndarray, pr: "Projection") -> "Projection":
    """Scatter a projection of the points ``idx`` into arrays for all n points; the others
    get face 0, dist +inf, zero normal (far outside)."""
    face = np.zeros(n, np.int64); face[idx] = pr.face
    bary = np.zeros((n, 3)); bary[idx] = pr.bary
    cl = np.zeros((n, 3)); cl[idx] = pr.closest
    dist = np.full(n, np.inf); dist[idx] = pr.dist
    nrm = np.zeros((n, 3)); nrm[idx] = pr.normal
    return Projection(face, bary, cl, dist, nrm)


def project(points, cand, topo: SurfaceTopology, verts, vnormals, verts_T=None) -> Projection:
    """Exact closest point of each point over its candidate faces.

    points (M,3); cand (M,K) face ids; verts (V,3) and vnormals (V,3) the surface at this
    instant (the solver blends them between frames); verts_T optional (3,V) contiguous copy.
    """
    M, K = cand.shape
    fv = topo.faces[cand.reshape(-1)]                       # (M*K,3)
    vT = np.ascontiguousarray(verts.T) if verts_T is None else verts_T
    P = np.repeat(np.ascontiguousarray(points.T), K, axis=1)
    a = np.take(vT, fv[:, 0], axis=1)
    b = np.take(vT, fv[:, 1], axis=1)
    c = np.take(vT, fv[:, 2], axis=1)
    cl, bary = closest_point_on_triangles_soa(P, a, b, c)
    diff = P - cl
    d2 = (diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2]).reshape(M, K)
    best = np.argmin(d2, axis=1) if K > 1 else np.zeros(M, np.int64)
    sel = np.arange(M) * K + best
    face = cand[np.arange(M), best]
    cl, bary, fvs = cl[:, sel].T, bary[:, sel].T, fv[sel]
    n = (vnormals[fvs[:, 0]] * bary[:, :1] + vnormals[fvs[:, 1]] * bary[:, 1:2]
         + vnormals[fvs[:, 2]] * bary[:, 2:])
    n /= np.maximum(np.sqrt(np.einsum("ij,ij->i", n, n)), _EPS)[:, None]
    diff = points - cl
    dist = np.sqrt(d2[np.arange(M), best])
    far = dist > 1e-9
    if topo.sdf is None:
        side = np.einsum("ij,ij->i", diff, n)
        sign = np.where((side < 0) & ~topo.two_sided[face], -1.0, 1.0)
        normal = np.where(far[:, None], diff * (sign / np.maximum(dist, _EPS))[:, None], n)
        return Projection(face, bary, cl, sign * dist, normal, d2)
    # field-decided sign: deep inside -> escape along the field gradient; near the surface
    # the side of the closest point is judged against the field's outward direction
    phi, grad = topo.sdf.sample(points)
    gl = np.sqrt(np.einsum("ij,ij->i", grad, grad))
    gn = np.where(gl[:, None] > _EPS, grad / np.maximum(gl, _EPS)[:, None], n)
    hh = 1.5 * topo.sdf.h
    deep = phi < -hh
    side = np.einsum("ij,ij->i", diff, gn)
    sign = np.where(deep | ((phi < hh) & (side < 0)), -1.0, 1.0)
    normal = np.where(far[:, None], diff * (sign / np.maximum(dist, _EPS))[:, None], gn)
    normal = np.where(deep[:, None], gn, normal)
    sd = np.where(deep, np.minimum(phi, -dist), sign * dist)
    return Projection(face, bary, cl, sd, normal, d2)
