"""Two cold runs give the same bytes (networks included), and two processes racing on one cache
give the same outputs and a consistent cache.

Each dress runs in its own process with its own empty cache (the demo, and a third-party pair),
with fast cloth settings; the correspondence networks and their eigenbases run as in a default
run. The manifests are compared without their wall-clock fields (``timings_s``, the output
paths, and in the race which stage hit the cache).
"""
import json
import os
import subprocess
import sys

import pytest

from conftest import external
from sdk.cache import cache_entries, verify

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
DEMO = (os.path.join(ROOT, "sdk", "assets", "demo_tshirt.obj"), os.path.join(ROOT, "sdk", "assets", "demo_character.glb"))
FAST = ["--frames", "6", "--static-frames", "0", "--quality", "draft", "--quiet", "--json"]
VOLATILE = ("timings_s", "outputs", "peak_memory_mb")

pytestmark = pytest.mark.slow


def _start(pair, out, cache):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.Popen([sys.executable, "-m", "sdk.cli", "dress", *pair, "-o", str(out), "--cache-dir", str(cache), *FAST],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _run_together(*jobs):
    procs = [_start(*j) for j in jobs]
    for p in procs:
        out, err = p.communicate(timeout=1800)
        assert p.returncode == 0, f"{out[-1500:]}\n{err[-1500:]}"
        assert "Traceback" not in err


def _outputs(d, drop=VOLATILE):
    files = {}
    for name in sorted(os.listdir(d)):
        data = open(os.path.join(d, name), "rb").read()
        if name.endswith(".result.json"):
            m = json.loads(data)
            data = json.dumps({k: v for k, v in m.items() if k not in drop}, sort_keys=True).encode()
        files[name] = data
    return files


def _entries(cache):
    out = {}
    for p in cache_entries(str(cache)):
        stage, key = os.path.basename(os.path.dirname(p)), os.path.basename(p)[:-4]
        data = open(p, "rb").read()
        assert verify(data, stage, key) is None, f"{p} does not verify"
        out[os.path.relpath(p, cache)] = data
    return out


def _same(a: dict, b: dict, what: str):
    assert sorted(a) == sorted(b), f"{what}: different files {sorted(a)} vs {sorted(b)}"
    diff = [k for k in a if a[k] != b[k]]
    assert not diff, f"{what}: bytes differ in {diff}"


@pytest.mark.parametrize("which", ["demo", "external"])
def test_two_cold_runs_identical_bytes(tmp_path, which):
    pair = DEMO if which == "demo" else (external("garments", "sample_shirt_longsleeve.obj"),
                                         external("bodies", "fourier_gr3_walking.obj"))
    _run_together((pair, tmp_path / "out1", tmp_path / "cache1"), (pair, tmp_path / "out2", tmp_path / "cache2"))
    _same(_outputs(tmp_path / "out1"), _outputs(tmp_path / "out2"), "outputs")
    e1, e2 = _entries(tmp_path / "cache1"), _entries(tmp_path / "cache2")
    assert len(e1) >= 6
    _same(e1, e2, "cache entries")


def test_two_processes_racing_on_one_cache(tmp_path):
    _run_together((DEMO, tmp_path / "out1", tmp_path / "cache"), (DEMO, tmp_path / "out2", tmp_path / "cache"))
    drop = VOLATILE + ("cache",)  # which process computed a stage and which read it is a race
    _same(_outputs(tmp_path / "out1", drop), _outputs(tmp_path / "out2", drop), "outputs")
    entries = _entries(tmp_path / "cache")  # every entry verifies
    assert len(entries) >= 6
    assert not [p for p in os.listdir(tmp_path / "cache" / "cloth") if p.startswith(".tmp-")]
    # a third run is served entirely by the raced cache, with the same outputs
    _run_together((DEMO, tmp_path / "out3", tmp_path / "cache"))
    m = json.loads(_outputs(tmp_path / "out3", ())["demo_tshirt_on_demo_character.result.json"])
    assert set(m["cache"].values()) == {"hit"}, m["cache"]
    _same(_outputs(tmp_path / "out1", drop), _outputs(tmp_path / "out3", drop), "outputs after the race")


_CORR_HASH = r"""
import hashlib, sys
import numpy as np
from sdk.body import load_default_body
from sdk.correspond.garment_to_proxy import GarmentCorrOptions, garment_to_proxy
from sdk.io import load_garment
g = load_garment(sys.argv[1])
c = garment_to_proxy(g.vertices, g.faces, load_default_body(), GarmentCorrOptions(threads=int(sys.argv[2])))
print(hashlib.sha256(np.ascontiguousarray(c.canonical).tobytes() + np.ascontiguousarray(c.surface_point).tobytes()).hexdigest())
"""


def test_garment_network_correspondence_independent_of_thread_counts():
    """Eigenbasis (BLAS) and network (onnxruntime) with 1 and 2 threads give the same bits."""
    hashes = set()
    for n in (1, 2):
        env = dict(os.environ, PYTHONPATH=ROOT, OPENBLAS_NUM_THREADS=str(n), OMP_NUM_THREADS=str(n))
        p = subprocess.run([sys.executable, "-c", _CORR_HASH, DEMO[0], str(n)], capture_output=True, text=True,
                           env=env, timeout=900)
        assert p.returncode == 0, p.stderr[-1500:]
        hashes.add(p.stdout.strip().splitlines()[-1])
    assert len(hashes) == 1
