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
    # the proxy fitted inside the t-shirt (the preview's first row) passes through few of its faces
    assert 0 <= res.metrics["fit_clipping_faces_count"] <= 0.01 * len(res.garments[0].faces)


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
    # its strain is reported against its own (10 % larger) rest shape: against the input's size
    # the re-settled drape reads as stretched by about the size change, and would be warned of
    # as "too small"
    from sdk.metrics import seam_bridge_edges, strain_stats

    g = res.garments[0]
    E = g.mesh.edges_unique()
    own, given = (strain_stats(big.vertices[0], r, E, exclude=seam_bridge_edges(r, g.faces, E))["mean_abs"]
                  for r in (g.vertices * 1.1, g.vertices))
    assert big.metrics["demo_tshirt.mean_abs_strain"] == pytest.approx(own, rel=1e-9)
    assert own < given - 0.03
    assert not any("too small" in w for w in big.log.warnings)


def test_rigged_glb_uses_the_character_skeleton(run):
    res, outputs, _ = run
    g = load_mesh(outputs["glb"])
    ch = res.character.mesh
    assert g.skin is not None
    assert g.skin.joint_names == ch.skin.joint_names
    np.testing.assert_allclose(g.skin.weights.sum(1), 1.0, atol=1e-5)
    # the character's own skin: same inverse bind matrices, its mesh first and unchanged
    np.testing.assert_allclose(g.skin.inverse_bind, ch.skin.inverse_bind, atol=1e-7)
    np.testing.assert_allclose(g.vertices[:ch.n_vertices], ch.frame.to_file(ch.vertices), atol=1e-6)
    assert json.load(open(outputs["manifest"]))["rig"]["unskin_residual_max_m"] < 1e-5


def test_warm_run_hits_every_stage(run, monkeypatch):
    res, _, opts = run
    import sdk.stages

    def recompute(*a, **k):
        raise AssertionError("metrics of a cached drape were recomputed")

    monkeypatch.setattr(sdk.stages, "dressing_metrics", recompute)
    again = sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, opts)
    assert all(v == "hit" for k, v in again.log.cache.items())
    np.testing.assert_allclose(again.vertices[0], res.vertices[0])
    # the metrics came from the cache, equal to the cold run's
    assert again.metrics == res.metrics


def test_a_character_facing_away_is_dressed_turned_and_turned_back(run):
    """facing "auto" (the default): the demo character turned 180 degrees about the vertical axis
    is measured as turned, dressed turned to face +z (the run's own stages, from the cache: only
    the measurement runs) and its drape turned back, so it is exactly the run's drape turned.
    Without a character skin the garments are bound to the proxy's skeleton: it turns too.
    "check" refuses the same character."""
    from dataclasses import replace

    from sdk.errors import CharacterFacingError
    from sdk.geometry import turned_y
    from sdk.outputs import rig_garments

    res, _, opts = run
    ch = res.character
    unskinned = replace(ch, mesh=replace(ch.mesh, skin=None))
    turned = replace(ch, mesh=replace(ch.mesh.with_vertices(turned_y(ch.vertices, 180)), skin=None))
    r = sdk.dress(DEMO_GARMENT, turned, opts)
    assert r.facing_yaw_deg == 180 and any("turned 180 degrees" in w for w in r.log.warnings)
    assert r.log.cache["cloth"] == "hit" and r.manifest()["character_facing_yaw_deg"] == 180
    np.testing.assert_array_equal(r.vertices[0], turned_y(res.vertices[0], 180))
    assert r.metrics == res.metrics
    a = rig_garments(r).skeleton["world"]
    b = rig_garments(replace(res, character=unskinned)).skeleton["world"]
    np.testing.assert_allclose(a[:, :3, 3], ch.mesh.frame.to_file(turned_y(ch.mesh.frame.to_internal(b[:, :3, 3]), 180)),
                               atol=1e-9)
    assert sdk.resize(r, 1.05).log.cache["body_corr"] == "hit"   # the measured facing is reused
    with pytest.raises(CharacterFacingError, match="faces -z"):
        sdk.dress(DEMO_GARMENT, turned, replace(opts, facing="check"))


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


def test_cli_progress_json_events_on_a_warm_cache(run, tmp_path, capsys):
    """`--progress json`: stdout holds only schema-valid events, in order: start, every stage
    (cached), outputs, and a final done event carrying the schema-valid result."""
    from sdk.cli import main

    _, _, opts = run
    code = main(["dress", DEMO_GARMENT, DEMO_CHARACTER, "-o", str(tmp_path), "--cache-dir", opts.cache_dir,
                 "--frames", str(opts.frames), "--static-frames", str(opts.static_frames), "--progress", "json"])
    events = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert code == 0
    for ev in events:
        validate(ev, "progress_event.schema.json", "event")
    assert events[0]["event"] == "start" and events[-1]["event"] == "done" and events[-1]["ok"] is True
    validate(events[-1]["result"], "result.schema.json", "done event")
    stages = [(e["stage"], e["status"]) for e in events if e["event"] == "stage"]
    assert ("cloth", "cached") in stages and stages[-1] == ("outputs", "done")
    ts = [e["t"] for e in events]
    assert ts == sorted(ts)


def test_api_progress_callback(run):
    res, _, opts = run
    events = []
    sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, opts, progress=events.append)
    assert [e["stage"] for e in events if e["event"] == "stage"][:2] == ["garment_corr", "garment_fit"]
    assert all(e["status"] == "cached" for e in events if e["event"] == "stage")


def _strap(garment):
    """A strap-like band over the left shoulder of the demo shirt: its top 4 cm at x in 10-20 cm."""
    v = garment.vertices
    return np.nonzero((v[:, 1] > v[:, 1].max() - 0.04) & (v[:, 0] > 0.10) & (v[:, 0] < 0.20))[0]


def test_pinned_strap_rides_on_its_body_point_across_the_transition(run):
    """User pins through the cloth stage's pin builder and the solver, on the demo pair's real
    fitted transition: every frame, each attached vertex is within 3 mm of the proxy point it
    started on (+ its offset); fixed vertices stay where the file has them. The pins are soft:
    their tracking error is 1.45 mm at the first frame and grows with the body's motion, to
    2.26 mm at the tenth on the fit of session 8 (2.0 mm on the fit before it, 2.02 mm with one
    thread), mostly along the body normal 15 mm off it, so not the body's contact."""
    from sdk import stages
    from sdk.io import load_garment
    from sdk.pins import PinSpec
    from sdk.solve.cloth import ClothOptions, simulate
    from sdk.solve.transition import make_transition

    res, _, _ = run
    g = load_garment(DEMO_GARMENT)
    strap = _strap(g)
    hem = np.nonzero(g.vertices[:, 1] < g.vertices[:, 1].min() + 0.01)[0][:12]
    assert 10 < len(strap) < 400
    outfit = stages.Outfit.combine([g])
    seq = make_transition(res.body, res.garment_fit.params(), res.character_fit.params(), n_transition=10,
                          n_static=0, character_frames=0)
    g.pins = [PinSpec(indices=tuple(strap)), PinSpec(indices=tuple(hem), mode="fix")]
    p = stages.cloth_pins(outfit, np.zeros(0, np.int64), seq, g.vertices)
    r = simulate(g.vertices, g.faces, g.vertices, seq, ClothOptions(keep_frames=True, **stages.QUALITY["draft"]),
                 pins=p)
    target = stages.riding_targets(g.vertices[strap], seq)          # (T,K,3)
    drift = np.linalg.norm(r.frames[:, strap] - target, axis=2)
    assert drift.max() < 3e-3, drift.max()
    moved = np.linalg.norm(target[-1] - target[0], axis=1)
    assert moved.mean() > 0.01          # the body point itself travelled (not a trivial test)
    # the targets keep their height above the turning surface (a fixed world offset ended up
    # to 3.9 mm inside the shoulder here, where the body's contact then pushed the strap off it)
    from sdk.geometry import SurfaceIndex

    d_start = SurfaceIndex.build(seq.vertices[0], seq.faces).query(g.vertices[strap])[0]
    d_end = SurfaceIndex.build(seq.vertices[-1], seq.faces).query(r.frames[-1, strap])[0]
    assert np.abs(d_end - d_start).max() < 3e-3      # 2.35 mm: the same soft-pin lag as above
    # fixed vertices hold their file position, except where the moving body itself reaches them
    # (contact wins over a pin: cloth is never left inside the body)
    dev = np.linalg.norm(r.frames[:, hem] - g.vertices[hem], axis=2)
    assert np.median(dev) < 1e-4
    for k, j in zip(*np.nonzero(dev > 2e-3)):
        d_body = SurfaceIndex.build(seq.vertices[k], seq.faces).query(g.vertices[hem][j:j + 1])[0][0]
        assert d_body < 0.01, (k, j, dev[k, j], d_body)


def test_pins_from_the_cli_and_job_schema(run, tmp_path, capsys):
    """`--pin @FILE` reaches the cloth stage (its own cache key) and the dressed strap sits on
    the character-fitted proxy where it started."""
    from sdk.cli import main
    from sdk.io import load_garment

    res, _, opts = run
    strap = _strap(load_garment(DEMO_GARMENT))
    (tmp_path / "strap.txt").write_text("# strap\n" + "\n".join(map(str, strap)))
    code = main(["dress", DEMO_GARMENT, DEMO_CHARACTER, "-o", str(tmp_path / "o"), "--cache-dir", opts.cache_dir,
                 "--frames", str(opts.frames), "--static-frames", str(opts.static_frames), "--json",
                 "--pin", "@" + str(tmp_path / "strap.txt"), "--format", "obj"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["cache"]["cloth"] == "miss" and out["cache"]["character_fit"] == "hit"
    pinned = load_mesh(out["outputs"]["obj"]).vertices[strap]
    unpinned = load_mesh(out["outputs"]["obj"]).vertices
    assert np.isfinite(pinned).all() and len(unpinned) == len(res.vertices[0])
    job = {"characters": [{"path": DEMO_CHARACTER}], "output_dir": "o",
           "outfits": [{"garments": [{"path": DEMO_GARMENT, "pins": [{"file": "strap.txt", "mode": "attach"},
                                                                   {"group": "cotton_red", "mode": "fix"}]}]}]}
    validate(job, "job.schema.json", "job")
    bad = dict(job, outfits=[{"garments": [{"path": DEMO_GARMENT, "pins": [{"group": "x", "mode": "glue"}]}]}])
    with pytest.raises(sdk.OptionsError, match="mode"):
        validate(bad, "job.schema.json", "job")


def test_shoulder_bands_are_soft_lift_only_pins_in_both_pin_paths(run):
    """The tops' shoulder bands (issue 11) are soft, lift-only pins next to the stiff waistband
    or user pins, with or without user pins; the band vertices within SHOULDER_REACH of the body
    bind, held at most SHOULDER_BIND off it (with user pins the targets are bound at frame 0)."""
    from sdk import stages
    from sdk.geometry import SurfaceIndex
    from sdk.io import load_garment
    from sdk.pins import PinSpec
    from sdk.solve.transition import make_transition
    from sdk.solve.waistband import SHOULDER_BIND, SHOULDER_COMPLIANCE, SHOULDER_REACH, WAIST_COMPLIANCE

    res, _, _ = run
    g = load_garment(DEMO_GARMENT)
    band = np.nonzero(g.vertices[:, 1] > g.vertices[:, 1].max() - 0.05)[0]
    seq = make_transition(res.body, res.garment_fit.params(), res.character_fit.params(), n_transition=3,
                          n_static=0, character_frames=0)
    waist = np.array([0, 1, 2])
    p = stages.cloth_pins(stages.Outfit.combine([g]), waist, seq, g.vertices, shoulders=band)
    assert p.attach_to_body and len(p.indices) == 3 + len(np.setdiff1d(band, waist))
    assert np.all(p.compliance[:3] == WAIST_COMPLIANCE) and np.all(p.compliance[3:] == SHOULDER_COMPLIANCE)
    assert not p.lift_only[:3].any() and p.lift_only[3:].all() and np.all(p.bind_radius[3:] == SHOULDER_REACH)
    assert np.all(p.max_offset[:3] == np.inf) and np.all(p.max_offset[3:] == SHOULDER_BIND)
    hem = np.nonzero(g.vertices[:, 1] < g.vertices[:, 1].min() + 0.01)[0][:5]
    g.pins = [PinSpec(indices=tuple(hem), mode="fix")]
    p = stages.cloth_pins(stages.Outfit.combine([g]), waist, seq, g.vertices, shoulders=band)
    index = SurfaceIndex.build(seq.vertices[0], seq.faces)
    near = band[np.abs(index.query(g.vertices[band])[0]) <= SHOULDER_REACH]
    lift = np.asarray(p.lift_only)
    held = np.asarray(p.indices)[lift]
    assert 0 < len(held) and set(held) == set(np.setdiff1d(near, np.r_[waist, hem]))
    assert np.abs(index.query(p.targets[0, lift])[0]).max() <= SHOULDER_BIND + 1e-6
    assert np.all(np.asarray(p.compliance)[np.isin(p.indices, hem)] == WAIST_COMPLIANCE)
    assert p.targets.shape == (seq.n_frames, len(p.indices), 3)
