"""Studio-grade outputs: a rigged, textured, two-material character whose bind pose differs from
its scene pose (tests/studio_assets.py), dressed with a textured two-material garment.

The drape is the demo t-shirt's drape on the demo character (``tests/data/demo_drape.npz``,
made by ``python tests/studio_assets.py``): the studio character shows exactly the demo
character in its scene pose, so the writer is tested on a real drape without re-running the
solver here (the full pipeline -> outputs path runs in test_pipeline.py).
"""
import json
import os
import subprocess
from types import SimpleNamespace

import numpy as np
import pytest

import gltf_check
from sdk.io import load_character, load_garment, load_mesh
from sdk.io.gltf import _world_matrices, read_gltf
from sdk.io.gltf_write import read_source, source_image_bytes
from sdk.outputs import write_outputs
from sdk.schemas import validate
from studio_assets import DRAPE, make_studio_character, make_studio_garment, writer_result

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BLENDER_PY = os.path.join(ROOT, ".venv-blender", "bin", "python")
FORMATS = ("obj", "glb", "gltf", "garment.glb")


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    d = tmp_path_factory.mktemp("studio")
    char = str(d / "studio_character.glb")
    info = make_studio_character(char)
    gpath = make_studio_garment(str(d / "garment"))
    drape = np.load(DRAPE)["vertices"].astype(np.float64)
    # metrics belong to the dressing run (test_pipeline.py); here they only fill the manifest's schema
    metrics = {"interpenetration_ratio": 0.0, "clipping_faces": 0.0, "poke_through_count": 0,
               "poke_through_max_mm": 0.0, "slid": None}
    res = writer_result([load_garment(gpath)], [drape], load_character(char), metrics)
    out = d / "out"
    outputs = write_outputs(res, str(out), formats=FORMATS, preview=False, rest_obj=True)
    return SimpleNamespace(info=info, char=char, garment=gpath, drape=drape, res=res, out=out, outputs=outputs,
                           src=read_source(char), glb=read_source(outputs["glb"]))


def _acc(src, i):
    from sdk.io.gltf import _accessor

    return _accessor(src.js, src.buffers, i, src.path)


def _garment_prims(src, name="studio_tshirt"):
    node = next(n for n in src.js["nodes"] if n.get("name") == name)
    return node, src.js["meshes"][node["mesh"]]["primitives"]


def _skinned(src, prim, skin):
    """Positions of a skinned primitive as an engine poses it (joint world @ IBM, LBS)."""
    world, _ = _world_matrices(src.js)
    sk = src.js["skins"][skin]
    ibm = _acc(src, sk["inverseBindMatrices"]).astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
    M = world[sk["joints"]] @ ibm
    a = prim["attributes"]
    P, J, W = (_acc(src, a[k]).astype(np.float64) for k in ("POSITION", "JOINTS_0", "WEIGHTS_0"))
    Mv = np.einsum("nk,nkab->nab", W, M[J.astype(np.int64)])
    return np.einsum("nab,nb->na", Mv[:, :3, :3], P) + Mv[:, :3, 3]


def test_studio_asset_bind_pose_differs_from_scene_pose(studio):
    assert studio.info["bind_vs_scene_max_m"] > 0.2
    assert gltf_check.problems(gltf_check.validate([studio.char])) == [] if not gltf_check.unavailable() else True


def test_character_skin_and_bind_space_data_are_the_input_s(studio):
    src, out = studio.src, studio.glb
    for si, sk in enumerate(src.js["skins"]):
        o = out.js["skins"][si]
        assert o["joints"] == sk["joints"] and o.get("skeleton") == sk.get("skeleton")
        np.testing.assert_allclose(_acc(out, o["inverseBindMatrices"]), _acc(src, sk["inverseBindMatrices"]), atol=1e-5)
        assert [out.js["nodes"][j]["name"] for j in o["joints"]] == studio.info["joint_names"]
    for mi, mesh in enumerate(src.js["meshes"]):
        for pi, prim in enumerate(mesh["primitives"]):
            oprim = out.js["meshes"][mi]["primitives"][pi]
            for k, a in prim["attributes"].items():
                np.testing.assert_allclose(_acc(out, oprim["attributes"][k]), _acc(src, a), atol=1e-5)
            np.testing.assert_array_equal(_acc(out, oprim["indices"]), _acc(src, prim["indices"]))
        np.testing.assert_allclose(_acc(out, out.js["meshes"][0]["primitives"][0]["attributes"]["POSITION"]),
                                   studio.info["bind"][0], atol=1e-5)


def test_character_content_is_re_emitted_untouched(studio):
    src, out = studio.src, studio.glb
    for key in ("nodes", "meshes", "materials", "textures", "samplers", "skins", "animations"):
        n = len(src.js.get(key, []))
        assert n and out.js[key][:n] == src.js[key], key
    assert out.js["asset"]["extras"] == src.js["asset"]["extras"] and out.js["asset"]["copyright"]
    assert out.js["scenes"][0]["nodes"][:len(src.js["scenes"][0]["nodes"])] == src.js["scenes"][0]["nodes"]
    # both character materials with their textures, byte for byte
    for i in range(len(src.js["images"])):
        assert source_image_bytes(out, i) == source_image_bytes(src, i)
    assert {source_image_bytes(out, i) for i in range(2)} == set(studio.info["textures"].values())
    for i, acc in enumerate(src.js["accessors"]):  # animation keys too
        np.testing.assert_array_equal(_acc(out, i), _acc(src, i))


def test_garment_is_bound_to_the_character_joints_and_reproduces_the_drape(studio):
    out = studio.glb
    node, prims = _garment_prims(out)
    ch_node = next(n for n in out.js["nodes"] if n.get("name") == "studio_character")
    assert node["skin"] == ch_node["skin"] == 0
    assert out.js["scenes"][0]["nodes"][-1] == out.js["nodes"].index(node)
    assert not {"matrix", "translation", "rotation", "scale"} & set(node)
    a = prims[0]["attributes"]
    W = _acc(out, a["WEIGHTS_0"])
    np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-6)
    assert _acc(out, a["JOINTS_0"]).max() < len(studio.info["joint_names"])
    src_idx = _acc(out, a["_SOURCE_INDEX"]).astype(np.int64).ravel()
    err = np.linalg.norm(_skinned(out, prims[0], 0) - studio.drape[src_idx], axis=1)
    assert err.max() < 1e-3
    rig = json.load(open(studio.outputs["manifest"]))["rig"]
    assert rig["skeleton"] == "character" and rig["joints"] == 24
    assert rig["unskin_residual_max_m"] < 1e-5
    # bind-space garment != drape: it really lives in the character's (rest) bind space
    bind = _acc(out, a["POSITION"]).astype(np.float64)
    assert np.linalg.norm(bind - studio.drape[src_idx], axis=1).max() > 0.1


def test_rest_pose_garment_sits_on_the_rest_pose_character(studio):
    """The garment un-skinned to the bind pose sits on the bind-pose body as the drape sits on
    the posed one (same distance profile), and the rest OBJ holds those positions."""
    from sdk.geometry import SurfaceIndex

    rest = load_mesh(studio.outputs["rest_obj"]).vertices
    ch_scene = read_gltf(studio.char)
    ch_bind = np.concatenate([studio.info["bind"][0], studio.info["bind"][1]]).astype(np.float64)
    d_scene = SurfaceIndex.build(ch_scene.vertices, ch_scene.faces).query(studio.drape)[0]
    d_bind = SurfaceIndex.build(ch_bind, ch_scene.faces).query(rest)[0]
    assert abs(np.median(d_bind) - np.median(d_scene)) < 0.004
    assert np.percentile(d_bind, 95) < np.percentile(d_scene, 95) + 0.01
    _, prims = _garment_prims(studio.glb)
    a = prims[0]["attributes"]
    src_idx = _acc(studio.glb, a["_SOURCE_INDEX"]).astype(np.int64).ravel()
    np.testing.assert_allclose(rest[src_idx], _acc(studio.glb, a["POSITION"]), atol=1e-6)


def test_garment_keeps_its_two_materials_and_textures(studio):
    out = studio.glb
    _, prims = _garment_prims(out)
    assert [p["extras"]["group"] for p in prims] == ["body", "sleeves"]
    mats = [out.js["materials"][p["material"]] for p in prims]
    assert [m["name"] for m in mats] == ["print_cotton", "trim_rib"]
    printed, trim = mats
    tex = out.js["textures"][printed["pbrMetallicRoughness"]["baseColorTexture"]["index"]]
    folder = os.path.dirname(studio.garment)
    assert source_image_bytes(out, tex["source"]) == open(os.path.join(folder, "textures", "print.png"), "rb").read()
    assert printed["normalTexture"]["scale"] == pytest.approx(0.7)
    assert "TANGENT" in prims[0]["attributes"]
    assert printed["pbrMetallicRoughness"]["baseColorFactor"] == [1.0, 1.0, 1.0, 1.0]
    np.testing.assert_allclose(trim["pbrMetallicRoughness"]["baseColorFactor"], [0.15, 0.25, 0.6, 1.0])
    assert "baseColorTexture" not in trim["pbrMetallicRoughness"]
    # glTF's v runs down: the OBJ's v is flipped
    g = load_mesh(studio.garment)
    src_idx = _acc(out, prims[0]["attributes"]["_SOURCE_INDEX"]).astype(np.int64).ravel()
    uv = _acc(out, prims[0]["attributes"]["TEXCOORD_0"])
    corner = {(int(v), int(t)) for v, t in zip(g.faces.ravel(), g.face_uvs.ravel())}
    v_of = dict(corner)
    k = np.arange(0, len(src_idx), 97)
    vt = np.array([v_of[int(s)] for s in src_idx[k]])
    vflip = 1.0 - g.uvs[vt, 1]
    assert np.mean(np.abs(uv[k, 1] - vflip) < 1e-6) > 0.9  # seam vertices may pick another of their UVs


def test_obj_output_resolves_its_mtl_and_textures(studio):
    folder = os.path.dirname(studio.garment)
    for rel in ("studio_tshirt.mtl", "textures/print.png", "textures/weave_n.png"):
        assert open(studio.out / rel, "rb").read() == open(os.path.join(folder, rel), "rb").read()
    m = load_mesh(studio.outputs["obj"])
    assert m.material_names == ["print_cotton", "trim_rib"] and m.group_names == ["body", "sleeves"]


def test_garment_only_glb_has_the_character_skeleton(studio):
    go = read_source(studio.outputs["garment.glb"])
    src = studio.src
    assert [m["name"] for m in go.js["meshes"]] == ["studio_tshirt"]
    sk = go.js["skins"][0]
    names = [go.js["nodes"][j]["name"] for j in sk["joints"]]
    assert names == studio.info["joint_names"]
    np.testing.assert_allclose(_acc(go, sk["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1),
                               np.linalg.inv(np.linalg.inv(studio.info["ibm"])), atol=1e-5)
    # same hierarchy (parent names) and the same scene pose as the character's joints
    wg, pg = _world_matrices(go.js)
    ws, ps = _world_matrices(src.js)
    sj = src.js["skins"][0]["joints"]
    name = lambda js, i: js["nodes"][i]["name"] if i >= 0 else None  # noqa: E731
    assert [name(go.js, pg[j]) for j in sk["joints"]] == [name(src.js, ps[j]) for j in sj]
    np.testing.assert_allclose(wg[sk["joints"]], ws[sj], atol=1e-9)
    assert [a["name"] for a in go.js["animations"]] == ["shrug"]
    # the same garment data as in the full scene, skinned to the drape
    _, prims = _garment_prims(go)
    _, full = _garment_prims(studio.glb)
    np.testing.assert_array_equal(_acc(go, prims[0]["attributes"]["POSITION"]),
                                  _acc(studio.glb, full[0]["attributes"]["POSITION"]))
    src_idx = _acc(go, prims[0]["attributes"]["_SOURCE_INDEX"]).astype(np.int64).ravel()
    assert np.linalg.norm(_skinned(go, prims[0], 0) - studio.drape[src_idx], axis=1).max() < 1e-3


def test_gltf_with_bin_and_texture_files(studio):
    p = studio.outputs["gltf"]
    js = json.load(open(p))
    assert js["buffers"][0]["uri"] == os.path.basename(p)[:-5] + ".bin"
    files = [im["uri"] for im in js["images"] if "uri" in im]
    assert files and all(os.path.isfile(os.path.join(os.path.dirname(p), f)) for f in files)
    g = read_source(p)
    for i in range(len(studio.glb.js["images"])):
        assert source_image_bytes(g, i) == source_image_bytes(studio.glb, i)
    a, b = read_gltf(p), read_gltf(studio.outputs["glb"])
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_manifest_records_frame_and_rig(studio):
    man = json.load(open(studio.outputs["manifest"]))
    validate(man, "result.schema.json", "manifest")
    assert man["units"] == "m" and man["up_axis"] == "y"
    assert man["rig"]["skin"].endswith("studio_character.glb#skins/0")


def test_two_writes_give_the_same_bytes(studio, tmp_path):
    again = write_outputs(studio.res, str(tmp_path), formats=FORMATS, preview=False, rest_obj=True)
    for k in ("glb", "garment.glb", "obj", "rest_obj"):
        assert open(again[k], "rb").read() == open(studio.outputs[k], "rb").read(), k


@pytest.mark.skipif(gltf_check.unavailable() is not None, reason=str(gltf_check.unavailable()))
def test_khronos_validator_reports_no_errors_or_warnings(studio):
    reports = gltf_check.validate([studio.outputs[k] for k in ("glb", "gltf", "garment.glb")])
    assert len(reports) == 3
    assert gltf_check.problems(reports) == []
    assert all(r["errors"] == 0 and r["warnings"] == 0 for r in reports)


def _blender(path):
    if not os.path.exists(BLENDER_PY):
        pytest.skip(f"Blender (bpy) venv not found at {BLENDER_PY}: run `bash setup.sh --blender`")
    r = subprocess.run([BLENDER_PY, os.path.join(ROOT, "tests", "blender_import.py"), str(path)],
                       capture_output=True, text=True, timeout=600)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("BLENDER_REPORT ")), None)
    assert r.returncode == 0 and line, r.stderr[-2000:]
    return json.loads(line[len("BLENDER_REPORT "):])


def _to_blender(P):
    """glTF (y up) -> Blender (z up), as Blender's importer converts."""
    P = np.asarray(P, np.float64)
    return np.stack([P[:, 0], -P[:, 2], P[:, 1]], 1)


def _bind_joint_heads(ibm):
    return _to_blender(np.linalg.inv(ibm.astype(np.float64))[:, :3, 3])


def test_blender_imports_the_dressed_scene(studio):
    from scipy.spatial import cKDTree

    rep = _blender(studio.outputs["glb"])
    assert rep["result"] == ["FINISHED"] and len(rep["armatures"]) == 1
    assert rep["actions"] == ["shrug"]  # the character's animation, driving the garment too
    bones = next(iter(rep["armatures"].values()))["bones"]
    names = studio.info["joint_names"]
    assert set(names) <= set(bones)
    # rest pose = the character's bind pose (from its inverse bind matrices), not the scene pose
    heads = np.array([bones[n] for n in names])
    np.testing.assert_allclose(heads, _bind_joint_heads(studio.info["ibm"]), atol=1e-4)
    garment, body = rep["meshes"]["studio_tshirt"], rep["meshes"]["studio_character"]
    for ob in (garment, body):
        assert set(names) & set(ob["vertex_groups"]) and ["ARMATURE", next(iter(rep["armatures"]))] in ob["modifiers"]
    mats = {m["name"]: m for m in garment["materials"]}
    assert set(mats) == {"print_cotton", "trim_rib"}
    assert any(im["size"] == [64, 64] and im["linked"] for im in mats["print_cotton"]["images"])
    cm = {m["name"]: m for m in body["materials"]}
    assert set(cm) == {"suit", "skin"} and all(cm[k]["images"][0]["size"] == [64, 64] for k in cm)
    # garment rest = our bind-space garment; posed by Blender's armature = the drape
    rest = load_mesh(studio.outputs["rest_obj"]).vertices
    d_rest = cKDTree(_to_blender(rest)).query(np.array(garment["rest"]))[0]
    d_pose = cKDTree(_to_blender(studio.drape)).query(np.array(garment["posed"]))[0]
    assert d_rest.max() < 1e-4 and d_pose.max() < 1e-3
    # the character's rest mesh is its bind-space data
    ch_bind = np.concatenate([studio.info["bind"][0], studio.info["bind"][1]])
    assert cKDTree(_to_blender(ch_bind)).query(np.array(body["rest"]))[0].max() < 1e-4


def test_blender_imports_the_garment_only_glb(studio):
    rep = _blender(studio.outputs["garment.glb"])
    assert rep["result"] == ["FINISHED"] and len(rep["armatures"]) == 1
    bones = next(iter(rep["armatures"].values()))["bones"]
    heads = np.array([bones[n] for n in studio.info["joint_names"]])
    np.testing.assert_allclose(heads, _bind_joint_heads(studio.info["ibm"]), atol=1e-4)
    assert "studio_character" not in rep["meshes"]
    g = rep["meshes"]["studio_tshirt"]
    assert set(studio.info["joint_names"]) & set(g["vertex_groups"]) and g["modifiers"][0][0] == "ARMATURE"


def test_mtl_to_pbr_mapping(tmp_path):
    from sdk.io.mtl import obj_material_library

    (tmp_path / "tex").mkdir()
    (tmp_path / "tex" / "a b.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (tmp_path / "n.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (tmp_path / "m.mtl").write_text(
        "newmtl glass\nKd 0.2 0.4 0.6\nTr 0.25\nNs 250\nPm 0.5\n"
        "newmtl cloth\nKd 0.5\nd 0.8\nmap_Kd -s 2 2 1 -o 0.1 -clamp on tex/a b.png\nnorm -bm 0.3 n.png\n"
        "newmtl leak\nmap_Kd ../../etc/passwd\nmap_Bump /etc/hosts\nbump missing.png\n")
    (tmp_path / "g.obj").write_text("mtllib m.mtl\nmtllib ../outside.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl cloth\nf 1 2 3\n")
    lib = obj_material_library(load_mesh(str(tmp_path / "g.obj")))
    g, c, leak = lib.materials["glass"], lib.materials["cloth"], lib.materials["leak"]
    assert g.base_color == pytest.approx((0.2, 0.4, 0.6, 0.75)) and g.metallic == 0.5
    assert g.roughness == pytest.approx(1 - 0.5)
    assert c.base_color == (1.0, 1.0, 1.0, 0.8)  # the texture replaces Kd
    assert c.base_color_texture == str((tmp_path / "tex" / "a b.png").resolve())
    assert c.normal_texture == str((tmp_path / "n.png").resolve()) and c.normal_scale == pytest.approx(0.3)
    assert leak.base_color_texture is None and leak.normal_texture is None
    assert sorted(r for r, _ in lib.files) == ["m.mtl", "n.png", os.path.join("tex", "a b.png")]
    assert len(lib.warnings) == 4  # ../outside.mtl, ../../etc/passwd, /etc/hosts, missing.png


def test_unskin_inverts_linear_blend_skinning(rng):
    from scipy.spatial.transform import Rotation

    from sdk.rig import skinning_matrices, unskin

    J = 5
    M = np.tile(np.eye(4), (J, 1, 1))
    M[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.6, (J, 3))).as_matrix()
    M[:, :3, 3] = rng.normal(0, 0.3, (J, 3))
    joints = np.stack([rng.permutation(J)[:4] for _ in range(500)])
    w = rng.dirichlet(np.ones(4), 500)
    bind = rng.normal(0, 0.5, (500, 3))
    S = skinning_matrices(joints, w, M)
    posed = np.einsum("nab,nb->na", S[:, :3, :3], bind) + S[:, :3, 3]
    got, res = unskin(posed, joints, w, M)
    np.testing.assert_allclose(got, bind, atol=1e-6)
    assert res.max() < 1e-6
    # two joints turned half a turn against each other: the blend collapses; the dominant
    # joint is inverted instead and the miss is reported
    M2 = np.tile(np.eye(4), (2, 1, 1))
    M2[1, :3, :3] = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    _, res2 = unskin(np.array([[0.0, 1.0, 0.0]]), np.array([[0, 1, 0, 0]]), np.array([[0.5, 0.5, 0, 0]]), M2)
    assert np.isfinite(res2).all() and res2[0] > 0.5


def test_gltf_garment_keeps_its_materials_and_gltf_character_its_image_files(studio, tmp_path):
    """A glTF garment (here: the garment-only GLB read back) keeps its own materials and
    textures; a .gltf character with image files gets them back byte for byte (embedded in GLB
    output, copied beside .gltf output)."""
    char = str(tmp_path / "char" / "studio_character.gltf")
    os.makedirs(os.path.dirname(char))
    make_studio_character(char)
    src = read_source(char)
    assert all("uri" in im for im in src.js["images"])
    g = load_garment(studio.outputs["garment.glb"])
    res = writer_result([g], [g.vertices], load_character(char))
    out = write_outputs(res, str(tmp_path / "out"), formats=("glb", "gltf"), preview=False)
    o = read_source(out["glb"])
    for i in range(len(src.js["images"])):
        assert source_image_bytes(o, i) == source_image_bytes(src, i)
    _, prims = _garment_prims(o, g.mesh.name)
    names = [o.js["materials"][p["material"]]["name"] for p in prims]
    assert names == ["print_cotton", "trim_rib"]
    printed = o.js["materials"][prims[0]["material"]]
    tex = o.js["textures"][printed["pbrMetallicRoughness"]["baseColorTexture"]["index"]]
    folder = os.path.dirname(studio.garment)
    assert source_image_bytes(o, tex["source"]) == open(os.path.join(folder, "textures", "print.png"), "rb").read()
    # glTF UVs pass through unflipped
    gp = read_source(studio.outputs["garment.glb"])
    _, gprims = _garment_prims(gp)
    np.testing.assert_array_equal(_acc(o, prims[0]["attributes"]["TEXCOORD_0"])[:50],
                                  _acc(gp, gprims[0]["attributes"]["TEXCOORD_0"])[:50])
    js = json.load(open(out["gltf"]))
    for im in js["images"][:2]:
        assert open(os.path.join(os.path.dirname(out["gltf"]), im["uri"]), "rb").read() == \
            source_image_bytes(src, js["images"].index(im))


def test_unrigged_scene_on_an_obj_character(studio, tmp_path):
    """An OBJ character comes into the scene as a static mesh with its own groups; rigged=False
    leaves the garment static in the scene pose."""
    from sdk.io import save_mesh

    ch = load_character(studio.char)
    p = str(tmp_path / "hero.obj")
    save_mesh(ch.mesh, p)
    res = writer_result([load_garment(studio.garment)], [studio.drape], load_character(p))
    out = write_outputs(res, str(tmp_path / "out"), formats=("glb",), rigged=False, preview=False)
    o = read_source(out["glb"])
    assert [m["name"] for m in o.js["meshes"]] == ["hero", "studio_tshirt"] and "skins" not in o.js
    _, prims = _garment_prims(o)
    src_idx = _acc(o, prims[0]["attributes"]["_SOURCE_INDEX"]).astype(np.int64).ravel()
    np.testing.assert_allclose(_acc(o, prims[0]["attributes"]["POSITION"]), studio.drape[src_idx], atol=1e-6)
    assert "rig" not in json.load(open(out["manifest"]))


def test_unrigged_character_gets_a_valid_proxy_skeleton(tmp_path):
    """A character without a skin (an OBJ): the garment is skinned to the fitted proxy's joints.
    The fit's per-axis scale must not shear those joint nodes (glTF forbids non-TRS matrices);
    the file validates and, skinned at bind, the garment is the drape."""
    import sdk
    from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT

    from tests.batch_assets import scaled_copy

    obj = scaled_copy(DEMO_CHARACTER, str(tmp_path / "slim.obj"), 0.96, "character")   # as the batch tests
    opts = sdk.DressOptions(correspondence="nearest", quality="draft", frames=3, static_frames=1,
                            character_frames=1, cache_dir=str(tmp_path / "cache"), quiet=True)
    res = sdk.dress(DEMO_GARMENT, obj, opts)
    out = write_outputs(res, str(tmp_path / "out"), formats=("glb",), preview=False)
    man = json.load(open(out["manifest"], encoding="utf-8"))
    assert man["rig"]["skeleton"] == "proxy" and man["rig"]["unskin_residual_max_m"] < 1e-4
    for node in read_source(out["glb"]).js["nodes"]:
        if "matrix" in node:   # decomposable to TRS: orthogonal columns, no shear
            m = np.asarray(node["matrix"], np.float64).reshape(4, 4).T[:3, :3]
            g = m.T @ m
            assert np.abs(g - np.diag(np.diag(g))).max() < 1e-6 * np.abs(g).max(), node["name"]
    if not gltf_check.unavailable():
        assert not gltf_check.problems(gltf_check.validate([out["glb"]]))
