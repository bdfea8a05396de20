import numpy as np
import trimesh

from sdk import metrics
from sdk.geometry import InsideTester, WindingIndex, closest_point_on_triangles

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
