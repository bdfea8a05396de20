"""Geometric queries on triangle meshes: closest points and generalized winding numbers.

Both work on any triangle soup (open, non-manifold, many components, duplicate faces), which is
what real characters are. Units are whatever the inputs use (metres in the SDK).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree


# a triangle whose squared sine of the angle at a (|ab x ac|^2 / (|ab|^2 |ac|^2)) is
# below this is treated as the union of its edges: its plane is numerically undefined
_FLAT = 1e-12


def turned_y(v, yaw_deg: float):
    """Points (N,3) turned ``yaw_deg`` about the vertical (y) axis through the origin, +z towards
    +x. Multiples of 90 degrees turn exactly (a permutation with signs), so turning a character
    there and back gives its vertices bit for bit."""
    a = np.radians(yaw_deg)
    c, s = (float(round(np.cos(a))), float(round(np.sin(a)))) if yaw_deg % 90 == 0 else (np.cos(a), np.sin(a))
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.asarray(v, np.float64) @ R.T


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def closest_point_on_triangles_soa(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Exact closest points of points ``p`` to triangles (a, b, c), pairwise, on component-major
    (3,M) arrays (row-wise contiguous arithmetic is ~1.7x faster in NumPy than (M,3) einsum).

    Returns (closest (3,M), barycentrics (3,M)).  Voronoi-region classification after Ericson,
    "Real-Time Collision Detection" §5.1.5: every region's answer is evaluated for all elements
    and blended with masks so that the first region that applies wins, as in the scalar
    algorithm.  Degenerate and needle triangles (collinear or coincident corners) are exactly the
    union of their edges, and get the nearest of their three edge points.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot3(ab, ap), _dot3(ac, ap)
    bp = p - b
    d3, d4 = _dot3(ab, bp), _dot3(ac, bp)
    cp = p - c
    d5, d6 = _dot3(ab, cp), _dot3(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    # d1 - d3 = |ab|², d2 - d6 = |ac|², (d4 - d3) + (d5 - d6) = |bc|²: the edge divisions below
    # can only fail on a flat triangle, which is redone from its edges at the end
    ab2, ac2 = d1 - d3, d2 - d6
    e43, e56 = d4 - d3, d5 - d6
    den = va + vb + vc                      # = |ab x ac|² (Lagrange identity)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = vb / den
        w = vc / den
        t_ab = d1 / ab2
        t_ac = d2 / ac2
        t_bc = e43 / (e43 + e56)
    # apply regions in reverse priority so the earliest test has the last word
    m = (va <= 0) & (e43 >= 0) & (e56 >= 0)               # edge BC
    v = np.where(m, 1 - t_bc, v); w = np.where(m, t_bc, w)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)                 # edge AC
    v = np.where(m, 0.0, v); w = np.where(m, t_ac, w)
    m = (d6 >= 0) & (d5 <= d6)                            # vertex C
    v = np.where(m, 0.0, v); w = np.where(m, 1.0, w)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)                 # edge AB
    v = np.where(m, t_ab, v); w = np.where(m, 0.0, w)
    m = (d3 >= 0) & (d4 <= d3)                            # vertex B
    v = np.where(m, 1.0, v); w = np.where(m, 0.0, w)
    m = (d1 <= 0) & (d2 <= 0)                             # vertex A
    v = np.where(m, 0.0, v); w = np.where(m, 0.0, w)
    # relative flatness test (an absolute one would flatten every millimetre-sized triangle);
    # "not >" also catches NaN from zero-length edges
    flat = ~(den > _FLAT * ab2 * ac2) | ~np.isfinite(v + w)
    if np.any(flat):
        v, w = v.copy(), w.copy()
        v[flat], w[flat] = _closest_on_edges(p[:, flat], a[:, flat], b[:, flat], c[:, flat])
    closest = a + ab * v + ac * w
    return closest, np.stack([1.0 - v - w, v, w])


def _closest_on_edges(p, a, b, c):
    """(v, w) barycentrics of the nearest point on the three edges of (3,M) triangles."""
    best_d2 = np.full(p.shape[1], np.inf)
    v = np.zeros(p.shape[1]); w = np.zeros(p.shape[1])
    # edge s -> e, point = s + t (e - s); bary (v, w) of that point for each edge
    for edge, (s, e) in enumerate(((a, b), (b, c), (c, a))):
        se, sp = e - s, p - s
        L2 = _dot3(se, se)
        t = np.clip(_dot3(se, sp) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        r = sp - se * t
        d2 = _dot3(r, r)
        better = d2 < best_d2
        best_d2 = np.where(better, d2, best_d2)
        # the point s + t (e - s) in barycentrics (v, w) of the triangle
        ev, ew = ((t, 0.0), (1.0 - t, t), (0.0, 1.0 - t))[edge]
        v = np.where(better, ev, v); w = np.where(better, ew, w)
    return v, w


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Exact closest points of points ``p`` (M,3) to triangles (a, b, c) (M,3 each), pairwise.

    Returns (points (M,3), barycentrics (M,3)).  Row-major front end of
    :func:`closest_point_on_triangles_soa` (same numbers).
    """
    q, bary = closest_point_on_triangles_soa(np.asarray(p, np.float64).T, np.asarray(a, np.float64).T,
                                             np.asarray(b, np.float64).T, np.asarray(c, np.float64).T)
    return q.T, bary.T


@dataclass
class SurfaceIndex:
    """A reusable closest-point index over a fixed triangle mesh.

    Dense surface samples (spacing <= ``spacing``) go in a KD-tree; a query's k nearest samples
    name candidate triangles, and the exact point-triangle distance picks the winner. Candidate
    misses are bounded by the sample spacing, so results are exact up to ~spacing²/size.
    """

    vertices: np.ndarray
    faces: np.ndarray
    sample_face: np.ndarray
    tree: cKDTree
    # component-major copy (3,V) of the vertices for the closest-point kernel
    vertices_T: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if self.vertices_T is None:
            self.vertices_T = np.ascontiguousarray(np.asarray(self.vertices, np.float64).T)

    @classmethod
    def build(cls, vertices: np.ndarray, faces: np.ndarray, spacing: float | None = None,
              max_samples: int = 400_000) -> "SurfaceIndex":
        V = np.asarray(vertices, dtype=np.float64)
        F = np.asarray(faces, dtype=np.int64)
        tri = V[F]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        if spacing is None:
            spacing = max(np.sqrt(area.sum() / max(len(F), 1)), 1e-6)
        n = np.maximum(np.ceil(area / spacing ** 2), 1).astype(np.int64)
        if n.sum() > max_samples:
            n = np.maximum((n * (max_samples / n.sum())).astype(np.int64), 1)
        fid = np.repeat(np.arange(len(F)), n)
        # centroid first, then stratified-ish random points (seeded: results are deterministic)
        rng = np.random.default_rng(0)
        r = rng.random((len(fid), 2))
        first = np.r_[0, np.cumsum(n)[:-1]]
        r[first] = (1 / 3, 1 / 3)
        flip = r.sum(1) > 1
        r[flip] = 1 - r[flip]
        t = tri[fid]
        pts = t[:, 0] + r[:, :1] * (t[:, 1] - t[:, 0]) + r[:, 1:] * (t[:, 2] - t[:, 0])
        return cls(vertices=V, faces=F, sample_face=fid, tree=cKDTree(pts))

    def query(self, points: np.ndarray, k: int = 8):
        """Closest surface points. Returns (distance (M,), point (M,3), face (M,), bary (M,3))."""
        P = np.asarray(points, dtype=np.float64)
        k = min(k, len(self.sample_face))
        _, idx = self.tree.query(P, k=k)
        idx = idx.reshape(len(P), k)
        cand = self.sample_face[idx]  # (M,k)
        fv = self.faces[cand.ravel()]
        VT = self.vertices_T
        PT = np.repeat(np.ascontiguousarray(P.T), k, axis=1)
        q, bary = closest_point_on_triangles_soa(PT, *(np.take(VT, fv[:, j], axis=1) for j in range(3)))
        r = q - PT
        d2 = _dot3(r, r).reshape(len(P), k)
        best = np.argmin(d2, axis=1)
        rows = np.arange(len(P)) * k + best
        return (np.sqrt(d2[np.arange(len(P)), best]), q[:, rows].T, cand[np.arange(len(P)), best],
                bary[:, rows].T)


def _solid_angles(PT: np.ndarray, TT: np.ndarray) -> np.ndarray:
    """Signed solid angle of triangles seen from points (van Oosterom & Strackee), pairwise, on
    component-major arrays (row arithmetic is ~3x faster in NumPy than (M,3) einsum/cross):
    PT (3,M) points, TT (9,M) triangle corners a, b, c as x, y, z rows."""
    Ax, Ay, Az = TT[0] - PT[0], TT[1] - PT[1], TT[2] - PT[2]
    Bx, By, Bz = TT[3] - PT[0], TT[4] - PT[1], TT[5] - PT[2]
    Cx, Cy, Cz = TT[6] - PT[0], TT[7] - PT[1], TT[8] - PT[2]
    la = np.sqrt(Ax * Ax + Ay * Ay + Az * Az)
    lb = np.sqrt(Bx * Bx + By * By + Bz * Bz)
    lc = np.sqrt(Cx * Cx + Cy * Cy + Cz * Cz)
    num = Ax * (By * Cz - Bz * Cy) + Ay * (Bz * Cx - Bx * Cz) + Az * (Bx * Cy - By * Cx)
    den = (la * lb * lc + (Ax * Bx + Ay * By + Az * Bz) * lc + (Bx * Cx + By * Cy + Bz * Cz) * la
           + (Cx * Ax + Cy * Ay + Cz * Az) * lb)
    return 2.0 * np.arctan2(num, den)


#: :meth:`WindingIndex.beyond`: the fast pass's opening ratio, and how near the level its
#: answer must be to be checked by the accurate sum (its largest measured error: 0.18)
SIDE_BETA = 1.2
SIDE_BAND = 0.4


@dataclass
class WindingIndex:
    """Fast generalized winding number (Barill et al. 2018, dipole order), vectorised traversal.

    A kd tree over face centroids stores per node its area-weighted normal sum (dipole), centre
    and radius. A node far from the query (distance > ``beta`` × radius) contributes its dipole;
    a near leaf is summed exactly (solid angles); a near inner node is opened. All (point, node)
    pairs of one tree level are processed as one NumPy batch. Robust to open meshes, duplicate
    opposite faces (they cancel) and interpenetrating components (>= 1 inside any of them).
    """

    vertices: np.ndarray
    faces: np.ndarray
    order: np.ndarray      # faces sorted so every node covers order[start:stop]
    start: np.ndarray
    stop: np.ndarray
    child: np.ndarray      # (nodes, 2), -1 for leaves
    centre: np.ndarray
    radius: np.ndarray
    dipole: np.ndarray
    beta: float = 2.0
    corners: tuple | None = field(default=None, repr=False, compare=False)   # for ray_hits, on first use
    CHUNK = 16384

    @classmethod
    def build(cls, vertices, faces, leaf_size: int = 16, beta: float = 2.0) -> "WindingIndex":
        V = np.asarray(vertices, dtype=np.float64)
        F = np.asarray(faces, dtype=np.int64)
        tri = V[F]
        cen = tri.mean(1)
        an = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(an, axis=1)
        order = np.arange(len(F))
        start, stop, child = [0], [len(F)], [[-1, -1]]
        i = 0
        while i < len(start):  # breadth-first median splits
            a, b = start[i], stop[i]
            if b - a > leaf_size:
                ids = order[a:b]
                ax = np.argmax(np.ptp(cen[ids], axis=0))
                order[a:b] = ids[np.argsort(cen[ids, ax], kind="stable")]
                h = a + (b - a) // 2
                child[i] = [len(start), len(start) + 1]
                start += [a, h]
                stop += [h, b]
                child += [[-1, -1], [-1, -1]]
            i += 1
        start, stop, child = np.array(start), np.array(stop), np.array(child)
        # per-node moments from prefix sums over the sorted faces
        so = order
        cw = np.concatenate([[0.0], np.cumsum(area[so])])
        cc = np.concatenate([np.zeros((1, 3)), np.cumsum(cen[so] * area[so, None], axis=0)])
        cd = np.concatenate([np.zeros((1, 3)), np.cumsum(an[so], axis=0)])
        wsum = cw[stop] - cw[start]
        cnt = (stop - start)[:, None]
        csum = np.concatenate([np.zeros((1, 3)), np.cumsum(cen[so], axis=0)])
        centre = np.where(wsum[:, None] > 0, (cc[stop] - cc[start]) / np.maximum(wsum, 1e-300)[:, None],
                          (csum[stop] - csum[start]) / cnt)
        dipole = cd[stop] - cd[start]
        # radius: farthest triangle corner from the centre, via per-face max corner distance
        # bounded by centroid distance + face size (cheap, conservative)
        fsize = np.linalg.norm(tri - cen[:, None], axis=2).max(1)
        # every (node, face below it) pair at once: F x depth pairs, one reduceat over nodes
        # (a Python loop over the ~2F/leaf nodes was 0.4 s on a 27k-face character)
        cnt = stop - start
        node = np.repeat(np.arange(len(start)), cnt)
        ids = so[_spans(start, cnt)]
        reach = np.linalg.norm(cen[ids] - centre[node], axis=1) + fsize[ids]
        radius = np.maximum.reduceat(reach, np.cumsum(cnt) - cnt)
        return cls(V, F, order, start, stop, child, centre, radius, dipole, beta)

    def __call__(self, points: np.ndarray, beta: float | None = None) -> np.ndarray:
        """Winding number per point (M,): ~1 inside a closed outward-wound surface, ~0 outside.
        ``beta``: the opening ratio of this evaluation (default the index's)."""
        beta = self.beta if beta is None else beta
        P = np.asarray(points, dtype=np.float64)
        out = np.zeros(len(P))
        PT = np.ascontiguousarray(P.T)
        # sorted faces' corners, component-major (9,F): one gather per leaf batch
        TT = np.ascontiguousarray(self.vertices[self.faces[self.order]].reshape(-1, 9).T)
        pm = np.arange(len(P))
        nd = np.zeros(len(P), dtype=np.int64)
        CT, DT = np.ascontiguousarray(self.centre.T), np.ascontiguousarray(self.dipole.T)
        while len(pm):
            d = [PT[k][pm] - CT[k][nd] for k in range(3)]
            r = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            far = r > beta * self.radius[nd]
            if far.any():
                nf, rf = nd[far], r[far]
                w = -(d[0][far] * DT[0][nf] + d[1][far] * DT[1][nf] + d[2][far] * DT[2][nf]) / (rf * rf * rf)
                out += np.bincount(pm[far], weights=w, minlength=len(P)) / (4 * np.pi)
            leaf = ~far & (self.child[nd, 0] < 0)
            if leaf.any():
                lp, ln = pm[leaf], nd[leaf]
                cnt = self.stop[ln] - self.start[ln]
                # exact sums in chunks of ~CHUNK solid angles: the temporaries stay in cache
                # (one batch of millions of pairs is several times slower)
                bounds = np.searchsorted(np.cumsum(cnt), np.arange(self.CHUNK, cnt.sum(), self.CHUNK))
                for lo, hi in zip(np.r_[0, bounds], np.r_[bounds, len(ln)]):
                    if hi <= lo:
                        continue
                    c = cnt[lo:hi]
                    rp = np.repeat(lp[lo:hi], c)
                    # face positions start[ln] .. stop[ln] for each pair, flattened
                    off = _spans(self.start[ln[lo:hi]], c)
                    om = _solid_angles(np.take(PT, rp, axis=1), np.take(TT, off, axis=1))
                    out += np.bincount(rp, weights=om, minlength=len(P)) / (4 * np.pi)
            inner = ~far & ~leaf
            pm = np.repeat(pm[inner], 2)
            nd = self.child[nd[inner]].ravel()
        return out

    def beyond(self, points: np.ndarray, level: float = 0.5, absolute: bool = False) -> np.ndarray:
        """(M,) bool: winding number (its magnitude with ``absolute``) > ``level``, as the
        index's own evaluation answers it, at a fraction of its cost.

        The sum is first taken with far nodes accepted from SIDE_BETA of their radius (3.5-4.3x
        faster on cloth beside a robot's 40k faces); only the points it leaves within SIDE_BAND
        of ``level`` are summed again at the index's beta.  On 1.1 M cloth points of ten corpus
        drapes (robots and a closed body) the two sums differed by at most 0.18, and none of
        those points lay within the band: every answer was the accurate sum's."""
        P = np.asarray(points, dtype=np.float64)
        w = self(P, SIDE_BETA)
        unsure = np.abs((np.abs(w) if absolute else w) - level) < SIDE_BAND
        if unsure.any():     # (an empty call would still gather every triangle)
            w[unsure] = self(P[unsure])
        return (np.abs(w) if absolute else w) > level

    def ray_hits(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(R,) bool: whether each ray origin + t·direction, t > 0, meets a triangle (any hit).

        A (ray, node) pair goes on only while the ray passes within the node's radius of its
        centre, ahead of the origin; leaves test their faces exactly (Moller-Trumbore); a ray
        that has hit opens no more nodes."""
        O = np.asarray(origins, np.float64)
        D = np.asarray(directions, np.float64)
        hit = np.zeros(len(O), bool)
        if self.corners is None:
            tri = self.vertices[self.faces[self.order]]
            self.corners = (tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        A, E1, E2 = self.corners
        rm, nd = np.arange(len(O)), np.zeros(len(O), np.int64)
        while len(rm):
            c = self.centre[nd] - O[rm]
            tc = np.einsum("ij,ij->i", c, D[rm])
            r = self.radius[nd]
            meet = (np.einsum("ij,ij->i", c, c) - tc * tc <= r * r) & (tc >= -r)
            rm, nd = rm[meet], nd[meet]
            leaf = self.child[nd, 0] < 0
            if leaf.any():
                ln = nd[leaf]
                cnt = self.stop[ln] - self.start[ln]
                rr = np.repeat(rm[leaf], cnt)
                ff = _spans(self.start[ln], cnt)
                hit[rr[_ray_meets_triangles(O[rr], D[rr], A[ff], E1[ff], E2[ff])]] = True
            inner = ~leaf & ~hit[rm]
            rm = np.repeat(rm[inner], 2)
            nd = self.child[nd[inner]].ravel()
        return hit


def _spans(start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """The positions start[i] .. start[i] + count[i] - 1 of every span, one flat array."""
    return np.repeat(start - (np.cumsum(count) - count), count) + np.arange(count.sum())


def _ray_meets_triangles(O, D, A, E1, E2) -> np.ndarray:
    """(K,) bool: ray k (origin O[k], direction D[k], t > 1e-9) meets triangle A + u E1 + v E2."""
    h = np.cross(D, E2)
    a = np.einsum("ij,ij->i", E1, h)
    ok = np.abs(a) > 1e-15
    f = 1.0 / np.where(ok, a, 1.0)
    s = O - A
    u = f * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, E1)
    v = f * np.einsum("ij,ij->i", D, q)
    t = f * np.einsum("ij,ij->i", E2, q)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)


#: the 26 grid directions (axes, face and body diagonals) as unit vectors, axes first
RAY_DIRECTIONS = np.array(sorted((d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)),
                                 key=lambda d: sum(map(abs, d))), np.float64)
RAY_DIRECTIONS /= np.linalg.norm(RAY_DIRECTIONS, axis=1, keepdims=True)


def enclosed(winding: WindingIndex, points: np.ndarray, max_escapes: int = 1) -> np.ndarray:
    """(M,) bool: points walled in by the surface, every one of the 26 grid rays from them
    meeting a triangle but at most ``max_escapes`` (the exact, point-level form of
    :func:`walled_in`: the inside of an open or hollow shell, which no viewer sees; a crevice
    between parts is seen along several of them). The axes go first, then the diagonals; a
    point that has shown two ways out is not cast again."""
    P = np.asarray(points, np.float64)
    escapes = np.zeros(len(P), np.int64)
    live = np.arange(len(P))
    for group in (RAY_DIRECTIONS[:6], RAY_DIRECTIONS[6:18], RAY_DIRECTIONS[18:]):
        if not len(live):
            break
        hits = winding.ray_hits(np.repeat(P[live], len(group), axis=0), np.tile(group, (len(live), 1)))
        escapes[live] += (~hits).reshape(len(live), len(group)).sum(1)
        live = live[escapes[live] <= max_escapes]
    return escapes <= max_escapes


def walled_in(band: np.ndarray) -> np.ndarray:
    """(X,Y,Z) bool: voxels from which all of the 26 grid rays (axes, face and body
    diagonals) but at most one meet a ``band`` voxel before they leave the grid.

    The inside of an open shell (a torso cover open at neck and arms) is walled in this way;
    a crevice between a robot's parts often is along the six axes alone but not along the
    diagonals (the corpus's GR3 robot: of 63k voxels walled in along the axes, 6.5k see out
    diagonally, and the cloth lying there was visibly outside in the renders).  The one ray
    let through is a hole's: a sphere with one face missing stays solid, not cut by the
    tube of voxels that see out through it."""
    escapes = np.zeros(band.shape, np.int8)
    for d in itertools.product((-1, 0, 1), repeat=3):
        if d != (0, 0, 0):
            escapes += ~_ray_meets(band, d)
    return escapes <= 1


def _ray_meets(band: np.ndarray, d: tuple) -> np.ndarray:
    """(X,Y,Z) bool: the ray from each voxel along the integer step d meets ``band`` (the
    voxel itself included): one sweep along an axis d moves on, each slice the band's slice
    OR the previous result shifted by d's other two components."""
    a = next(i for i in range(3) if d[i])
    B = np.moveaxis(band, a, 0)
    e0, e1 = (d[i] for i in range(3) if i != a)
    J, K = B.shape[1:]
    dst = (slice(max(0, -e0), J - max(0, e0)), slice(max(0, -e1), K - max(0, e1)))
    src = (slice(max(0, e0), J - max(0, -e0)), slice(max(0, e1), K - max(0, -e1)))
    R = np.empty_like(B)
    order = range(len(B) - 1, -1, -1) if d[a] > 0 else range(len(B))
    prev = None
    for i in order:
        R[i] = B[i]
        if prev is not None:
            R[i][dst] |= prev[src]
        prev = R[i]
    return np.moveaxis(R, 0, a)


@dataclass
class VoxelInside:
    """Inside test for triangle soups whose orientation cannot be trusted (robots, scans).

    The surface is rasterised into a voxel grid (dense surface samples), closed by one voxel
    of dilation, and the exterior is flood-filled from the grid border: every other voxel is
    inside. Points in the surface band (the voxels the surface itself occupies) are decided by
    their closest surface point: its normal is oriented outward by probing which side holds
    exterior voxels, and the point is inside when it lies behind it. Two-sided sheets,
    inconsistent winding and interpenetrating parts are all handled; gaps narrower than a voxel
    are closed.
    """

    origin: np.ndarray
    h: float
    inside: np.ndarray     # (X,Y,Z) bool: inside voxels (surface band excluded)
    band: np.ndarray       # (X,Y,Z) bool: surface band
    surface: SurfaceIndex

    @classmethod
    def build(cls, vertices, faces, h: float | None = None, max_voxels: int = 4_000_000,
              enclosure: bool = True) -> "VoxelInside":
        """``enclosure``: also count voxels walled in by the surface along all 26 grid rays
        (:func:`walled_in`) as inside (open shells); off for a closed surface, whose exterior
        the flood fill finds exactly (the rule would fill the gap under a lowered arm)."""
        from scipy import ndimage

        V = np.asarray(vertices, np.float64)
        F = np.asarray(faces, np.int64)
        lo, hi = V.min(0), V.max(0)
        ext = hi - lo
        if h is None:
            h = max(ext.max() / 256.0, (np.prod(ext + 1e-9) / max_voxels) ** (1 / 3))
        origin = lo - 3 * h
        shape = np.ceil((ext + 6 * h) / h).astype(int) + 1
        surf = SurfaceIndex.build(V, F, spacing=h / 2, max_samples=3_000_000)
        pts = surf.tree.data
        ijk = np.floor((pts - origin) / h).astype(int)
        occ = np.zeros(shape, dtype=bool)
        occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        band = ndimage.binary_dilation(occ, iterations=1)
        lab, _ = ndimage.label(~band)
        border = np.unique(np.concatenate([lab[0].ravel(), lab[-1].ravel(), lab[:, 0].ravel(),
                                           lab[:, -1].ravel(), lab[:, :, 0].ravel(), lab[:, :, -1].ravel()]))
        exterior = np.isin(lab, border[border > 0])
        # open shells (a robot's torso cover open at neck and arms) enclose space that a flood
        # fill cannot see: also count voxels walled in by the surface along all 26 grid rays
        enclosed = walled_in(band) if enclosure else np.zeros(shape, dtype=bool)
        inside = ~band & (~exterior | enclosed)
        return cls(origin=origin, h=h, inside=inside, band=band, surface=surf)

    def _cell(self, P):
        ijk = np.floor((P - self.origin) / self.h).astype(int)
        ok = ((ijk >= 0) & (ijk < np.array(self.inside.shape))).all(1)
        return ijk, ok

    def __call__(self, points: np.ndarray) -> np.ndarray:
        P = np.asarray(points, np.float64)
        ijk, ok = self._cell(P)
        out = np.zeros(len(P), dtype=bool)
        c = ijk[ok]
        out[ok] = self.inside[c[:, 0], c[:, 1], c[:, 2]]
        inband = np.zeros(len(P), dtype=bool)
        inband[ok] = self.band[c[:, 0], c[:, 1], c[:, 2]]
        if inband.any():
            bp = P[inband]
            d, q, f, _ = self.surface.query(bp)
            t = self.surface.vertices[self.surface.faces[f]]
            n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
            # orient n outward: the side whose probes reach exterior (not inside, not band) voxels
            score = np.zeros(len(bp))
            for k in (1.5, 2.5, 3.5):
                for sgn in (1.0, -1.0):
                    pc, okp = self._cell(q + sgn * k * self.h * n)
                    ext = np.ones(len(bp), dtype=bool)
                    cc = pc[okp]
                    ext[okp] = ~self.inside[cc[:, 0], cc[:, 1], cc[:, 2]] & ~self.band[cc[:, 0], cc[:, 1], cc[:, 2]]
                    score += sgn * ext
            n_out = np.where(score[:, None] >= 0, n, -n)
            behind = np.einsum("ij,ij->i", bp - q, n_out) < 0
            # a band point whose both sides look exterior (thin open sheet) is outside
            out[inband] = behind & (np.abs(score) > 0)
        return out


@dataclass
class SegmentIndex:
    """Certifies that straight segments meet no triangle of a mesh (then, on a closed surface,
    both ends have the same winding number: it only changes across the surface).

    Every triangle is covered by the points of its barycentric grid, fine enough that each of
    its points is within ``radius`` of one. A triangle that meets a segment has a point within
    half the segment's length of its midpoint, so a grid point within that plus ``radius``:
    when the midpoint's ``k`` nearest grid points reach farther than that, their triangles are
    all the ones the segment can meet, and a conservative exact test against them decides
    (touching, coplanar and degenerate cases count as meeting). Metres."""

    vertices: np.ndarray
    faces: np.ndarray
    sample_face: np.ndarray
    tree: cKDTree
    radius: float

    @classmethod
    def build(cls, vertices, faces, spacing: float = 0.006, max_split: int = 64) -> "SegmentIndex":
        V = np.asarray(vertices, np.float64)
        F = np.asarray(faces, np.int64)
        tri = V[F]
        longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
        n = np.clip(np.ceil(longest / spacing), 1, max_split).astype(np.int64)
        pts, fid = [], []
        for k in np.unique(n):
            sel = np.nonzero(n == k)[0]
            ij = np.array([(i, j) for i in range(k + 1) for j in range(k + 1 - i)], np.float64) / k
            bary = np.column_stack([1 - ij.sum(1), ij])
            pts.append(np.einsum("gk,fkd->fgd", bary, tri[sel]).reshape(-1, 3))
            fid.append(np.repeat(sel, len(bary)))
        # a point of a sub-triangle (edges 1/n of the face's) is within its longest edge of a corner
        radius = float((longest / n).max(initial=0.0))
        return cls(V, F, np.concatenate(fid), cKDTree(np.concatenate(pts)), radius)

    def clear(self, a: np.ndarray, b: np.ndarray, k: int = 32) -> np.ndarray:
        """(M,) bool: segment a[i] -> b[i] (M,3 each) certainly meets no triangle. Rows whose
        ``k`` nearest grid points do not cover their ball (a long segment, two sheets of
        surface near it) are asked again with 4k."""
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        ok, covered = self._clear(a, b, k)
        again = np.nonzero(~covered)[0]
        if len(again) and k < len(self.sample_face):
            ok[again] = self._clear(a[again], b[again], 4 * k)[0]
        return ok

    def _clear(self, a, b, k):
        """(clear (M,), covered (M,)): covered rows' k nearest grid points reach past the ball
        (or there are fewer than k grid points in it)."""
        reach = (0.5 * np.linalg.norm(b - a, axis=1) + self.radius) * (1 + 1e-9)
        k = min(k, len(self.sample_face))
        d, idx = self._nearest(0.5 * (a + b), reach, k)
        covered = d[:, -1] > reach if k < len(self.sample_face) else np.ones(len(a), bool)
        row, col = np.nonzero((d <= reach[:, None]) & covered[:, None])
        # a face seen through several of its grid points is tested once per row
        pair = np.unique(row * np.int64(len(self.faces)) + self.sample_face[idx[row, col]])
        row, face = pair // len(self.faces), pair % len(self.faces)
        ok = covered.copy()
        ok[row[_segment_may_meet(a[row], b[row], self.vertices[self.faces[face]])]] = False
        return ok, covered

    def _nearest(self, m, reach, k):
        """The k nearest grid points of each m (M,3) within its reach (M,) (inf beyond): rows in
        chunks of similar reach, each searched only that far (a search from far off the mesh,
        unbounded, costs many times more: a box mesh's panels around the proxy took 7 s)."""
        d = np.full((len(m), k), np.inf)
        idx = np.full((len(m), k), len(self.sample_face))
        order = np.argsort(reach, kind="stable")
        for lo in range(0, len(m), 4096):
            rows = order[lo:lo + 4096]
            dd, ii = self.tree.query(m[rows], k=k, distance_upper_bound=float(reach[rows[-1]]))
            d[rows], idx[rows] = dd.reshape(len(rows), k), ii.reshape(len(rows), k)
        return d, idx


def inside_by_groups(points: np.ndarray, links: np.ndarray, segments: SegmentIndex, test) -> np.ndarray:
    """``test(points)`` (an inside test whose answer only changes across the surface of
    ``segments``' closed mesh) evaluated once per group of points joined by ``links`` (L,2)
    whose segments meet no triangle, the group's answer given to all its points."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    P = np.asarray(points, np.float64)
    L = np.asarray(links, np.int64).reshape(-1, 2)
    ok = segments.clear(P[L[:, 0]], P[L[:, 1]]) if len(L) else np.zeros(0, bool)
    A = coo_matrix((np.ones(int(ok.sum())), (L[ok, 0], L[ok, 1])), shape=(len(P), len(P)))
    _, group = connected_components(A, directed=False)
    _, seed = np.unique(group, return_index=True)
    return np.asarray(test(P[seed]), bool)[group]


def _segment_may_meet(a, b, tri) -> np.ndarray:
    """(M,) bool, conservative: segment a -> b may meet triangle tri (M,3,3) (False only when
    both ends are strictly on one side of its plane, or the line passes strictly beside one of
    its edges, by more than a relative 1e-9)."""
    c0, c1, c2 = tri[:, 0], tri[:, 1], tri[:, 2]
    nrm = np.cross(c1 - c0, c2 - c0)
    sa = np.einsum("ij,ij->i", nrm, a - c0)
    sb = np.einsum("ij,ij->i", nrm, b - c0)
    scale = np.linalg.norm(nrm, axis=1) * (np.linalg.norm(a - c0, axis=1) + np.linalg.norm(b - c0, axis=1))
    tp = 1e-9 * scale
    apart = ((sa > tp) & (sb > tp)) | ((sa < -tp) & (sb < -tp))
    e = b - a
    r0, r1, r2 = c0 - a, c1 - a, c2 - a
    s = np.stack([np.einsum("ij,ij->i", e, np.cross(r0, r1)), np.einsum("ij,ij->i", e, np.cross(r1, r2)),
                  np.einsum("ij,ij->i", e, np.cross(r2, r0))])
    reach = np.maximum(np.maximum(np.linalg.norm(r0, axis=1), np.linalg.norm(r1, axis=1)), np.linalg.norm(r2, axis=1))
    t2 = 1e-9 * np.linalg.norm(e, axis=1) * reach * reach
    beside = (s.min(0) < -t2) & (s.max(0) > t2)
    return ~(apart | beside)


def face_sample_chain(vertices: np.ndarray, faces: np.ndarray):
    """The 7 sample points of every triangle (corners, edge points at 1/3 and 2/3, centroid)
    with each shared point listed once, and the links that chain them for
    :meth:`InsideTester.along`: each edge through its two points, each centroid to its nearest
    corner. Returns (points (N + 2E + F, 3): vertices, then the 1/3 and the 2/3 points of the
    unique edges, then centroids; links (L,2); inv (F,3): each face's three unique edges)."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    fe = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    E, inv = np.unique(fe, axis=0, return_inverse=True)
    a, b = V[E[:, 0]], V[E[:, 1]]
    C = V[F].mean(axis=1)
    P = np.concatenate([V, (2 * a + b) / 3, (a + 2 * b) / 3, C])
    near = F[np.arange(len(F)), np.argmin(np.linalg.norm(V[F] - C[:, None], axis=2), axis=1)]
    n, m = len(V), len(E)
    p1, p2 = n + np.arange(m), n + m + np.arange(m)
    links = np.concatenate([np.column_stack([E[:, 0], p1]), np.column_stack([p1, p2]),
                            np.column_stack([p2, E[:, 1]]), np.column_stack([near, n + 2 * m + np.arange(len(F))])])
    return P, links, inv.reshape(-1, 3)


@dataclass
class InsideTester:
    """The SDK's inside test: generalized winding number, OR the voxel test for meshes that are
    not one closed, consistently wound surface.

    The winding number is exact for closed, consistently wound bodies (the proxy, most game
    characters); the voxel test covers what the winding number cannot see (open shells,
    inconsistent winding, two-sided sheets: robots and kitbashed characters).  On a closed
    body the voxel test only adds errors (cloth in the gap under the demo character's arms,
    winding number -0.03, was "inside" by voxels; of its vertices pushed 1 cm out along their
    normals 883 were "inside" by voxels, 562 by the winding number), so there it is left out
    (voxels None).

    Elsewhere a point the voxel test calls inside (and the winding number does not) counts as
    inside only when it is :func:`enclosed`, walled in along all 26 grid rays but one by the
    exact triangles. The voxel answer alone erred near the surface: on four of the corpus's
    robot drapes 93-97 % of the faces it clipped had every sample point outside by the winding
    number (|w| < 0.03), 1-13 mm off the robot (on the GR2 shirt 150 of 150 such points were
    outside by the parity of nine random rays too), while the robot's hollow torso cover, which
    the winding number misses, stays inside.
    """

    winding: WindingIndex
    voxels: VoxelInside | None
    segments: SegmentIndex | None = None    # built by the first :meth:`along` (closed surfaces)
    surface: SurfaceIndex | None = None     # built by the first :meth:`closest`

    @classmethod
    def build(cls, vertices, faces) -> "InsideTester":
        from .solve.cloth.topology import closed_surface

        V, F = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
        return cls(WindingIndex.build(V, F), None if closed_surface(V, F) else VoxelInside.build(V, F))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        P = np.asarray(points, np.float64)
        inside = self.winding.beyond(P, 0.5)
        if self.voxels is not None:
            maybe = np.nonzero(~inside & self.voxels(P))[0]
            inside[maybe] = enclosed(self.winding, P[maybe])
        return inside

    def closest(self, points: np.ndarray):
        """Closest points on the tested mesh (:meth:`SurfaceIndex.query`), its index built once."""
        if self.surface is None:
            self.surface = SurfaceIndex.build(self.winding.vertices, self.winding.faces)
        return self.surface.query(points)

    def along(self, points: np.ndarray, links: np.ndarray) -> np.ndarray:
        """The same as calling the tester on ``points`` (M,3), given ``links`` (L,2): pairs of
        points joined by a straight segment (a cloth edge; a face's sample point and a corner).
        On a closed surface points joined by segments that meet no triangle share one answer
        (:func:`inside_by_groups`), so the winding number runs once per group, not per point
        (the demo drape's 43k face samples: 1.8 s by winding number alone). Open surfaces
        (voxel test) test every point."""
        P = np.asarray(points, np.float64)
        if self.voxels is not None or len(P) == 0:
            return self(P)
        if self.segments is None:
            self.segments = SegmentIndex.build(self.winding.vertices, self.winding.faces)
        return inside_by_groups(P, links, self.segments, self)
