"""Mesh topology for the cloth solver: edges, bending stencils, pieces, masses, colourings.

Everything here depends only on the faces (and the rest shape for masses), so it is built
once per garment.  All functions are vectorised; loops run over colours or rounds, never
over vertices, edges or faces.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ...errors import InvalidMeshError


def validate_faces(faces: np.ndarray, n_vertices: int, what: str = "garment") -> np.ndarray:
    """Return faces as (F,3) int64 after checking shape and index range."""
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InvalidMeshError(f"{what} faces must be a non-empty (F,3) array, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.isfinite(f)) or np.any(f != np.round(f)):
            raise InvalidMeshError(f"{what} faces must hold integer vertex indices")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= n_vertices:
        raise InvalidMeshError(
            f"{what} faces index vertices outside [0, {n_vertices}): min {f.min()}, max {f.max()}")
    return f


def validate_vertices(v: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
        raise InvalidMeshError(f"{what} must be a non-empty (N,3) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidMeshError(f"{what} holds non-finite coordinates")
    return a


def nondegenerate_faces(faces: np.ndarray) -> np.ndarray:
    """Mask (F,) of faces whose three indices differ."""
    return (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])


def unique_edges(faces: np.ndarray):
    """Undirected edges of a triangle mesh.

    Returns (edges (E,2) int64 with edges[:,0] < edges[:,1], edge_of_halfedge (3F,) int64)
    where half-edge 3*f+k is the edge from corner k to corner k+1 of face f.
    """
    he = np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2)
    he = np.sort(he, axis=1)
    edges, inv = np.unique(he, axis=0, return_inverse=True)
    return edges.astype(np.int64), inv.reshape(-1).astype(np.int64)


def bending_stencils(faces: np.ndarray):
    """Hinge stencils for every pair of faces sharing an edge (non-manifold edges: every pair).

    Returns (stencils (H,4) int64, face_pair (H,2) int64).  Stencil columns are
    (hinge vertex 0, hinge vertex 1, wing of face A, wing of face B); the order is fixed by
    sorted hinge indices, so the sign of the dihedral angle does not depend on face winding.
    Pairs whose two wings coincide (duplicate faces) are dropped.
    """
    F = len(faces)
    he = np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2)
    wing = np.roll(faces, -2, axis=1).reshape(-1)          # corner opposite each half-edge
    face_of = np.repeat(np.arange(F), 3)
    key = np.sort(he, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")
    g = inv[order]                                           # group id per sorted half-edge
    start = np.searchsorted(g, np.arange(len(counts)))
    size = counts[g]
    rank = np.arange(len(order)) - start[g]
    # half-edge at rank r pairs with the (size-1-r) half-edges after it in its group
    n_after = size - 1 - rank
    a_sorted = np.repeat(np.arange(len(order)), n_after)
    # offset 1..n_after for each repeated entry
    first = np.cumsum(n_after) - n_after
    offs = np.arange(len(a_sorted)) - np.repeat(first, n_after) + 1
    b_sorted = a_sorted + offs
    ha, hb = order[a_sorted], order[b_sorted]
    k = key[ha]
    st = np.stack([k[:, 0], k[:, 1], wing[ha], wing[hb]], axis=1).astype(np.int64)
    fp = np.stack([face_of[ha], face_of[hb]], axis=1).astype(np.int64)
    keep = st[:, 2] != st[:, 3]
    return st[keep], fp[keep]


def face_areas(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    c = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    return 0.5 * np.linalg.norm(c, axis=1)


def closed_surface(v: np.ndarray, faces: np.ndarray) -> bool:
    """True when the triangles are one connected surface, closed and consistently wound (every
    directed edge appears once and its reverse once), enclosing a positive volume.

    Such a surface's inside is unambiguous (no open shells, two-sided sheets or buried parts):
    the winding number alone decides it, and the cloth collider's voxel field can be coarse.
    Vertices split at UV seams leave edges unpaired: such a mesh counts as open (the
    conservative answer).  v (V,3) m, faces (F,3) int.
    """
    if len(faces) < 4:
        return False
    he = np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2)
    n = int(faces.max()) + 1
    fwd = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    if len(np.unique(fwd)) != len(fwd) or not np.array_equal(np.sort(fwd), np.sort(rev)):
        return False
    if len(np.unique(face_pieces(faces, n))) != 1:
        return False
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c))) > 0.0


def face_pieces(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Piece id per face = connected component of the face graph through shared vertices."""
    F = len(faces)
    rows = np.repeat(np.arange(F), 3)
    A = sp.csr_matrix((np.ones(3 * F), (rows, faces.reshape(-1))), shape=(F, n_vertices))
    # faces connected through vertices: bipartite graph faces+vertices
    G = sp.bmat([[None, A], [A.T, None]], format="csr")
    _, lab = connected_components(G, directed=False)
    face_lab = lab[:F]
    _, face_lab = np.unique(face_lab, return_inverse=True)
    return face_lab.astype(np.int64)


def vertex_from_faces(values_per_face: np.ndarray, faces: np.ndarray, n_vertices: int,
                      fill=0) -> np.ndarray:
    """A per-vertex integer value taken from its incident faces: the largest (so a seam
    vertex between an inner and an outer layer counts as outer).  Unused vertices get fill."""
    vals = np.asarray(values_per_face, dtype=np.int64)
    out = np.full(n_vertices, np.iinfo(np.int64).min, dtype=np.int64)
    np.maximum.at(out, faces.reshape(-1), np.repeat(vals, 3))
    out[out == np.iinfo(np.int64).min] = fill
    return out


def colour_constraints(members: np.ndarray, n_vertices: int, seed: int = 0) -> np.ndarray:
    """Colour constraints so that no two of one colour share a vertex (for Gauss-Seidel).

    members (C,k) int: the vertices of each constraint.  Returns colour (C,) int64.
    Vectorised Luby-style rounds: each round, every uncoloured constraint whose random
    priority is the largest among the candidates touching each of its vertices joins the
    current colour; its neighbours wait for the next colour.
    """
    C, k = members.shape
    rng = np.random.default_rng(seed)
    prio = rng.permutation(C).astype(np.int64) + 1
    colour = np.full(C, -1, dtype=np.int64)
    flat = members.reshape(-1)
    c = 0
    while np.any(colour < 0):
        cand = colour < 0
        while np.any(cand):
            best = np.zeros(n_vertices, dtype=np.int64)
            p = np.where(cand, prio, 0)
            np.maximum.at(best, flat, np.repeat(p, k))
            win = cand & np.all(best[members] == prio[:, None], axis=1)
            colour[win] = c
            # vertices now taken by this colour block their other candidates
            taken = np.zeros(n_vertices, dtype=bool)
            taken[members[win].reshape(-1)] = True
            cand = cand & ~win & ~np.any(taken[members], axis=1)
        c += 1
    return colour


def incidence_count(members: np.ndarray, n_vertices: int) -> np.ndarray:
    """Number of constraints touching each vertex (N,) float64."""
    return np.bincount(members.reshape(-1), minlength=n_vertices).astype(np.float64)


def tack_pairs(rest, faces, face_piece, face_layer, radius: float):
    """Where the separate pieces of one garment touch at rest: pairs (K,2) of an open-edge
    vertex of one piece and the nearest vertex of another piece of the same layer within
    ``radius`` m (rest shape), sorted and unique. A collar, yoke or pocket modelled as its
    own mesh island lies on the piece it is sewn to; unconnected, it slides off it (the
    corpus t-shirt's main piece, whose neck hole the collar covers, slid off the shoulders)."""
    from scipy.spatial import cKDTree

    from ..register.geom import boundary_vertices

    F = np.asarray(faces, np.int64)
    N = len(rest)
    vp = vertex_from_faces(face_piece, F, N, fill=-1)
    vl = vertex_from_faces(face_layer, F, N, fill=-1)
    bnd = np.nonzero(boundary_vertices(F, N))[0]
    if len(bnd) == 0 or len(np.unique(vp[vp >= 0])) < 2:
        return np.zeros((0, 2), np.int64)
    k = 8
    d, idx = cKDTree(rest).query(rest[bnd], k=k, distance_upper_bound=radius)
    ok = (idx < N)
    idx = np.where(ok, idx, 0)
    ok &= (vp[idx] != vp[bnd, None]) & (vl[idx] == vl[bnd, None]) & (vp[idx] >= 0)
    has = ok.any(1)
    first = np.argmax(ok, axis=1)[has]
    pairs = np.sort(np.stack([bnd[has], idx[has, first]], 1), axis=1)
    return np.unique(pairs, axis=0).astype(np.int64)
