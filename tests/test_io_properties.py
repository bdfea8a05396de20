"""Property-based round trips (hypothesis): OBJ write -> read, glTF accessor packing, PLY."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdk.io.gltf import read_gltf, write_glb
from sdk.io.obj import format_obj, parse_obj
from sdk.io.ply import read_ply
from sdk.mesh import Mesh

SETTINGS = settings(max_examples=25, deadline=None)


@st.composite
def meshes(draw, max_v=30, max_f=40):
    nv = draw(st.integers(3, max_v))
    f32 = st.floats(-1e4, 1e4, allow_nan=False, width=32)
    V = np.array(draw(st.lists(st.tuples(f32, f32, f32), min_size=nv, max_size=nv)), np.float64)
    nf = draw(st.integers(1, max_f))
    F = np.array(draw(st.lists(st.tuples(*[st.integers(0, nv - 1)] * 3), min_size=nf, max_size=nf)), np.int64)
    uv = None
    if draw(st.booleans()):
        uv = np.array(draw(st.lists(st.tuples(st.floats(0, 1, width=32), st.floats(0, 1, width=32)),
                                    min_size=nv, max_size=nv)), np.float64)
    groups = draw(st.lists(st.text("abcXYZ_-0123", min_size=1, max_size=6), min_size=0, max_size=3, unique=True))
    G = np.array([draw(st.integers(0, len(groups) - 1)) for _ in range(nf)], np.int32) if groups else None
    return Mesh(vertices=V, faces=F, uvs=uv, face_uvs=F.copy() if uv is not None else None,
                face_group=G, group_names=groups)


@SETTINGS
@given(meshes())
def test_obj_write_read_identical(m):
    text = format_obj(m, m.vertices)
    r = parse_obj(text, "<prop>")
    # 9 significant digits: exact for float32 values (what engines store), identical text after
    assert np.array_equal(r.vertices.astype(np.float32), m.vertices.astype(np.float32))
    assert np.array_equal(r.faces, m.faces)
    if m.uvs is not None:
        assert np.array_equal(r.uvs.astype(np.float32), m.uvs.astype(np.float32))
        assert np.array_equal(r.face_uvs, m.face_uvs)
    if m.face_group is not None:
        assert [r.group_names[g] for g in r.face_group] == [m.group_names[g] for g in m.face_group]
    # writing what was read gives the same text, and moving a vertex changes only its line
    assert format_obj(r, r.vertices) == text
    P = r.vertices.copy()
    P[0] += 0.5
    changed = [a != b for a, b in zip(format_obj(r, P).split("\n"), text.split("\n"))]
    assert sum(changed) == (1 if not np.array_equal(P[0], r.vertices[0]) else 0)


@pytest.mark.gltf_not_validated("random joints and weights: a packing test, not an asset")
@SETTINGS
@given(meshes(), st.booleans())
def test_gltf_accessor_packing_round_trip(tmp_path_factory, m, skinned):
    n = len(m.vertices)
    part = {"name": "p", "vertices": m.vertices, "faces": m.faces, "uvs": m.uvs}
    skel = None
    if skinned:
        rng = np.random.default_rng(n)
        W = rng.random((n, 4)) + 1e-3
        part["joints"], part["weights"] = rng.integers(0, 3, (n, 4)), W / W.sum(1, keepdims=True)
        skel = {"names": ["a", "b", "c"], "parents": [-1, 0, 1], "world": np.tile(np.eye(4), (3, 1, 1))}
    p = tmp_path_factory.mktemp("glb") / "m.glb"
    write_glb(str(p), [part], skeleton=skel)
    r = read_gltf(str(p))
    if skinned:  # posed by an identity skin: the weights' renormalisation costs an ulp at most
        np.testing.assert_allclose(r.vertices, m.vertices.astype(np.float32), rtol=1e-12, atol=1e-12)
    else:
        assert np.array_equal(r.vertices, m.vertices.astype(np.float32))
    assert np.array_equal(r.faces, m.faces)
    if m.uvs is not None:
        assert np.array_equal(r.uvs, m.uvs.astype(np.float32))
    if skinned:
        assert np.array_equal(r.skin.joints, part["joints"])
        assert np.allclose(r.skin.weights, part["weights"], atol=1e-6)


@SETTINGS
@given(meshes())
def test_ply_reader_matches_trimesh_on_valid_files(m):
    trimesh = pytest.importorskip("trimesh")
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    for enc in ("binary", "ascii"):
        data = tm.export(file_type="ply", encoding=enc)
        r = read_ply(data if isinstance(data, bytes) else data.encode(), "<prop>")
        assert np.array_equal(r.faces, m.faces)
        assert np.allclose(r.vertices, m.vertices, rtol=1e-6, atol=1e-6)
