"""Proxy body: shipped file format, forward, symmetry, analytic gradients, loaders."""
from __future__ import annotations

import os
import pickle
import sys
import types

import numpy as np
import pytest
import scipy.sparse as sp

import sdk.body as sb
from sdk.body.model import rodrigues, rodrigues_vjp
from sdk.body.schema import BODY_SCHEMA, check_body_arrays
from sdk.errors import ModelFileError, OptionsError, UnsafeModelFileError


@pytest.fixture(scope="module")
def body():
    return sb.load_default_body()


# ---- shipped file -------------------------------------------------------------------------

def test_shipped_file_matches_bake_schema():
    with np.load(sb.DEFAULT_BODY_PATH, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    assert set(arrays) == set(BODY_SCHEMA), set(arrays) ^ set(BODY_SCHEMA)
    sizes = check_body_arrays(arrays, "shipped")
    assert sizes["V"] == 13348 and sizes["F"] == 26692 and sizes["J"] == 24
    assert sizes["B"] >= 16 and sizes["K"] == 23
    assert sb.DEFAULT_BODY_PATH.stat().st_size < 6e6


def test_schema_check_catches_bad_file():
    with np.load(sb.DEFAULT_BODY_PATH, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    bad = dict(arrays, weights=arrays["weights"].astype(np.float64))
    with pytest.raises(ValueError, match="weights"):
        check_body_arrays(bad)
    bad = dict(arrays, J_shapedirs=arrays["J_shapedirs"][:, :, :-1])
    with pytest.raises(ValueError, match="B="):
        check_body_arrays(bad)
    bad = {k: v for k, v in arrays.items() if k != "mirror"}
    with pytest.raises(ValueError, match="mirror"):
        check_body_arrays(bad)


def test_default_body_conventions(body):
    assert body.V == 13348 and body.J == 24 and body.B >= 16
    np.testing.assert_allclose(body.J_template[0], 0.0, atol=1e-9)      # pelvis at origin
    assert 1.6 < body.height < 1.8
    assert abs(body.floor_y - body.v_template[:, 1].min()) < 1e-6   # float32 storage
    names = body.joint_names
    # +x is the character's left; the face points to +z
    assert body.J_template[names.index("left_shoulder"), 0] > 0.1
    assert body.J_template[names.index("right_hip"), 0] < -0.05
    kp = body.keypoints(body.v_template)
    nose, lear = kp[body.keypoint_names.index("nose")], kp[body.keypoint_names.index("left_ear")]
    assert nose[2] > lear[2] + 0.05 and lear[0] > 0.03
    np.testing.assert_allclose(np.asarray(body.keypoint_regressor.sum(1)).ravel(), 1.0, atol=1e-5)
    np.testing.assert_allclose(body.weights.sum(1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(body.vertex_part24, np.argmax(body.weights, 1))
    np.testing.assert_array_equal(body.canonical, body.v_template)
    assert body.uv.shape[1] == 2 and body.faces_uv.max() < len(body.uv) and body.uv.min() >= 0


def test_default_body_is_closed(body):
    e = np.sort(body.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert np.all(counts == 2)


def test_waist_loop_circumference(body):
    loop = body.v_template[body.waist_loop]
    circ = np.linalg.norm(loop - np.roll(loop, 1, axis=0), axis=1).sum()
    assert 0.6 < circ < 1.1          # mean adult waist, metres
    assert np.ptp(loop[:, 1]) < 0.08  # roughly horizontal


def test_phenotype_sliders_reproduce_bake(body):
    ex = body.extras
    labels = [str(x) for x in ex["pheno_labels"]]
    vals = {lab: ex["pheno_check_params"][:, i] for i, lab in enumerate(labels)}
    np.testing.assert_allclose(body.betas_from_phenotype(**vals), ex["pheno_check_betas"], atol=1e-8)
    tall = body.forward(betas=body.betas_from_phenotype(height=1.0, age=0.8)).vertices
    short = body.forward(betas=body.betas_from_phenotype(height=0.0, age=0.8)).vertices
    assert np.ptp(tall[:, 1]) > np.ptp(short[:, 1]) + 0.1
    with pytest.raises(OptionsError, match="unknown phenotype"):
        body.betas_from_phenotype(shoe_size=0.3)


# ---- forward ------------------------------------------------------------------------------

def test_zero_pose_reproduces_template(body):
    out = body.forward()
    np.testing.assert_allclose(out.vertices, body.v_template, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.joints, body.J_template, rtol=0, atol=1e-12)
    beta = np.linspace(-1.5, 1.5, body.B)
    out = body.forward(np.zeros((24, 3)), beta, np.zeros(3))
    np.testing.assert_allclose(out.vertices, body.v_template + body.shapedirs @ beta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.joints, body.J_template + body.J_shapedirs @ beta, rtol=0, atol=1e-12)


def test_forward_scale_transl_displacement(body):
    rng = np.random.default_rng(1)
    pose = rng.normal(scale=0.3, size=(24, 3))
    d = rng.normal(scale=0.01, size=(body.V, 3))
    base = body.forward(pose)
    s, t = np.array([1.1, 0.9, 1.3]), np.array([0.2, -0.1, 0.5])
    out = body.forward(pose, None, t, None, s)
    np.testing.assert_allclose(out.vertices, base.vertices * s + t, atol=1e-12)
    np.testing.assert_allclose(out.joints, base.joints * s + t, atol=1e-12)
    # transforms map rest points of a rigid part onto the output
    j = body.joint_names.index("head")
    only_head = body.weights[:, j] > 1 - 1e-7
    rest_h = np.c_[body.v_template[only_head], np.ones(only_head.sum())]
    np.testing.assert_allclose((out.transforms[j] @ rest_h.T).T[:, :3], out.vertices[only_head], atol=1e-12)
    # displacement is applied in the rest frame and then skinned
    dd = body.forward(pose, displacement=d).vertices - base.vertices
    assert 0.5 * np.abs(d).mean() < np.abs(dd).mean() < 2 * np.abs(d).mean()
    # a posed elbow actually moves the hand and nothing on the other side
    p = np.zeros((24, 3))
    p[body.joint_names.index("left_elbow")] = [0, 0, 1.0]
    moved = np.linalg.norm(body.forward(p).vertices - body.v_template, axis=1) > 1e-9
    assert moved[body.vertex_part24 == body.joint_names.index("left_hand")].all()
    assert not moved[body.vertex_part24 == body.joint_names.index("right_hand")].any()


def test_forward_rejects_bad_input(body):
    with pytest.raises(OptionsError, match="pose"):
        body.forward(np.zeros((23, 3)))
    with pytest.raises(OptionsError, match="NaN"):
        body.forward(betas=np.full(body.B, np.nan))
    with pytest.raises(OptionsError, match="displacement"):
        body.forward(displacement=np.zeros((10, 3)))


# ---- symmetry -----------------------------------------------------------------------------

def _lr_swap(names):
    def other(n):
        return n.replace("left", "#").replace("right", "left").replace("#", "right")
    return np.array([names.index(other(n)) for n in names])


def test_mirror_symmetry(body):
    mir = body.mirror
    np.testing.assert_array_equal(mir[mir], np.arange(body.V))
    flip = np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(body.v_template[mir] * flip, body.v_template, atol=2e-4)
    swap = _lr_swap(body.joint_names)
    np.testing.assert_array_equal(body.vertex_part24[mir], swap[body.vertex_part24])
    np.testing.assert_allclose(body.weights[mir][:, swap], body.weights, atol=1e-6)
    np.testing.assert_allclose(body.J_template[swap] * flip, body.J_template, atol=2e-4)
    # shapes are symmetric too, so a mirrored posed body is the body in the mirrored pose
    rng = np.random.default_rng(2)
    pose = rng.normal(scale=0.4, size=(24, 3))
    beta = rng.normal(size=body.B)
    a = body.forward(pose, beta).vertices
    mpose = pose[swap] * np.array([1.0, -1.0, -1.0])     # reflect x: axial vectors flip y, z
    b = body.forward(mpose, beta).vertices
    np.testing.assert_allclose(b[mir] * flip, a, rtol=0, atol=5e-4)
    assert np.abs(a).max() > 0.5
    assert len(np.unique(body.face_region)) >= 5
    regs = body.region_names
    L, R = regs.index("hand.L"), regs.index("hand.R")
    assert (body.face_region == L).sum() == (body.face_region == R).sum() > 1000


# ---- gradients ----------------------------------------------------------------------------

def _fd_check(model, params, n_disp=24, seed=0, eps=1e-6):
    rng = np.random.default_rng(seed)
    gV = rng.normal(size=(model.V, 3))
    gJ = rng.normal(size=(model.J, 3))

    def loss(p):
        o = model.forward(p["pose"], p["betas"], p["transl"], p["displacement"], p["scale"])
        return np.sum(o.vertices * gV) + np.sum(o.joints * gJ)

    grads = model.vjp(params, gV, gJ)
    worst = {}
    for key in ("pose", "betas", "transl", "scale", "displacement"):
        x = params[key]
        idx = list(np.ndindex(x.shape))
        if key == "displacement":
            idx = [idx[i] for i in rng.choice(len(idx), n_disp, replace=False)]
        fd = np.empty(len(idx))
        for n, ii in enumerate(idx):
            pp = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in params.items()}
            pp[key][ii] += eps
            lp = loss(pp)
            pp[key][ii] -= 2 * eps
            lm = loss(pp)
            fd[n] = (lp - lm) / (2 * eps)
        an = np.array([grads[key][ii] for ii in idx])
        worst[key] = np.linalg.norm(an - fd) / max(np.linalg.norm(fd), 1e-12)
    return worst


def test_vjp_matches_finite_differences(body):
    rng = np.random.default_rng(3)
    pose = rng.normal(scale=0.5, size=(24, 3))
    pose[3] = 0.0                     # exactly zero and tiny rotations use the series branch
    pose[6] = [1e-5, -2e-5, 3e-6]
    params = dict(pose=pose, betas=rng.normal(size=body.B), transl=rng.normal(size=3),
                  displacement=rng.normal(scale=0.01, size=(body.V, 3)),
                  scale=np.array([1.1, 0.95, 1.2]))
    rel = _fd_check(body, params)
    assert all(v < 1e-4 for v in rel.values()), rel


def test_vjp_reuses_forward_cache(body):
    rng = np.random.default_rng(4)
    p = sb.BodyParams(pose=rng.normal(scale=0.3, size=(24, 3)), betas=rng.normal(size=body.B),
                      transl=np.zeros(3))
    out = body.forward(p.pose, p.betas, p.transl, keep_cache=True)
    g = rng.normal(size=(body.V, 3))
    a, b = body.vjp(p, g, out=out), body.vjp(p, g)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=1e-12)
    with pytest.raises(OptionsError, match="d_vertices"):
        body.vjp(p, g[:10])


def test_rodrigues_and_its_gradient():
    rng = np.random.default_rng(5)
    r = np.concatenate([rng.normal(size=(6, 3)), 1e-4 * rng.normal(size=(3, 3)), np.zeros((1, 3)),
                        [[np.pi - 1e-3, 0, 0]]])
    R = rodrigues(r)
    np.testing.assert_allclose(R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    G = rng.normal(size=R.shape)
    g = rodrigues_vjp(r, G)
    eps = 1e-7
    for i in range(3):
        dr = np.zeros_like(r)
        dr[:, i] = eps
        fd = np.einsum("jab,jab->j", G, rodrigues(r + dr) - rodrigues(r - dr)) / (2 * eps)
        np.testing.assert_allclose(g[:, i], fd, rtol=1e-5, atol=1e-7)


# ---- SMPL loaders -------------------------------------------------------------------------

def _tiny_smpl(seed=0, J=4, V=30, B=3, with_posedirs=True):
    rng = np.random.default_rng(seed)
    v = rng.normal(scale=0.3, size=(V, 3))
    W = rng.random((V, J)) ** 4
    W /= W.sum(1, keepdims=True)
    Jreg = rng.random((J, V)) * (rng.random((J, V)) < 0.3)
    Jreg /= Jreg.sum(1, keepdims=True)
    d = dict(v_template=v, shapedirs=rng.normal(scale=0.02, size=(V, 3, B)), J_regressor=Jreg,
             weights=W, kintree_table=np.array([[4294967295, 0, 1, 1], np.arange(J)])[:, :J],
             f=rng.integers(0, V, size=(20, 3)).astype(np.uint32))
    if with_posedirs:
        d["posedirs"] = rng.normal(scale=0.01, size=(V, 3, 9 * (J - 1)))
    return d


def test_smpl_npz_loads_and_maps_keys(tmp_path):
    d = _tiny_smpl()
    path = tmp_path / "tiny_smpl.npz"
    np.savez(path, **d)
    m = sb.load_body(path)
    assert (m.V, m.J, m.B) == (30, 4, 3)
    np.testing.assert_array_equal(m.parents, [-1, 0, 1, 1])
    np.testing.assert_allclose(m.J_template, d["J_regressor"] @ d["v_template"], atol=1e-12)
    beta = np.array([0.5, -1.0, 2.0])
    out = m.forward(betas=beta)
    vs = d["v_template"] + d["shapedirs"] @ beta
    np.testing.assert_allclose(out.vertices, vs, atol=1e-12)
    np.testing.assert_allclose(out.joints, d["J_regressor"] @ vs, atol=1e-12)
    # posedirs are applied: posing with and without them differs by the corrective
    pose = np.random.default_rng(0).normal(scale=0.4, size=(4, 3))
    no_pd = sb.BodyModel(
        v_template=m.v_template, shapedirs=m.shapedirs, J_template=m.J_template,
        J_shapedirs=m.J_shapedirs, weights=m.weights, parents=m.parents, faces=m.faces)
    assert np.abs(m.forward(pose).vertices - no_pd.forward(pose).vertices).max() > 1e-4
    params = dict(pose=pose, betas=beta, transl=np.array([0.1, 0.2, 0.3]),
                  displacement=np.zeros((30, 3)), scale=np.array([1.0, 1.2, 0.8]))
    rel = _fd_check(m, params, n_disp=12)
    assert all(v < 1e-4 for v in rel.values()), rel


def _dump_smpl_pkl(d, path):
    """Write ``d`` like an SMPL release pickle: chumpy ``Ch`` objects (state dict with the array in
    'x') and a scipy CSC J_regressor. chumpy is not installed, so a stand-in module is registered
    only while pickling."""
    class Ch:
        def __init__(self, x):
            self.x = x

        def __getstate__(self):
            return {"x": self.x, "_dirty_vars": set()}

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    pkg, mod = types.ModuleType("chumpy"), types.ModuleType("chumpy.ch")
    mod.Ch, pkg.ch = Ch, mod
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch")}
    sys.modules.update({"chumpy": pkg, "chumpy.ch": mod})
    try:
        obj = dict(d)
        for k in ("v_template", "shapedirs", "weights", "posedirs"):
            obj[k] = Ch(d[k])
        obj["J_regressor"] = sp.csc_matrix(d["J_regressor"])
        obj["bs_style"] = "lbs"
        path.write_bytes(pickle.dumps(obj, protocol=2))
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def test_smpl_pkl_loads_through_restricted_unpickler(tmp_path):
    d = _tiny_smpl(seed=1)
    _dump_smpl_pkl(d, tmp_path / "tiny.pkl")
    np.savez(tmp_path / "tiny.npz", **d)
    a, b = sb.load_body(tmp_path / "tiny.pkl"), sb.load_body(tmp_path / "tiny.npz")
    for k in ("v_template", "shapedirs", "weights", "posedirs", "faces", "parents"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    for k in ("J_template", "J_shapedirs"):      # sparse vs dense regressor: rounding only
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-15)
    pose = np.full((4, 3), 0.2)
    np.testing.assert_allclose(a.forward(pose).vertices, b.forward(pose).vertices, atol=1e-12)


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_malicious_pickle_is_refused_without_running_code(tmp_path):
    marker = tmp_path / "pwned"
    d = _tiny_smpl()
    d["v_template"] = _Evil(marker)
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps(d, protocol=2))
    with pytest.raises(UnsafeModelFileError, match="system"):
        sb.load_body(path)
    assert not marker.exists()
    # other gadgets: builtins.eval and a pickled function reference
    for payload in (pickle.dumps({"x": (eval, ("1+1",))}),
                    b"cbuiltins\neval\n(V__import__('os').system('touch " + str(marker).encode()
                    + b"')\ntR."):
        path.write_bytes(payload)
        with pytest.raises(UnsafeModelFileError):
            sb.load_body(path)
    assert not marker.exists()


def test_loader_errors_are_typed(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        sb.load_body(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelFileError, match="junk.npz"):
        sb.load_body(tmp_path / "junk.npz")
    np.savez(tmp_path / "partial.npz", v_template=np.zeros((3, 3)))
    with pytest.raises(ModelFileError, match="missing"):
        sb.load_body(tmp_path / "partial.npz")
    np.savez(tmp_path / "obj.npz", v_template=np.array([{"a": 1}], dtype=object))
    with pytest.raises(UnsafeModelFileError):
        sb.load_body(tmp_path / "obj.npz")
    (tmp_path / "m.obj").write_text("v 0 0 0\n")
    with pytest.raises(ModelFileError, match="unsupported"):
        sb.load_body(tmp_path / "m.obj")
