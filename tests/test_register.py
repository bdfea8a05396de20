"""Registration: loss-term gradients, recovery of known parameters, robustness, garments, I/O."""
from __future__ import annotations

import numpy as np
import pytest

import sdk.body as sb
from sdk.body.model import rodrigues
from sdk.errors import InvalidMeshError, ModelFileError, OptionsError, RegistrationError
from sdk.solve.register import (CharacterFitOptions, GarmentFitOptions, ProxyDFit, ProxyFit,
                                fit_inside_garment, fit_to_character)
from sdk.geometry import SurfaceIndex, closest_point_on_triangles
from sdk.solve.register.geom import surface_pairs, uniform_laplacian
from sdk.solve.register.limits import joint_limits, limit_penalty
from sdk.solve.register.optim import NLOPT_RESULTS, Objective, Priors, run_lbfgs
from tools.synth.cases import (corrupt_correspondences, make_box_garment,
                               make_character, make_garment, vertex_surface_points)
from sdk.solve.register.terms import (CorrespondenceTerm, LaplacianPreservationTerm,
                                      OutsidePenaltyTerm, PairedPlaneTerm, PointsBehindTerm, bary_matrix,
                                      displacement_laplacian, selection_matrix)

STOP_REASONS = set(NLOPT_RESULTS.values()) | {"ROUNDOFF_LIMITED", "FORCED_STOP_NONFINITE"}


@pytest.fixture(scope="module")
def body():
    return sb.load_default_body()


def _geodesic(a, b):
    Ra, Rb = rodrigues(a), rodrigues(b)
    return np.arccos(np.clip((np.einsum("jab,jab->j", Ra, Rb) - 1) / 2, -1, 1))


def _fd_rel(f, x, g, idx, eps=1e-7):
    fd = np.empty(len(idx))
    for n, i in enumerate(idx):
        xp, xm = x.copy(), x.copy()
        xp.flat[i] += eps
        xm.flat[i] -= eps
        fd[n] = (f(xp) - f(xm)) / (2 * eps)
    an = g.reshape(-1)[idx]
    return np.linalg.norm(an - fd) / max(np.linalg.norm(fd), 1e-300)


# ---- gradients of every term --------------------------------------------------------------

def test_every_loss_term_gradient(body):
    rng = np.random.default_rng(0)
    verts = body.forward(rng.normal(scale=0.2, size=(24, 3)), rng.normal(size=body.B)).vertices
    V = body.V
    M = 400
    vid = rng.choice(V, M, replace=False)
    fid, bary = vertex_surface_points(body, vid)
    bary = rng.dirichlet(np.ones(3), M)                      # interior points
    S = bary_matrix(body.faces, fid, bary, V)
    tgt = S @ verts + rng.normal(scale=0.03, size=(M, 3))
    w = rng.random(M)
    nrm = rng.normal(size=(M, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    L = uniform_laplacian(body.faces, V)
    terms = {
        "corres_ls": CorrespondenceTerm(S=S, targets=tgt, weight=w, sigma=None),
        "corres_gm": CorrespondenceTerm(S=S, targets=tgt, weight=w, sigma=0.02),
        "b2s_plane": PairedPlaneTerm(S=S, targets=tgt, normals=nrm, weight=w, mu=0.1),
        "s2b_plane": PairedPlaneTerm(S=selection_matrix(vid, V), targets=tgt, normals=nrm,
                                     weight=w, mu=0.1),
        # half the pairs violate the margin, so the hinge is active
        "outside": OutsidePenaltyTerm(idx=vid, anchor=verts[vid] - 0.01 * nrm * rng.choice(
            [-1, 1], M)[:, None], normal=nrm, margin=0.003),
        # cloth points half of which the proxy surface points have swallowed
        "behind": PointsBehindTerm(S=S, anchor=S @ verts + 0.01 * nrm * rng.choice([-1, 1], M)[:, None],
                                   normal=nrm, margin=0.003),
        "lap_preserve": LaplacianPreservationTerm(L=L, rest_norm=np.linalg.norm(
            L @ body.v_template, axis=1) * 1.1),
    }
    check = rng.choice(V * 3, 60, replace=False)
    check = np.union1d(check, np.ravel(vid[:20, None] * 3 + np.arange(3)))
    for name, term in terms.items():
        val, g = term(verts)
        assert np.isfinite(val) and val > 0, name
        rel = _fd_rel(lambda x: term(x.reshape(V, 3))[0], verts.copy(), g, check, eps=1e-6)
        assert rel < 1e-4, (name, rel)
    d = rng.normal(scale=0.01, size=(V, 3))
    LtL = (L.T @ L).tocsr()
    val, g = displacement_laplacian(L, LtL, d)
    assert _fd_rel(lambda x: displacement_laplacian(L, LtL, x.reshape(V, 3))[0], d, g, check) < 1e-4
    lo, hi = joint_limits(body.joint_names)
    pose = rng.normal(scale=1.5, size=(24, 3))
    val, g = limit_penalty(pose, lo, hi)
    assert val > 0
    assert _fd_rel(lambda x: limit_penalty(x.reshape(24, 3), lo, hi)[0], pose, g, np.arange(72)) < 1e-4


def test_objective_gradient_through_body(body):
    """The assembled objective (data terms via the body's vjp + every prior) vs finite
    differences w.r.t. each parameter group."""
    rng = np.random.default_rng(1)
    case = make_character(body, 7)
    S = bary_matrix(body.faces, case.face_id, case.bary, body.V)
    tgt = case.vertices[case.corr_index]
    L = uniform_laplacian(body.faces, body.V)
    obj = Objective(body=body, terms={"c": (1.0, CorrespondenceTerm(S=S, targets=tgt,
                                                                    weight=np.ones(len(tgt)),
                                                                    sigma=0.05))},
                    priors=Priors(shape=1e-3, shape_box=1e-2, shape_radius=0.5, scale=1e-2,
                                  pose_limits=1e-2, pose_l2=1e-3, disp=1e-1, disp_lap=1.0),
                    limits=joint_limits(body.joint_names), L=L, LtL=(L.T @ L).tocsr())
    p = dict(pose=rng.normal(scale=0.8, size=(24, 3)), betas=rng.normal(size=body.B),
             transl=rng.normal(size=3), scale=rng.uniform(0.8, 1.2, 3),
             displacement=rng.normal(scale=0.01, size=(body.V, 3)))
    _, grads, parts = obj(p)
    assert parts["pose_limits"] > 0 and parts["shape_box"] > 0
    for g in ("pose", "betas", "transl", "scale", "displacement"):
        x = p[g]
        idx = np.arange(x.size) if x.size < 100 else rng.choice(x.size, 40, replace=False)

        def f(xx, g=g):
            return obj(dict(p, **{g: xx.reshape(x.shape)}), want_grad=False)[0]
        assert _fd_rel(f, x.copy(), grads[g], idx, eps=1e-6) < 1e-4, g


# ---- geometry -----------------------------------------------------------------------------

def test_projection_matches_brute_force(body):
    """The closest points the fits pair with (SurfaceIndex rebuilt on the posed proxy, as for a
    moving proxy) are the exact brute-force ones."""
    rng = np.random.default_rng(2)
    verts = body.forward(rng.normal(scale=0.2, size=(body.J, 3))).vertices
    pts = verts[rng.integers(0, body.V, 50)] + rng.normal(scale=0.03, size=(50, 3))
    f, b, q, d2 = surface_pairs(SurfaceIndex.build(verts, body.faces), pts)
    T = verts[body.faces]
    brute = np.array([np.min(np.sum((closest_point_on_triangles(
        np.repeat(p[None], len(T), 0), T[:, 0], T[:, 1], T[:, 2])[0] - p) ** 2, axis=1))
        for p in pts])
    np.testing.assert_allclose(d2, brute, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nk,nkc->nc", b, T[f]), q, atol=1e-12)
    assert np.all(b >= -1e-12) and np.allclose(b.sum(1), 1)


# ---- character fit ------------------------------------------------------------------------

def test_recovers_known_pose_shape_scale(body):
    case = make_character(body, 11)
    fit = fit_to_character(body, case.vertices, case.faces, case.corr_index, case.face_id,
                           case.bary, options=CharacterFitOptions(fit_displacement=False))
    gt = case.params
    assert _geodesic(fit.theta_b, gt["pose"]).max() < 2e-3
    db = fit.beta_b - gt["betas"]
    # the leading components are pinned; the last ones move the surface < 1 mm per unit, so
    # they are judged by their effect on the rest shape
    assert np.abs(db[:8]).max() < 2e-2 and np.abs(db).max() < 0.2
    assert np.linalg.norm(body.shapedirs @ db, axis=1).max() < 1e-3
    assert np.abs(fit.s - gt["scale"]).max() < 1e-3
    np.testing.assert_allclose(fit.transl, gt["transl"], atol=1e-3)
    err = np.linalg.norm(fit.vertices(body) - case.vertices, axis=1)
    assert err.max() < 1e-3
    assert fit.stop_reason in STOP_REASONS
    assert all(st["stop_reason"] in STOP_REASONS for st in fit.stats["stages"])
    assert fit.stats["seconds"] < 60


def test_displacement_fits_stylised_character_and_resists_swaps(body):
    """A big-headed character with 10 % of the correspondences swapped left/right: the robust
    fit with d still lands on the surface (Chamfer, height-normalised) and keeps the swaps out."""
    case = make_character(body, 12, stylise="big_head")
    fid, bary, bad = corrupt_correspondences(body, case.face_id, case.bary, seed=3, swap_frac=0.1)
    h = np.ptp(case.vertices[:, 1])
    opts = CharacterFitOptions(outer_disp=1, maxeval_disp=80)
    fit = fit_to_character(body, case.vertices, case.faces, case.corr_index, fid, bary,
                           options=opts)
    v = fit.vertices(body)
    for a in (fit.theta_b, fit.beta_b, fit.d, fit.s, fit.transl):
        assert np.all(np.isfinite(a))
    from scipy.spatial import cKDTree
    cd = (cKDTree(v / h).query(case.vertices / h)[0] ** 2).mean() + \
        (cKDTree(case.vertices / h).query(v / h)[0] ** 2).mean()
    assert cd < 2e-5, cd
    # swapped pairs stay unfitted: their proxy points are far from the (wrong) targets
    S = bary_matrix(body.faces, fid, bary, body.V)
    res = np.linalg.norm(S @ v - case.vertices[case.corr_index], axis=1)
    assert np.median(res[bad]) > 10 * np.median(res[~bad])
    assert np.abs(fit.d).max() > 0.005                # d took up the head


def test_character_fit_validates_inputs(body):
    case = make_character(body, 13)
    with pytest.raises(InvalidMeshError, match="NaN"):
        bad = case.vertices.copy()
        bad[3, 1] = np.nan
        fit_to_character(body, bad, case.faces, case.corr_index, case.face_id, case.bary)
    with pytest.raises(OptionsError, match="bary"):
        fit_to_character(body, case.vertices, case.faces, case.corr_index, case.face_id,
                         case.bary[:, :2])
    with pytest.raises(OptionsError, match="at least 10"):
        fit_to_character(body, case.vertices, case.faces, case.corr_index[:5],
                         case.face_id[:5], case.bary[:5])
    with pytest.raises(InvalidMeshError, match="out of range"):
        fit_to_character(body, case.vertices, case.faces + body.V, case.corr_index,
                         case.face_id, case.bary)


def test_lbfgs_driver_never_returns_nan(body):
    """An objective that turns NaN mid-run: the driver stops, says so, and keeps the best
    finite point; with no finite value at all it raises a typed error."""
    class Flaky:
        n_evals = 0

        def __call__(self, p, want_grad=True):
            self.n_evals += 1
            x = p["betas"]                       # Rosenbrock: many evaluations to converge
            val = float(np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))
            g = np.zeros_like(x)
            g[:-1] = -400 * x[:-1] * (x[1:] - x[:-1] ** 2) - 2 * (1 - x[:-1])
            g[1:] += 200 * (x[1:] - x[:-1] ** 2)
            if self.n_evals > 8:
                val = np.nan
            return val, dict(betas=g), {}
    p = dict(pose=np.zeros((24, 3)), betas=np.zeros(3), transl=np.zeros(3), scale=None,
             displacement=None)
    out, rep = run_lbfgs(Flaky(), p, ("betas",), maxeval=50)
    assert rep.stop_reason == "FORCED_STOP_NONFINITE"
    assert np.all(np.isfinite(out["betas"])) and rep.f_end < 2.0   # f(0) = 2

    class AlwaysNan(Flaky):
        n_evals = 10
    with pytest.raises(RegistrationError, match="no finite"):
        run_lbfgs(AlwaysNan(), p, ("betas",), maxeval=50)


# ---- inside a garment ---------------------------------------------------------------------

def test_fit_inside_synthetic_shirt(body):
    g = make_garment(body, 21, "shirt")
    fit = fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary,
                             options=GarmentFitOptions(outer=3))
    st = fit.stats
    assert st["stop_reason"] in STOP_REASONS
    assert st["checked_pairs"] > 1000
    assert st["proxy_outside"] == 0, st["max_outside_m"]
    covered_joints = np.unique(body.vertex_part24[g.source_vertex])
    assert np.median(_geodesic(fit.theta_c, g.params["pose"])[covered_joints]) < 0.1
    # the fitted proxy fills the garment: most garment vertices are within ~3 ease of it
    from scipy.spatial import cKDTree
    d, _ = cKDTree(fit.vertices(body)).query(g.vertices)
    assert np.median(d) < 3 * g.info["ease_mean"]


def test_box_mesh_preset_keeps_a_plausible_body(body):
    """A synthetic box mesh (a shirt flattened onto front/back panels 0.45 m apart, seam
    slivers between them) with exact correspondences: the default fit used to inflate the proxy
    onto the panels (|beta| > 3); the population walls now keep it plausible too, and the box-mesh
    preset keeps a near-mean body inside the panels with the covered joints at the generating
    body's heights."""
    from sdk.solve.cloth.rest import repair_box_mesh_rest
    g = make_box_garment(body, 1, "shirt")
    assert repair_box_mesh_rest(g.vertices, g.faces).rest_triangles is not None
    gt = body.forward(g.params["pose"], g.params["betas"], g.params["transl"])
    used = np.unique(body.vertex_part24[g.source_vertex])
    plain = fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary)
    assert np.abs(plain.beta_c).max() <= 3.0 and plain.stats["plausibility"]["ok"]   # the shape box holds
    fit = fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary,
                             options=GarmentFitOptions.box_mesh())
    st = fit.stats
    assert st["stop_reason"] in STOP_REASONS and st["slice_groups"] > 20
    assert np.abs(fit.beta_c).max() < 1.6
    assert st["checked_pairs"] > 300 and st["proxy_outside"] == 0
    ft = body.forward(fit.theta_c, fit.beta_c, fit.transl)
    assert np.abs(ft.joints[used, 1] - gt.joints[used, 1]).max() < 0.025
    assert np.linalg.norm(ft.joints[used] - gt.joints[used], axis=1).mean() < 0.05


def test_fit_garment_uses_box_preset_on_garmentcode_skirt(body):
    from conftest import external
    from sdk import stages
    from sdk.io import load_garment
    g = load_garment(external("garments", "sample_skirt_pencil_slit.obj"))
    corr = stages.garment_correspondence(g.vertices, g.faces, body, "nearest")
    fit = stages.fit_garment(g.vertices, g.faces, corr, body)
    assert fit.stats["options_preset"] == "box_mesh"
    assert np.abs(fit.beta_c).max() < 1.6                       # default options: 4.3
    assert fit.stats["proxy_outside"] == 0
    v = fit.vertices(body)
    assert abs(v[:, 1].min()) < 0.05                            # stands on the garment's floor


# ---- results ------------------------------------------------------------------------------

def test_results_round_trip(tmp_path, body):
    rng = np.random.default_rng(5)
    a = ProxyDFit(theta_b=rng.normal(size=(24, 3)), beta_b=rng.normal(size=body.B),
                  d=rng.normal(size=(body.V, 3)), s=np.ones(3), transl=np.zeros(3),
                  stats={"stop_reason": "FTOL_REACHED", "stages": [{"n": 1}]}, input_hash="ab")
    a.save(tmp_path / "d.npz")
    b = ProxyDFit.load(tmp_path / "d.npz")
    for k in ("theta_b", "beta_b", "d", "s", "transl"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert b.stats == a.stats and b.input_hash == "ab" and b.stop_reason == "FTOL_REACHED"
    np.testing.assert_array_equal(b.pose, a.theta_b)          # body-parameter aliases
    c = ProxyFit(theta_c=a.theta_b, beta_c=a.beta_b, transl=a.transl, stats={"x": 1})
    c.save(tmp_path / "c.npz")
    assert ProxyFit.load(tmp_path / "c.npz").stats == {"x": 1}
    with pytest.raises(ModelFileError, match="ProxyFit"):
        ProxyDFit.load(tmp_path / "c.npz")


def test_a_fit_through_the_garment_is_redone_with_the_cloth_point_term(body, monkeypatch):
    """fit_garment measures how much of the garment its fit passes through; over
    FIT_RETRY_CLIPPING it fits again with the cloth-point term on and keeps the fit that passes
    through less. With the threshold below any share the retry always runs."""
    from sdk import stages
    from sdk.correspond.types import GarmentCorrespondence

    g = make_garment(body, 21, "shirt")
    corr = GarmentCorrespondence.from_surface_points(body, g.face_id, g.bary, "test")
    quick = stages.GarmentFitStageOptions(default=GarmentFitOptions(outer=1))    # one penetration round
    fit = stages.fit_garment(g.vertices, g.faces, corr, body, quick)
    clip = stages.fit_clipping(g.vertices, g.faces, fit.vertices(body), body.faces)
    assert fit.stats["fit_clipping"] == clip and clip["fit_clipping_faces"] <= stages.FIT_RETRY_CLIPPING
    assert "cloth_inside_retry" not in fit.stats                 # a good fit is not redone
    monkeypatch.setattr(stages, "FIT_RETRY_CLIPPING", -1.0)
    again = stages.fit_garment(g.vertices, g.faces, corr, body, quick)
    r = again.stats["cloth_inside_retry"]
    assert r["first"] == clip["fit_clipping_faces"]
    kept = again.stats["fit_clipping"]["fit_clipping_faces"]
    assert kept == min(r["first"], r["retried"]) and (r["kept"] == "retried") == (r["retried"] < r["first"])
