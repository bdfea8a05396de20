"""Which inside test the cloth solver uses for the real character: the fine voxel field unless
the character is one closed, consistently wound surface (sdk.solve.cloth.needs_fine_sdf), a
coarser one then; and the metrics' InsideTester (winding number alone on a closed surface)."""
import numpy as np
import pytest
import trimesh

from sdk.solve.cloth import needs_fine_sdf
from sdk.solve.cloth.collider import SurfaceTopology
from sdk.solve.cloth.topology import closed_surface
from sdk.stages import CharacterSDF
from sdk.mesh import Mesh


def _sphere():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.2)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def test_closed_consistent_surface_needs_no_fine_field():
    v, f = _sphere()
    assert closed_surface(v, f)
    assert not needs_fine_sdf(v, SurfaceTopology(f, v, 0.02))


def test_open_inverted_split_two_sided_and_two_part_surfaces_need_the_fine_field():
    v, f = _sphere()
    cases = {
        "open (one face missing)": (v, f[1:]),
        "inside out": (v, f[:, ::-1]),
        "one face flipped": (v, np.concatenate([f[:1, ::-1], f[1:]])),
        "two separate closed parts": (np.concatenate([v, v + 1.0]), np.concatenate([f, f + len(v)])),
        "two-sided sheet (a face duplicated with the other winding)": (v, np.concatenate([f, f[:1, ::-1]])),
    }
    # a UV seam: one vertex duplicated, its faces re-pointed on one side
    vs = np.concatenate([v, v[:1]])
    fs = f.copy()
    rows = np.nonzero((fs == 0).any(1))[0][:2]
    fs[rows] = np.where(fs[rows] == 0, len(v), fs[rows])
    cases["vertex split at a seam"] = (vs, fs)
    for name, (vv, ff) in cases.items():
        assert needs_fine_sdf(vv, SurfaceTopology(ff, vv, 0.02)), name


def test_character_field_is_coarse_for_a_closed_character_and_fine_for_an_open_one():
    from sdk.solve.cloth import CLOSED_FIELD_FACTOR

    v, f = _sphere()
    for faces, h in ((f, 0.01 * CLOSED_FIELD_FACTOR), (f[1:], 0.01)):
        g = CharacterSDF.build(Mesh(v, faces), 0.01).grid()
        assert g.h == pytest.approx(h) and g.phi.ndim == 3
        # the field says inside at the centre, outside beyond the radius
        phi, _ = g.sample(np.array([[0.0, 0.0, 0.0], [0.0, 0.3, 0.0]]))
        assert phi[0] < -0.1 and phi[1] > 0.05


def test_metrics_inside_tester_uses_the_winding_number_alone_on_a_closed_character():
    from sdk.demo import DEMO_CHARACTER
    from sdk.geometry import InsideTester, VoxelInside
    from sdk.io import load_character
    from sdk.mesh import vertex_normals

    c = load_character(DEMO_CHARACTER)
    t = InsideTester.build(c.vertices, c.faces)
    assert t.voxels is None
    # points 1 cm outside the skin along its normals: the voxel test calls some of them inside
    # where the winding number, exact on a closed surface, does not
    P = c.vertices + 0.01 * vertex_normals(c.vertices, c.faces)
    voxel_only = VoxelInside.build(c.vertices, c.faces)(P) & ~(t.winding(P) > 0.5)
    assert voxel_only.sum() > 50
    assert not t(P[voxel_only]).any()
    # an open mesh keeps the voxel test
    v, f = _sphere()
    assert InsideTester.build(v, f[1:]).voxels is not None


def test_enclosure_rule_only_adds_outside_voxels_on_a_closed_character():
    """On a closed character the open-shell enclosure rule can only err: every voxel walled in
    along the six axes alone (between legs, under the arms) is outside by the exact winding
    number.  The 26-ray rule that VoxelInside uses adds far fewer of them; the solver's field
    for such a character is built without either."""
    from sdk.demo import DEMO_CHARACTER
    from sdk.geometry import VoxelInside, WindingIndex, _ray_meets
    from sdk.io import load_character

    c = load_character(DEMO_CHARACTER)
    with_rule = VoxelInside.build(c.vertices, c.faces, h=0.012, enclosure=True)
    without = VoxelInside.build(c.vertices, c.faces, h=0.012, enclosure=False)
    assert not (without.inside & ~with_rule.inside).any()
    axes = np.ones_like(without.band)
    for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
        axes &= _ray_meets(without.band, d)
    by_axes = np.argwhere(axes & ~without.band & ~without.inside)
    added = np.argwhere(with_rule.inside & ~without.inside)
    assert len(by_axes) > 10 and len(added) <= len(by_axes) // 4
    w = WindingIndex.build(c.vertices, c.faces)
    for ijk in (by_axes, added):
        assert (w(with_rule.origin + (ijk + 0.5) * with_rule.h) < 0.5).all()


def test_segment_index_never_clears_a_segment_through_the_surface():
    """Segments from random points to points near a sphere's surface: every one that crosses
    it (its ends on two sides, by radius) is refused; most of the rest are certified."""
    from sdk.geometry import SegmentIndex

    v, f = _sphere()
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    r = np.abs(np.einsum("ij,ij->i", n / np.linalg.norm(n, axis=1, keepdims=True), v[f[:, 0]])).min()
    assert 0.18 < r < 0.2                          # the faceted sphere lies between r and 0.2
    idx = SegmentIndex.build(v, f, spacing=0.01)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4000, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = a + rng.normal(scale=0.3, size=a.shape) * 0.1
    a, b = a * rng.uniform(0.9 * r, 1.1 * 0.2, (4000, 1)), b * rng.uniform(0.9 * r, 1.1 * 0.2, (4000, 1))
    ok = idx.clear(a, b)
    ra, rb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    crossing = ((ra < r) & (rb > 0.2)) | ((rb < r) & (ra > 0.2))
    assert crossing.sum() > 200 and not ok[crossing].any()
    same = ((ra < 0.98 * r) & (rb < 0.98 * r)) | ((ra > 0.2) & (rb > 0.2)) & (np.linalg.norm(a - b, axis=1) < 0.03)
    assert ok[same].mean() > 0.5
    # far off the mesh (fewer grid points in reach than searched for): short segments are
    # clear, a long one through the sphere is not
    far = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert idx.clear(far, far + 0.01).all()
    assert not idx.clear(np.array([[-1.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]])).any()
    # a segment along a face, or touching an edge, is not certified
    c = v[f[0]]
    assert not idx.clear(c[:1], c[1:2]).any()
    assert not idx.clear((c[:1] + c[1:2]) / 2 * 1.1, (c[:1] + c[1:2]) / 2 * 0.9).any()


def test_along_gives_the_testers_answer_on_a_closed_surface():
    """InsideTester.along (points joined by segments that meet no triangle share one answer)
    gives the tester's own answer for points near the surface on both sides of it, joined in
    chains of short links as cloth edges are."""
    from sdk.geometry import InsideTester

    v, f = _sphere()
    tester = InsideTester.build(v, f)
    assert tester.voxels is None
    rng = np.random.default_rng(4)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = d * rng.uniform(0.17, 0.23, (3000, 1))
    links = np.column_stack([np.arange(2999), np.arange(1, 3000)])
    links = np.concatenate([links, rng.integers(0, 3000, (3000, 2))])
    want = tester(pts)
    assert (tester.along(pts, links) == want).all() and 0.2 < want.mean() < 0.8
    assert tester.segments is not None


def test_open_character_counts_voxel_points_inside_only_where_walled_in():
    """GR3 (interpenetrating parts, open shells: the voxel test's kind of character). Points 5 mm
    off its faces, outside by the winding number: the voxel test calls a share of them inside
    (crevices, the band's orientation probes). The SDK's test keeps only those walled in by
    the exact triangles along all 26 grid rays but one, and they are the hidden ones: seen
    along 64 random directions, the points it lets go see out several times as often."""
    from conftest import external
    from sdk.geometry import InsideTester
    from sdk.io import load_character

    c = load_character(external("bodies", "fourier_gr3_walking.obj"))
    V, F = np.asarray(c.vertices), np.asarray(c.faces)
    T = InsideTester.build(V, F)
    rng = np.random.default_rng(0)
    tri = V[F[rng.choice(len(F), 1500, replace=False)]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a = np.linalg.norm(n, axis=1)
    P = tri.mean(1)[a > 1e-10] + 0.005 * n[a > 1e-10] / a[a > 1e-10, None]
    P = P[(np.abs(T.winding(P)) < 0.2) & T.voxels(P)]
    assert len(P) > 100
    kept = T(P)
    assert 0.2 < kept.mean() < 0.9
    D = rng.normal(size=(64, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    seen = (~T.winding.ray_hits(np.repeat(P, 64, axis=0), np.tile(D, (len(P), 1)))).reshape(len(P), 64).mean(1)
    assert np.median(seen[~kept]) > 4 * max(np.median(seen[kept]), 0.01)
    # a sphere with one face missing (open) is walled in; 1 cm outside it, nothing is
    v, f = _sphere()
    t = InsideTester.build(v, f[1:])
    assert t.voxels is not None and t(np.zeros((1, 3)))[0]
    assert not t(v * 1.05).any()


def test_fast_side_test_gives_the_accurate_sums_answer_across_an_opening():
    # a hemisphere bowl of 10k faces: along its axis and across its rim the winding number
    # runs smoothly from 0 to 1, so many points fall in the band the fast pass must hand on
    from sdk.geometry import SIDE_BAND, SIDE_BETA, WindingIndex

    m = trimesh.creation.icosphere(subdivisions=5, radius=0.2)
    v, f = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    f = f[v[f].mean(1)[:, 1] < 0.0]
    W = WindingIndex.build(v, f)
    rng = np.random.default_rng(0)
    P = np.concatenate([rng.uniform(-0.3, 0.3, (4000, 3)),
                        np.c_[rng.uniform(-0.25, 0.25, (2000, 1)), rng.uniform(-0.05, 0.05, (2000, 1)),
                              rng.uniform(-0.25, 0.25, (2000, 1))]])
    w, fast = W(P), W(P, SIDE_BETA)
    assert np.abs(fast - w).max() < SIDE_BAND / 2       # the band is wide for what the fast sum errs
    handed_on = np.abs(fast - 0.5) < SIDE_BAND
    assert handed_on.sum() > 500 and (~handed_on).sum() > 2000
    assert ((fast > 0.5) != (w > 0.5)).sum() > 10      # the fast sum alone would answer these wrong
    for level, absolute in ((0.5, False), (0.5, True), (0.2, False)):
        want = (np.abs(w) if absolute else w) > level
        assert np.array_equal(W.beyond(P, level, absolute), want)
    inv = WindingIndex.build(v, f[:, ::-1])              # wound inwards: |w| is the answer
    assert np.array_equal(inv.beyond(P, 0.5, absolute=True), np.abs(inv(P)) > 0.5)
