"""Long cloth faces against the body (sdk.solve.cloth.face_contact) and pieces tacked where
they touch at rest (topology.tack_pairs)."""
import numpy as np

from sdk import metrics
from sdk.geometry import InsideTester
from sdk.solve.cloth import ClothOptions, Pins, simulate
from sdk.solve.cloth.face_contact import FaceSamples
from sdk.solve.cloth.topology import face_pieces, tack_pairs, unique_edges
from sdk.solve.transition import BodySequence
from tools.synth.scenes import capped_cylinder, grid_sheet

FAST = dict(substeps=10, stretch_iterations=2)
R = 0.05     # m, the arm's radius


def _grid(xs, zs, y):
    """A sheet over the grid xs x zs at height y (triangulated per cell)."""
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    v = np.stack([X.ravel(), np.full(X.size, y), Z.ravel()], 1)
    nx, nz = len(xs), len(zs)
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(nz - 1), indexing="ij")
    a = (i * nz + j).ravel()
    f = np.concatenate([np.stack([a, a + 1, a + nz], 1), np.stack([a + 1, a + nz + 1, a + nz], 1)])
    return v, f.astype(np.int64)


def _sheet_with_a_long_column():
    """1 cm cells, except one 6 cm column across the top of an arm along x."""
    zs = np.concatenate([np.arange(-0.15, -0.029, 0.01), np.arange(0.03, 0.151, 0.01)])
    return _grid(np.arange(-0.1, 0.101, 0.01), zs, R + 0.006)


def _arm():
    cv, cf = capped_cylinder(1.0, -0.4, 0.4, 48, 12, axis=0)
    return cv * [1.0, R, R], cf


def _rest_lengths(v, f):
    """(edges, their lengths, each face's three edge lengths), as the solver hands them over."""
    e, he = unique_edges(f)
    L = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    return e, L, L[he].reshape(-1, 3)


def test_samples_sit_on_long_edges_and_faces_only():
    v, f = _sheet_with_a_long_column()
    s = FaceSamples.build(f, *_rest_lengths(v, f))
    np.testing.assert_allclose(s.w.sum(1), 1.0)
    # every sample lies inside the 6 cm column (|z| < 3 cm), none at a vertex
    P = s.points(v)
    assert np.all(np.abs(P[:, 2]) < 0.03 + 1e-9)
    assert np.all(s.w.max(1) < 1.0)
    # a uniform sheet has no long edge: nothing to sample
    gv, gf = grid_sheet(10, 0.3)
    assert FaceSamples.build(gf, *_rest_lengths(gv, gf)) is None


def test_long_faces_do_not_cut_through_a_limb():
    v, f = _sheet_with_a_long_column()
    cv, cf = _arm()
    body = BodySequence.static(cv, cf, 30)
    inside = InsideTester.build(cv, cf)
    clip = {}
    for k in (0.0, 2.5):
        r = simulate(v, f, v, body, ClothOptions(**FAST, face_samples=k))
        assert not metrics.inside_mask(r.vertices, cv, cf, index=inside).any()
        clip[k] = metrics.clipped_faces(r.vertices, f, inside).sum()
        assert (r.info["face_samples"] > 0) == (k > 0)
    # the flat 6 cm faces over a 5 cm radius dip ~9 mm into the arm between their corners
    assert clip[0.0] >= 20, clip
    assert clip[2.5] == 0, clip


def test_a_patch_lying_on_its_garment_is_tacked_on():
    # a pocket: its own mesh island 5 mm above a hanging sheet held by its top edge
    sv, sf = _grid(np.arange(-0.1, 0.101, 0.02), np.arange(-0.1, 0.101, 0.02), 0.0)
    sv = sv[:, [0, 2, 1]]                                  # hanging in the x-y plane
    pv, pf = _grid(np.arange(-0.04, 0.041, 0.02), np.arange(-0.04, 0.041, 0.02), 0.0)
    pv = pv[:, [0, 2, 1]] + [0.0, 0.0, 0.005]
    v = np.concatenate([sv, pv])
    f = np.concatenate([sf, pf + len(sv)])
    fp = face_pieces(f, len(v))
    pairs = tack_pairs(v, f, fp, np.zeros(len(f), np.int64), 0.015)
    # every open-edge vertex of the patch (16 on its rim) is tied to the sheet, and no
    # vertex to one of its own piece
    piece = np.zeros(len(v), np.int64)
    piece[len(sv):] = 1
    assert len(pairs) == 16 and np.all(piece[pairs[:, 0]] != piece[pairs[:, 1]])
    cv, cf = _arm()
    body = BodySequence.static(cv + [0.0, 0.0, -1.0], cf, 20)        # a body far away
    top = np.nonzero(sv[:, 1] > 0.099)[0]
    drop = {}
    for k in (0.0, 1.5):
        r = simulate(v, f, v, body, ClothOptions(**FAST, tack_radius=k), pins=Pins(top))
        drop[k] = float(v[len(sv):, 1].mean() - r.vertices[len(sv):, 1].mean())
        assert r.info["n_tacks"] == (16 if k else 0)
    assert drop[0.0] > 0.2            # untacked, it falls off
    assert drop[1.5] < 0.02, drop     # tacked, it stays where it was sewn
