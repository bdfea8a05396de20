"""Every case of the malformed-input corpus (tests/malformed_corpus.py) has its stated outcome:
0 untyped errors, 0 tracebacks, 0 silent acceptance, each case under 2 GiB and a time cap."""
import json
import os
import re
import subprocess
import sys

import pytest

import malformed_corpus  # tests/ is on the path (pytest's rootdir conftest)

CASE_SECONDS = 30.0  # generous for a loaded CI machine; the slowest case takes ~1 s alone


@pytest.fixture(scope="module")
def corpus_run(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("corpus"))
    manifest = malformed_corpus.write(root)
    env = dict(os.environ, PYTHONPATH=malformed_corpus.ROOT, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               LUIVITON_CORPUS_MEMORY_CAP=str(2 << 30))
    p = subprocess.run([sys.executable, malformed_corpus.__file__, "run", root], capture_output=True, text=True,
                       env=env, timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    got = {r["name"]: r for r in map(json.loads, p.stdout.splitlines())}
    return manifest, got


def test_corpus_is_big_and_covers_every_format():
    names = [c[0] for c in malformed_corpus.cases()]
    assert len(names) >= 100 and len(set(names)) == len(names)
    for prefix in ("obj_", "gltf_", "glb_", "ply_", "job_", "options_", "paths_"):
        assert sum(n.startswith(prefix) for n in names) >= 3, prefix


def test_every_case_has_its_expected_outcome(corpus_run):
    manifest, got = corpus_run
    wrong = []
    for c in manifest:
        r = got.get(c["name"])
        if r is None:
            wrong.append(f"{c['name']}: did not run")
            continue
        e = c["expect"]
        if isinstance(e, list):  # accepted, and what was read is what the file holds
            if r["outcome"] != "ok" or (len(e) > 1 and r["read"] != e[1:]):
                wrong.append(f"{c['name']}: expected acceptance {e[1:]}, got {r}")
        elif r["outcome"] != "typed" or r["error"] != e["error"] or not re.search(e["match"], r["message"]):
            wrong.append(f"{c['name']}: expected {e['error']} /{e['match']}/, got {r['outcome']} "
                         f"{r.get('error')}: {r.get('message', '')[:200]}")
        if r["seconds"] > CASE_SECONDS:
            wrong.append(f"{c['name']}: took {r['seconds']} s")
    assert not wrong, "\n".join(wrong)
    assert not [r for r in got.values() if r["outcome"] == "untyped"]


def test_refused_uris_do_not_reveal_existence(corpus_run):
    _, got = corpus_run
    a, b = got["gltf_uri_parent_escape_existing"], got["gltf_uri_parent_escape_missing"]
    strip = lambda m: re.sub(r"^.*?: ", "", m)  # noqa: E731 (the file names differ)
    assert strip(a["message"]) == strip(b["message"])
