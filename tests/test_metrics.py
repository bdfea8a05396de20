import numpy as np
import trimesh

from sdk import metrics
from sdk.geometry import InsideTester, SurfaceIndex, WindingIndex, closest_point_on_triangles

from conftest import external


def test_chamfer_known_offset():
    a = np.random.default_rng(0).normal(size=(500, 3))
    assert metrics.chamfer_distance(a, a) == 0.0
    b = a + [0.001, 0, 0]  # tiny shift: nearest neighbour is the shifted twin
    np.testing.assert_allclose(metrics.chamfer_distance(a, b), 2 * 0.001 ** 2, rtol=1e-6)


def test_point_to_mesh_exact_against_brute_force(rng):
    s = trimesh.creation.icosphere(3)
    P = rng.uniform(-1.5, 1.5, (300, 3))
    d = metrics.point_to_mesh(P, s.vertices, s.faces)
    tri = s.vertices[s.faces]
    best = np.full(len(P), np.inf)
    for f in range(len(tri)):
        q, _ = closest_point_on_triangles(P, *[np.repeat(tri[f:f + 1, k], len(P), 0) for k in range(3)])
        best = np.minimum(best, np.linalg.norm(q - P, axis=1))
    np.testing.assert_allclose(d, best, atol=1e-12)


def test_closest_point_regions():
    a, b, c = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    cases = {(-1, -1, 0): (0, 0, 0), (2, -0.5, 1): (1, 0, 0), (0.25, 0.25, 3): (0.25, 0.25, 0),
             (1, 1, 0): (0.5, 0.5, 0), (-1, 0.5, 0): (0, 0.5, 0)}
    for p, q in cases.items():
        got, bary = closest_point_on_triangles(np.array([p], float), a, b, c)
        np.testing.assert_allclose(got[0], q, atol=1e-12)
        np.testing.assert_allclose(bary.sum(), 1.0)


def test_closest_point_small_and_degenerate_triangles(rng):
    # a 1 mm triangle is a triangle: the point above its interior projects straight down (an
    # absolute flatness threshold would send it to the centroid)
    s = 1e-3
    got, bary = closest_point_on_triangles(np.array([[s / 4, s / 4, 1.0]]), np.zeros((1, 3)),
                                           np.array([[s, 0, 0]]), np.array([[0, s, 0]]))
    np.testing.assert_allclose(got[0], (s / 4, s / 4, 0), atol=1e-15)
    np.testing.assert_allclose(bary[0], (0.5, 0.25, 0.25), atol=1e-12)
    # collinear and coincident corners: the triangle is its edges; compare with dense samples
    # of the three segments
    M = 600
    a = rng.normal(size=(M, 3))
    b = a + rng.normal(size=(M, 3))
    c = a + (b - a) * rng.uniform(-1, 2, (M, 1))       # collinear, c anywhere on the line
    c[:150] = b[:150]
    b[150:250] = a[150:250]
    c[150:200] = a[150:200]                            # a point "triangle"
    p = rng.normal(size=(M, 3)) * 2
    q, bary = closest_point_on_triangles(p, a, b, c)
    assert np.all(np.isfinite(q)) and np.allclose(bary.sum(1), 1.0)
    np.testing.assert_allclose(bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c, q, atol=1e-12)
    t = np.linspace(0, 1, 4001)[:, None, None]
    best = np.full(M, np.inf)
    for s0, s1 in ((a, b), (b, c), (c, a)):
        best = np.minimum(best, np.linalg.norm(s0 + t * (s1 - s0) - p, axis=2).min(0))
    d = np.linalg.norm(q - p, axis=1)
    assert np.all(d <= best + 1e-12) and np.all(d >= best - 1e-5)


def test_winding_inside_sphere_and_open_mesh(rng):
    s = trimesh.creation.icosphere(3)
    P = rng.uniform(-1.4, 1.4, (3000, 3))
    r = np.linalg.norm(P, axis=1)
    keep = np.abs(r - 1) > 0.03
    m = metrics.inside_mask(P, s.vertices, s.faces)
    assert (m[keep] == (r[keep] < 1)).all()
    # duplicate every face with reversed winding: the winding number cancels to 0 ...
    F2 = np.vstack([s.faces, s.faces[:, ::-1]])
    assert not (WindingIndex.build(s.vertices, F2)(P) > 0.5).any()
    # ... but the voxel test still sees the closed two-sided shell, so the SDK's test does too
    m2 = metrics.inside_mask(P, s.vertices, F2)
    assert (m2[keep] == (r[keep] < 1)).mean() > 0.995
    # randomly flipped winding (inconsistent orientation) is handled the same way
    flip = np.random.default_rng(3).random(len(s.faces)) < 0.5
    F3 = np.where(flip[:, None], s.faces[:, ::-1], s.faces)
    m3 = metrics.inside_mask(P, s.vertices, F3)
    assert (m3[keep] == (r[keep] < 1)).mean() > 0.995
    # a sphere with a hole still classifies its interior away from the hole
    centroids = s.vertices[s.faces].mean(1)
    open_f = s.faces[centroids[:, 1] < 0.9]
    inner = P[(r < 0.5)]
    assert metrics.inside_mask(inner, s.vertices, open_f).mean() > 0.99
    # two overlapping spheres (interpenetrating components): inside either counts once
    s2v = s.vertices + [0.5, 0, 0]
    V = np.vstack([s.vertices, s2v])
    F = np.vstack([s.faces, s.faces + len(s.vertices)])
    q = np.array([[0.25, 0, 0], [1.3, 0, 0], [-0.9, 0, 0], [2, 0, 0]])
    np.testing.assert_array_equal(metrics.inside_mask(q, V, F), [True, True, True, False])


def test_interpenetration_ratio():
    s = trimesh.creation.icosphere(3)
    pts = np.vstack([s.vertices * 0.9, s.vertices * 1.1])
    np.testing.assert_allclose(metrics.interpenetration_ratio(pts, s.vertices, s.faces), 0.5)


def test_geodesic_on_sphere_within_five_percent(rng):
    s = trimesh.creation.icosphere(4)
    g = metrics.GeodesicOracle(s.vertices, s.faces)
    i, j = rng.integers(0, len(s.vertices), (2, 300))
    a, b = s.vertices[i], s.vertices[j]
    true = np.arccos(np.clip((a * b).sum(1), -1, 1))
    d = g.between(a, b)
    far = true > 0.3
    rel = d[far] / true[far] - 1
    assert rel.min() > -0.01 and np.median(rel) < 0.05
    assert metrics.mean_geodesic_error(a, a, g) == 0.0


def test_strain_stats():
    rest = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    e = np.array([[0, 1], [0, 2]])
    cur = rest * [1.02, 0.99, 1]
    s = metrics.strain_stats(cur, rest, e)
    np.testing.assert_allclose([s["max_stretch"], s["max_compression"], s["mean_abs"]], [0.02, 0.01, 0.015])
    np.testing.assert_allclose(metrics.mean_euclidean_error(rest, rest + [0, 0, 2], height=2.0), 1.0)


def test_inside_robot_character():
    import json

    from sdk.io import load_character, load_garment

    path = external("bodies", "fourier_gr3_walking.obj")
    c = load_character(path)
    g = load_garment(external("garments", "sample_shorts.obj"))
    T = InsideTester.build(c.vertices, c.faces)
    # box-mesh shorts panels hang in front of/behind the body: almost nothing inside the robot
    assert metrics.interpenetration_ratio(g.vertices, c.vertices, c.faces, index=T) < 0.01
    # the torso cover is an open shell with inconsistent winding: the winding number alone
    # misses its interior, the SDK's test finds it
    parts = {p["link"]: p for p in json.load(open(path.replace(".obj", "_layout.json")))["parts"]}
    t = parts["torso_link"]
    v = c.vertices[t["vertex_start"]:t["vertex_end"]]
    centre = ((v.min(0) + v.max(0)) / 2)[None]
    assert T.winding(centre)[0] < 0.5
    assert T(centre)[0]
    far = np.array([[0.0, 1.0, 1.0], [1.0, 1.0, 0.0]])
    assert not T(far).any()


def _grid_box(half, k):
    """Closed box of side 2·half, every face a regular 2^k × 2^k grid (welded)."""
    m = trimesh.creation.box(extents=[2 * half] * 3)
    for _ in range(k):
        m = m.subdivide()
    m.merge_vertices()
    return np.asarray(m.vertices, float), np.asarray(m.faces)


def _dented_box_case():
    """A 0.30 m cube character (1.9 cm grid) in a 0.32 m closed box "garment" (1 cm grid) whose
    top has a 9 × 9-vertex square pushed 1 cm below the cube's top: the faces touching it clip,
    and the 5 × 5 cube-top vertices over the dent poke through (10 mm over the flat part)."""
    CV, CF = _grid_box(0.15, 4)
    GV, GF = _grid_box(0.16, 5)
    dent = (np.abs(GV[:, 1] - 0.16) < 1e-9) & (np.abs(GV[:, 0]) <= 0.04 + 1e-9) & (np.abs(GV[:, 2]) <= 0.04 + 1e-9)
    GV[dent, 1] = 0.14
    return CV, CF, GV, GF, dent


def test_clipping_faces_and_poke_through_known_counts():
    CV, CF, GV, GF, dent = _dented_box_case()
    assert dent.sum() == 81
    inside = InsideTester.build(CV, CF)
    clipped = metrics.clipped_faces(GV, GF, inside)
    # a face with one dented corner has its 2/3-weight sample 3.3 mm under the cube's top; a
    # face without one lies 1 cm above the cube
    want = np.isin(GF, np.nonzero(dent)[0]).any(axis=1)
    assert want.sum() == 198 and (clipped == want).all()
    np.testing.assert_allclose(metrics.clipping_faces(GV, GF, inside), 198 / len(GF))
    poke = metrics.poke_through(GV, GF, CV, inside)
    over = (np.abs(CV[:, 1] - 0.15) < 1e-9) & (np.abs(CV[:, 0]) < 0.04) & (np.abs(CV[:, 2]) < 0.04)
    assert poke["count"] == over.sum() == 25
    assert sorted(poke["vertices"]) == sorted(np.nonzero(over)[0])
    np.testing.assert_allclose(poke["max_depth_mm"], 10.0, atol=1e-6)
    # the undented garment: nothing clips, nothing pokes
    GV0, _ = _grid_box(0.16, 5)
    assert metrics.clipping_faces(GV0, GF, inside) == 0.0
    assert metrics.poke_through(GV0, GF, CV, inside)["count"] == 0


def test_clipped_faces_touch_tolerance():
    """A sample point counts only when it is deeper than ``tol`` under the body's surface: the
    dent's faces reach 3.3 mm (a dented corner's 2/3 sample) to 10 mm (the dent's own faces)."""
    CV, CF, GV, GF, dent = _dented_box_case()
    inside, surface = InsideTester.build(CV, CF), SurfaceIndex.build(CV, CF)
    every = metrics.clipped_faces(GV, GF, inside)
    assert (metrics.clipped_faces(GV, GF, inside, surface, 0.002) == every).all()
    deep = metrics.clipped_faces(GV, GF, inside, surface, 0.005)
    inner = np.isin(GF, np.nonzero(dent)[0]).all(axis=1)      # all three corners 1 cm down
    assert inner.sum() > 0 and (deep >= inner).all() and deep.sum() < every.sum()
    assert not metrics.clipped_faces(GV, GF, inside, surface, 0.011).any()


def test_poke_through_ignores_uncovered_body_and_winding():
    CV, CF, GV, GF, dent = _dented_box_case()
    inside = InsideTester.build(CV, CF)
    # the garment wound the other way round is the same garment
    assert metrics.poke_through(GV, GF[:, ::-1], CV, inside)["count"] == 25
    # a body part beside the garment (a second cube 5 cm to its side) is not poking through it
    side = CV + [0.40, 0.0, 0.0]
    both_v, both_f = np.vstack([CV, side]), np.vstack([CF, CF + len(CV)])
    r = metrics.poke_through(GV, GF, both_v, InsideTester.build(both_v, both_f))
    assert r["count"] == 25 and (r["vertices"] < len(CV)).all()


def test_slid_in_body_heights():
    proxy, pf = _grid_box(0.2, 2)
    garment = proxy * 1.05
    anchor = np.nonzero(garment[:, 1] > 0.2)[0]
    # the body moved up 0.3 m and the garment with it: nothing slid
    assert abs(metrics.slid(garment, garment + [0, 0.3, 0], anchor, proxy, proxy + [0, 0.3, 0], pf, 2.0)) < 1e-9
    # the garment stayed 0.3 m lower than the body: slid 0.3 / 2 body heights
    np.testing.assert_allclose(metrics.slid(garment, garment, anchor, proxy, proxy + [0, 0.3, 0], pf, 2.0), 0.15)
    assert metrics.slid(garment, garment, anchor[:0], proxy, proxy, pf, 2.0) == 0.0
    # off one side only (the right half of the anchor 0.3 m low): as slid as off both
    one = garment.copy()
    one[anchor[garment[anchor, 0] > np.median(garment[anchor, 0])], 1] -= 0.3
    np.testing.assert_allclose(metrics.slid(garment, one, anchor, proxy, proxy, pf, 2.0), 0.15)


def test_strain_without_seam_bridges():
    # two flat panels 0.4 m apart joined by long bridge triangles (a box mesh in miniature)
    n = 21
    x, y = np.meshgrid(np.linspace(0, 0.2, n), np.linspace(0, 0.2, n))
    panel = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    quads = [(i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j) for i in range(n - 1) for j in range(n - 1)]
    F1 = np.array([(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads])
    V = np.vstack([panel, panel + [0, 0, 0.4]])
    left0, left1 = np.arange(0, n * n, n), np.arange(0, n * n, n) + n * n
    bridges = [(left0[i], left0[i + 1], left1[i]) for i in range(n - 1)] + \
        [(left0[i + 1], left1[i + 1], left1[i]) for i in range(n - 1)]
    F = np.vstack([F1, F1 + n * n, bridges])
    E = np.unique(np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    bridge = metrics.seam_bridge_edges(V, F, E)
    assert bridge.sum() == 2 * n - 1   # the n straight bridges and n - 1 diagonals
    # sewn: the second panel moved next to the first; panels unstretched, bridges shrunk 40x
    sewn = V.copy()
    sewn[n * n:, 2] = 0.01
    assert metrics.strain_stats(sewn, V, E, exclude=bridge)["mean_abs"] < 1e-12
    assert metrics.strain_stats(sewn, V, E)["mean_abs"] > 0.01


def test_over_stretched_and_slipped_drapes_are_reported():
    from sdk.stages import SLID_WARNING, STRAIN_WARNING, drape_warnings

    m = {"shirt.mean_abs_strain": 0.03, "shorts.mean_abs_strain": 0.24, "hat.mean_abs_strain": None}
    w = drape_warnings(m, ["shirt", "shorts", "hat"])
    assert len(w) == 1 and w[0].startswith("shorts: mean edge strain 24 %") and "--size" in w[0]
    assert drape_warnings({"a.mean_abs_strain": STRAIN_WARNING, "a.slid": SLID_WARNING}, ["a"]) == []
    w = drape_warnings({"robe.mean_abs_strain": 0.02, "robe.slid": 0.18, "hat.slid": None}, ["robe", "hat"])
    assert len(w) == 1 and w[0].startswith("robe: slid 0.18 body heights") and "--pin" in w[0]


def _square_ring(x, half, k=8):
    """Points of a square ring around the x axis (4k points, counter-clockwise seen from +x)."""
    t = np.linspace(-half, half, k + 1)[:-1]
    side = [(half, s) for s in t] + [(-s, half) for s in t] + [(-half, -s) for s in t] + [(s, -half) for s in t]
    return np.array([(x, y, z) for y, z in side])


def _tube(rings):
    """Quads between consecutive rings (each (M,3), same M) as triangles: (vertices, faces)."""
    V = np.concatenate(rings)
    m = len(rings[0])
    F = []
    for r in range(len(rings) - 1):
        for i in range(m):
            a, b = r * m + i, r * m + (i + 1) % m
            F += [(a, b, b + m), (a, b + m, a + m)]
    return V, np.array(F)


def test_poke_depth_past_a_turned_back_cuff_is_the_cuffs_depth():
    """An arm (a closed box, 3 cm half-width) runs 10 cm past a sleeve whose cuff is turned in:
    the fold at the sleeve's end is sunk 3 mm into the arm, and the hem, further in, is the
    sleeve's boundary. The arm's vertices past the cuff have their closest cloth point on the
    fold (not on the boundary ring), under the skin, so they count; their depth is the fold's
    3 mm, not their distance to it (up to 10 cm: the hand past a bunched cuff on the corpus's
    GR2 shirt)."""
    arm = trimesh.creation.box(extents=[0.45, 0.06, 0.06])
    arm.apply_translation([-0.025, 0.0, 0.0])
    for _ in range(3):
        arm = arm.subdivide()
    CV, CF = np.asarray(arm.vertices), np.asarray(arm.faces)
    xs = list(np.linspace(-0.2, -0.02, 10)) + [-0.006, 0.0, -0.006, -0.012]
    halves = [0.035] * 10 + [0.031, 0.027, 0.025, 0.024]
    GV, GF = _tube([_square_ring(x, h) for x, h in zip(xs, halves)])
    poke = metrics.poke_through(GV, GF, CV, InsideTester.build(CV, CF))
    assert poke["count"] > 10
    np.testing.assert_allclose(poke["max_depth_mm"], 3.0, atol=0.05)
    from scipy.spatial import cKDTree

    assert cKDTree(GV).query(CV[poke["vertices"]])[0].max() > 0.05
