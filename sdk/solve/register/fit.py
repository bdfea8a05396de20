"""The two registration problems of the paper, solved with NLopt LD_LBFGS.

* :func:`fit_to_character` — proxy+D (theta_b, beta_b, d, s) to a character mesh:
  L = l_corres L_corres + l_b2s L_b2s + l_s2b L_s2b + l_shape |beta|^2 + l_d |d|^2 + l_s |s-1|^2
      + l_lap |L d|^2 + joint-limit pose prior.
  Staged: robust similarity from the correspondences -> per-part Procrustes pose -> (theta, beta,
  s, transl) on correspondences -> + bidirectional point-to-surface distances (ICP-style outer
  loop) -> + displacement d.
* :func:`fit_inside_garment` — proxy (theta_c, beta_c) inside a rest-posed garment:
  L = l_c2s L_c2s + l_shape |beta|^2 + joint-limit prior + l_lap L_lap + l_pene L_pene, where
  L_pene penalises proxy vertices in front of the garment (signed distance to the plane of the
  nearest garment face, outward normal) — robust to open, non-watertight garments. Box-mesh
  garments (flat GarmentCode panels) use GarmentFitOptions.box_mesh(): cross-section centroid
  pairs L_slices instead of full-weight per-vertex pulls, which would inflate the shape.

Correspondences are inputs, from any source: proxy surface points (face id (M,), barycentrics
(M,3)) with confidence weights (M,), paired with character vertices (``char_index``) or with
every garment vertex. Units: metres, y-up (the SDK frame). OPENBLAS_NUM_THREADS=1 recommended.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ...errors import OptionsError
from ...geometry import SurfaceIndex
from ...mesh import check_arrays, vertex_normals
from ...results import hash_arrays
from .geom import (boundary_vertices, coarse_basis, surface_pairs, uniform_laplacian,
                   unit_face_normals)
from ..cloth.rest import SLIVER_FACTOR as _SLIVER_FACTOR
from .init import init_pose_by_parts, robust_similarity, root_alignment
from .limits import joint_limits
from .dstep import displacement_step
from .optim import Objective, Priors, StageReport, diag_scales, run_lbfgs, whitening
from .results import ProxyDFit, ProxyFit
from .terms import (CorrespondenceTerm, LaplacianPreservationTerm, OutsidePenaltyTerm,
                    PairedPlaneTerm, bary_matrix, pairing_directions, selection_matrix)


# ---- options ------------------------------------------------------------------------------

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
    disp_solver: str = "lbfgs"             # "lbfgs": d among NLopt's variables; "linear": dstep.py
    disp_backend: str = "nlopt"            # L-BFGS of the d stage: "nlopt" or "scipy" (comparison)
    disp_ftol: float = 1e-10               # relative f tolerance of the d stage's L-BFGS
    disp_vector_storage: int = 10          # L-BFGS memory of the d stage
    disp_coarse: int = 0                   # > 0: d = U d_c over this many coarse vertices
    disp_sweeps: int = 3                   # d-solve / global L-BFGS alternations per pairing
    disp_tol: float = 1e-3                 # ... until a sweep gains less (relative)
    fit_displacement: bool = True
    seed: int = 0


@dataclass
class GarmentFitOptions:
    """Weights and schedule of fit_inside_garment (:meth:`box_mesh` for box-mesh garments)."""
    w_c2s: float = 1.0
    w_shape: float = 1e-8
    w_shape_box: float = 1e-5
    shape_radius: float = 3.0
    w_pose_limits: float = 1e-3
    w_pose_l2: float = 1e-8
    w_lap: float = 1e-3
    w_pene: float = 300.0
    corres_sigma: float | None = 0.05
    margin: float = 0.003                  # keep the proxy this far behind the garment (m)
    cover_radius: float = 0.03             # proxy vertices this close (canonical) to a match are covered
    pair_radius: float = 0.12              # ignore coverage pairs farther than this (m)
    boundary_clearance: float = 0.02       # ... or whose garment point is this near an open edge
    min_facing: float = 0.2                # ... or whose garment face does not face the proxy's way
    outer: int = 4
    corres_rounds: int = 6
    maxeval_corres: int = 40
    maxeval_pene: int = 40
    c2s_axis_weight: tuple | None = None   # weights of the squared x, y, z c2s residuals (None = 1)
    w_slices: float = 0.0                  # cross-section centroid term (see _slice_groups); 0 = off
    slice_height: float = 0.05             # canonical height of one cross-section slab (m)
    slice_min_points: int = 10             # slabs with fewer matched garment vertices are ignored
    sliver_edge: float | None = None       # faces with an edge > this x median: see sliver_faces
    preset: str = "default"
    seed: int = 0

    @classmethod
    def box_mesh(cls, **overrides) -> "GarmentFitOptions":
        """Preset for box meshes (GarmentCode's pre-simulation layout: flat front and back
        panels ~0.45 m apart, joined by long seam slivers; detected by
        sdk.solve.cloth.rest.repair_box_mesh_rest).

        Pulling every garment vertex onto such panels inflates the proxy (|beta| up to 4 on the
        GarmentCode samples, 13 on synthetic box meshes). Instead: cross-section centroids carry
        the correspondences (they fix each part's height, centre and direction but not its
        girth); the per-vertex term keeps full weight on y only (a panel's vertical layout is
        the body's) and 2 % on x/z (a tie-break for the twists the centroids cannot see); the
        shape stays near the mean (L2 1e-4, soft box at 1.5 sd) and the non-root joints near
        the rest A-pose (the garment's own pose; uncovered legs fold otherwise); the inside
        test pairs seam slivers only with points that project inside them (see
        proxy_outside_garment). Measured in bench/register_boxmesh.py."""
        base = dict(c2s_axis_weight=(0.02, 1.0, 0.02), w_slices=1.0, w_shape=1e-4,
                    w_shape_box=1e-2, shape_radius=1.5, w_pose_l2=1e-3,
                    sliver_edge=_SLIVER_FACTOR, preset="box_mesh")
        base.update(overrides)
        return cls(**base)


# ---- helpers ------------------------------------------------------------------------------

def _check_corr(body, face_id, bary, weight, n, what):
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


def _trim_weights(d, base_w, trim, trim_min):
    thr = max(trim * float(np.median(d)), trim_min)
    return np.where(d <= thr, base_w, 0.0), thr


def _points_parts(body, S):
    """Joint id (M,) whose part each surface point lies on (argmax of interpolated weights)."""
    return np.asarray(np.argmax(S @ body.weights, axis=1)).ravel()


def _slice_groups(body, S, w, height: float, min_points: int):
    """Cross-section groups of garment-to-proxy correspondences: the matched proxy points are
    binned by (body part, slab of ``height`` m along the canonical y axis); each bin holds the
    garment vertices matched around one ring of the body (front, back and sides). Returns
    (G (K,M) sparse confidence-weighted averaging matrix, group weights (K,) = summed
    confidence). Pairing bin centroids, G S verts <-> G garment, fixes where each part sits
    (height, centre, orientation of the limbs) but not the girth: a box mesh's flat panels are
    far wider than the body, and pulling every point onto them inflates the shape."""
    M = S.shape[0]
    canon = S @ body.canonical
    corner = np.asarray(S[np.arange(M)].argmax(axis=1)).ravel()      # dominant vertex per point
    part = np.asarray(body.vertex_part24, dtype=np.int64)[corner]
    slab = np.floor(canon[:, 1] / height).astype(np.int64)
    key = part * 100_000 + (slab - slab.min())
    _, gid = np.unique(key, return_inverse=True)
    K = int(gid.max()) + 1
    cnt = np.bincount(gid, weights=(w > 0).astype(np.float64), minlength=K)
    Wk = np.bincount(gid, weights=w, minlength=K)
    keep = (cnt >= min_points) & (Wk > 0)
    sel = keep[gid] & (w > 0)
    remap = np.cumsum(keep) - 1
    rows = remap[gid[sel]]
    G = sp.csr_matrix((w[sel] / Wk[gid[sel]], (rows, np.nonzero(sel)[0])), shape=(int(keep.sum()), M))
    return G, Wk[keep]


def _jac_body(body, n: int = 1500):
    """A fixed, seeded vertex sample of ``body`` for the whitening Hessian (see optim.whitening)."""
    idx = np.random.default_rng(12345).choice(body.V, min(n, body.V), replace=False)
    return body.vertex_subset(np.sort(idx))


def _schedule(sigma):
    """Robust-scale annealing for the correspondence rounds: 0.3 m, 0.1 m, then ``sigma``."""
    if sigma is None:
        return None
    return [x for x in (0.3, 0.1) if x > sigma] + [sigma]


def _box_curvature(params, priors):
    """Diagonal curvature of the active shape-box prior (betas beyond the radius)."""
    if not priors.shape_box:
        return 0.0
    return 2.0 * priors.shape_box * (np.abs(params["betas"]) > priors.shape_radius)


def _whitened_rounds(body, obj, params, active, w_data, prior_diag, rounds, maxeval, label,
                     reports, corr=None, sigmas=None, axis_weight=None):
    """Short L-BFGS runs, each in coordinates whitened at its start point (see
    optim.whitening); stops when NLopt converges or a round gains < 1e-6 (relative) — after
    the robust scale schedule ``sigmas`` (applied to ``corr``, annealed from nearly least
    squares to the final robust scale so a poor start is not trapped) has run out."""
    for r in range(rounds):
        if sigmas:
            corr.sigma = sigmas[min(r, len(sigmas) - 1)]
        pd = dict(prior_diag, betas=prior_diag.get("betas", 0.0) + _box_curvature(params, obj.priors))
        A = whitening(body, params, active, w_data, pd, jac_body=_jac_body(body),
                      axis_weight=axis_weight)
        params, rep = run_lbfgs(obj, params, active, whiten=A, maxeval=maxeval,
                                name=f"{label}{r}")
        reports.append(rep)
        annealing = bool(sigmas) and r < len(sigmas) - 1
        if not annealing and (rep.stop_reason in ("SUCCESS", "FTOL_REACHED", "XTOL_REACHED") or
                              rep.f_start - rep.f_end <= 1e-6 * max(rep.f_start, 1e-30)):
            break
    return params


# ---- proxy+D to a character ---------------------------------------------------------------

def initial_alignment(body, S, Y, w, lo, hi, with_scale: bool = True) -> dict:
    """The character fit's starting point (no optimisation): a robust similarity gives the root
    rotation, uniform scale and translation, then per-part Procrustes the joint rotations.
    S (M,V) sparse barycentric map to the proxy, Y (M,3) m targets, w (M,) weights; lo/hi the
    joint limits; ``with_scale=False`` keeps the uniform scale at 1. Returns body parameters
    (pose, betas=0, transl, scale (3,), displacement=None)."""
    betas = np.zeros(body.B)
    X = S @ body.v_template
    R0, c0, t0 = robust_similarity(X, Y, w, with_scale=with_scale)
    part = _points_parts(body, S)
    root = root_alignment(X, Y, w, part, c0)
    if root is not None:
        R0, t0 = root
    J0 = body.J_template[0]
    transl = t0 - c0 * (J0 - R0 @ J0)
    scale = np.full(3, c0)
    pose = init_pose_by_parts(body, betas, X, part, (Y - transl) / scale, w, R0, lo, hi)
    return dict(pose=pose, betas=betas, transl=transl, scale=scale, displacement=None)


def fit_to_character(body, char_vertices, char_faces, char_index, face_id, bary, weight=None,
                     options: CharacterFitOptions | None = None) -> ProxyDFit:
    """Fit proxy+D (theta_b, beta_b, d, s, transl) to a character.

    body: BodyModel; char_vertices (N,3) m, char_faces (F,3); correspondences: char_index (M,)
    character vertex ids paired with proxy surface points (face_id (M,), bary (M,3)), weight (M,)
    confidences (None = 1). Returns ProxyDFit; ``stats`` holds per-stage NLopt stop reasons.
    """
    opt = options or CharacterFitOptions()
    t_start = time.perf_counter()
    cv, cf = check_arrays(char_vertices, char_faces, "character")
    char_index = np.asarray(char_index, dtype=np.int64).reshape(-1)
    if len(char_index) and (char_index.min() < 0 or char_index.max() >= len(cv)):
        raise OptionsError(f"correspondences: char_index out of range [0, {len(cv)})")
    face_id, bary, w = _check_corr(body, face_id, bary, weight, len(char_index), "correspondences")
    rng = np.random.default_rng(opt.seed)
    V = body.V
    S = bary_matrix(body.faces, face_id, bary, V)
    Y = cv[char_index]
    lo, hi = joint_limits(body.joint_names)

    # 1.-2. robust similarity + per-part Procrustes
    params = initial_alignment(body, S, Y, w, lo, hi)
    c0 = float(params["scale"][0])

    priors = Priors(shape=opt.w_shape, shape_box=opt.w_shape_box,
                    shape_radius=opt.shape_radius, scale=opt.w_scale,
                    pose_limits=opt.w_pose_limits, pose_l2=opt.w_pose_l2)
    corr = CorrespondenceTerm(S=S, targets=Y, weight=w, sigma=opt.corres_sigma)
    obj = Objective(body=body, terms={"corres": (opt.w_corres, corr)}, priors=priors,
                    limits=(lo, hi))
    prior_diag = dict(betas=2 * opt.w_shape, scale=2 * opt.w_scale)
    reports = []
    active = ("pose", "betas", "transl", "scale")
    # 3. correspondences only; re-whitening between short L-BFGS runs acts like Gauss-Newton
    #    steps and reaches the exact optimum in ~70 evaluations (vs >1000 without)
    params = _whitened_rounds(body, obj, params, active, opt.w_corres, prior_diag,
                              opt.corres_rounds, opt.maxeval_corres, "corres", reports,
                              corr, _schedule(opt.corres_sigma))

    # 4. + bidirectional point-to-surface distances, ICP-style rounds
    char_index_s = SurfaceIndex.build(cv, cf)
    char_fn = unit_face_normals(cv, cf)
    b2s_pts = cv if len(cv) <= opt.n_b2s else cv[np.sort(rng.choice(len(cv), opt.n_b2s,
                                                                     replace=False))]
    s2b_sub = np.arange(V) if V <= opt.n_s2b else np.sort(rng.choice(V, opt.n_s2b, replace=False))

    def pair_terms(params, s2b_idx):
        verts = body.forward(params["pose"], params["betas"], params["transl"],
                             obj.fine_displacement(params["displacement"]), params["scale"]).vertices
        # the proxy moved since the last round: a fresh index (~25 ms) is cheaper than tracking it
        fidx, fb, q, d2 = surface_pairs(SurfaceIndex.build(verts, body.faces), b2s_pts)
        wb, thr_b = _trim_weights(np.sqrt(d2), np.ones(len(b2s_pts)), opt.trim, opt.trim_min)
        nb = pairing_directions(q, b2s_pts, unit_face_normals(verts, body.faces[fidx]))
        b2s = PairedPlaneTerm(S=bary_matrix(body.faces, fidx, fb, V), targets=b2s_pts,
                              normals=nb, weight=wb, mu=opt.icp_mu)
        p = verts[s2b_idx]
        cfid, _, cq, d2s = surface_pairs(char_index_s, p)
        ws, thr_s = _trim_weights(np.sqrt(d2s), np.ones(len(s2b_idx)), opt.trim, opt.trim_min)
        ns = pairing_directions(p, cq, char_fn[cfid])
        s2b = PairedPlaneTerm(S=selection_matrix(s2b_idx, V), targets=cq, normals=ns, weight=ws,
                              mu=opt.icp_mu)
        return b2s, s2b, dict(b2s_trim_m=thr_b, s2b_trim_m=thr_s,
                              b2s_kept=float((wb > 0).mean()), s2b_kept=float((ws > 0).mean()),
                              b2s_rms_m=float(np.sqrt(np.mean(d2[wb > 0]))),
                              s2b_rms_m=float(np.sqrt(np.mean(d2s[ws > 0]))))

    w_data = opt.w_corres + opt.w_b2s + opt.w_s2b

    def icp(params, rounds, active, s2b_idx, maxeval, label, scales=None, w_corres=opt.w_corres):
        info = {}
        for r in range(rounds):
            A = whitening(body, params, active[:4], w_data, dict(
                prior_diag, betas=prior_diag["betas"] + _box_curvature(params, obj.priors)),
                jac_body=_jac_body(body))
            b2s, s2b, info = pair_terms(params, s2b_idx)
            obj.terms = {"corres": (w_corres, corr), "b2s": (opt.w_b2s, b2s),
                         "s2b": (opt.w_s2b, s2b)}
            f_before = obj(params, want_grad=False)[0]
            params, rep = run_lbfgs(obj, params, active, scales, whiten=A, maxeval=maxeval,
                                    name=f"{label}{r}",
                                    backend=opt.disp_backend if scales else "nlopt",
                                    ftol_rel=opt.disp_ftol if scales else 1e-10,
                                    vector_storage=opt.disp_vector_storage if scales else 10)
            reports.append(rep)
            if f_before - rep.f_end < opt.icp_tol * max(f_before, 1e-12):
                break
        return params, info

    params, info = icp(params, opt.outer_pose, active, s2b_sub, opt.maxeval_pose, "pose_icp")

    def disp_alternating(params, polish=None):
        """ICP rounds over d: per pairing, alternate the exact d solve (dstep.py) with whitened
        L-BFGS on the global parameters (d fixed) until a sweep gains < icp_tol."""
        info = {}
        for r in range(opt.outer_disp):
            b2s, s2b, info = pair_terms(params, np.arange(V))
            obj.terms = {"corres": (w_corres_disp, corr), "b2s": (opt.w_b2s, b2s),
                         "s2b": (opt.w_s2b, s2b)}
            f_round = obj(params, want_grad=False)[0]
            for k in range(opt.disp_sweeps):
                f0 = obj(params, want_grad=False)[0]
                t0 = time.perf_counter()
                dnew, dinfo = displacement_step(body, params, obj.terms, opt.w_disp, opt.w_lap,
                                                obj.LtL)
                params = dict(params, displacement=dnew)
                f1 = obj(params, want_grad=False)[0]
                reports.append(StageReport(name=f"disp_solve{r}.{k}", stop_reason="LINEAR_SOLVE",
                                           n_evals=2, seconds=time.perf_counter() - t0,
                                           f_start=float(f0), f_end=float(f1)))
                A = whitening(body, params, active, w_data, dict(
                    prior_diag, betas=prior_diag["betas"] + _box_curvature(params, obj.priors)),
                    jac_body=_jac_body(body))
                params, rep = run_lbfgs(obj, params, active, whiten=A, maxeval=opt.maxeval_pose,
                                        name=f"disp_globals{r}.{k}")
                reports.append(rep)
                if f0 - rep.f_end < opt.disp_tol * max(f0, 1e-12):
                    break
            if polish is not None:
                A = whitening(body, params, active, w_data, dict(
                    prior_diag, betas=prior_diag["betas"] + _box_curvature(params, obj.priors)),
                    jac_body=_jac_body(body))
                params, rep = run_lbfgs(obj, params, active + ("displacement",), polish, whiten=A,
                                        maxeval=opt.maxeval_disp, name=f"disp_joint{r}")
                reports.append(rep)
            if f_round - rep.f_end < opt.icp_tol * max(f_round, 1e-12):
                break
        return params, info

    # 5. + displacement d (rest frame) with |d|^2 and Laplacian priors
    w_corres_disp = opt.w_corres if opt.w_corres_disp is None else opt.w_corres_disp
    d = np.zeros((V, 3))
    if opt.fit_displacement:
        L = uniform_laplacian(body.faces, V)
        obj.L, obj.LtL = L, (L.T @ L).tocsr()
        obj.priors = Priors(shape=opt.w_shape, shape_box=opt.w_shape_box,
                            shape_radius=opt.shape_radius, scale=opt.w_scale,
                            pose_limits=opt.w_pose_limits, pose_l2=opt.w_pose_l2,
                            disp=opt.w_disp, disp_lap=opt.w_lap)
        params["displacement"] = d
        sc = dict(displacement=diag_scales(V, w_data, 2 * opt.w_disp / V))
        if opt.disp_coarse:
            # d = U d_c on a smooth partition of unity over disp_coarse vertices: 10x fewer
            # variables for NLopt; each coarse entry moves sum_i U_ik^2 vertices' worth
            U, _ = coarse_basis(body.canonical, body.faces, opt.disp_coarse, seed=opt.seed)
            obj.disp_basis = U
            mass = np.asarray(U.multiply(U).sum(0)).ravel()
            params["displacement"] = np.zeros((U.shape[1], 3))
            sc = dict(displacement=(1.0 / np.sqrt(2.0 * (w_data + opt.w_disp) * mass / V))[:, None])
        if opt.disp_solver == "linear":
            params, info = disp_alternating(params)
        elif opt.disp_solver == "linear+lbfgs":
            params, info = disp_alternating(params, polish=sc)
        else:
            params, info = icp(params, opt.outer_disp, active + ("displacement",), np.arange(V),
                               opt.maxeval_disp, "disp_icp", sc, w_corres=w_corres_disp)
        d = obj.fine_displacement(params["displacement"])
        params["displacement"] = d

    final = obj(params, want_grad=False)
    stats = dict(stop_reason=reports[-1].stop_reason, stages=[r.as_dict() for r in reports],
                 n_evals=int(sum(r.n_evals for r in reports)),
                 seconds=round(time.perf_counter() - t_start, 3), loss=float(final[0]),
                 parts={k: float(v) for k, v in final[2].items()}, pairing=info,
                 init=dict(similarity_scale=float(c0)),
                 corres_residual_median_m=float(np.median(corr.residuals(
                     body.forward(params["pose"], params["betas"], params["transl"], d,
                                  params["scale"]).vertices))))
    return ProxyDFit(theta_b=params["pose"], beta_b=params["betas"], d=d, s=params["scale"],
                     transl=params["transl"], stats=stats,
                     input_hash=hash_arrays(cv, cf, char_index, face_id, bary, w),
                     options_hash=hash_arrays(asdict(opt)))


# ---- proxy inside a garment ---------------------------------------------------------------

def _orient_normals(gv, gf, targets_posed):
    """Outward unit face normals of the garment: flip a connected component's winding when most
    of its vertices' normals point towards the matched proxy points instead of away."""
    fn = unit_face_normals(gv, gf)
    e = gf[:, [0, 1, 1, 2]].reshape(-1, 2)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(gv), len(gv)))
    n_comp, vlab = connected_components(adj, directed=False)
    lab = vlab[gf[:, 0]]
    cen = gv[gf].mean(1)
    tgt = targets_posed[gf].mean(1)
    vote = np.einsum("ij,ij->i", fn, cen - tgt)
    flip = np.bincount(lab, weights=np.sign(vote), minlength=n_comp) < 0
    return np.where(flip[lab][:, None], -fn, fn), int(flip.sum())


def sliver_faces(gv, gf, max_edge: float | None) -> np.ndarray | None:
    """(F,) bool: faces whose longest edge exceeds ``max_edge`` x the median edge (a box mesh's
    seam slivers, spanning the 0.45 m between its front and back panels), or None."""
    if max_edge is None:
        return None
    L = np.linalg.norm(gv[gf[:, [1, 2, 0]]] - gv[gf], axis=2)
    return L.max(1) > max_edge * np.median(L)


def _arm_pose(body, params, part, w):
    """The garment's arm pose as fitted: mean upper-arm angle below horizontal (deg) and 'A'
    (> 25 deg) or 'T'; None when the garment has no sleeves (no matches on the upper arms)."""
    names = body.joint_names
    try:
        js = [(names.index(f"{s}_shoulder"), names.index(f"{s}_elbow")) for s in ("left", "right")]
    except ValueError:
        return None
    if sum(int(np.sum((part == a) & (w > 0))) for a, _ in js) < 20:
        return None
    J = body.forward(params["pose"], params["betas"], params["transl"]).joints
    ang = [np.degrees(np.arcsin(np.clip((J[a, 1] - J[b, 1]) / max(np.linalg.norm(J[a] - J[b]), 1e-9),
                                        -1, 1))) for a, b in js]
    a = float(np.mean(ang))
    return dict(below_horizontal_deg=round(a, 1), kind="A" if a > 25 else "T")


def proxy_outside_garment(proxy_vertices, proxy_faces, covered, gv, gf, outward,
                          pair_radius=0.12, boundary_clearance=0.02, min_facing=0.2,
                          surface_index=None, boundary_tree=None, sliver=None):
    """Which covered proxy vertices lie in front of (outside) the garment.

    Each covered proxy vertex is paired with its nearest garment face; a pair counts only if it
    is close (``pair_radius`` m), away from the garment's open edges (``boundary_clearance``)
    and facing the same way as the proxy there (garment outward normal . proxy normal >
    ``min_facing``) — which rejects the sleeve's inner side seen from the torso in an armpit,
    or the other leg in a crotch. The signed distance is to the plane of that face (> 0 =
    outside). ``sliver`` (F,) bool marks seam slivers (see :func:`sliver_faces`): they pair only
    with points that project inside them, as their plane extended past the narrow strip cuts
    through the neck beside a shoulder seam or the torso below an armpit. ``surface_index``: a
    prebuilt SurfaceIndex of the garment (gv, gf), reused across rounds. Returns (sd (M,),
    valid (M,) bool, face (M,)) for the covered vertices."""
    index = SurfaceIndex.build(gv, gf) if surface_index is None else surface_index
    p = proxy_vertices[covered]
    fid, fb, q, d2 = surface_pairs(index, p)
    sd = np.einsum("ij,ij->i", p - gv[gf[fid, 0]], outward[fid])
    npx = vertex_normals(proxy_vertices, proxy_faces)[covered]
    valid = (np.sqrt(d2) <= pair_radius) & (np.einsum("ij,ij->i", npx, outward[fid]) > min_facing)
    if boundary_tree is not None:
        db, _ = boundary_tree.query(q)
        valid &= db > boundary_clearance
    if sliver is not None:
        valid &= ~sliver[fid] | (fb.min(1) > 0.02)
    return sd, valid, fid


def fit_inside_garment(body, garment_vertices, garment_faces, face_id, bary, weight=None,
                       options: GarmentFitOptions | None = None) -> ProxyFit:
    """Fit the proxy (theta_c, beta_c, transl) inside a rest-posed garment.

    garment_vertices (N,3) m, garment_faces (F,3) (open meshes fine); correspondences per garment
    vertex: face_id (N,), bary (N,3) on the proxy, weight (N,) confidences (None = 1).
    Returns ProxyFit with ``stats['proxy_outside']`` (covered proxy vertices in front of the
    garment) and per-stage NLopt stop reasons.
    """
    opt = options or GarmentFitOptions()
    t_start = time.perf_counter()
    gv, gf = check_arrays(garment_vertices, garment_faces, "garment")
    face_id, bary, w = _check_corr(body, face_id, bary, weight, len(gv), "garment correspondences")
    V, B = body.V, body.B
    S = bary_matrix(body.faces, face_id, bary, V)
    lo, hi = joint_limits(body.joint_names)

    # 1. rigid alignment (the garment's size is the body's: no free scale) + per-part pose
    betas = np.zeros(B)
    X = S @ body.v_template
    R0, _, t0 = robust_similarity(X, gv, w, with_scale=False)
    part = _points_parts(body, S)
    root = root_alignment(X, gv, w, part, 1.0)
    if root is not None:
        R0, t0 = root
    J0 = body.J_template[0]
    transl = t0 - (J0 - R0 @ J0)
    pose = init_pose_by_parts(body, betas, X, part, gv - transl, w, R0, lo, hi)
    params = dict(pose=pose, betas=betas, transl=transl, scale=None, displacement=None)

    aw = None if opt.c2s_axis_weight is None else np.asarray(opt.c2s_axis_weight, np.float64)
    corr = CorrespondenceTerm(S=S, targets=gv, weight=w, sigma=opt.corres_sigma, axis_weight=aw)
    L = uniform_laplacian(body.faces, V)
    lap = LaplacianPreservationTerm(L=L, rest_norm=np.linalg.norm(L @ body.v_template, axis=1))
    priors = Priors(shape=opt.w_shape, shape_box=opt.w_shape_box, shape_radius=opt.shape_radius,
                    pose_limits=opt.w_pose_limits, pose_l2=opt.w_pose_l2)
    base_terms = {"c2s": (opt.w_c2s, corr), "lap": (opt.w_lap, lap)}
    n_slices = 0
    if opt.w_slices > 0:
        G, Wk = _slice_groups(body, S, w, opt.slice_height, opt.slice_min_points)
        n_slices = len(Wk)
        if n_slices:
            base_terms["slices"] = (opt.w_slices, CorrespondenceTerm(
                S=(G @ S).tocsr(), targets=G @ gv, weight=Wk, sigma=opt.corres_sigma))
    obj = Objective(body=body, terms=dict(base_terms), priors=priors, limits=(lo, hi))
    active = ("pose", "betas", "transl")
    # curvature of the priors for the whitening (pose_l2 acts on the non-root joints)
    pose_curv = np.full((body.J, 3), 2 * opt.w_pose_l2)
    pose_curv[0] = 0.0
    prior_diag = dict(betas=2 * opt.w_shape, pose=pose_curv)
    reports = []
    # per-axis curvature of the data terms for the whitening (both act on matched points)
    wh_axis = opt.w_c2s * (np.ones(3) if aw is None else aw) + (opt.w_slices if n_slices else 0.0)
    params = _whitened_rounds(body, obj, params, active, 1.0, prior_diag,
                              opt.corres_rounds, opt.maxeval_corres, "c2s", reports,
                              corr, _schedule(opt.corres_sigma), axis_weight=wh_axis)

    # 2. coverage: proxy vertices near the matched part of the proxy (canonical space)
    dcov, _ = cKDTree(S @ body.canonical).query(body.canonical)
    covered = np.where(dcov <= opt.cover_radius)[0]
    verts = body.forward(params["pose"], params["betas"], params["transl"]).vertices
    outward, n_flipped = _orient_normals(gv, gf, S @ verts)
    sliver = sliver_faces(gv, gf, opt.sliver_edge)
    gproj = SurfaceIndex.build(gv, gf)
    bnd = boundary_vertices(gf, len(gv))
    btree = cKDTree(gv[bnd]) if bnd.any() else None

    # 3. + penetration term, ICP-style rounds (re-pair covered vertices with garment faces).
    #    Re-pairing can also escalate: a round that pushes vertices behind their faces may
    #    push others out through the next ones (conflicting seams of a box mesh), so the
    #    parameters after the round with the fewest outside vertices are returned.
    best, stop = None, False
    for r in range(opt.outer + 1):
        verts = body.forward(params["pose"], params["betas"], params["transl"]).vertices
        sd, valid, fid = proxy_outside_garment(verts, body.faces, covered, gv, gf, outward,
                                               opt.pair_radius, opt.boundary_clearance,
                                               opt.min_facing, gproj, btree, sliver)
        n_out = int(np.sum(sd[valid] > 0))
        if best is None or n_out <= best[0]:
            best = (n_out, r, params, sd, valid)
        if r == opt.outer or stop:
            break
        idx = covered[valid]
        pene = OutsidePenaltyTerm(idx=idx, anchor=gv[gf[fid[valid], 0]],
                                  normal=outward[fid[valid]], margin=opt.margin)
        obj.terms = dict(base_terms, pene=(opt.w_pene, pene))
        f_before = obj(params, want_grad=False)[0]
        A = whitening(body, params, active, 1.0, prior_diag, jac_body=_jac_body(body),
                      axis_weight=wh_axis)
        params, rep = run_lbfgs(obj, params, active, whiten=A, maxeval=opt.maxeval_pene,
                                name=f"pene{r}")
        reports.append(rep)
        stop = f_before - rep.f_end < 1e-4 * max(f_before, 1e-12) and r > 0
    _, kept_round, params, sd, valid = best

    final = obj(params, want_grad=False)
    stats = dict(stop_reason=reports[-1].stop_reason, stages=[r.as_dict() for r in reports],
                 n_evals=int(sum(r.n_evals for r in reports)),
                 seconds=round(time.perf_counter() - t_start, 3), loss=float(final[0]),
                 parts={k: float(v) for k, v in final[2].items()},
                 arm_pose=_arm_pose(body, params, part, w),
                 covered_vertices=int(len(covered)), checked_pairs=int(valid.sum()),
                 slice_groups=n_slices, penetration_rounds_kept=kept_round,
                 sliver_faces=int(sliver.sum()) if sliver is not None else 0,
                 proxy_outside=int(np.sum(sd[valid] > 0)),
                 max_outside_m=float(max(sd[valid].max(), 0.0)) if valid.any() else 0.0,
                 flipped_components=n_flipped)
    return ProxyFit(theta_c=params["pose"], beta_c=params["betas"], transl=params["transl"],
                    stats=stats, input_hash=hash_arrays(gv, gf, face_id, bary, w),
                    options_hash=hash_arrays(asdict(opt)))
