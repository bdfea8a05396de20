"""End-to-end on the bundled demo assets (one cold run shared by the module's tests)."""
import json

import numpy as np
import pytest

import sdk
from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT
from sdk.io import load_mesh
from sdk.schemas import validate


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cache = str(tmp_path_factory.mktemp("cache"))
    opts = sdk.DressOptions(cache_dir=cache, quiet=True, frames=20, static_frames=8)
    res = sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, opts)
    out = str(tmp_path_factory.mktemp("out"))
    outputs = sdk.write_outputs(res, out)
    return res, outputs, opts


def test_output_keeps_topology_order_and_uvs(run):
    res, outputs, _ = run
    src = load_mesh(DEMO_GARMENT)
    out = load_mesh(outputs["obj"])
    assert out.n_vertices == src.n_vertices
    np.testing.assert_array_equal(out.faces, src.faces)
    np.testing.assert_array_equal(out.face_uvs, src.face_uvs)
    np.testing.assert_array_equal(out.uvs, src.uvs)
    assert out.group_names == src.group_names
    # only v lines differ from the input file
    a = open(DEMO_GARMENT).read().splitlines()
    b = open(outputs["obj"]).read().splitlines()
    assert len(a) == len(b) and all(x == y for x, y in zip(a, b) if not x.startswith("v "))
    assert np.isfinite(out.vertices).all()
    assert not np.allclose(out.vertices, src.vertices)  # it moved


def test_dressed_garment_does_not_clip_the_character(run):
    res, _, _ = run
    assert res.metrics["interpenetration_ratio"] < 0.02
    assert res.metrics["demo_tshirt.mean_abs_strain"] < 0.08


def test_manifest_and_preview(run):
    res, outputs, _ = run
    man = json.load(open(outputs["manifest"]))
    validate(man, "result.schema.json", "manifest")
    assert set(man["cache"]) >= {"garment_corr", "garment_fit", "body_corr", "character_fit", "cloth"}
    from PIL import Image

    im = Image.open(outputs["preview"])
    assert im.size[0] > 0 and np.asarray(im).std() > 5  # not a blank image


def test_resize_reruns_only_the_cloth_stage(run):
    res, _, opts = run
    big = sdk.resize(res, 1.1)
    assert big.log.cache["cloth_resize"] in ("miss", "computed") and "cloth" not in big.log.cache
    for s in ("garment_corr", "garment_fit", "body_corr", "character_fit"):
        assert big.log.cache[s] == "hit"
    assert big.log.timings_s["total"] < 0.6 * res.log.timings_s["total"]
    # a larger rest shape sits looser: its mean distance to the body grows
    from sdk.geometry import SurfaceIndex

    idx = SurfaceIndex.build(res.character.vertices, res.character.faces)
    assert idx.query(big.vertices[0])[0].mean() > idx.query(res.vertices[0])[0].mean()


def test_rigged_glb_uses_the_character_skeleton(run):
    res, outputs, _ = run
    g = load_mesh(outputs["glb"])
    ch = res.character.mesh
    assert g.skin is not None
    assert g.skin.joint_names == ch.skin.joint_names
    np.testing.assert_allclose(g.skin.weights.sum(1), 1.0, atol=1e-5)


def test_warm_run_hits_every_stage(run):
    res, _, opts = run
    again = sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, opts)
    assert all(v == "hit" for k, v in again.log.cache.items())
    np.testing.assert_allclose(again.vertices[0], res.vertices[0])


def test_cli_dress_json_is_a_valid_result(run, tmp_path, capsys):
    """`luiviton dress --json` on the module's warm cache: every stage a hit, a schema-valid
    manifest on stdout, the files it names on disk."""
    from sdk.cli import main

    _, _, opts = run
    code = main(["dress", DEMO_GARMENT, DEMO_CHARACTER, "-o", str(tmp_path), "--cache-dir", opts.cache_dir,
                 "--frames", str(opts.frames), "--static-frames", str(opts.static_frames), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["ok"] is True
    validate(out, "result.schema.json", "cli output")
    assert all(out["cache"][s] == "hit" for s in ("garment_corr", "garment_fit", "body_corr", "character_fit", "cloth"))
    for kind in ("obj", "glb", "preview", "manifest"):
        assert (tmp_path / out["outputs"][kind].split("/")[-1]).exists()


def test_cli_errors_are_typed_one_liners(tmp_path, capsys):
    from sdk.cli import main

    missing = str(tmp_path / "nope.obj")
    assert main(["dress", missing, DEMO_CHARACTER, "-o", str(tmp_path), "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] is False and out["error"] == "InvalidMeshError" and "nope.obj" in out["message"]
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("luiviton: error:") and "bad.obj" in err and len(err.strip().splitlines()) == 1
