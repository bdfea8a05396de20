"""The command line: fails fast with one line naming the option (exit 2), help for every
option, readable summaries, progress events."""
import json
import os
import time

import pytest

from sdk.cli import build_parser, format_summary, main
from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT
from sdk.schemas import validate

FAST_FAIL_S = 2.0


@pytest.fixture(autouse=True, scope="module")
def _warm_imports():
    """The budget is the CLI's own work: Python's imports (NumPy, SciPy, jsonschema) take 1-3 s
    on a loaded 2-core machine whatever the CLI does, so they are paid here first."""
    import sdk.io  # noqa: F401
    import sdk.pipeline  # noqa: F401

    import jsonschema  # noqa: F401


def _run(argv, capsys):
    t0 = time.perf_counter()
    code = main(argv)
    dt = time.perf_counter() - t0
    cap = capsys.readouterr()
    return code, cap.out, cap.err, dt


def _bad_cases(tmp):
    afile = tmp / "afile.txt"
    afile.write_text("x")
    out = str(tmp / "out")
    link_dir = tmp / "linked"
    link_dir.mkdir()
    # an output that would land on the input garment through a symlink
    os.symlink(DEMO_GARMENT, link_dir / "demo_tshirt_on_demo_character.obj")
    os.symlink(DEMO_GARMENT, tmp / "alias.png")
    (tmp / "idx.txt").write_text("0 1 2 999999\n")
    base = [DEMO_GARMENT, DEMO_CHARACTER]
    return [
        (["dress", *base, "-o", out, "--material", "unobtainium"], "--material"),
        (["dress", *base, "-o", str(afile)], "--output"),
        (["dress", *base, "-o", str(afile / "sub")], "--output"),
        (["dress", *base, "-o", "/proc/luiviton-out"], "--output"),
        (["dress", *base, "-o", str(link_dir)], "--output"),
        (["dress", *base, "-o", out, "--frames", "10000000"], "--frames"),
        (["dress", *base, "-o", out, "--frames", "many"], "--frames"),
        (["dress", *base, "-o", out, "--frames", "1"], "--frames"),
        (["dress", *base, "-o", out, "--static-frames", "-1"], "--static-frames"),
        (["dress", *base, "-o", out, "--frames", "2", "--static-frames", "0", "--material", "x"], "--material"),
        (["dress", *base, "-o", out, "--size", "0"], "--size"),
        (["dress", *base, "-o", out, "--size", "nan"], "--size"),
        (["dress", *base, "-o", out, "--size", "40"], "--size"),
        (["dress", *base, "-o", out, "--size-xyz", "1", "1", "0"], "--size"),
        (["resize", *base, "-o", out, "--size", "-2"], "--size"),
        (["dress", *base, "-o", out, "--preview", str(tmp / "p.jpg")], "--preview"),
        (["dress", *base, "-o", out, "--preview", DEMO_GARMENT], "--preview"),
        (["dress", *base, "-o", out, "--preview", str(tmp / "alias.png")], "--preview"),
        (["dress", *base, "-o", out, "--preview", str(tmp)], "--preview"),
        (["dress", *base, "-o", out, "--cache-dir", str(afile)], "--cache-dir"),
        (["dress", *base, "-o", out, "--quality", "ultra"], "--quality"),
        (["dress", *base, "-o", out, "--format", "fbx"], "--format"),
        (["dress", *base, "-o", out, "--pin", "no_such_group"], "--pin"),
        (["dress", *base, "-o", out, "--fix", "@" + str(tmp / "missing.txt")], "--fix"),
        (["dress", *base, "-o", out, "--pin", "@" + str(tmp / "idx.txt")], "--pin"),
        (["dress", *base, "-o", out, "--pin", "color:1,0"], "--pin"),
        (["dress", *base, "-o", out, "--bogus"], "--bogus"),
        (["dress", DEMO_CHARACTER, "-o", out], "garment"),
        (["dress", str(tmp / "nope.obj"), DEMO_CHARACTER, "-o", out], "nope.obj"),
        (["dress", *base], "--output"),
        (["frobnicate"], "frobnicate"),
    ]


def test_bad_options_fail_fast_with_one_line(tmp_path, capsys):
    """Every case: exit 2 within 2 s, one stderr line that names the option, nothing written.
    (Measured in process after the imports, see _warm_imports.)"""
    import sdk.io

    # pins are resolved on the loaded garment: those cases may also spend the (pure-Python)
    # OBJ parse, measured here in the same run
    t0 = time.perf_counter()
    sdk.io.load_garment(DEMO_GARMENT)
    sdk.io.load_character(DEMO_CHARACTER)
    t_load = time.perf_counter() - t0
    slow = []
    for argv, needle in _bad_cases(tmp_path):
        code, out, err, dt = _run(argv, capsys)
        assert code == 2, (argv, code, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("luiviton: error:"), (argv, err)
        assert needle in lines[0], (argv, lines[0])
        budget = FAST_FAIL_S + (t_load if needle in ("--pin", "--fix") else 0.0)
        slow += [(argv, dt)] if dt > budget else []
    assert not slow, slow
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    assert os.path.islink(tmp_path / "linked" / "demo_tshirt_on_demo_character.obj")


def test_errors_in_json_modes_are_one_object(tmp_path, capsys):
    code, out, _, _ = _run(["dress", DEMO_GARMENT, DEMO_CHARACTER, "-o", str(tmp_path), "--frames", "0", "--json"],
                           capsys)
    doc = json.loads(out)
    assert code == 2 and doc["ok"] is False and doc["error"] == "OptionsError" and "--frames" in doc["message"]
    code, out, _, _ = _run(["dress", DEMO_GARMENT, DEMO_CHARACTER, "-o", str(tmp_path), "--material", "x",
                            "--progress", "json"], capsys)
    events = [json.loads(line) for line in out.strip().splitlines()]
    for ev in events:
        validate(ev, "progress_event.schema.json", "event")
    assert code == 2 and events[0]["event"] == "start" and events[-1]["event"] == "error"
    assert "--material" in events[-1]["message"]


def test_no_arguments_print_usage_and_commands(capsys):
    code = main([])
    out = capsys.readouterr().out
    assert code == 2 and out.startswith("usage: luiviton")
    for cmd in ("inspect", "dress", "resize", "demo", "batch", "models"):
        assert cmd in out


def test_every_option_has_help_and_dress_help_has_an_example(capsys):
    import argparse

    p = build_parser()
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    for name, sp in subs.choices.items():
        for a in sp._actions:
            assert a.help and a.help != argparse.SUPPRESS, (name, a.option_strings or a.dest)
    with pytest.raises(SystemExit):
        main(["dress", "--help"])
    out = capsys.readouterr().out
    assert "examples:" in out and "luiviton dress shirt.obj hero.glb -o out/" in out


def test_summary_is_aligned_text_with_units():
    m = {"ok": True, "garments": ["/a/shirt.obj"], "character": "/b/hero.glb",
         "outputs": {"obj": "out/x.obj", "preview": "out/x.png"},
         "timings_s": {"garment_corr": 1.234, "cloth": 16.8, "total": 28.7},
         "cache": {"garment_corr": "hit", "cloth": "miss"},
         "metrics": {"interpenetration_ratio": 0.001, "shirt.mean_abs_strain": 0.028,
                     "shirt.p95_abs_strain": 0.09, "character_fit_chamfer": 4.6e-5, "proxy_outside_garment": 3,
                     "clipping_faces": 0.0012, "fit_clipping_faces": 0.005, "shirt.slid": 0.0019, "slid": 0.0019},
         "fallbacks": [], "warnings": ["box-mesh garment"]}
    text = format_summary(m)
    assert "{" not in text and "'" not in text
    assert "shirt.obj on hero.glb" in text
    assert "  1.23 s  (hit)" in text and " 16.80 s  (miss)" in text
    assert "0.10 %" in text and "2.80 %" in text and "4.60e-05" in text
    line = next(ln for ln in text.splitlines() if "proxy vertices outside the garment" in ln)
    assert line.split()[-1] == "3" and "%" not in line      # a count, not a percentage
    assert "fitted proxy through the garment)  0.50 %" in text and "through the character)" in text
    assert "shirt: slid" in text and "+0.002 body heights" in text
    stage_lines = [ln for ln in text.splitlines() if ln.endswith(" s") or "s  (" in ln]
    assert len({ln.index(" s") for ln in stage_lines}) == 1   # the seconds column is aligned


def test_bad_job_files_fail_fast(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    base = {"characters": [{"path": DEMO_CHARACTER}], "outfits": [{"garments": [{"path": DEMO_GARMENT}]}]}
    cases = [(dict(base, output_dir="o", options={"frames": 10000000}), "options.frames"),
             (dict(base, output_dir="afile"), "output_dir"),
             (dict(base, output_dir="o", outfits=[{"garments": [{"path": DEMO_GARMENT, "pins": [{"mode": "fix"}]}]}]),
              "pins[0]")]
    for job, needle in cases:
        p = tmp_path / "job.json"
        p.write_text(json.dumps(job))
        code, _, err, dt = _run(["batch", str(p)], capsys)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1 and dt < FAST_FAIL_S, (job, err)
