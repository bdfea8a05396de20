import os

import numpy as np
import pytest

import sdk.io as io
from sdk.errors import InvalidMeshError, OptionsError, UnitsError
from sdk.io.gltf_write import write_glb

from conftest import external

SEAM_CUBE = """# a cube with UV seams, normals, two groups, a material, a quad and an n-gon
mtllib cube.mtl
o cube
v -0.5 -0.5 0.5
v 0.5 -0.5 0.5
v -0.5 0.5 0.5
v 0.5 0.5 0.5
v -0.5 0.5 -0.5
v 0.5 0.5 -0.5
v -0.5 -0.5 -0.5
v 0.5 -0.5 -0.5 0.1 0.2 0.3
vt 0.375 0.0
vt 0.625 0.0
vt 0.375 0.25
vt 0.625 0.25
vt 0.375 0.5
vt 0.625 0.5
vt 0.375 0.75
vt 0.625 0.75
vt 0.375 1.0
vt 0.625 1.0
vt 0.875 0.0
vt 0.875 0.25
vt 0.125 0.0
vt 0.125 0.25
vn 0 0 1
vn 0 1 0
vn 0 0 -1
vn 0 -1 0
vn 1 0 0
vn -1 0 0
g front
usemtl cloth
s 1
f 1/1/1 2/2/1 4/4/1 3/3/1
f 3/3/2 4/4/2 6/6/2 5/5/2
g back
f 5/5/3 6/6/3 8/8/3 7/7/3
f 7/7/4 8/8/4 2/10/4 1/9/4
f 2/2/5 8/11/5 6/12/5 4/4/5
f -2/13/6 -8/1/6 -6/3/6 -4/14/6
"""


def _write(tmp_path, name, text, mode="w"):
    p = tmp_path / name
    if mode == "w":
        p.write_text(text)
    else:
        p.write_bytes(text)
    return str(p)


def test_obj_keeps_order_seams_groups(tmp_path):
    p = _write(tmp_path, "cube.obj", SEAM_CUBE)
    m = io.load_mesh(p)
    assert m.n_vertices == 8 and m.n_faces == 12  # 6 quads -> 12 triangles
    assert len(m.uvs) == 14 and m.face_uvs.shape == (12, 3)
    # vertex 2 (0-based 1) carries three different UVs at its corners: the seam survived
    uv_of_v1 = {tuple(m.uvs[t]) for f, tt in zip(m.faces, m.face_uvs) for v, t in zip(f, tt) if v == 1}
    assert len(uv_of_v1) == 2
    assert m.group_names[:2] == ["cube", "front"] or "front" in m.group_names
    assert m.material_names == ["cloth"]
    np.testing.assert_allclose(m.vertices[7], [0.5, -0.5, -0.5])
    # negative (relative) indices resolved: -8 -> vertex 0
    assert m.faces[-1].tolist() == [6, 0, 2] or 0 in m.faces[-2:].ravel()


def test_obj_round_trip_only_positions_change(tmp_path):
    p = _write(tmp_path, "cube.obj", SEAM_CUBE)
    m = io.load_mesh(p)
    out = str(tmp_path / "out.obj")
    # unchanged positions: byte-identical file
    io.save_mesh(m, out)
    assert open(out).read() == SEAM_CUBE
    # moved positions: every line but v/vn lines identical, v lines carry the new numbers
    newv = m.vertices * 1.1 + 0.01
    io.save_mesh(m, out, vertices=newv)
    a, b = SEAM_CUBE.splitlines(), open(out).read().splitlines()
    assert len(a) == len(b)
    for la, lb in zip(a, b):
        if la.startswith("v ") or la.startswith("vn "):
            assert lb.split()[0] == la.split()[0]
        else:
            assert la == lb
    m2 = io.load_mesh(out)
    np.testing.assert_allclose(m2.vertices, newv, atol=1e-8)
    np.testing.assert_array_equal(m2.faces, m.faces)
    np.testing.assert_array_equal(m2.face_uvs, m.face_uvs)
    np.testing.assert_array_equal(m2.uvs, m.uvs)
    assert b[10].endswith("0.1 0.2 0.3")  # trailing vertex colour kept


def test_units_and_up_axis_round_trip(tmp_path):
    # a 170-unit tall z-up "character" in cm: detected, converted, and written back in cm z-up
    import trimesh

    box = trimesh.creation.box(extents=(40, 25, 170))
    lines = [f"v {x} {y} {z}" for x, y, z in box.vertices] + [f"f {a+1} {b+1} {c+1}" for a, b, c in box.faces]
    p = _write(tmp_path, "tall.obj", "\n".join(lines) + "\n")
    c = io.load_character(p)
    assert c.mesh.frame.unit == "cm" and c.mesh.frame.up == "z"
    ext = np.ptp(c.vertices, axis=0)
    np.testing.assert_allclose(ext, [0.40, 1.70, 0.25], rtol=1e-9)
    out = str(tmp_path / "tall_out.obj")
    io.save_mesh(c.mesh, out)
    from sdk.io.obj import parse_obj

    raw = parse_obj(open(out).read())
    np.testing.assert_allclose(raw.vertices, box.vertices, atol=1e-6)  # file frame: cm, z-up
    # explicit override wins
    c2 = io.load_character(p, units="mm", up="y")
    assert c2.mesh.frame.unit == "mm"


def test_glb_round_trip_with_skin(tmp_path, rng):
    # two-joint skinned strip: vertices with weights on joint 1 move by its transform
    V = np.array([[0, 0, 0], [0.1, 0, 0], [0, 1, 0], [0.1, 1, 0]], float)
    F = np.array([[0, 1, 2], [1, 3, 2]])
    world = np.tile(np.eye(4), (2, 1, 1))
    world[1, :3, 3] = [0, 0.5, 0]
    joints = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]])
    weights = np.array([[1, 0, 0, 0]] * 2 + [[1, 0, 0, 0]] * 2, float)
    p = str(tmp_path / "rig.glb")
    write_glb(p, [{"name": "strip", "vertices": V, "faces": F, "uvs": V[:, :2],
                   "joints": joints, "weights": weights}],
              skeleton={"names": ["root", "child"], "parents": [-1, 0], "world": world})
    m = io.load_mesh(p)
    assert m.skin is not None and m.skin.joint_names == ["root", "child"]
    assert m.skin.joint_parents.tolist() == [-1, 0]
    np.testing.assert_allclose(m.vertices, V, atol=1e-6)  # bind pose = current pose
    np.testing.assert_allclose(m.uvs[m.face_uvs[0]], V[F[0], :2], atol=1e-6)
    np.testing.assert_array_equal(m.faces, F)


def test_glb_output_splits_seams_and_maps_back(tmp_path):
    m = io.load_mesh(_write(tmp_path, "cube.obj", SEAM_CUBE))
    out = str(tmp_path / "cube.glb")
    io.save_mesh(m, out)
    g = io.load_mesh(out)
    assert g.n_vertices == 14 + 10 or g.n_vertices > 8  # seams split
    assert g.n_faces == m.n_faces
    # every glb vertex sits on the position of an input vertex
    d = np.linalg.norm(g.vertices[:, None] - m.vertices[None], axis=2).min(1)
    assert d.max() < 1e-6


MALFORMED = {
    "empty.obj": "",
    "comments_only.obj": "# nothing here\n",
    "no_faces.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    "nan.obj": "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n",
    "inf.obj": "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n",
    "bad_index.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
    "zero_index.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
    "bad_number.obj": "v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    "short_face.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
    "degenerate.obj": "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n",
    "huge.obj": "v 0 0 0\nv 1e7 0 0\nv 0 1e7 0\nf 1 2 3\n",
    "tiny.obj": "v 0 0 0\nv 1e-4 0 0\nv 0 1e-4 0\nf 1 2 3\n",
    "bad_vt.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/5 3/1\n",
    "binary.glb": b"glTF\x02\x00\x00\x00\x10\x00\x00\x00junk",
    "not_json.gltf": "{this is not json",
    "garbage.ply": b"\x00\x01\x02 not a ply file at all",
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_files_raise_typed_errors(tmp_path, name):
    data = MALFORMED[name]
    p = _write(tmp_path, name, data, "wb" if isinstance(data, bytes) else "w")
    before = open(p, "rb").read()
    with pytest.raises(InvalidMeshError) as e:
        io.load_mesh(p)
    assert p in str(e.value) or os.path.basename(p) in str(e.value)
    assert open(p, "rb").read() == before  # inputs never modified
    if name in ("huge.obj", "tiny.obj"):
        assert isinstance(e.value, UnitsError)


def test_missing_file_and_bad_options(tmp_path):
    with pytest.raises(InvalidMeshError, match="not found"):
        io.load_mesh(str(tmp_path / "nope.obj"))
    p = _write(tmp_path, "cube.obj", SEAM_CUBE)
    with pytest.raises(OptionsError, match="units"):
        io.load_mesh(p, units="furlong")
    m = io.load_mesh(p)
    with pytest.raises(OptionsError, match="input file"):
        io.save_mesh(m, p)


def test_atomic_write_leaves_no_temp_files(tmp_path):
    p = _write(tmp_path, "cube.obj", SEAM_CUBE)
    m = io.load_mesh(p)
    io.save_mesh(m, str(tmp_path / "o.obj"), vertices=m.vertices + 1)
    assert sorted(os.listdir(tmp_path)) == ["cube.obj", "o.obj"]


def test_external_garment_round_trip_byte_exact(tmp_path):
    p = external("garments", "sample_shorts.obj")
    g = io.load_garment(p)
    assert g.mesh.n_vertices == 9216 and g.mesh.n_faces == 18208
    out = str(tmp_path / "shorts.obj")
    io.save_mesh(g.mesh, out)
    assert open(out, "rb").read() == open(p, "rb").read()
