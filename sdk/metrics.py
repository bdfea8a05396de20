"""Accuracy metrics shared by tests, benchmarks and training tools.

Units follow the inputs (metres in the SDK). Correspondence errors are usually reported on the
height-normalised proxy: pass ``height`` to divide distances by it.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .geometry import InsideTester, SurfaceIndex, face_sample_chain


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


def strain_stats(vertices: np.ndarray, rest: np.ndarray, edges: np.ndarray,
                 exclude: np.ndarray | None = None) -> dict:
    """Summary of :func:`edge_strain`: mean |strain|, p95 |strain|, max stretch, max compression.
    exclude: (E,) bool, edges left out (box-mesh seam bridges: :func:`seam_bridge_edges`)."""
    edges = np.asarray(edges)
    if exclude is not None and (~np.asarray(exclude)).any():
        edges = edges[~np.asarray(exclude)]
    s = edge_strain(vertices, rest, edges)
    a = np.abs(s)
    return {"mean_abs": float(a.mean()), "p95_abs": float(np.percentile(a, 95)),
            "max_stretch": float(s.max()), "max_compression": float(-s.min())}


# ----------------------------------------------------------------------------- viewer-level metrics
# What a viewer sees rather than what the vertices do: cloth faces through the body, body
# poking out between cloth vertices, garments that slid down. Metres, y-up.

#: barycentric weights (7,3) of a face's sample points (:func:`face_samples`): the level-3 grid
#: without its corners, 6 edge points and the centroid
FACE_SAMPLE_BARY = np.array([(i, j, 3 - i - j) for i in range(4) for j in range(4 - i)
                             if max(i, j, 3 - i - j) < 3], np.float64) / 3.0


def face_samples(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 7, 3) sample points per triangle: the level-3 barycentric grid minus the corners."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    return np.einsum("sk,fkd->fsd", FACE_SAMPLE_BARY, tri)


def clipped_faces(vertices: np.ndarray, faces: np.ndarray, inside: InsideTester,
                  depth: SurfaceIndex | None = None, tol: float = 0.0, with_vertices: bool = False):
    """(F,) bool: garment triangles with any of their 7 sample points (:func:`face_samples`)
    inside the character (``inside``: the character's :class:`InsideTester`). Catches a face
    that passes through a limb while all three of its vertices stay outside.

    The edge samples (at 1/3 and 2/3) are shared by the two faces of an edge: each is tested
    once (4 points per face instead of 7 on a closed mesh), together with the vertices, joined
    along each edge through its two points and from each centroid to its nearest corner
    (:meth:`InsideTester.along`).
    ``depth`` (the body's SurfaceIndex) and ``tol`` m: a point counts only when it is also
    more than tol from the body's surface (a cloth resting on the body touches it).
    ``with_vertices``: also return which vertices are inside, (F,) and (N,)."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    if len(F) == 0:
        none = np.zeros(0, dtype=bool)
        return (none, inside(V)) if with_vertices else none
    P, links, inv = face_sample_chain(V, F)
    n, m = len(V), (len(P) - len(V) - len(F)) // 2
    all_in = inside.along(P, links)
    vin, hit = all_in[:n], all_in[n:]
    if depth is not None and hit.any():
        hit[hit] = depth.query(P[n:][hit])[0] > tol
    edge_hit = hit[:m] | hit[m:2 * m]
    clipped = edge_hit[inv].any(axis=1) | hit[2 * m:]
    return (clipped, vin) if with_vertices else clipped


def clipping_faces(vertices: np.ndarray, faces: np.ndarray, inside: InsideTester) -> float:
    """Share of garment triangles that clip into the character, in [0, 1] (:func:`clipped_faces`)."""
    return float(clipped_faces(vertices, faces, inside).mean()) if len(faces) else 0.0


def oriented_vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V,3) unit area-weighted vertex normals, flipped per connected piece so they point away
    from the piece's enclosed volume (outward for garments wound either way; a tube or a
    shell around a body encloses positive volume with outward normals)."""
    from scipy.sparse.csgraph import connected_components

    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # 2 × area × normal
    e = F[:, [0, 1, 1, 2]].reshape(-1, 2)
    n_comp, comp = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(V),) * 2),
                                        directed=False)
    fc = comp[F[:, 0]]
    centre = np.zeros((n_comp, 3))
    np.add.at(centre, comp, V)
    centre /= np.maximum(np.bincount(comp, minlength=n_comp), 1)[:, None]
    vol = np.zeros(n_comp)
    np.add.at(vol, fc, np.einsum("fd,fd->f", fn, V[F].mean(1) - centre[fc]))
    fn = fn * np.where(vol[fc] < 0, -1.0, 1.0)[:, None]
    vn = np.zeros_like(V)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)


POKE_TOL = 1e-3     # m: a body vertex closer than this to the cloth touches it, it does not poke
POKE_REACH = 0.10   # m: body vertices farther than this from every cloth vertex are not covered


def poke_through(garment_vertices: np.ndarray, garment_faces: np.ndarray, character_vertices: np.ndarray,
                 inside: InsideTester, tol: float = POKE_TOL) -> dict:
    """Character vertices showing through the cloth, within the region the garment covers.

    A character vertex v pokes through when its closest garment point q (i) is not on the
    garment's open-boundary ring (necklines, cuffs, hems: beyond them the body is uncovered),
    (ii) lies inside the character (the cloth is under the skin there) and (iii) has v on its
    outer side (along the outward cloth normal) with a depth over ``tol``. An arm hanging beside
    a dress fails (ii); a head above a neckline fails (i).

    The depth is |v − q|, but at most how deep q lies under the character's surface (its
    distance to it): where the body shows through, the cloth is that far under the skin. A
    vertex beyond a bunched cuff has its closest cloth point on the fold, not on the boundary
    ring: on the corpus's GR2 shirt the hand up to 94 mm past a cuff sunk 1.4-3.5 mm into the
    wrist counted as 94 mm deep (the shirt's deepest poke is now 4.4 mm). On a fine mesh v lies
    over q and both are the same; under a sharp corner the distance to the surface is smaller
    (by up to 1/sqrt(3) under a cube's corner).
    Returns {"count": int, "max_depth_mm": float, "vertices": (K,) ids}.
    """
    from .solve.register.geom import boundary_vertices

    G = np.asarray(garment_vertices, np.float64)
    Fg = np.asarray(garment_faces, np.int64)
    C = np.asarray(character_vertices, np.float64)
    near = cKDTree(G).query(C, distance_upper_bound=POKE_REACH)[0] < np.inf
    cand = np.nonzero(near)[0]
    none = {"count": 0, "max_depth_mm": 0.0, "vertices": np.zeros(0, np.int64)}
    if len(cand) == 0:
        return none
    d, q, f, bary = SurfaceIndex.build(G, Fg).query(C[cand])
    corner = Fg[f, np.argmax(bary, axis=1)]
    covered = ~boundary_vertices(Fg, len(G))[corner]
    n = np.einsum("mk,mkd->md", bary, oriented_vertex_normals(G, Fg)[Fg[f]])
    outside = np.einsum("md,md->m", C[cand] - q, n) > 0
    sel = covered & outside & (d > tol)
    sel[sel] = inside(q[sel])
    if sel.any():
        under = inside.closest(q[sel])[0]
        d[sel] = np.minimum(d[sel], under)
        sel &= d > tol
    if not sel.any():
        return none
    return {"count": int(sel.sum()), "max_depth_mm": float(d[sel].max() * 1e3), "vertices": cand[sel]}


def worse_side_mean(values: np.ndarray, x: np.ndarray) -> float:
    """The larger of the means of ``values`` on either side of the median of ``x`` (a
    garment slipping off one shoulder, or down one hip, is as visible as off both)."""
    values = np.asarray(values, np.float64)
    if len(values) == 0:
        return 0.0
    left = np.asarray(x) <= np.median(x)
    sides = [values[m].mean() for m in (left, ~left) if m.any()]
    return float(max(sides))


def slid(rest_vertices: np.ndarray, final_vertices: np.ndarray, anchor: np.ndarray,
         rest_proxy: np.ndarray, final_proxy: np.ndarray, proxy_faces: np.ndarray, height: float) -> float:
    """How far the garment's anchor (waistband of a bottom; neckline and shoulders of a top)
    moved down the body between the rest garment around the proxy fitted inside it and the
    final drape, in body heights (positive = lower than worn; 0 for an empty anchor), on the
    worse of its two sides (left and right of the rest garment's x median).

    Each anchor vertex is tied to its closest point on the rest-fitted proxy (``rest_proxy``
    vertices); the same surface point on the proxy fitted to the character (``final_proxy``,
    same faces), plus the vertex's rest height offset, is where it should sit. Characters are
    upright (y-up), so down the body is −y."""
    a = np.asarray(anchor, np.int64)
    if len(a) == 0:
        return 0.0
    P = np.asarray(rest_vertices, np.float64)[a]
    _, q, f, bary = SurfaceIndex.build(rest_proxy, proxy_faces).query(P)
    target = np.einsum("mk,mkd->md", bary, np.asarray(final_proxy, np.float64)[np.asarray(proxy_faces)[f]])
    expected_y = target[:, 1] + (P[:, 1] - q[:, 1])
    return worse_side_mean(expected_y - np.asarray(final_vertices, np.float64)[a, 1], P[:, 0]) / height


def seam_bridge_edges(rest_vertices: np.ndarray, faces: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E,) bool: box-mesh seam bridges among ``edges`` (the slivers the cloth stage repairs,
    :func:`sdk.solve.cloth.rest.repair_box_mesh_rest`); all False for ordinary garments."""
    from .solve.cloth.rest import SLIVER_FACTOR, repair_box_mesh_rest

    rep = repair_box_mesh_rest(rest_vertices, faces)
    if rep.rest_triangles is None:
        return np.zeros(len(edges), dtype=bool)
    R = np.asarray(rest_vertices, np.float64)
    return np.linalg.norm(R[edges[:, 0]] - R[edges[:, 1]], axis=1) > SLIVER_FACTOR * rep.median_edge
