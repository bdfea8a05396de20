"""The model workflow: registry and checksums, golden outputs, user re-exports in
$LUIVITON_MODELS, and ModelFileError before any stage for a corrupted or mismatching file."""
import json
import os
import shutil

import pytest

import sdk
from sdk import models
from sdk.cli import main
from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT
from sdk.errors import ModelFileError


def _perturbed(src: str, dst: str) -> str:
    """A loadable re-export whose weights differ (low bits flipped in the weight data)."""
    b = bytearray(open(src, "rb").read())
    i = int(len(b) * 0.7)
    for j in range(i, i + 256):
        b[j] ^= 0x01
    open(dst, "wb").write(bytes(b))
    return dst


def test_records_match_the_shipped_files():
    """models.json is refreshed with every shipped model (tools/make_golden.py)."""
    for name, rec in models.manifest().items():
        p = models.shipped_path(name)
        assert models.file_sha256(p) == rec["sha256"], f"{p}: re-run tools/make_golden.py {name}"
        assert os.path.getsize(p) == rec["size_bytes"]
        assert os.path.getsize(os.path.join(models.MODELS_DIR, rec["golden"])) < 400_000


def test_models_lists_what_a_user_needs(capsys, monkeypatch):
    monkeypatch.delenv(models.ENV, raising=False)
    assert main(["models", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    by = {m["name"]: m for m in rep["models"]}
    assert set(by) == {"garment_corr", "body_corr"}
    b = by["body_corr"]
    assert b["source"] == "shipped" and b["opset"] == {"ai.onnx": 17} and len(b["sha256"]) == 64
    assert list(b["inputs"]) == ["input"] and list(b["outputs"]) == ["coord", "side", "part"]
    assert b["size_bytes"] > 1e6 and "step 4500" in b["training_record"] and b["version"]
    assert main(["models"]) == 0
    text = capsys.readouterr().out
    assert "sha256" in text and "opset" in text and "MiB" in text and "{" not in text


def test_verify_shipped_models(capsys, monkeypatch):
    monkeypatch.delenv(models.ENV, raising=False)
    assert main(["models", "verify"]) == 0
    text = capsys.readouterr().out
    assert "verify: all models OK" in text and "tolerance: |ours - reference| <= 0.0001" in text


def test_user_models_verify_against_shipped(tmp_path, monkeypatch, capsys):
    shutil.copy(models.shipped_path("body_corr"), tmp_path / "body_corr.onnx")
    _perturbed(models.shipped_path("garment_corr"), str(tmp_path / "garment_corr.onnx"))
    monkeypatch.setenv(models.ENV, str(tmp_path))
    assert models.model_path("body_corr") == str(tmp_path / "body_corr.onnx")
    rep = models.verify_models(against_shipped=True)
    by = {m["name"]: m for m in rep["models"]}
    assert by["body_corr"]["ok"] and by["body_corr"]["source"] == models.ENV
    assert all(r["max_abs_diff"] == 0.0 for r in by["body_corr"]["against_shipped"].values())
    g = by["garment_corr"]
    assert not g["ok"] and not g["against_shipped"]["canonical"]["ok"]
    assert g["against_shipped"]["canonical"]["max_abs_diff"] > 1e-3
    assert main(["models", "verify", "--against-shipped"]) == 1
    assert "garment_corr: FAILED" in capsys.readouterr().out


def test_mismatching_user_model_fails_before_any_stage(tmp_path, monkeypatch):
    # a body network where the garment network belongs: other inputs and outputs
    shutil.copy(models.shipped_path("body_corr"), tmp_path / "garment_corr.onnx")
    monkeypatch.setenv(models.ENV, str(tmp_path))
    events = []
    with pytest.raises(ModelFileError, match="garment_corr.onnx"):
        sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, sdk.DressOptions(cache_dir=None), progress=events.append)
    assert events == []


def test_corrupted_shipped_model_fails_before_any_stage(tmp_path, monkeypatch):
    """A shipped file whose bytes changed: ModelFileError naming it, from the API and the CLI."""
    fake = tmp_path / "models"
    fake.mkdir()
    for f in ("models.json", "garment_corr.onnx", "body_corr.onnx"):
        shutil.copy(os.path.join(models.MODELS_DIR, f), fake / f)
    _perturbed(str(fake / "body_corr.onnx"), str(fake / "body_corr.onnx"))
    monkeypatch.setattr(models, "MODELS_DIR", str(fake))
    monkeypatch.setattr(models, "MANIFEST", str(fake / "models.json"))
    monkeypatch.delenv(models.ENV, raising=False)
    events = []
    with pytest.raises(ModelFileError, match=r"body_corr.onnx: checksum mismatch"):
        sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, sdk.DressOptions(cache_dir=None), progress=events.append)
    assert events == []
    assert main(["dress", DEMO_GARMENT, DEMO_CHARACTER, "-o", str(tmp_path / "out"), "--cache-dir", ""]) == 2
    assert models.verify_models()["ok"] is False


def test_onnx_header_rejects_non_onnx(tmp_path):
    p = tmp_path / "x.onnx"
    p.write_bytes(b"\xff" * 64)
    with pytest.raises(ModelFileError, match="x.onnx"):
        models.onnx_header(str(p))
