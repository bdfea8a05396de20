"""Proxy+D (theta_b, beta_b, d, s, transl) fitted to a character mesh, as named stages of one
:class:`CharacterFit`:

  L = l_corres L_corres + l_b2s L_b2s + l_s2b L_s2b + l_shape |beta|^2 + l_d |d|^2 + l_s |s-1|^2
      + l_lap |L d|^2 + joint-limit pose prior.

  align (robust similarity from the correspondences -> per-part Procrustes pose)
  -> fit_correspondences ((theta, beta, s, transl) on the correspondences)
  -> fit_surfaces (+ bidirectional point-to-surface distances, ICP-style rounds)
  -> fit_displacement (+ displacement d, rest frame, with |d|^2 and Laplacian priors).

Each stage takes and returns parameters and builds the objective it needs (no stage edits
another's terms). Correspondences are inputs, from any source: character vertices
``char_index`` (M,) paired with proxy surface points (face_id (M,), bary (M,3)), confidence
weights (M,). Units: metres, y-up. OPENBLAS_NUM_THREADS=1 recommended.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp

from ...errors import OptionsError
from ...geometry import SurfaceIndex
from ...results import hash_arrays
from .common import (check_corr, check_mesh, initial_alignment, jac_body, prior_curvature,
                     sigma_schedule, whitened_rounds)
from .geom import surface_pairs, uniform_laplacian, unit_face_normals
from .limits import joint_limits
from .optim import Objective, Priors, diag_scales, run_lbfgs, whitening
from .results import ProxyDFit
from .terms import CorrespondenceTerm, PairedPlaneTerm, bary_matrix, pairing_directions, selection_matrix


@dataclass
class CharacterFitOptions:
    """Weights (data terms are weighted means of squared metres) and schedule of fit_to_character."""
    w_corres: float = 1.0
    w_corres_disp: float | None = None     # correspondence weight once d is free (None = w_corres)
    w_b2s: float = 1.0
    w_s2b: float = 1.0
    w_shape: float = 1e-9
    w_shape_box: float = 1e-5
    shape_radius: float = 3.0
    w_scale: float = 1e-6
    w_disp: float = 1e-2
    w_lap: float = 3.0
    w_pose_limits: float = 1e-3
    w_pose_l2: float = 1e-9
    corres_sigma: float | None = 0.05      # Geman-McClure scale (m); None = least squares
    icp_mu: float = 0.1                    # point-to-point share of the linearised ICP pairs
    icp_tol: float = 1e-3                  # stop the rounds when a round gains less (relative)
    n_b2s: int = 6000                      # character points used by L_b2s (subsampled)
    n_s2b: int = 4000                      # proxy vertices used by L_s2b before d is added
    trim: float = 3.0                      # drop pairs beyond trim x median distance ...
    trim_min: float = 0.1                  # ... but never below this (m): a 2 cm floor left
                                           # misplaced limbs unpulled (network corr. CD 3.4e-4 -> 5.4e-5)
    outer_pose: int = 4                    # ICP rounds for (theta, beta, s)
    outer_disp: int = 2                    # ICP rounds with d
    corres_rounds: int = 6                 # whitened L-BFGS restarts on the correspondences
    maxeval_corres: int = 40               # evaluations per restart
    maxeval_pose: int = 40
    maxeval_disp: int = 60                 # (2 x 60 gives the same Chamfer as 2 x 100)
    fit_displacement: bool = True
    seed: int = 0                          # subsampling of the b2s / s2b points

    _WEIGHTS = ("w_corres", "w_b2s", "w_s2b", "w_shape", "w_shape_box", "w_scale", "w_disp", "w_lap",
                "w_pose_limits", "w_pose_l2", "icp_mu", "icp_tol", "trim", "trim_min")
    _COUNTS = ("n_b2s", "n_s2b", "outer_pose", "outer_disp", "corres_rounds", "maxeval_corres",
               "maxeval_pose", "maxeval_disp", "seed")

    @classmethod
    def from_dict(cls, d: dict) -> "CharacterFitOptions":
        """Options from a mapping; an unknown (e.g. misspelt) name raises OptionsError."""
        known = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(d) - known)
        if bad:
            raise OptionsError(f"CharacterFitOptions: unknown option(s) {bad}; known: {sorted(known)}")
        return cls(**d).validate()

    def validate(self) -> "CharacterFitOptions":
        def num(k, v, lo=0.0):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < lo:
                raise OptionsError(f"CharacterFitOptions.{k}: must be a finite number >= {lo}, got {v!r}")
        for k in self._WEIGHTS:
            num(k, getattr(self, k))
        for k in ("w_corres_disp", "corres_sigma"):
            if getattr(self, k) is not None:
                num(k, getattr(self, k))
        num("shape_radius", self.shape_radius, 1e-6)
        for k in self._COUNTS:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise OptionsError(f"CharacterFitOptions.{k}: must be an integer >= 0, got {v!r}")
        if not isinstance(self.fit_displacement, bool):
            raise OptionsError(f"CharacterFitOptions.fit_displacement: must be true or false, got {self.fit_displacement!r}")
        return self

    def priors(self, with_displacement: bool = False) -> Priors:
        """The parameter priors (the d priors only once d is free)."""
        return Priors(shape=self.w_shape, shape_box=self.w_shape_box, shape_radius=self.shape_radius,
                      scale=self.w_scale, pose_limits=self.w_pose_limits, pose_l2=self.w_pose_l2,
                      disp=self.w_disp if with_displacement else 0.0,
                      disp_lap=self.w_lap if with_displacement else 0.0)

    def prior_diag(self) -> dict:
        """Curvature of the quadratic priors on the global parameters (for the whitening)."""
        return dict(betas=2 * self.w_shape, scale=2 * self.w_scale)


def _trim_weights(d, base_w, trim, trim_min):
    thr = max(trim * float(np.median(d)), trim_min)
    return np.where(d <= thr, base_w, 0.0), thr


GLOBALS = ("pose", "betas", "transl", "scale")


@dataclass
class CharacterFit:
    """One proxy+D fit problem: the character, its correspondences and the fixed samples of its
    surface; :meth:`run` chains the stages (see the module docstring)."""
    body: object
    cv: np.ndarray
    cf: np.ndarray
    corr: CorrespondenceTerm
    opt: CharacterFitOptions
    limits: tuple
    char_index: SurfaceIndex
    char_normals: np.ndarray
    b2s_points: np.ndarray
    s2b_subset: np.ndarray
    reports: list
    L: sp.csr_matrix | None = None
    LtL: sp.csr_matrix | None = None
    last_objective: Objective | None = None
    similarity_scale: float = 1.0

    @classmethod
    def build(cls, body, cv, cf, char_index, face_id, bary, w, opt: CharacterFitOptions) -> "CharacterFit":
        rng = np.random.default_rng(opt.seed)
        S = bary_matrix(body.faces, face_id, bary, body.V)
        corr = CorrespondenceTerm(S=S, targets=cv[char_index], weight=w, sigma=opt.corres_sigma)
        b2s = cv if len(cv) <= opt.n_b2s else cv[np.sort(rng.choice(len(cv), opt.n_b2s, replace=False))]
        V = body.V
        s2b = np.arange(V) if V <= opt.n_s2b else np.sort(rng.choice(V, opt.n_s2b, replace=False))
        return cls(body=body, cv=cv, cf=cf, corr=corr, opt=opt, limits=joint_limits(body.joint_names),
                   char_index=SurfaceIndex.build(cv, cf), char_normals=unit_face_normals(cv, cf),
                   b2s_points=b2s, s2b_subset=s2b, reports=[])

    @property
    def w_data(self) -> float:
        return self.opt.w_corres + self.opt.w_b2s + self.opt.w_s2b

    def objective(self, terms: dict, with_displacement: bool = False) -> Objective:
        return Objective(body=self.body, terms=terms, priors=self.opt.priors(with_displacement),
                         limits=self.limits, L=self.L, LtL=self.LtL)

    def whiten(self, params, priors, groups=GLOBALS, w_data=None):
        return whitening(self.body, params, groups, self.w_data if w_data is None else w_data,
                         prior_curvature(self.opt.prior_diag(), params, priors), jac_body=jac_body(self.body))

    # -- stages
    def align(self) -> dict:
        """Robust similarity + per-part Procrustes (no optimisation)."""
        return initial_alignment(self.body, self.corr.S, self.corr.targets, self.corr.weight, *self.limits)

    def fit_correspondences(self, params) -> dict:
        """Correspondences only; re-whitening between short L-BFGS runs acts like Gauss-Newton
        steps and reaches the exact optimum in ~70 evaluations (vs >1000 without)."""
        o = self.opt
        obj = self.objective({"corres": (o.w_corres, self.corr)})
        return whitened_rounds(self.body, obj, params, GLOBALS, o.w_corres, o.prior_diag(), o.corres_rounds,
                               o.maxeval_corres, "corres", self.reports, self.corr,
                               sigma_schedule(o.corres_sigma))

    def pair_terms(self, params, s2b_idx):
        """This round's linearised point-to-surface pairs (b2s: character samples to the posed
        proxy; s2b: proxy vertices ``s2b_idx`` to the character), trimmed, and their stats."""
        body, o = self.body, self.opt
        verts = body.forward(params["pose"], params["betas"], params["transl"], params["displacement"],
                             params["scale"]).vertices
        # the proxy moved since the last round: a fresh index (~25 ms) is cheaper than tracking it
        fidx, fb, q, d2 = surface_pairs(SurfaceIndex.build(verts, body.faces), self.b2s_points)
        wb, thr_b = _trim_weights(np.sqrt(d2), np.ones(len(q)), o.trim, o.trim_min)
        nb = pairing_directions(q, self.b2s_points, unit_face_normals(verts, body.faces[fidx]))
        b2s = PairedPlaneTerm(S=bary_matrix(body.faces, fidx, fb, body.V), targets=self.b2s_points,
                              normals=nb, weight=wb, mu=o.icp_mu)
        p = verts[s2b_idx]
        cfid, _, cq, d2s = surface_pairs(self.char_index, p)
        ws, thr_s = _trim_weights(np.sqrt(d2s), np.ones(len(s2b_idx)), o.trim, o.trim_min)
        s2b = PairedPlaneTerm(S=selection_matrix(s2b_idx, body.V), targets=cq,
                              normals=pairing_directions(p, cq, self.char_normals[cfid]), weight=ws, mu=o.icp_mu)
        return b2s, s2b, dict(b2s_trim_m=thr_b, s2b_trim_m=thr_s,
                              b2s_kept=float((wb > 0).mean()), s2b_kept=float((ws > 0).mean()),
                              b2s_rms_m=float(np.sqrt(np.mean(d2[wb > 0]))),
                              s2b_rms_m=float(np.sqrt(np.mean(d2s[ws > 0]))))

    def surface_terms(self, params, s2b_idx, w_corres):
        b2s, s2b, info = self.pair_terms(params, s2b_idx)
        return {"corres": (w_corres, self.corr), "b2s": (self.opt.w_b2s, b2s), "s2b": (self.opt.w_s2b, s2b)}, info

    def icp(self, params, rounds, active, s2b_idx, maxeval, label, scales=None, w_corres=None,
            with_displacement=False):
        """ICP-style rounds: re-pair, whiten the global parameters, L-BFGS; stop when a round
        gains less than icp_tol (relative). Returns (params, last pairing stats)."""
        o = self.opt
        info = {}
        for r in range(rounds):
            terms, info = self.surface_terms(params, s2b_idx, o.w_corres if w_corres is None else w_corres)
            obj = self.last_objective = self.objective(terms, with_displacement)
            A = self.whiten(params, obj.priors)
            f_before = obj(params, want_grad=False)[0]
            params, rep = run_lbfgs(obj, params, active, scales, whiten=A, maxeval=maxeval, name=f"{label}{r}")
            self.reports.append(rep)
            if f_before - rep.f_end < o.icp_tol * max(f_before, 1e-12):
                break
        return params, info

    def fit_surfaces(self, params):
        """+ bidirectional point-to-surface distances on (theta, beta, s, transl)."""
        return self.icp(params, self.opt.outer_pose, GLOBALS, self.s2b_subset, self.opt.maxeval_pose, "pose_icp")

    def fit_displacement(self, params):
        """+ displacement d (rest frame, every proxy vertex) with |d|^2 and Laplacian priors."""
        o, V = self.opt, self.body.V
        self.L = uniform_laplacian(self.body.faces, V)
        self.LtL = (self.L.T @ self.L).tocsr()
        params = dict(params, displacement=np.zeros((V, 3)))
        sc = dict(displacement=diag_scales(V, self.w_data, 2 * o.w_disp / V))
        return self.icp(params, o.outer_disp, GLOBALS + ("displacement",), np.arange(V), o.maxeval_disp,
                        "disp_icp", sc, w_corres=o.w_corres if o.w_corres_disp is None else o.w_corres_disp,
                        with_displacement=True)

    def run(self):
        """align -> fit_correspondences -> fit_surfaces -> fit_displacement. Returns (params, info)."""
        start = self.align()
        self.similarity_scale = float(start["scale"][0])
        params = self.fit_correspondences(start)
        params, info = self.fit_surfaces(params)
        if self.opt.fit_displacement:
            params, info = self.fit_displacement(params)
        else:
            params = dict(params, displacement=np.zeros((self.body.V, 3)))
        return params, info

    def stats(self, params, info, seconds: float, similarity_scale: float) -> dict:
        """The result's record: loss parts of the last stage's objective, NLopt stop reasons and
        evaluations per stage, the last pairing and the median correspondence residual."""
        final = self.last_objective(params, want_grad=False)
        verts = self.body.forward(params["pose"], params["betas"], params["transl"], params["displacement"],
                                  params["scale"]).vertices
        return dict(stop_reason=self.reports[-1].stop_reason, stages=[r.as_dict() for r in self.reports],
                    n_evals=int(sum(r.n_evals for r in self.reports)), seconds=round(seconds, 3),
                    loss=float(final[0]), parts={k: float(v) for k, v in final[2].items()}, pairing=info,
                    init=dict(similarity_scale=similarity_scale),
                    corres_residual_median_m=float(np.median(self.corr.residuals(verts))))


def fit_to_character(body, char_vertices, char_faces, char_index, face_id, bary, weight=None,
                     options: CharacterFitOptions | None = None) -> ProxyDFit:
    """Fit proxy+D (theta_b, beta_b, d, s, transl) to a character.

    body: BodyModel; char_vertices (N,3) m, char_faces (F,3); correspondences: char_index (M,)
    character vertex ids paired with proxy surface points (face_id (M,), bary (M,3)), weight (M,)
    confidences (None = 1). Returns ProxyDFit; ``stats`` holds per-stage NLopt stop reasons.
    """
    opt = (options or CharacterFitOptions()).validate()
    t_start = time.perf_counter()
    cv, cf = check_mesh(char_vertices, char_faces, "character")
    char_index = np.asarray(char_index, dtype=np.int64).reshape(-1)
    if len(char_index) and (char_index.min() < 0 or char_index.max() >= len(cv)):
        raise OptionsError(f"correspondences: char_index out of range [0, {len(cv)})")
    face_id, bary, w = check_corr(body, face_id, bary, weight, len(char_index), "correspondences")
    fit = CharacterFit.build(body, cv, cf, char_index, face_id, bary, w, opt)
    params, info = fit.run()
    return ProxyDFit(theta_b=params["pose"], beta_b=params["betas"], d=params["displacement"], s=params["scale"],
                     transl=params["transl"],
                     stats=fit.stats(params, info, time.perf_counter() - t_start, fit.similarity_scale),
                     input_hash=hash_arrays(cv, cf, char_index, face_id, bary, w),
                     options_hash=hash_arrays(asdict(opt)))
