"""body_to_proxy with the shipped ONNX: a regression guard on small bundled held-out bodies."""
from __future__ import annotations

import os

import numpy as np
import pytest

from sdk.body import load_default_body
from sdk.correspond.body_to_proxy import (DEFAULT_MODEL_PATH, BodyCorrModel, BodyCorrOptions,
                                          BodyCorrespondence, body_to_proxy)
from sdk.errors import InvalidMeshError, ModelFileError, NotHumanoidError, RendererUnavailableError
from sdk.render import Renderer

FIXTURE = os.path.join(os.path.dirname(__file__), "data", "body_corr_val.npz")
# measured with the shipped model (sdk/models/MODELS.md), plus a margin; a regression trips these
MEE_AFTER_MAX = {"plain": 0.05, "proportions": 0.06, "robot_prim": 0.12}
SWAP_AFTER_MAX = {"plain": 0.02, "proportions": 0.03, "robot_prim": 0.10}


@pytest.fixture(scope="module")
def renderer():
    try:
        r = Renderer()
    except RendererUnavailableError as e:
        pytest.skip(str(e))
    yield r
    r.release()


@pytest.fixture(scope="module")
def body():
    return load_default_body()


@pytest.fixture(scope="module")
def model():
    return BodyCorrModel()  # the shipped model must exist: a missing file is a failure


@pytest.fixture(scope="module")
def cases():
    z = np.load(FIXTURE)
    return [(str(f), z[f"b{i}_vertices"].astype(np.float64), z[f"b{i}_faces"].astype(np.int64),
             z[f"b{i}_gt"].astype(np.float64), z[f"b{i}_part"]) for i, f in enumerate(z["families"])]


def test_shipped_model_regression(cases, body, model, renderer, tmp_path):
    h = body.height
    for fam, v, f, gt, part in cases:
        res = body_to_proxy(v, f, body, model=model, renderer=renderer)
        assert res.face_id.shape == (len(v),) and res.bary.shape == (len(v), 3)
        assert np.allclose(res.bary.sum(1), 1.0) and (res.bary >= -1e-9).all()
        assert np.allclose(body.surface_points(res.face_id, res.bary), res.canonical)
        e = np.linalg.norm(res.canonical - gt, axis=1) / h
        assert res.valid.mean() > 0.3, fam
        assert e[res.valid].mean() <= MEE_AFTER_MAX[fam], (fam, e[res.valid].mean())
        off = np.abs(gt[:, 0]) > 0.04 * h
        m = res.valid & off
        swap = (np.sign(res.canonical[m, 0]) != np.sign(gt[m, 0])).mean()
        assert swap <= SWAP_AFTER_MAX[fam], (fam, swap)
        # the filter keeps the better matches
        assert e[res.valid].mean() <= e.mean() + 1e-9
    # save / load round trip
    p = res.save(str(tmp_path / "bc.npz"))
    back = BodyCorrespondence.load(p)
    assert np.array_equal(back.face_id, res.face_id) and back.timings == res.timings


def test_bad_inputs_are_typed(body, model, renderer, tmp_path):
    v = np.random.default_rng(0).normal(size=(100, 3))
    f = np.array([[0, 1, 2]])
    with pytest.raises(InvalidMeshError):
        body_to_proxy(v, f + 500, body, model=model, renderer=renderer)
    flat = v * np.array([1.0, 0.01, 1.0])  # lying down / wrong up axis
    with pytest.raises(NotHumanoidError, match="upright"):
        body_to_proxy(flat, f, body, model=model, renderer=renderer)
    with pytest.raises(ModelFileError, match="not found"):
        BodyCorrModel(str(tmp_path / "missing.onnx"))
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match="not a loadable"):
        BodyCorrModel(str(bad))


def test_default_model_path_is_shipped():
    assert DEFAULT_MODEL_PATH.endswith(os.path.join("sdk", "models", "body_corr.onnx"))
    assert os.path.getsize(DEFAULT_MODEL_PATH) < 16 * 2**20
