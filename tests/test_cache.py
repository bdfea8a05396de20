"""The stage cache verifies every entry it reads: damage means recompute + replace, named."""
import os
import time
from dataclasses import dataclass

import numpy as np
import pytest

from sdk import cache as C
from sdk.errors import OptionsError
from sdk.results import save_result


@dataclass
class Toy:
    x: np.ndarray
    note: str = ""


def _cache(d):
    log = C.StageLog()
    return C.StageCache(str(d), log, C.Progress()), log


def _run(d, calls, value=1.0):
    sc, log = _cache(d)

    def fn():
        calls.append(1)
        return Toy(x=np.full(5, value), note="n")
    return sc.run("toy", "abc123", Toy, fn), log


def test_entry_is_sealed_and_hit(tmp_path):
    calls = []
    r1, log1 = _run(tmp_path, calls)
    r2, log2 = _run(tmp_path, calls)
    assert len(calls) == 1 and log1.cache["toy"] == "miss" and log2.cache["toy"] == "hit"
    assert np.array_equal(r1.x, r2.x)
    data = open(tmp_path / "toy" / "abc123.npz", "rb").read()
    assert C.verify(data, "toy", "abc123") is None
    assert C.verify(data, "toy", "other") == "filed under the wrong stage or key"


def _damage_cases(p, tmp_path):
    good = open(p, "rb").read()
    # the case: a well-formed result whose vertices were shifted by 0.5 m, unsealed
    forged = tmp_path / "forged.npz"
    save_result(Toy(x=np.full(5, 1.5), note="n"), str(forged), key="abc123")
    flipped = bytearray(good)
    flipped[len(good) // 3] ^= 0x10
    return {"truncated": good[: len(good) // 2], "empty": b"", "bit_flip": bytes(flipped),
            "forged": open(forged, "rb").read(), "garbage": b"PK\x05\x06" + b"\x00" * 30}


@pytest.mark.parametrize("case", ["truncated", "empty", "bit_flip", "forged", "garbage", "wrong_version", "wrong_key"])
def test_damaged_entry_is_recomputed_and_named(tmp_path, case, monkeypatch):
    calls = []
    _run(tmp_path, calls)
    p = tmp_path / "toy" / "abc123.npz"
    if case == "wrong_version":
        monkeypatch.setattr(C, "__version__", "0.0.0-old")
        p.unlink()
        _run(tmp_path, calls)
        monkeypatch.undo()
    elif case == "wrong_key":
        sc, _ = _cache(tmp_path)
        sc.run("toy", "other", Toy, lambda: Toy(x=np.full(5, 9.0)))
        os.replace(tmp_path / "toy" / "other.npz", p)
    else:
        p.write_bytes(_damage_cases(p, tmp_path)[case])
    n = len(calls)
    res, log = _run(tmp_path, calls)
    assert len(calls) == n + 1, "a damaged entry must not be used"
    assert np.array_equal(res.x, np.full(5, 1.0))
    assert log.cache["toy"] == "repaired"
    assert any(w.startswith("cache repair: the toy entry abc123") for w in log.warnings)
    assert C.verify(p.read_bytes(), "toy", "abc123") is None  # replaced by a good entry
    _, log = _run(tmp_path, calls)
    assert log.cache["toy"] == "hit" and len(calls) == n + 1


def test_stale_temporaries_swept(tmp_path):
    (tmp_path / "toy").mkdir()
    old, new = tmp_path / "toy" / ".tmp-old.npz", tmp_path / "toy" / ".tmp-new.npz"
    old.write_bytes(b"x")
    new.write_bytes(b"x")
    t = time.time() - 2 * 3600
    os.utime(old, (t, t))
    _cache(tmp_path)
    assert not old.exists() and new.exists()


def test_unusable_cache_dir_is_typed(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OptionsError, match="cache_dir: .* is not a folder"):
        _cache(f)
    if os.geteuid() != 0:  # root writes through permission bits
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(OptionsError, match="cannot write"):
            _cache(ro)


def test_usage_and_clear_touch_only_entries(tmp_path):
    _run(tmp_path, [])
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "toy" / "readme.md").write_text("mine too")
    u = C.cache_usage(str(tmp_path))
    assert u["entries"] == 1 and u["stages"]["toy"]["bytes"] > 0
    assert C.clear_cache(str(tmp_path)) == 1
    assert (tmp_path / "notes.txt").exists() and (tmp_path / "toy" / "readme.md").exists()
    assert C.cache_usage(str(tmp_path))["entries"] == 0


def test_cli_cache_command(tmp_path, capsys):
    from sdk.cli import main

    _run(tmp_path, [])
    assert main(["cache", "--cache-dir", str(tmp_path), "--json"]) == 0
    assert '"entries": 1' in capsys.readouterr().out
    assert main(["cache", "--cache-dir", str(tmp_path), "--clear", "--json"]) == 0
    assert '"removed_files": 1' in capsys.readouterr().out
