"""The Blender add-on (plugins/blender): its CLI runner here, and the add-on itself headlessly in
Blender-as-a-module (bpy 4.5.18 in .venv-blender, made by `setup.sh --blender`)."""
import json
import os
import subprocess
import sys
import zipfile

import pytest

from plugins.blender.build_zip import build

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def _runner():
    """The add-on's runner module on its own (its package imports bpy)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "luiviton_blender_runner", os.path.join(ROOT, "plugins", "blender", "luiviton_blender", "runner.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_r = _runner()
CLIError, dress_command, progress_text, run_cli = _r.CLIError, _r.dress_command, _r.progress_text, _r.run_cli

BLENDER_PY = os.path.join(ROOT, ".venv-blender", "bin", "python")
CLI = os.path.join(ROOT, ".venv", "bin", "luiviton")


def _fake_cli(tmp_path, lines, code=0, stderr=""):
    p = tmp_path / "luiviton"
    body = "".join(f"print({json.dumps(ln)}, flush=True)\n" for ln in lines)
    p.write_text(f"#!{sys.executable}\nimport sys\n{body}sys.stderr.write({stderr!r})\nsys.exit({code})\n")
    p.chmod(0o755)
    return str(p)


def test_runner_reads_events_and_the_result(tmp_path):
    evs = [{"v": 1, "event": "start", "t": 0, "command": "dress", "sdk_version": "0"},
           {"v": 1, "event": "frames", "t": 1, "stage": "cloth", "frame": 5, "n_frames": 10, "fraction": 0.5,
            "eta_s": 3.0},
           {"v": 1, "event": "done", "t": 2, "ok": True, "result": {"ok": True, "outputs": {"glb": "x.glb"}}}]
    got = []
    res = run_cli([_fake_cli(tmp_path, ["not json", *map(json.dumps, evs)])], got.append)
    assert res["outputs"]["glb"] == "x.glb" and [e["event"] for e in got] == ["start", "frames", "done"]
    assert progress_text(got[1]) == "LUIVITON: cloth 50 % (frame 5/10, ETA 3 s)"


def test_runner_errors_are_one_line(tmp_path):
    err = {"v": 1, "event": "error", "t": 0, "ok": False, "error": "OptionsError", "message": "--frames: bad"}
    with pytest.raises(CLIError, match="^OptionsError: --frames: bad$"):
        run_cli([_fake_cli(tmp_path, [json.dumps(err)], code=2)])
    with pytest.raises(CLIError, match="exited with status 3: boom"):
        run_cli([_fake_cli(tmp_path, [], code=3, stderr="trace\nboom\n")])
    with pytest.raises(CLIError, match="not found or not executable"):
        run_cli([str(tmp_path / "nope")])


def test_command_line_and_zip(tmp_path):
    cmd = dress_command("/sdk/luiviton", ["a.obj"], "c.glb", "out", resize=1.1, quality="draft", frames=6)
    assert cmd[:5] == ["/sdk/luiviton", "resize", "a.obj", "c.glb", "-o"]
    assert cmd[cmd.index("--progress") + 1] == "json" and cmd[cmd.index("--size") + 1] == "1.1000"
    z = build(str(tmp_path / "a.zip"))
    assert sorted(zipfile.ZipFile(z).namelist()) == ["luiviton_blender/__init__.py", "luiviton_blender/runner.py"]
    assert open(build(str(tmp_path / "b.zip")), "rb").read() == open(z, "rb").read()   # reproducible


@pytest.mark.slow
def test_addon_dresses_and_resizes_headlessly(tmp_path):
    """Enable the add-on from its zip, Dress the demo pair (fast settings), check the new object,
    its Armature modifier and vertex groups, then Resize; a bad option is one error report."""
    if not os.path.isfile(BLENDER_PY):
        pytest.skip(f"{BLENDER_PY} not found: run `bash setup.sh --blender` (bpy 4.5.18, Python 3.11)")
    env = dict(os.environ, PYTHONPATH=ROOT, BLENDER_USER_RESOURCES=str(tmp_path / "blender_user"),
               LUIVITON_CACHE=os.environ.get("LUIVITON_CACHE", str(tmp_path / "cache")))
    out = tmp_path / "seen.json"
    r = subprocess.run([BLENDER_PY, os.path.join(ROOT, "plugins", "blender", "tests", "headless.py"), CLI, str(out),
                        "draft", "6", "2", "nearest"], env=env, capture_output=True, text=True, timeout=1200)
    seen = json.loads(out.read_text()) if out.exists() else {}
    assert r.returncode == 0 and seen.get("ok"), (seen, r.stdout[-3000:], r.stderr[-3000:])
    assert seen["vertex_groups"] >= 10 and seen["resized_size"] == pytest.approx(1.1)
    assert "material" in seen.get("error_report", "")
