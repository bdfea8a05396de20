"""garment_to_proxy with the shipped model (sdk/models/garment_corr.onnx) on bundled held-out garments.

The fixtures (tests/data/garment_corr_fixtures.npz, made by tools/train_torch/make_corr_fixtures.py)
come from seeds no dataset split uses; 'tank' and 'skirt_flared' are categories never trained on.
"""
import os

import numpy as np
import pytest

from sdk.body import load_default_body
from sdk.correspond.features import input_features, normalize_positions
from sdk.correspond.garment_to_proxy import (DEFAULT_MODEL_PATH, GarmentCorrespondence, GarmentCorrOptions,
                                             garment_to_proxy, load_model)
from sdk.correspond.operators import OperatorOptions, compute_operators
from sdk.errors import InvalidMeshError, ModelFileError

FIX = os.path.join(os.path.dirname(__file__), "data", "garment_corr_fixtures.npz")
# per-garment MEE (height-normalised) the shipped model must stay under on the fixtures
# (measured with the shipped model: tshirt 0.013, tank 0.015, skirt_flared 0.027)
MEE_MAX = 0.05
MEE_MEAN_MAX = 0.03


def fixtures():
    z = np.load(FIX)
    return [dict(vertices=z[f"g{i}_vertices"].astype(np.float64), faces=z[f"g{i}_faces"].astype(np.int64),
                 canonical=z[f"g{i}_canonical"].astype(np.float64), category=str(z[f"g{i}_category"]))
            for i in range(int(z["n"]))]


@pytest.fixture(scope="module")
def body():
    return load_default_body()


@pytest.fixture(scope="module")
def results(body):
    opt = GarmentCorrOptions(threads=1)
    return [(g, garment_to_proxy(g["vertices"], g["faces"], body, opt)) for g in fixtures()]


def test_model_file_and_metadata():
    m = load_model(DEFAULT_MODEL_PATH, threads=1)
    assert DEFAULT_MODEL_PATH.stat().st_size < 20_000_000
    assert m.k_eig == 64 and m.n_neighbors == 8
    assert len(m.config["part_names"]) == 24


def test_onnx_output_deterministic():
    g = fixtures()[0]
    m = load_model(DEFAULT_MODEL_PATH, threads=1)
    xn, _, _ = normalize_positions(g["vertices"])
    ops = compute_operators(xn, g["faces"], OperatorOptions(k_eig=m.k_eig, n_neighbors=m.n_neighbors))
    a = m.run(input_features(xn, ops.normals), ops)
    b = m.run(input_features(xn, ops.normals), ops)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert np.all(np.isfinite(a[0])) and a[0].shape == (len(xn), 3) and a[1].shape == (len(xn), 24)


def test_shipped_model_accuracy(results, body):
    mees = []
    for g, c in results:
        mee = np.linalg.norm(c.surface_point - g["canonical"], axis=1).mean() / body.height
        mees.append(mee)
        assert mee < MEE_MAX, (g["category"], mee)
        assert c.facing == "as_given", (g["category"], c.facing_scores)
    assert np.mean(mees) < MEE_MEAN_MAX, mees


def test_outputs_are_consistent(results, body):
    for g, c in results:
        n = len(g["vertices"])
        assert c.face_id.shape == (n,) and c.bary.shape == (n, 3) and c.uv.shape == (n, 2)
        assert np.allclose(c.bary.sum(1), 1.0) and c.bary.min() >= -1e-9
        # the surface point is the barycentric combination of the canonical proxy face
        sp = np.einsum("nk,nkc->nc", c.bary, body.canonical[body.faces[c.face_id]])
        assert np.allclose(sp, c.surface_point, atol=1e-6)
        assert np.all((c.confidence >= 0) & (c.confidence <= 1))


def test_correspondence_save_load(tmp_path, results):
    _, c = results[0]
    p = c.save(str(tmp_path / "corr.npz"))
    d = GarmentCorrespondence.load(p)
    assert np.array_equal(d.face_id, c.face_id) and np.array_equal(d.bary, c.bary)
    assert d.facing == c.facing and d.facing_scores == c.facing_scores


@pytest.mark.parametrize("i", [0, 1, 2])
def test_turned_garment_is_detected(body, i):
    g = fixtures()[i]
    v = g["vertices"]
    cen = 0.5 * (v.min(0) + v.max(0))
    turned = (v - cen) * np.array([-1.0, 1.0, -1.0]) + cen
    c = garment_to_proxy(turned, g["faces"], body, GarmentCorrOptions(threads=1))
    assert c.facing == "turned_180", c.facing_scores
    assert c.facing_scores["method"] == "facing head"
    mee = np.linalg.norm(c.surface_point - g["canonical"], axis=1).mean() / body.height
    assert mee < MEE_MAX
    # without detection the turned garment maps its back onto the body's front
    c0 = garment_to_proxy(turned, g["faces"], body, GarmentCorrOptions(threads=1, detect_facing=False))
    assert np.linalg.norm(c0.surface_point - g["canonical"], axis=1).mean() / body.height > 2 * mee


def test_bad_inputs(body, tmp_path):
    with pytest.raises(InvalidMeshError):
        garment_to_proxy(np.zeros((0, 3)), np.zeros((0, 3), int), body)
    g = fixtures()[0]
    with pytest.raises(ModelFileError):
        garment_to_proxy(g["vertices"], g["faces"], body, GarmentCorrOptions(model_path=str(tmp_path / "no.onnx")))
