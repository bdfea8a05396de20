"""ONNX export of the body-correspondence network: parity with torch (max |diff| <= 1e-4).

Needs torch (the training environment); skipped in the runtime environment, where it can be run
as a script with the training venv instead:

    PYTHONPATH=. /work/main/.venv-train/bin/python tests/test_export_body_corr.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "sdk" / "models" / "body_corr.onnx"
CKPT = ROOT / "runs" / "body_corr" / "best.pt"


def _exporter():
    pytest.importorskip("torch", reason="torch not installed (runtime venv): run this file as a script "
                                        "with the training venv")
    pytest.importorskip("onnx")
    sys.path.insert(0, str(ROOT / "export"))
    import export_body_corr
    return export_body_corr


def test_export_parity_fresh_weights(tmp_path):
    ex = _exporter()
    net, _, _ = ex.load_net(None)
    out = ex.export(net, tmp_path / "m.onnx", {"train_step": 0})
    assert out.stat().st_size > 1e6 and not (tmp_path / "m.onnx.data").exists()  # one file
    x = ex.sample_inputs(3, 128)
    assert ex.parity(net, out, x) <= ex.PARITY_TOL
    # dynamic batch and size
    assert ex.parity(net, out, ex.sample_inputs(1, 96, seed=1)) <= ex.PARITY_TOL


def test_shipped_onnx_matches_its_checkpoint():
    ex = _exporter()
    if not SHIPPED.exists() or not CKPT.exists():
        pytest.skip(f"needs {SHIPPED} and the training checkpoint {CKPT}")
    import onnx
    meta = {p.key: p.value for p in onnx.load(str(SHIPPED)).metadata_props}
    net, _, info = ex.load_net(str(CKPT))
    if int(meta.get("train_step", -1)) != info["step"]:
        pytest.skip(f"checkpoint is at step {info['step']}, the shipped model at {meta.get('train_step')}")
    assert ex.parity(net, SHIPPED, ex.sample_inputs(2, 128)) <= ex.PARITY_TOL


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "export"))
    sys.path.insert(0, str(ROOT / "tools" / "train_torch"))
    import tempfile

    import export_body_corr as ex
    net, _, _ = ex.load_net(None)
    with tempfile.TemporaryDirectory() as d:
        out = ex.export(net, Path(d) / "m.onnx")
        res = {"fresh_128": ex.parity(net, out, ex.sample_inputs(3, 128)),
               "fresh_96": ex.parity(net, out, ex.sample_inputs(1, 96, seed=1))}
    if SHIPPED.exists() and CKPT.exists():
        net, _, info = ex.load_net(str(CKPT))
        res["shipped_vs_checkpoint"] = ex.parity(net, SHIPPED, ex.sample_inputs(2, 128))
    print(json.dumps(res))
    sys.exit(0 if max(res.values()) <= ex.PARITY_TOL else 1)
