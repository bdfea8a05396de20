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
