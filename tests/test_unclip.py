"""The final face-level clean-up (sdk.solve.cloth.unclip): cloth faces across a box edge."""
import numpy as np
import trimesh

from sdk import metrics
from sdk.geometry import InsideTester, SegmentIndex, SurfaceIndex, WindingIndex
from sdk.solve.cloth.unclip import UNCLIP_MARGIN, unclip


def _box():
    """A closed 20 cm box whose top is y = 0 and whose +x side is x = 0.1 (metres)."""
    b = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    return np.asarray(b.vertices) - [0.0, 0.1, 0.0], np.asarray(b.faces, np.int64)


def _strip_over_the_edge():
    """Cloth folded over the box's edge x = 0.1, y = 0: 4 mm off the top and off the side, with
    no vertex on the edge itself, so the faces that join top and side cut through the corner."""
    top = [(x, 0.004) for x in np.arange(0.0, 0.0901, 0.01)]
    side = [(0.104, y) for y in np.arange(-0.01, -0.0801, -0.01)]
    prof = np.array(top + side)
    zs = np.arange(-0.05, 0.0501, 0.01)
    v = np.array([(px, py, z) for px, py in prof for z in zs])
    nz = len(zs)
    i, j = np.meshgrid(np.arange(len(prof) - 1), np.arange(nz - 1), indexing="ij")
    a = (i * nz + j).ravel()
    f = np.concatenate([np.stack([a, a + 1, a + nz], 1), np.stack([a + 1, a + nz + 1, a + nz], 1)])
    return v, f.astype(np.int64)


def test_unclip_lifts_faces_across_a_sharp_edge_and_moves_nothing_else():
    bv, bf = _box()
    v, f = _strip_over_the_edge()
    inside = InsideTester.build(bv, bf)
    assert not inside(v).any()
    before = metrics.clipped_faces(v, f, inside)
    assert before.sum() >= 10          # the faces joining top and side, all along the edge
    out, rep = unclip(v, f, WindingIndex.build(bv, bf), SurfaceIndex.build(bv, bf))
    assert rep.faces_before == before.sum() and rep.faces_after == 0
    assert metrics.clipped_faces(out, f, inside).sum() == 0
    assert not inside(out).any()
    moved = np.linalg.norm(out - v, axis=1)
    # only corners of the faces that clipped move, and by less than the chord's depth + margin
    assert np.all(moved[np.setdiff1d(np.arange(len(v)), f[before].ravel())] == 0)
    assert 0 < moved.max() < 0.01 + UNCLIP_MARGIN
    assert rep.vertices_moved == int((moved > 0).sum())
    # the input is not modified
    assert np.array_equal(v, _strip_over_the_edge()[0])
    # a closed body's segment index (points take their corner's answer) changes nothing
    same, rep2 = unclip(v, f, WindingIndex.build(bv, bf), SurfaceIndex.build(bv, bf),
                        segments=SegmentIndex.build(bv, bf))
    assert np.array_equal(same, out) and rep2 == rep


def test_unclip_keeps_pinned_corners_and_a_clear_drape_as_it_is():
    bv, bf = _box()
    v, f = _strip_over_the_edge()
    w, s = WindingIndex.build(bv, bf), SurfaceIndex.build(bv, bf)
    clipped = metrics.clipped_faces(v, f, InsideTester.build(bv, bf))
    pinned = np.zeros(len(v), bool)
    pinned[f[clipped, 0]] = True
    out, _ = unclip(v, f, w, s, movable=~pinned)
    assert np.array_equal(out[pinned], v[pinned])
    assert np.linalg.norm(out - v, axis=1).max() > 0     # the other corners still move
    # lifted 1 cm off the box everywhere nothing clips: nothing to do
    clear = v + [[0.01, 0.01, 0.0]]
    out, rep = unclip(clear, f, w, s)
    assert rep.faces_before == 0 and rep.vertices_moved == 0 and np.array_equal(out, clear)


def test_simulate_ends_with_no_face_through_a_box_it_drapes_over():
    """A 3.5 cm-cell sheet falls over a 20 cm box (the proxy and the character): the solver
    keeps its vertices off the box, not the faces across its edges; the clean-up does."""
    from sdk.solve.cloth import ClothOptions, simulate
    from sdk.solve.transition import BodySequence
    from tools.synth.scenes import grid_sheet

    bv, bf = _box()
    v, f = grid_sheet(21, 0.7, y=0.01)
    body = BodySequence(np.repeat(bv[None], 24, 0), bf, character_vertices=bv, character_faces=bf,
                        character_frames=8)
    inside = InsideTester.build(bv, bf)
    fast = dict(substeps=10, stretch_iterations=2)
    raw = simulate(v, f, v, body, ClothOptions(**fast, unclip=False))
    assert "unclip" not in raw.info and metrics.clipped_faces(raw.vertices, f, inside).sum() > 0
    r = simulate(v, f, v, body, ClothOptions(**fast))
    assert r.info["unclip"]["faces_before"] == metrics.clipped_faces(raw.vertices, f, inside).sum()
    assert metrics.clipped_faces(r.vertices, f, inside).sum() == 0 and not inside(r.vertices).any()
    assert np.abs(r.vertices - raw.vertices).max() < 0.02
    import pytest

    from sdk.errors import OptionsError
    with pytest.raises(OptionsError, match="options.unclip"):
        ClothOptions(unclip="yes").validate()


def test_unclip_finds_the_faces_of_a_corner_the_solver_left_inside():
    """A corner 15 mm inside the box (deeper than its edges are long) bounds nothing: every face around it is tested."""
    bv, bf = _box()
    v, f = _strip_over_the_edge()
    k = int(np.argmin(np.abs(v[:, 0] - 0.05) + np.abs(v[:, 2]) + np.abs(v[:, 1] - 0.004)))
    v[k, 1] = -0.015
    inside = InsideTester.build(bv, bf)
    assert inside(v).sum() == 1
    _, rep = unclip(v, f, WindingIndex.build(bv, bf), SurfaceIndex.build(bv, bf))
    assert rep.faces_before == metrics.clipped_faces(v, f, inside).sum()


def test_each_distinct_sample_point_is_tested_once():
    """Two faces sharing an edge share its two third-points: 2 per edge + 1 per face."""
    from sdk.metrics import FACE_SAMPLE_BARY
    from sdk.solve.cloth.unclip import _point_keys

    v, f = _strip_over_the_edge()
    keys = _point_keys(f, len(v))
    edges = np.unique(np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    assert len(np.unique(keys)) == 2 * len(edges) + len(f)
    pts = np.einsum("sk,fkd->fsd", FACE_SAMPLE_BARY, v[f]).reshape(-1, 3)
    _, first, inv = np.unique(keys, return_index=True, return_inverse=True)
    np.testing.assert_allclose(pts, pts[first][inv], atol=1e-15)


def test_clean_up_indices_are_kept_for_the_same_character_and_rebuilt_for_another():
    """The character's clean-up indices live in an IndexMemo the sequence carries: a second
    drape on the same box reads them (the same object, the same drape bit for bit), a moved
    box is rebuilt (never a stale index)."""
    from sdk.solve.cloth import ClothOptions, simulate
    from sdk.solve.cloth.unclip import IndexMemo
    from sdk.solve.transition import BodySequence
    from tools.synth.scenes import grid_sheet

    bv, bf = _box()
    v, f = grid_sheet(11, 0.5, y=0.01)
    memo = IndexMemo()

    def drape(box):
        seq = BodySequence(np.repeat(box[None], 10, 0), bf, character_vertices=box, character_faces=bf,
                           character_frames=4, character_index=memo)
        return simulate(v, f, v, seq, ClothOptions(substeps=10, stretch_iterations=2)).vertices

    plain = simulate(v, f, v, BodySequence(np.repeat(bv[None], 10, 0), bf, character_vertices=bv, character_faces=bf,
                                           character_frames=4), ClothOptions(substeps=10, stretch_iterations=2)).vertices
    first = drape(bv)
    kept = memo.get(bv, bf, True)
    np.testing.assert_array_equal(drape(bv), first)
    np.testing.assert_array_equal(first, plain)
    assert memo.get(bv, bf, True) is kept
    drape(bv + [0.0, 0.001, 0.0])
    assert memo.get(bv, bf, True) is not kept


def test_metrics_tester_made_of_the_clean_up_indices_answers_as_a_fresh_one():
    from sdk.mesh import Mesh
    from sdk.solve.cloth.unclip import IndexMemo
    from sdk.stages import CharacterColliders

    bv, bf = _box()
    memo = IndexMemo()
    memo.get(bv, bf, True)
    shared = CharacterColliders(Mesh(bv, bf))
    shared.offer(memo)
    assert shared.inside.winding is memo.built(bv, bf).winding
    P = np.random.default_rng(0).uniform(-0.15, 0.15, (2000, 3)) + [0.0, -0.1, 0.0]
    fresh = InsideTester.build(bv, bf)
    np.testing.assert_array_equal(shared.inside(P), fresh(P))
    links = np.column_stack([np.arange(1999), np.arange(1, 2000)])
    np.testing.assert_array_equal(shared.inside.along(P, links), fresh.along(P, links))
    # another mesh is not made of them
    other = CharacterColliders(Mesh(bv * 1.01, bf))
    other.offer(memo)
    assert other.inside.winding is not memo.built(bv, bf).winding
