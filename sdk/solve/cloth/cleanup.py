"""Face-level clean-up after the drape: no cloth face passes through the character.

The solver keeps cloth *vertices* outside the body, but a triangle can still dip into it between
its vertices (side seams and sleeves on the demo: 79 of 12,180 faces, body vertices poking
through by up to 17 mm). This pass finds every point of the cloth surface that is inside the
character — a barycentric grid on each face (its corners, the edge thirds and the centroid,
the points sdk.metrics tests) plus, for each character vertex near the cloth, the cloth point
closest to it — and moves the face's vertices by the least change that brings the point out to
``margin`` beyond the character's surface (Δv_i = b_i δ / Σ b², the largest push per vertex
wins), a few times over. It only moves cloth that is inside, by millimetres, so strain barely
changes. Pure function of (cloth, character); metres, y-up.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ...geometry import InsideTester, SurfaceIndex

# barycentric sample grid per face: 3 corners, 6 edge thirds, the centroid
_GRID = np.array([(i, j, 3 - i - j) for i in range(4) for j in range(4 - i)], np.float64) / 3.0


@dataclass(frozen=True)
class CleanupOptions:
    """margin: m kept between a pushed cloth point and the skin; iterations: passes (each
    re-tests the moved cloth); reach: m, character vertices farther than this from every cloth
    vertex are not tested for poking through; max_push: m, the largest move of a vertex per pass."""
    margin: float = 0.002
    iterations: int = 6
    reach: float = 0.05
    max_push: float = 0.02      # m per pass: deeper crossings (cloth through a limb) are not its job


def _samples(V, F):
    """Sample points (F*10, 3) with their face (F*10,) and barycentrics (F*10, 3)."""
    tri = V[F]
    P = np.einsum("sk,fkd->fsd", _GRID, tri).reshape(-1, 3)
    face = np.repeat(np.arange(len(F)), len(_GRID))
    return P, face, np.tile(_GRID, (len(F), 1))


def _poke_points(V, F, char_v, inside, reach):
    """Cloth points closest to character vertices within ``reach`` of the cloth that lie inside
    the character (the cloth is under the skin where a body vertex shows through it), with
    those character vertices: (points, faces, barycentrics, character vertices)."""
    edge = np.linalg.norm(V[F] - V[F[:, [1, 2, 0]]], axis=2).max()
    near = np.nonzero(cKDTree(V).query(char_v, distance_upper_bound=reach + edge)[0] < np.inf)[0]
    if len(near):
        d, q, f, b = SurfaceIndex.build(V, F).query(char_v[near])
        sel = d <= reach
        sel[sel] = inside(q[sel])
        if sel.any():
            return q[sel], f[sel], b[sel], char_v[near[sel]]
    return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))


def _pushes(P, targets, face, bary, F, n_vertices, margin):
    """Per cloth vertex the largest least-norm displacement (n_vertices, 3) that moves each
    inside point P to ``margin`` beyond its target (the way out of the character)."""
    d = targets - P
    ln = np.linalg.norm(d, axis=1, keepdims=True)
    delta = d + margin * d / np.maximum(ln, 1e-12)
    scale = 1.0 / np.einsum("ij,ij->i", bary, bary)
    best = np.zeros((n_vertices, 3))
    best_n = np.zeros(n_vertices)
    for k in range(3):
        dv = (bary[:, k] * scale)[:, None] * delta
        nv = np.linalg.norm(dv, axis=1)
        vid = F[face, k]
        order = np.argsort(nv)                       # larger pushes written last win
        vid, dv, nv = vid[order], dv[order], nv[order]
        upd = nv > best_n[vid]
        best[vid[upd]] = dv[upd]
        best_n[vid[upd]] = nv[upd]
    return best


def clean_clipping(vertices, faces, char_vertices, char_faces, inside: InsideTester | None = None,
                   options: CleanupOptions | None = None):
    """Push cloth faces out of the character. vertices (N,3) m, faces (F,3) the draped cloth;
    char_vertices/char_faces the character (``inside``: its prebuilt InsideTester). Returns
    (new vertices (N,3), info: inside points found by each pass and after the last, vertices
    moved, largest move m)."""
    o = options or CleanupOptions()
    V = np.array(vertices, dtype=np.float64)
    F = np.asarray(faces, np.int64)
    cv = np.asarray(char_vertices, np.float64)
    inside = inside or InsideTester.build(cv, char_faces)
    char_index = SurfaceIndex.build(cv, char_faces)
    moved = np.zeros(len(V), bool)
    counts = []
    V0 = V.copy()
    for it in range(o.iterations + 1):
        P, face, bary = _samples(V, F)
        hit = inside(P)
        qp, qf, qb, qc = _poke_points(V, F, cv, inside, o.reach)
        counts.append(int(hit.sum()) + len(qp))
        if counts[-1] == 0 or it == o.iterations:
            break
        # inside grid points leave by their closest skin point; a poke's cloth point goes over
        # the body vertex showing through it
        _, q, _, _ = char_index.query(P[hit])
        push = _pushes(np.concatenate([P[hit], qp]), np.concatenate([q, qc]), np.r_[face[hit], qf],
                       np.concatenate([bary[hit], qb]), F, len(V), o.margin)
        n = np.linalg.norm(push, axis=1, keepdims=True)
        push *= np.minimum(1.0, o.max_push / np.maximum(n, 1e-12))
        V += push
        moved |= np.linalg.norm(push, axis=1) > 0
    step = np.linalg.norm(V - V0, axis=1)
    return V, dict(inside_points=counts, vertices_moved=int(moved.sum()),
                   max_move_m=float(step.max()) if len(step) else 0.0)


def clean_result(res, character_vertices, character_faces, inside: InsideTester | None = None,
                 options: CleanupOptions | None = None):
    """A copy of the solver's ClothResult with :func:`clean_clipping` applied to its final
    vertices; ``info['cleanup']`` says what moved (the per-frame stats stay the solver's)."""
    import dataclasses

    V, info = clean_clipping(res.vertices, res.faces, character_vertices, character_faces, inside, options)
    return dataclasses.replace(res, vertices=V, info=dict(res.info, cleanup=info))
