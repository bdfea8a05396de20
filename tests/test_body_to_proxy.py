"""body_to_proxy with the shipped ONNX: a regression guard on small bundled held-out bodies."""
from __future__ import annotations

import os

import numpy as np
import pytest

from sdk.body import load_default_body
from sdk.correspond.body_to_proxy import (DEFAULT_MODEL_PATH, BodyCorrModel, BodyCorrespondence, body_to_proxy)
from sdk.errors import InvalidMeshError, ModelFileError, NotHumanoidError

FIXTURE = os.path.join(os.path.dirname(__file__), "data", "body_corr_val.npz")
# Measured with the shipped model (step-4500 checkpoint: MEE after the filter 0.013 / 0.032 /
# 0.042, kept 0.50 / 0.38 / 0.29, swaps 0 after, 0 / 0 / 0.005 before), plus a margin; a
# regression trips these. Tighten them when a better model ships (sdk/models/MODELS.md).
MEE_AFTER_MAX = {"plain": 0.025, "proportions": 0.045, "robot_prim": 0.055}
SWAP_AFTER_MAX = {"plain": 0.01, "proportions": 0.02, "robot_prim": 0.03}
KEPT_MIN = 0.2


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
        assert res.valid.mean() > KEPT_MIN, (fam, res.valid.mean())
        assert e[res.valid].mean() <= MEE_AFTER_MAX[fam], (fam, e[res.valid].mean())
        off = np.abs(gt[:, 0]) > 0.04 * h
        m = res.valid & off
        swap = (np.sign(res.canonical[m, 0]) != np.sign(gt[m, 0])).mean()
        assert swap <= SWAP_AFTER_MAX[fam], (fam, swap)
        # the filter must not keep worse matches than it drops (within 0.005: the paper's energy
        # favours dense regions, so on a body with even errors it can lose a little; MODELS.md)
        assert e[res.valid].mean() <= e.mean() + 0.005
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


def test_mirror_input_is_the_mirrored_scene(body, renderer):
    """Rendering the x-mirrored character from the mirrored cameras gives mirror_input()."""
    from sdk.correspond.body_to_proxy import mirror_input
    from tools.synth import bodies as synth
    from sdk.render import fit_rig
    from sdk.render.netinput import body_net_input
    sb = synth.make_body(body, 77, "plain", yaw_deg=20.0)
    v2, f2 = sb.vertices * [-1.0, 1.0, 1.0], sb.faces[:, ::-1]
    cams, cams2 = fit_rig(sb.vertices, 4, (10.0,), tight=True), fit_rig(v2, 4, (10.0,), tight=True)
    x = body_net_input(renderer.render(sb.vertices, sb.faces, cams, 64), cams)
    x2 = body_net_input(renderer.render(v2, f2, cams2, 64), cams2)[[0, 3, 2, 1]]  # azimuth a -> -a
    d = np.abs(mirror_input(x) - x2)
    assert d.mean() < 1e-5 and (d > 1e-3).mean() < 1e-3


def test_mirror_tta_is_exactly_equivariant(cases, body, model, renderer):
    from sdk.correspond.body_to_proxy import _MIRROR25, mirror_input, run_network
    from sdk.render import fit_rig
    from sdk.render.netinput import body_net_input
    _, v, f, _, _ = cases[0]
    cams = fit_rig(v, 2, (10.0,), tight=True)
    x = body_net_input(renderer.render(v, f, cams, 64), cams)
    c1, s1, p1 = run_network(model, x)
    c2, s2, p2 = run_network(model, mirror_input(x))
    assert np.abs(c1 - c2[:, :, ::-1]).max() < 1e-4
    assert np.abs(s1 + s2[:, :, ::-1]).max() < 1e-3          # logit(1 - p) = -logit(p)
    assert np.abs(p1 - p2[:, :, ::-1][..., _MIRROR25]).max() < 1e-4
