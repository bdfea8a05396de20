"""ONNX export of the body-correspondence network: parity with torch (max |diff| <= 1e-4).

Needs torch (the training environment); skipped in the runtime environment, where it can be run
as a script with the training venv instead:

    PYTHONPATH=. /work/main/.venv-train/bin/python tests/test_export_body_corr.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "sdk" / "models" / "body_corr.onnx"
RUN = ROOT / "runs" / "body_corr"


def _checkpoint_for(step: int):
    """A local training checkpoint (best.pt or a kept best_stepN.pt) at ``step``, if any."""
    import torch
    for p in [RUN / "best.pt", *sorted(RUN.glob("best_step*.pt"))]:
        if p.exists() and int(torch.load(p, weights_only=False, map_location="cpu")["step"]) == step:
            return p
    return None


def _exporter():
    pytest.importorskip("torch", reason="torch not installed (runtime venv): run this file as a script "
                                        "with the training venv")
    pytest.importorskip("onnx")
    from export import export_body_corr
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
    import onnx
    meta = {p.key: p.value for p in onnx.load(str(SHIPPED)).metadata_props}
    ck = _checkpoint_for(int(meta.get("train_step", -1)))
    if ck is None:
        pytest.skip(f"no training checkpoint at step {meta.get('train_step')} under {RUN} (not in git)")
    net, _, _ = ex.load_net(str(ck))
    assert ex.parity(net, SHIPPED, ex.sample_inputs(2, 128)) <= ex.PARITY_TOL


if __name__ == "__main__":
    import tempfile

    from export import export_body_corr as ex
    net, _, _ = ex.load_net(None)
    with tempfile.TemporaryDirectory() as d:
        out = ex.export(net, Path(d) / "m.onnx")
        res = {"fresh_128": ex.parity(net, out, ex.sample_inputs(3, 128)),
               "fresh_96": ex.parity(net, out, ex.sample_inputs(1, 96, seed=1))}
    import onnx
    step = int({p.key: p.value for p in onnx.load(str(SHIPPED)).metadata_props}.get("train_step", -1))
    ck = _checkpoint_for(step)
    if ck is not None:
        net, _, _ = ex.load_net(str(ck))
        res["shipped_vs_checkpoint"] = ex.parity(net, SHIPPED, ex.sample_inputs(2, 128))
    print(json.dumps(res))
    sys.exit(0 if max(res.values()) <= ex.PARITY_TOL else 1)
