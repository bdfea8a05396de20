"""Benchmarks cannot silently pass: no data or a NaN/empty summary is a non-zero exit."""
import json
import os
import subprocess
import sys

import pytest

from bench import guard

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def test_nan_and_empty_summaries_are_found_rows_may_hold_nan():
    res = {"overall": {"n": 3, "mee": float("nan")}, "held_out": {"n": 0}, "rows": [{"side": float("nan")}],
           "ok": {"n": 2, "mee": 0.1}}
    assert guard.bad_summary_fields(res) == [".overall.mee", ".held_out (n = 0)"]


def test_write_result_refuses_and_keeps_the_old_file(tmp_path, capsys):
    p = tmp_path / "r.json"
    p.write_text('{"old": 1}')
    with pytest.raises(SystemExit) as e:
        guard.write_result(p, {"summary": {"n": 0, "x": float("inf")}}, "demo_bench")
    assert e.value.code == 1 and json.loads(p.read_text()) == {"old": 1}
    assert "demo_bench: error: summary is not finite or empty" in capsys.readouterr().err
    guard.write_result(p, {"summary": {"n": 1, "x": 0.5}}, "demo_bench")
    assert json.loads(p.read_text())["summary"]["x"] == 0.5


def test_garment_corr_bench_without_data_exits_non_zero(tmp_path):
    out = tmp_path / "gc.json"
    p = subprocess.run([sys.executable, os.path.join(ROOT, "bench", "garment_corr.py"), "--data", str(tmp_path / "nothing"),
                        "--out", str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode == 2, p.stdout[-500:] + p.stderr[-1500:]
    assert "no validation garments" in p.stderr and not out.exists()
