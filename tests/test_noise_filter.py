"""Noise filter (paper): keeps locally rigid matches, drops planted left/right swaps."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import dijkstra

from sdk.body import load_default_body
from sdk.correspond.noise_filter import kring_rows, noise_filter, rigidity_energy
from sdk.errors import InvalidMeshError


@pytest.fixture(scope="module")
def body():
    return load_default_body()


def _posed(body, seed=3):
    rng = np.random.default_rng(seed)
    pose = np.zeros((24, 3))
    pose[[1, 2, 4, 5, 16, 17, 18, 19]] = rng.normal(0, 0.4, (8, 3))
    return body.forward(pose, rng.normal(0, 1, body.B)).vertices


def test_kring_matches_graph_distance():
    m = trimesh.creation.icosphere(2)
    n = len(m.vertices)
    rows = np.array([0, 5, 77])
    e = m.edges_unique
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    d = dijkstra(a, directed=False, indices=rows, unweighted=True)
    r2 = kring_rows(m.faces, n, rows, 2)
    r4 = kring_rows(m.faces, n, rows, 4, start=r2, k_start=2)  # incremental growth
    assert (r2.toarray() > 0).tolist() == (d <= 2).tolist()
    assert (r4.toarray() > 0).tolist() == (d <= 4).tolist()


def test_energy_zero_for_rigid_and_scaled_copies(body):
    v = body.v_template
    rot = trimesh.transformations.rotation_matrix(0.8, [0, 1, 0])[:3, :3]  # characters stay upright
    t = 1.7 * v @ rot.T + 0.4
    res = noise_filter(v, body.faces, t)
    assert res.valid.all() and res.iterations == 1
    e = rigidity_energy(kring_rows(body.faces, len(v), np.arange(50), 2), np.arange(50), v, v @ rot.T,
                        np.ones(len(v), bool))
    assert e.max() < 1e-12


def _coarse(body, v):
    """The proxy clustered to ~2k vertices (exact rings), with the labels carried along."""
    from tools.synth import bodies as synth
    w = np.c_[v, body.mirror[:, None].astype(float)]  # carry the posed position and the mirror id
    rm = synth.RigMesh(body.canonical, body.faces, w, np.zeros((24, 3)), body.canonical,
                       body.vertex_part24.astype(np.uint8))
    c = synth.vertex_cluster(rm, 0.035)
    return c.weights[:, :3], c.faces, c.vertices, c.part


@pytest.mark.parametrize("exact_max", [100_000, 600])  # exact rings / subsampled large rings
def test_removes_planted_swaps(body, exact_max):
    v, faces, canon, part = _coarse(body, _posed(body))  # character: the proxy, other pose and shape
    assert len(v) < 3000
    t = canon.copy()                       # matches: the canonical proxy ...
    swap = np.isin(part, [18, 20, 4])      # ... with left forearm, hand and shin swapped
    t[swap] *= np.array([-1.0, 1.0, 1.0])  # (the proxy is x-symmetric: mirror = flip x)
    t += np.random.default_rng(0).normal(0, 0.002, t.shape)
    res = noise_filter(v, faces, t, exact_max_vertices=exact_max)
    assert res.iterations >= 2 and res.kept_per_iteration == sorted(res.kept_per_iteration, reverse=True)
    assert res.valid[swap].mean() < 0.1            # planted swaps are removed ...
    assert res.valid[~swap].mean() > 0.5           # ... most good matches stay
    # the rule is relative (mean + 0.5 std): even clean matches lose their noisiest vertices,
    # but far fewer of them land in the planted region
    clean = noise_filter(v, faces, canon + np.random.default_rng(0).normal(0, 0.002, t.shape),
                         exact_max_vertices=exact_max)
    assert clean.valid[swap].mean() > 3 * res.valid[swap].mean()


def test_initial_valid_set_is_respected(body):
    v = _posed(body)
    init = np.random.default_rng(1).random(len(v)) < 0.7
    res = noise_filter(v, body.faces, body.canonical, valid=init, max_iters=2)
    assert not (res.valid & ~init).any()


def test_bad_input_is_typed():
    m = trimesh.creation.icosphere(1)
    with pytest.raises(InvalidMeshError, match="both be"):
        noise_filter(m.vertices, m.faces, m.vertices[:-1])
    bad = m.vertices.copy()
    bad[0] = np.nan
    with pytest.raises(InvalidMeshError, match="NaN"):
        noise_filter(m.vertices, m.faces, bad)
    with pytest.raises(InvalidMeshError, match="faces"):
        noise_filter(m.vertices, m.faces + 1000, m.vertices)
