"""The inside-garment fit keeps a plausible body (issue 11): shape within the proxy's population
however loose the garment, bare body parts at the rest pose, fits stable under correspondence
noise, implausible ends flagged; options validated."""
from __future__ import annotations

import numpy as np
import pytest

import sdk.body as sb
from sdk.errors import OptionsError
from sdk.geometry import SurfaceIndex
from sdk.solve.register import CharacterFitOptions, GarmentFitOptions, ProxyFit, fit_inside_garment
from sdk.solve.register.common import population_norm
from tools.synth.cases import make_garment
from sdk.solve.register.terms import bary_matrix

# the priors before this issue: a 1e-5 shape box, no Mahalanobis ball, soft limits, no rest hold
WEAK = dict(w_shape=1e-8, w_shape_box=1e-5, w_shape_ball=0.0, w_pose_limits=1e-3, w_neutral=0.0, w_stay=0.0)


@pytest.fixture(scope="module")
def body():
    return sb.load_default_body()


def _perturbed(body, fid, bary, seed, sigma):
    """The correspondences moved by isotropic noise of ``sigma`` m on the canonical surface."""
    c = bary_matrix(body.faces, fid, bary, body.V) @ body.canonical
    c = c + np.random.default_rng(seed).normal(scale=sigma, size=c.shape)
    _, _, f2, b2 = SurfaceIndex.build(body.canonical, body.faces).query(c)
    return f2, b2


def test_loose_dress_fit_stays_in_population(body):
    """A dress 4-15 cm loose: the weak priors inflate the proxy to ||beta|| 12.9 (bound 6.3); the
    defaults keep it a body of the population; with weak priors and no retry the result says so."""
    g = make_garment(body, 7, "dress", ease=(0.04, 0.15))
    weak = fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary,
                              options=GarmentFitOptions(outer=2, retry_prior_factor=0.0, **WEAK))
    assert np.linalg.norm(weak.beta_c) > population_norm(body.B) + 2
    assert weak.stats["plausible"] is False and not weak.stats["plausibility"]["retried"]
    assert "not a plausible body" in weak.warnings()[0]
    fit = fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary, options=GarmentFitOptions(outer=2))
    assert fit.stats["plausible"] and fit.warnings() == []
    assert np.abs(fit.beta_c).max() <= 3.05 and np.linalg.norm(fit.beta_c) <= population_norm(body.B)
    assert fit.stats["proxy_outside"] <= 5


def test_retry_rescues_an_implausible_fit(body):
    g = make_garment(body, 7, "dress", ease=(0.04, 0.15))
    fit = fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary, options=GarmentFitOptions(
        outer=1, retry_prior_factor=10.0, **WEAK))
    assert fit.stats["plausibility"]["retried"] and fit.stats["plausible"]


@pytest.fixture(scope="module")
def shirt(body):
    g = make_garment(body, 3, "shirt")
    return g, fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary)


def test_bare_parts_stay_at_rest(body, shirt):
    """Under a t-shirt the legs, head and forearms are bare: their joints stay at the rest pose
    (weak priors let the optimiser bend them up to ~1 rad on the demo t-shirt)."""
    _, fit = shirt
    bare = set(fit.stats["bare_joints"])
    assert {"left_knee", "right_hip", "head", "left_elbow", "right_wrist"} <= bare
    assert not bare & {"pelvis", "spine1", "spine2", "spine3", "left_shoulder", "right_shoulder"}
    idx = [body.joint_names.index(n) for n in bare]
    assert np.abs(fit.theta_c[idx]).max() < 0.01


@pytest.mark.parametrize("kind", ["shirt", "trousers"])
def test_fit_is_stable_under_correspondence_noise(body, shirt, kind):
    """Correspondences perturbed by 1e-3 body heights move the fitted proxy by < 1 cm (before:
    up to 4 cm on trousers, 2.8 cm on the demo t-shirt: the push-inside rounds amplified it;
    the trousers 1.08 cm until the upright prior held their root: 0.90 cm)."""
    if kind == "shirt":
        g, ref = shirt
    else:
        g = make_garment(body, 3, kind)
        ref = fit_inside_garment(body, g.vertices, g.faces, g.face_id, g.bary)
    fid, bary = _perturbed(body, g.face_id, g.bary, 1, 1e-3 * body.height)
    fit = fit_inside_garment(body, g.vertices, g.faces, fid, bary)
    move = np.linalg.norm(fit.vertices(body) - ref.vertices(body), axis=1)
    assert move.max() < 0.01, move.max()


def test_fit_keeps_a_tight_cuff_outside(body):
    """The sleeve ends of a synthetic shirt pulled 2.5 cm in around the arms: the proxy-vertex
    penetration term skips cloth next to open edges, so the arms run through the cuffs (3.1 % of
    the garment's faces more than 2 mm inside the proxy); the cloth-point term pushes them back
    (0.33 %)."""
    from sdk import metrics as M
    from sdk.geometry import InsideTester
    from sdk.mesh import vertex_normals
    from sdk.solve.register.geom import boundary_vertices
    from scipy.spatial import cKDTree

    g = make_garment(body, 21, "shirt")
    V, F = g.vertices, g.faces
    ring = np.nonzero(boundary_vertices(F, len(V)))[0]
    cuffs = ring[np.abs(V[ring, 0]) > np.percentile(np.abs(V[:, 0]), 90)]
    w = np.clip(1 - cKDTree(V[cuffs]).query(V)[0] / 0.04, 0, 1)
    V = V - 0.025 * w[:, None] * vertex_normals(V, F)

    def clipped(**o):
        P = fit_inside_garment(body, V, F, g.face_id, g.bary, options=GarmentFitOptions(outer=3, **o)).vertices(body)
        return M.clipped_faces(V, F, InsideTester.build(P, body.faces), SurfaceIndex.build(P, body.faces), 0.002).mean()

    assert clipped() > 0.02                       # the default: the term is off
    assert clipped(w_cloth_inside=100.0) < 0.01


def test_population_norm_is_the_chi_quantile():
    from scipy.stats import chi2

    for b in (10, 20, 32):
        assert population_norm(b) == pytest.approx(np.sqrt(chi2.ppf(0.995, b)), rel=1e-12)


def test_fit_options_are_validated():
    with pytest.raises(OptionsError, match="disp_solver"):
        CharacterFitOptions.from_dict({"disp_solver": "linaer"})          # bench-only / misspelt
    with pytest.raises(OptionsError, match="w_b2s"):
        CharacterFitOptions(w_b2s=-1.0).validate()
    with pytest.raises(OptionsError, match="outer_pose"):
        CharacterFitOptions(outer_pose=1.5).validate()
    assert CharacterFitOptions.from_dict({"w_disp": 0.1}).w_disp == 0.1
    with pytest.raises(OptionsError, match="w_pene"):
        GarmentFitOptions(w_pene=float("nan")).validate()
    with pytest.raises(OptionsError, match="w_cloth_inside"):
        GarmentFitOptions(w_cloth_inside=-1.0).validate()
    with pytest.raises(OptionsError, match="neutral_coverage"):
        GarmentFitOptions(neutral_coverage=2.0).validate()
    GarmentFitOptions.box_mesh().validate()


def test_plausibility_warning_round_trips(tmp_path):
    f = ProxyFit(theta_c=np.zeros((24, 3)), beta_c=np.full(20, 4.0), transl=np.zeros(3),
                 stats={"plausibility": dict(ok=False, max_abs_beta=4.0, beta_norm=17.9, beta_abs_bound=3.0,
                                             beta_norm_bound=6.3, pose_limit_excess_rad=0.0, worst_joint="pelvis",
                                             retried=True)})
    f.save(tmp_path / "f.npz")
    w = ProxyFit.load(tmp_path / "f.npz").warnings()
    assert len(w) == 1 and "after a retry" in w[0]
