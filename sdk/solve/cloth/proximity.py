"""Cloth-cloth proximity: vertex-triangle repulsion between pieces and layers.

Pairs are found once per frame with a ``cKDTree`` over triangle centroids and then kept
apart every substep by a one-sided distance constraint ``side * dot(x_v - c, n_f) >= h``.

* Between layers the side is fixed by the layer order: a vertex of an outer layer must be
  on the outside of an inner-layer triangle ("outside" = the triangle normal turned away
  from the body), and an inner vertex on the inside of an outer triangle.  That also undoes
  layer crossings present at the start, gradually (capped push per substep).
* Between two pieces of the same layer (and, on request, within a piece) the side is the
  one the pair is on at the start of the frame, so the contact only stops new crossings.
  Within a piece, pairs that are already close in the rest shape are neighbours, not
  contacts, and are skipped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ...geometry import closest_point_on_triangles

_EPS = 1e-12


@dataclass
class ProximityPairs:
    """Per-frame contact candidates (P pairs): vertex (P,), face (P,), side (P,) +-1 (which
    side of the face's oriented normal the vertex must stay on), tri_w_scale (P,) inverse-
    mass factor for the triangle's vertices, capped (P,) bool (pair starts crossed, resolve
    gradually)."""
    vertex: np.ndarray
    face: np.ndarray
    side: np.ndarray
    orient: np.ndarray      # (P,) +-1: multiplies the geometric face normal -> "outward" normal
    tri_w_scale: np.ndarray
    vert_w_scale: np.ndarray
    capped: np.ndarray


def _tri_normals(x, faces):
    n = np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1), _EPS)[:, None]


def find_pairs(x, faces, rest, face_piece, face_layer, vertex_piece, vertex_layer,
               vertex_outward, thickness, search_radius, same_piece: bool,
               layer_weight: float, k: int = 8) -> ProximityPairs:
    """Candidate vertex-face pairs within ``search_radius`` of a face centroid.

    x, rest (N,3); faces (F,3); face_piece/face_layer (F,); vertex_piece/vertex_layer (N,);
    vertex_outward (N,3) unit direction away from the body (zeros where unknown).
    """
    tri = x[faces]
    cen = tri.mean(axis=1)
    circ = np.max(np.linalg.norm(tri - cen[:, None], axis=2), axis=1)
    r = search_radius + float(circ.max(initial=0.0))
    tree = cKDTree(cen)
    kk = min(k, len(faces))
    d, f = tree.query(x, k=kk, distance_upper_bound=r)
    if kk == 1:
        d, f = d[:, None], f[:, None]
    ok = np.isfinite(d)
    v = np.repeat(np.arange(len(x)), kk)[ok.reshape(-1)]
    f = f[ok]
    fv = faces[f]
    ok = np.all(fv != v[:, None], axis=1)
    same = face_piece[f] == vertex_piece[v]
    same_layer = face_layer[f] == vertex_layer[v]
    if not same_piece:
        ok &= ~(same & same_layer)
    else:
        # neighbours in the rest shape are not contacts
        cl, _ = closest_point_on_triangles(rest[v], rest[fv[:, 0]], rest[fv[:, 1]], rest[fv[:, 2]])
        rest_d = np.linalg.norm(rest[v] - cl, axis=1)
        ok &= ~(same & same_layer & (rest_d < 2.5 * search_radius))
    v, f, fv = v[ok], f[ok], fv[ok]
    # keep only pairs really within reach of the triangle (not just its centroid)
    cl, _ = closest_point_on_triangles(x[v], x[fv[:, 0]], x[fv[:, 1]], x[fv[:, 2]])
    diff = x[v] - cl
    near = np.einsum("ij,ij->i", diff, diff) < search_radius ** 2
    v, f, fv, diff = v[near], f[near], fv[near], diff[near]
    n = _tri_normals(x, faces[f]) if len(f) else np.zeros((0, 3))
    out = vertex_outward[fv].sum(axis=1)
    orient = np.where(np.einsum("ij,ij->i", n, out) < 0, -1.0, 1.0)
    sd = np.einsum("ij,ij->i", diff, n) * orient
    lv, lf = vertex_layer[v], face_layer[f]
    side = np.where(lv > lf, 1.0, np.where(lv < lf, -1.0, np.where(sd < 0, -1.0, 1.0)))
    capped = (lv != lf) & (side * sd < 0)
    tri_w = np.where(lv > lf, layer_weight, 1.0)
    vert_w = np.where(lv < lf, layer_weight, 1.0)
    return ProximityPairs(v, f, side, orient, tri_w, vert_w, capped)


def project_pairs(x, faces, w, pairs: ProximityPairs, thickness: float, max_push: float,
                  relaxation: float = 1.0) -> int:
    """One Jacobi pass of the pair constraints, in place on x (N,3).  Returns the number of
    pairs that were closer than ``thickness``."""
    P = len(pairs.vertex)
    if P == 0:
        return 0
    v, fv = pairs.vertex, faces[pairs.face]
    a, b, c = x[fv[:, 0]], x[fv[:, 1]], x[fv[:, 2]]
    cl, bary = closest_point_on_triangles(x[v], a, b, c)
    n = np.cross(b - a, c - a)
    n = n / np.maximum(np.linalg.norm(n, axis=1), _EPS)[:, None]
    n *= (pairs.orient * pairs.side)[:, None]
    d = np.einsum("ij,ij->i", x[v] - cl, n)
    viol = d < thickness
    if not np.any(viol):
        return 0
    idx = np.nonzero(viol)[0]
    push = thickness - d[idx]
    push = np.where(pairs.capped[idx] & (d[idx] < 0), np.minimum(push, max_push), push)
    wv = w[v[idx]] * pairs.vert_w_scale[idx]
    wt = w[fv[idx]] * pairs.tri_w_scale[idx, None]           # (M,3)
    bb = bary[idx]
    denom = wv + np.einsum("ij,ij->i", wt, bb * bb)
    lam = np.where(denom > 0, push / np.maximum(denom, _EPS), 0.0)
    nn = n[idx]
    targets = np.concatenate([v[idx], fv[idx].reshape(-1)])
    coef = np.concatenate([wv * lam, (-wt * bb * lam[:, None]).reshape(-1)])
    dirs = np.concatenate([nn, np.repeat(nn, 3, axis=0)])
    N = len(x)
    cnt = np.bincount(targets, weights=(coef != 0).astype(float), minlength=N)
    scale = relaxation / np.maximum(cnt, 1.0)
    for k in range(3):
        x[:, k] += scale * np.bincount(targets, weights=coef * dirs[:, k], minlength=N)
    return int(len(idx))
