"""Run the torch-side tests (ONNX export parity, network shapes) in the training venv.

The runtime venv has no torch by design, so the export tests skip there; when `.venv-train`
exists (``setup.sh --train``, which CI runs) this test runs them in it and requires them to pass.
"""
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TRAIN_PY = ROOT / ".venv-train" / "bin" / "python"
TORCH_TESTS = sorted(str(p) for p in (ROOT / "tests").glob("test_export_*.py"))


@pytest.mark.skipif(not TRAIN_PY.exists(), reason="no .venv-train (run `bash setup.sh --train`)")
@pytest.mark.skipif(os.environ.get("LUIVITON_IN_TRAIN_VENV") == "1", reason="already in the training venv")
def test_export_parity_in_training_venv():
    assert TORCH_TESTS, "no torch-side test files found"
    env = dict(os.environ, PYTHONPATH=str(ROOT), LUIVITON_IN_TRAIN_VENV="1", OMP_NUM_THREADS="1")
    r = subprocess.run([str(TRAIN_PY), "-m", "pytest", "-q", "-p", "no:cacheprovider", *TORCH_TESTS],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    tail = (r.stdout + r.stderr)[-3000:]
    assert r.returncode == 0, tail
    assert " passed" in r.stdout and "failed" not in r.stdout, tail
