import numpy as np
import trimesh

from sdk.solve.cloth.rest import repair_box_mesh_rest

from conftest import external


def test_regular_garment_needs_no_repair():
    m = trimesh.creation.icosphere(3)
    r = repair_box_mesh_rest(m.vertices, m.faces)
    assert r.rest_triangles is None


def test_box_mesh_slivers_are_shortened():
    from sdk.io import load_garment

    g = load_garment(external("garments", "sample_shorts.obj"))
    r = repair_box_mesh_rest(g.vertices, g.faces)
    assert r.rest_triangles is not None and r.n_sliver_edges > 500
    rt = r.rest_triangles
    L = np.linalg.norm(rt[:, [1, 2, 0]] - rt, axis=2)
    L3 = np.linalg.norm(g.vertices[g.faces[:, [1, 2, 0]]] - g.vertices[g.faces], axis=2)
    # every repaired edge is cloth-sized; unrepaired faces keep their exact 3D lengths
    assert L.max() < 12 * r.median_edge
    untouched = (L3 < 12 * r.median_edge).all(1)
    np.testing.assert_allclose(L[untouched], L3[untouched], rtol=1e-9)


def test_demo_garment_slivers_are_not_seam_bridges():
    from sdk.demo import DEMO_GARMENT
    from sdk.io import load_garment

    g = load_garment(DEMO_GARMENT)
    assert repair_box_mesh_rest(g.vertices, g.faces).rest_triangles is None


def _grid(n: int, x0: float = 0.0, h: float = 0.01):
    """(n+1)^2 vertices, 2 n^2 faces: a flat n x n sheet of h-metre squares starting at x0."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    v = np.stack([x0 + i.ravel() * h, j.ravel() * h, np.zeros(i.size)], 1)
    k = (i[:-1, :-1] * (n + 1) + j[:-1, :-1]).ravel()
    f = np.concatenate([np.stack([k, k + n + 1, k + 1], 1), np.stack([k + 1, k + n + 1, k + n + 2], 1)])
    return v, f


def test_long_thin_faces_that_bridge_no_panels_are_not_seam_bridges():
    # a sheet whose last column of vertices is pulled 20 cm out: long, thin faces along one
    # border (a flared hem's coarse triangles), well above the sliver share, but one piece
    v, f = _grid(30)
    v[v[:, 0] > 0.295, 0] += 0.2
    L = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2)
    assert (L > 12 * np.median(L)).mean() > 0.005
    assert repair_box_mesh_rest(v, f).rest_triangles is None


def test_slivers_that_join_two_panels_are_seam_bridges():
    # two sheets 30 cm apart, joined along their facing borders by a strip of sliver faces
    a, fa = _grid(20)
    b, fb = _grid(20, x0=0.5)
    v = np.concatenate([a, b])
    n = 21
    left = np.arange(20 * n, 21 * n)                 # a's border at x = 0.2
    right = len(a) + np.arange(n)                    # b's border at x = 0.5
    strip = np.concatenate([np.stack([left[:-1], right[:-1], left[1:]], 1),
                            np.stack([left[1:], right[:-1], right[1:]], 1)])
    f = np.concatenate([fa, fb + len(a), strip])
    r = repair_box_mesh_rest(v, f)
    assert r.rest_triangles is not None and r.n_sliver_edges >= 2 * 20
