"""What both registration problems share: input checks, the whitened L-BFGS rounds, the prior
curvature for the whitening, the correspondence-driven starting point, and the plausibility
check of a fitted body against the proxy's population. Units: metres, y-up."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import OptionsError
from ...mesh import check_arrays
from .init import init_pose_by_parts, robust_similarity, root_alignment
from .optim import whitening, run_lbfgs

#: the proxy's betas are N(0, I) over its population (sdk/models/MODELS.md): a component beyond
#: 3 sd, or a norm beyond the chi distribution's 99.5 % quantile, is no body of that population
POPULATION_BETA_ABS = 3.0
POPULATION_QUANTILE = 0.995
#: joint-limit violation (rad) a plausible fit may keep (the limits are soft priors)
POSE_LIMIT_TOLERANCE = 0.05


def population_norm(n_betas: int) -> float:
    """Largest plausible ||beta|| (Mahalanobis distance to the population mean) for B betas:
    the chi distribution's quantile, sqrt(chi2.ppf(q, B)) = sqrt(2 P^-1(B/2, q)) through the
    inverse regularised gamma function (scipy.stats, which would say the same, costs 0.6 s to
    import)."""
    from scipy.special import gammaincinv

    return float(np.sqrt(2.0 * gammaincinv(0.5 * n_betas, POPULATION_QUANTILE)))


@dataclass(frozen=True)
class Plausibility:
    """Whether fitted body parameters lie within the proxy's population: every |beta| <=
    ``beta_abs_bound``, ||beta|| <= ``beta_norm_bound``, joint-limit excess <= the tolerance."""
    ok: bool
    max_abs_beta: float
    beta_norm: float
    beta_abs_bound: float
    beta_norm_bound: float
    pose_limit_excess_rad: float
    worst_joint: str

    def as_dict(self) -> dict:
        return dict(ok=self.ok, max_abs_beta=round(self.max_abs_beta, 3),
                    beta_norm=round(self.beta_norm, 3), beta_abs_bound=self.beta_abs_bound,
                    beta_norm_bound=round(self.beta_norm_bound, 3),
                    pose_limit_excess_rad=round(self.pose_limit_excess_rad, 3),
                    worst_joint=self.worst_joint)


def plausibility(body, params: dict, lo: np.ndarray, hi: np.ndarray, slack: float = 0.05) -> Plausibility:
    """Check ``params`` (pose (J,3) rad, betas (B,)) against the population bounds (``slack``
    lets a fit rest on a soft bound's edge)."""
    b = np.asarray(params["betas"], np.float64)
    pose = np.asarray(params["pose"], np.float64)
    excess = np.maximum(pose - hi, 0.0) + np.maximum(lo - pose, 0.0)
    per_joint = excess.max(1)
    j = int(np.argmax(per_joint))
    nb, ab = population_norm(len(b)), POPULATION_BETA_ABS
    ok = bool(np.abs(b).max() <= ab + slack and np.linalg.norm(b) <= nb + slack
              and per_joint[j] <= POSE_LIMIT_TOLERANCE)
    return Plausibility(ok=ok, max_abs_beta=float(np.abs(b).max()), beta_norm=float(np.linalg.norm(b)),
                        beta_abs_bound=ab, beta_norm_bound=nb, pose_limit_excess_rad=float(per_joint[j]),
                        worst_joint=body.joint_names[j])


def check_mesh(v, f, what):
    """(N,3) float64 vertices and (F,3) int64 faces, or InvalidMeshError naming ``what``."""
    return check_arrays(v, f, what)


def check_corr(body, face_id, bary, weight, n, what):
    """Validated proxy surface points (face_id (n,), bary (n,3)) and weights (n,)."""
    face_id = np.asarray(face_id, dtype=np.int64).reshape(-1)
    bary = np.asarray(bary, dtype=np.float64)
    if face_id.shape != (n,) or bary.shape != (n, 3):
        raise OptionsError(f"{what}: need face_id ({n},) and bary ({n},3), got {face_id.shape} "
                           f"and {bary.shape}")
    if n and (face_id.min() < 0 or face_id.max() >= len(body.faces)):
        raise OptionsError(f"{what}: face ids out of range [0, {len(body.faces)})")
    if not np.all(np.isfinite(bary)):
        raise OptionsError(f"{what}: barycentrics contain NaN or inf")
    w = np.ones(n) if weight is None else np.asarray(weight, dtype=np.float64).reshape(-1)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise OptionsError(f"{what}: weights must be ({n},) finite and >= 0")
    if (w > 0).sum() < 10:
        raise OptionsError(f"{what}: at least 10 correspondences with positive weight are needed, "
                           f"got {(w > 0).sum()}")
    return face_id, bary, w


def points_parts(body, S):
    """Joint id (M,) whose part each surface point lies on (argmax of interpolated weights)."""
    return np.asarray(np.argmax(S @ body.weights, axis=1)).ravel()


def jac_body(body, n: int = 1500):
    """A fixed, seeded vertex sample of ``body`` for the whitening Hessian (see optim.whitening)."""
    idx = np.random.default_rng(12345).choice(body.V, min(n, body.V), replace=False)
    return body.vertex_subset(np.sort(idx))


def sigma_schedule(sigma):
    """Robust-scale annealing for the correspondence rounds: 0.3 m, 0.1 m, then ``sigma``."""
    if sigma is None:
        return None
    return [x for x in (0.3, 0.1) if x > sigma] + [sigma]


def prior_curvature(prior_diag: dict, params: dict, priors) -> dict:
    """``prior_diag`` plus the diagonal curvature of the active hinge priors on the betas (the
    shape box beyond its radius, the Mahalanobis ball beyond its norm) for the whitening."""
    b = np.asarray(params["betas"], np.float64)
    extra = np.zeros_like(b)
    if priors.shape_box:
        extra += 2.0 * priors.shape_box * (np.abs(b) > priors.shape_radius)
    nb = float(np.linalg.norm(b))
    if priors.shape_ball and nb > priors.shape_norm:
        extra += 2.0 * priors.shape_ball * b * b / (nb * nb)
    return dict(prior_diag, betas=prior_diag.get("betas", 0.0) + extra)


def whitened_rounds(body, obj, params, active, w_data, prior_diag, rounds, maxeval, label,
                    reports, corr=None, sigmas=None, axis_weight=None):
    """Short L-BFGS runs, each in coordinates whitened at its start point (see
    optim.whitening); stops when NLopt converges or a round gains < 1e-6 (relative) — after
    the robust scale schedule ``sigmas`` (applied to ``corr``, annealed from nearly least
    squares to the final robust scale so a poor start is not trapped) has run out."""
    for r in range(rounds):
        if sigmas:
            corr.sigma = sigmas[min(r, len(sigmas) - 1)]
        A = whitening(body, params, active, w_data, prior_curvature(prior_diag, params, obj.priors),
                      jac_body=jac_body(body), axis_weight=axis_weight)
        params, rep = run_lbfgs(obj, params, active, whiten=A, maxeval=maxeval, name=f"{label}{r}")
        reports.append(rep)
        annealing = bool(sigmas) and r < len(sigmas) - 1
        if not annealing and (rep.stop_reason in ("SUCCESS", "FTOL_REACHED", "XTOL_REACHED") or
                              rep.f_start - rep.f_end <= 1e-6 * max(rep.f_start, 1e-30)):
            break
    return params


def initial_alignment(body, S, Y, w, lo, hi, with_scale: bool = True) -> dict:
    """A fit's starting point (no optimisation): a robust similarity gives the root rotation,
    uniform scale and translation, then per-part Procrustes the joint rotations.
    S (M,V) sparse barycentric map to the proxy, Y (M,3) m targets, w (M,) weights; lo/hi the
    joint limits; ``with_scale=False`` keeps the uniform scale at 1. Returns body parameters
    (pose, betas=0, transl, scale (3,), displacement=None)."""
    betas = np.zeros(body.B)
    X = S @ body.v_template
    R0, c0, t0 = robust_similarity(X, Y, w, with_scale=with_scale)
    part = points_parts(body, S)
    root = root_alignment(X, Y, w, part, c0)
    if root is not None:
        R0, t0 = root
    J0 = body.J_template[0]
    transl = t0 - c0 * (J0 - R0 @ J0)
    scale = np.full(3, c0)
    pose = init_pose_by_parts(body, betas, X, part, (Y - transl) / scale, w, R0, lo, hi)
    return dict(pose=pose, betas=betas, transl=transl, scale=scale, displacement=None)
