"""The synthetic garment generator (tools/synth/garments.py, NumPy only)."""
import numpy as np
import pytest
import scipy.sparse as sp

from sdk.body import load_default_body
from tools.synth import garments as gs


@pytest.fixture(scope="module")
def body():
    return load_default_body()


def edge_face_counts(F):
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), 1)
    return np.unique(e, axis=0, return_counts=True)[1]


def components(V, F):
    n = len(V)
    g = sp.coo_matrix((np.ones(3 * len(F)), (F.ravel(), np.roll(F, 1, 1).ravel())), shape=(n, n))
    return sp.csgraph.connected_components(g, directed=False)[0]


def test_deterministic_and_labelled(body):
    a = gs.generate_garment(body, 123, category="tshirt", n_vertices=2000)
    b = gs.generate_garment(body, 123, category="tshirt", n_vertices=2000)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.canonical, b.canonical)
    c = gs.generate_garment(body, 124, category="tshirt", n_vertices=2000)
    assert len(c.vertices) != len(a.vertices) or not np.array_equal(c.vertices, a.vertices)
    n = len(a.vertices)
    assert 1500 < n < 3000
    assert a.face_id.min() >= 0 and a.face_id.max() < len(body.faces)
    assert np.allclose(a.bary.sum(1), 1, atol=1e-5)
    can = np.einsum("nk,nkc->nc", a.bary, body.canonical[body.faces[a.face_id]])
    assert np.allclose(can, a.canonical, atol=1e-5)
    # a t-shirt lives on torso and arms: no labels on the head, hands below wrists, or feet
    assert not np.isin(a.part, [gs.P_HEAD, gs.P_LFOOT, gs.P_RFOOT, gs.P_LANK, gs.P_RANK]).any()
    # left of the garment -> left of the body
    assert np.mean(np.sign(a.vertices[:, 0]) == np.sign(a.canonical[:, 0])) > 0.95


@pytest.mark.parametrize("cat", ["trousers", "skirt_flared", "hoodie", "coat_lined"])
def test_categories_cover_their_parts(body, cat):
    g = gs.generate_garment(body, 7, category=cat, n_vertices=2000,
                            overrides=dict(seam_mode="welded", pockets=False, tsplit=False, flatten=0.0))
    parts = set(np.unique(g.part).tolist())
    if cat == "trousers":
        assert {gs.P_LKNEE, gs.P_RKNEE} <= parts and gs.P_HEAD not in parts
    if cat == "hoodie":
        assert gs.P_HEAD in parts and {gs.P_LELB, gs.P_RELB} <= parts
    if cat == "coat_lined":
        assert len(g.meta["pieces"]) >= 2 and components(g.vertices, g.faces) >= 2
    if cat == "skirt_flared":
        assert g.meta["params"]["hem_ratio"] > 1.25
    # welded seams: a manifold mesh
    assert edge_face_counts(g.faces).max() <= 2


def test_non_manifold_variants(body):
    g = gs.generate_garment(body, 11, category="tshirt", n_vertices=2000,
                            overrides=dict(seam_mode="welded", pockets=True, tsplit=False, flatten=0.0))
    assert edge_face_counts(g.faces).max() >= 3  # pocket edges shared by three faces
    g = gs.generate_garment(body, 11, category="tshirt", n_vertices=2000,
                            overrides=dict(seam_mode="gap", pockets=False, tsplit=False, flatten=0.0))
    assert components(g.vertices, g.faces) >= 2  # front and back panels no longer connected
    g = gs.generate_garment(body, 11, category="tshirt", n_vertices=2000,
                            overrides=dict(seam_mode="welded", pockets=False, tsplit=True, flatten=0.0))
    # split faces leave T-junction vertices: more boundary edges than the welded original
    w = gs.generate_garment(body, 11, category="tshirt", n_vertices=2000,
                            overrides=dict(seam_mode="welded", pockets=False, tsplit=False, flatten=0.0))
    assert (edge_face_counts(g.faces) == 1).sum() > (edge_face_counts(w.faces) == 1).sum()
