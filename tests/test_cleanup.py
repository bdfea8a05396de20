"""Face-level clean-up (issue 11): a cloth sheet over a pyramid whose apex shows through between
its vertices comes out with the apex under the cloth; a sheet whose faces dip into the pyramid
between outside vertices comes out with no face inside; cloth away from the crossing stays."""
from __future__ import annotations

import numpy as np

from sdk.geometry import InsideTester, SurfaceIndex
from sdk.solve.cloth.cleanup import _samples, clean_clipping


def _pyramid(h=0.6, r=0.3):
    v = np.array([[-r, 0, -r], [r, 0, -r], [r, 0, r], [-r, 0, r], [0, h, 0]], np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 1], [1, 4, 2], [2, 4, 3], [3, 4, 0]])
    # outward winding: flip faces whose normal points to the centroid
    c = v.mean(0)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", n, v[f].mean(1) - c) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def _sheet(y, n=20, half=1.0):
    g = (np.arange(n) + 0.5) / n * 2 * half - half      # no vertex on the apex axis
    X, Z = np.meshgrid(g, g, indexing="ij")
    v = np.c_[X.ravel(), np.full(X.size, y), Z.ravel()]
    i = np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]
    i = i.ravel()
    f = np.r_[np.c_[i, i + n, i + 1], np.c_[i + 1, i + n, i + n + 1]]
    return v, f


def test_a_vertex_poking_through_between_cloth_vertices_is_covered():
    cv, cf = _pyramid()
    inside = InsideTester.build(cv, cf)
    gv, gf = _sheet(0.57)
    assert not inside(gv).any()                          # no vertex inside ...
    P, _, _ = _samples(gv, gf)
    assert not inside(P).any()                           # ... nor any face sample, but the apex
    _, q, _, _ = SurfaceIndex.build(gv, gf).query(cv[4:5])   # shows through between them
    assert inside(q).all() and q[0, 1] < cv[4, 1]
    out, info = clean_clipping(gv, gf, cv, cf, inside=inside)
    P, _, _ = _samples(out, gf)
    assert not inside(P).any() and info["inside_points"][-1] == 0
    d, q, _, _ = SurfaceIndex.build(out, gf).query(cv[4:5])
    assert q[0, 1] > cv[4, 1]                            # the apex is under the cloth
    far = np.hypot(gv[:, 0], gv[:, 2]) > 0.2
    assert np.abs(out[far] - gv[far]).max() == 0.0
    assert info["max_move_m"] < 0.06


def test_faces_dipping_between_vertices_are_pushed_out():
    cv, cf = _pyramid()
    inside = InsideTester.build(cv, cf)
    gv, gf = _sheet(0.52)
    P, _, _ = _samples(gv, gf)
    assert not inside(gv).any() and inside(P).sum() > 0
    out, info = clean_clipping(gv, gf, cv, cf, inside=inside)
    P, _, _ = _samples(out, gf)
    assert not inside(P).any() and info["inside_points"][0] > 0
    far = np.hypot(gv[:, 0], gv[:, 2]) > 0.2
    assert np.abs(out[far] - gv[far]).max() == 0.0
