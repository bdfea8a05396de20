"""Batch jobs on both engines: 2 garments x 2 characters at draft settings.

One cold Ray job is shared by the module; the other runs reuse its garment and character stages
from a copy of its cache (only the cloth stage re-runs), which keeps the module around a minute
on an idle 2-core machine.
"""
import json
import os
import shutil
import signal
import threading
import time

import numpy as np
import pytest
from PIL import Image

from tests.batch_assets import make_assets, obj_vertices, write_job  # noqa: E402

from sdk.batch import STATE_DIR, run_job  # noqa: E402
from sdk.schemas import validate  # noqa: E402

pytestmark = pytest.mark.slow
STAGES = ("garment_corr", "garment_fit", "body_corr", "character_fit", "character_sdf", "cloth")


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    return make_assets(str(tmp_path_factory.mktemp("assets")))


@pytest.fixture(scope="module")
def ray_session():
    pytest.importorskip("ray")
    from sdk.batch_ray import init_ray

    ray = init_ray(workers=2)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def cold(assets, ray_session, tmp_path_factory):
    d = tmp_path_factory.mktemp("cold")
    job = write_job(str(d / "job.json"), assets["garments"], assets["characters"], str(d / "out"), str(d / "cache"))
    events = []
    summary = run_job(job, engine="ray", progress=events.append)
    return {"job": job, "summary": summary, "events": events, "dir": d}


def copy_cache(cold, dst, keep_cloth=False) -> str:
    """The cold job's stage cache, without its cloth results unless ``keep_cloth``."""
    shutil.copytree(cold["dir"] / "cache", dst, ignore=None if keep_cloth else shutil.ignore_patterns("cloth"))
    return str(dst)


def failures(summary) -> list:
    return [(n["id"], n.get("error"), n.get("message")) for n in summary["nodes"] if n["status"] == "failed"]


def pair(summary, name):
    return next(p for p in summary["pairs"] if p["name"] == name)


def test_ray_job_runs_each_garment_and_character_stage_once(cold):
    s = cold["summary"]
    validate(s, "job_result.schema.json")
    assert s["ok"] and s["counts"] == {"pairs": 4, "done": 4, "skipped": 0, "failed": 0}, failures(s)
    assert s["stage_runs"] == {"garment_corr": 2, "garment_fit": 2, "body_corr": 2, "character_fit": 2,
                               "character_sdf": 2, "cloth": 4}
    for n in s["nodes"]:
        assert n["attempts"] == 1 and n["status"] == "done"
        want = {"outfit": ["garment_corr", "garment_fit"], "pair": ["cloth"],
                "character": ["body_corr", "character_fit", "character_sdf"]}[n["kind"]]
        assert n["stages_run"] == want, n
    # pair by pair, each of the 4 pairs would have run all 6 stages
    assert s["stage_runs_pair_by_pair"] == {k: 4 for k in STAGES}
    assert s["reuse_factor"] == pytest.approx(24 / 14, abs=1e-3)
    for p in s["pairs"]:
        assert p["retries"] == {"outfit": 0, "character": 0, "pair": 0}
        assert os.path.exists(p["outputs"]["obj"]) and os.path.exists(p["outputs"]["glb"])
        assert p["metrics"]["interpenetration_ratio"] < 0.5
    assert not os.path.exists(os.path.join(s["output_dir"], STATE_DIR))


def test_progress_events_per_pair_and_contact_sheet(cold):
    ev = cold["events"]
    assert ev[0]["event"] == "batch" and ev[0]["status"] == "start" and ev[-1]["status"] == "done"
    for e in ev:
        validate(e, "progress_event.schema.json")
    done = sorted(e["pair"] for e in ev if e["event"] == "pair")
    assert done == sorted(p["name"] for p in cold["summary"]["pairs"])
    cloth = [e for e in ev if e["event"] == "stage" and e["stage"] == "cloth" and e["status"] == "done"]
    assert sorted(e["job"] for e in cloth) == done and all(e["seconds"] > 0 for e in cloth)
    sheet = cold["summary"]["contact_sheet"]
    with Image.open(sheet) as im:
        assert im.size == (2 * 240, 2 * (240 + 18))
        a = np.asarray(im.convert("L"), dtype=float)
    # every tile holds a rendered preview (not the blank page)
    for r in range(2):
        for c in range(2):
            tile = a[r * 258 + 18:(r + 1) * 258, c * 240:(c + 1) * 240]
            assert tile.std() > 10


def test_local_engine_gives_the_same_outputs(cold, assets, tmp_path):
    job = write_job(str(tmp_path / "job.json"), assets["garments"], assets["characters"], str(tmp_path / "out"),
                    copy_cache(cold, tmp_path / "cache"))
    s = run_job(job, engine="local")
    assert s["ok"] and s["counts"]["done"] == 4
    assert s["stage_runs"] == {k: (4 if k == "cloth" else 0) for k in STAGES}
    for p in s["pairs"]:
        q = pair(cold["summary"], p["name"])
        a, b = obj_vertices(p["outputs"]["obj"]), obj_vertices(q["outputs"]["obj"])
        assert np.abs(a - b).max() <= 1e-6, p["name"]
        for k in p["metrics"]:
            assert p["metrics"][k] == pytest.approx(q["metrics"][k], abs=1e-6)


def _kill_first_pair_worker(out_dir: str, killed: list) -> None:
    """Wait for a pair task to start (its attempt log names its pid), then SIGKILL that worker."""
    d = os.path.join(out_dir, STATE_DIR, "attempts")
    t_end = time.time() + 300
    while time.time() < t_end:
        names = sorted(n for n in os.listdir(d) if n.startswith("pair-")) if os.path.isdir(d) else []
        if names:
            time.sleep(0.5)   # mid-task
            with open(os.path.join(d, names[0])) as f:
                pid = int(f.readline())
            os.kill(pid, signal.SIGKILL)
            killed.append(names[0])
            return
        time.sleep(0.05)


def test_killed_worker_is_retried_and_every_pair_finishes(cold, assets, ray_session, tmp_path):
    job = write_job(str(tmp_path / "job.json"), assets["garments"], assets["characters"], str(tmp_path / "out"),
                    copy_cache(cold, tmp_path / "cache"))
    killed = []
    killer = threading.Thread(target=_kill_first_pair_worker, args=(str(tmp_path / "out"), killed))
    killer.start()
    s = run_job(job, engine="ray")
    killer.join()
    assert len(killed) == 1
    assert s["ok"] and s["counts"]["done"] == 4
    victim = pair(s, killed[0][len("pair-"):])
    assert victim["retries"]["pair"] >= 1
    assert next(n for n in s["nodes"] if n["id"] == "pair:" + victim["name"])["attempts"] >= 2
    np.testing.assert_allclose(obj_vertices(victim["outputs"]["obj"]),
                               obj_vertices(pair(cold["summary"], victim["name"])["outputs"]["obj"]), atol=1e-6)


@pytest.mark.parametrize("engine,workers", [("ray", None), ("local", 2)])
def test_malformed_garment_fails_only_its_pairs(cold, assets, tmp_path, engine, workers):
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")
    job = write_job(str(tmp_path / "job.json"), [assets["garments"][0], str(bad)], assets["characters"],
                    str(tmp_path / "out"), copy_cache(cold, tmp_path / "cache", keep_cloth=True))
    s = run_job(job, engine=engine, workers=workers)
    assert not s["ok"] and s["counts"] == {"pairs": 4, "done": 2, "skipped": 0, "failed": 2}, failures(s)
    assert sum(s["stage_runs"].values()) == 0   # the good pairs came from the shared cache
    for p in s["pairs"]:
        if p["outfit"] == "broken":
            assert p["status"] == "failed" and p["failed_node"] == "outfit:1"
            assert p["error"] == "InvalidMeshError" and "broken.obj" in p["message"]
        else:
            assert p["status"] == "done" and os.path.exists(p["outputs"]["glb"])
    with open(os.path.join(s["output_dir"], "job.result.json")) as f:
        assert json.load(f)["counts"]["failed"] == 2


def test_rerun_of_a_finished_job_does_no_work(cold, capsys):
    """Last in the module: it edits one output of the cold job."""
    from sdk.cli import main

    out = cold["summary"]["pairs"]
    stamps = {p["outputs"]["obj"]: os.stat(p["outputs"]["obj"]).st_mtime_ns for p in out}
    assert main(["batch", cold["job"], "--engine", "local", "--progress", "json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith('{"v"')]
    assert sorted(e["status"] for e in lines if e["event"] == "pair") == ["skipped"] * 4
    assert not any(e["event"] == "stage" for e in lines)
    with open(os.path.join(cold["summary"]["output_dir"], "job.result.json")) as f:
        s = json.load(f)
    assert s["counts"]["skipped"] == 4 and s["nodes"] == [] and sum(s["stage_runs"].values()) == 0
    assert {k: os.stat(k).st_mtime_ns for k in stamps} == stamps
    # a damaged output is not complete: only that pair runs again (its stages from the cache)
    victim = out[0]["outputs"]["obj"]
    with open(victim, "a") as f:
        f.write("# edited\n")
    s = run_job(cold["job"], engine="local")
    assert s["counts"] == {"pairs": 4, "done": 1, "skipped": 3, "failed": 0}
    assert sum(s["stage_runs"].values()) == 0
    assert not open(victim).read().endswith("# edited\n")


def test_engine_options_are_typed_errors(tmp_path):
    from sdk.errors import OptionsError

    job = str(tmp_path / "job.json")
    for kw, field in (({"engine": "spark"}, "engine"), ({"address": "auto"}, "address"), ({"workers": 0}, "workers")):
        with pytest.raises(OptionsError, match=field):
            run_job(job, **kw)
