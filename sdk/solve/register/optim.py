"""The objective assembly (data terms on posed vertices + priors on parameters) and the NLopt
LD_LBFGS driver with analytic gradients from the body model's vjp."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import nlopt
import numpy as np

from ...errors import RegistrationError
from .limits import limit_penalty
from .terms import displacement_laplacian

NLOPT_RESULTS = {1: "SUCCESS", 2: "STOPVAL_REACHED", 3: "FTOL_REACHED", 4: "XTOL_REACHED",
                 5: "MAXEVAL_REACHED", 6: "MAXTIME_REACHED", -1: "FAILURE",
                 -2: "INVALID_ARGS", -3: "OUT_OF_MEMORY", -4: "ROUNDOFF_LIMITED",
                 -5: "FORCED_STOP"}

GROUPS = ("pose", "betas", "transl", "scale", "displacement")


@dataclass
class Priors:
    """Weights of the parameter priors (0 disables). Units: shape ||beta||^2 (a weak pull to
    the mean), shape_box squared excess of |beta| over shape_radius (the linear shape space
    extrapolates into monsters beyond ~3 sd), scale ||s-1||^2,
    pose_limits rad^2 of violation, pose_l2 rad^2 (non-root joints), disp mean |d|^2 (m^2),
    disp_lap mean |L d|^2 (m^2); shape_ball relu(||beta|| - shape_norm)^2 (betas are N(0, I)
    over the proxy's population, so ||beta|| is the Mahalanobis distance to its mean);
    pose_rest (J,) per-joint weights of |theta_j|^2 (rad^2): holds joints at the rest pose.
    upright: rad^2 of the root rotation's x and z (pitch and roll) components: garments and
    characters stand upright (y-up), a loose robe otherwise lets the body lean back in it.

    """
    shape: float = 0.0
    shape_box: float = 0.0          # sum relu(|beta| - shape_radius)^2: keeps betas realistic
    shape_radius: float = 3.0
    shape_ball: float = 0.0
    shape_norm: float = 6.0
    pose_rest: np.ndarray | None = None
    scale: float = 0.0
    pose_limits: float = 0.0
    pose_l2: float = 0.0
    disp: float = 0.0
    disp_lap: float = 0.0
    upright: float = 0.0


@dataclass
class Objective:
    """Sum of weighted data terms (callables verts (V,3) -> (value, dverts)) and priors."""
    body: object
    terms: dict                      # name -> (weight, term)
    priors: Priors
    limits: tuple                    # (lo, hi) (J,3)
    L: object = None                 # uniform Laplacian (for disp_lap)
    LtL: object = None
    disp_basis: object = None        # sparse (V,K) U: p["displacement"] holds coarse (K,3), d = U @ it
    n_evals: int = 0

    def fine_displacement(self, d):
        """The (V,3) displacement of a parameter value (coarse values through disp_basis)."""
        if d is None or self.disp_basis is None or len(d) == self.body.V:
            return d
        return self.disp_basis @ d

    def __call__(self, p: dict, want_grad: bool = True):
        """p: dict(pose, betas, transl, scale, displacement). Returns (total, grads, parts)."""
        body = self.body
        coarse = p["displacement"] is not None and self.disp_basis is not None \
            and len(p["displacement"]) != body.V
        if coarse:
            p = dict(p, displacement=self.disp_basis @ p["displacement"])
        out = body.forward(p["pose"], p["betas"], p["transl"], p["displacement"], p["scale"],
                           keep_cache=want_grad)
        self.n_evals += 1
        verts = out.vertices
        total = 0.0
        parts = {}
        dV = np.zeros_like(verts)
        for name, (w, term) in self.terms.items():
            if w == 0:
                continue
            val, g = term(verts)
            parts[name] = val
            total += w * val
            if want_grad:
                dV += w * g
        pr = self.priors
        grads = None
        if want_grad:
            grads = body.vjp(p, dV, None, out=out)
        if pr.shape:
            b = p["betas"]
            parts["shape"] = float(b @ b)
            total += pr.shape * parts["shape"]
            if want_grad:
                grads["betas"] = grads["betas"] + 2.0 * pr.shape * b
        if pr.shape_box:
            b = p["betas"]
            ex = np.maximum(np.abs(b) - pr.shape_radius, 0.0)
            parts["shape_box"] = float(ex @ ex)
            total += pr.shape_box * parts["shape_box"]
            if want_grad:
                grads["betas"] = grads["betas"] + 2.0 * pr.shape_box * ex * np.sign(b)
        if pr.shape_ball:
            b = p["betas"]
            nb = float(np.linalg.norm(b))
            ex = max(nb - pr.shape_norm, 0.0)
            parts["shape_ball"] = ex * ex
            total += pr.shape_ball * parts["shape_ball"]
            if want_grad and ex > 0:
                grads["betas"] = grads["betas"] + 2.0 * pr.shape_ball * ex * b / nb
        if pr.pose_rest is not None:
            q = p["pose"]
            m = np.asarray(pr.pose_rest, np.float64)[:, None]
            parts["pose_rest"] = float(np.sum(m * q * q))
            total += parts["pose_rest"]
            if want_grad:
                grads["pose"] = grads["pose"] + 2.0 * m * q
        if pr.scale and p["scale"] is not None:
            ds = p["scale"] - 1.0
            parts["scale"] = float(ds @ ds)
            total += pr.scale * parts["scale"]
            if want_grad:
                grads["scale"] = grads["scale"] + 2.0 * pr.scale * ds
        if pr.pose_limits:
            val, g = limit_penalty(p["pose"], *self.limits)
            parts["pose_limits"] = val
            total += pr.pose_limits * val
            if want_grad:
                grads["pose"] = grads["pose"] + pr.pose_limits * g
        if pr.upright:
            r = p["pose"][0, [0, 2]]
            parts["upright"] = float(r @ r)
            total += pr.upright * parts["upright"]
            if want_grad:
                grads["pose"] = grads["pose"].copy()
                grads["pose"][0, [0, 2]] += 2.0 * pr.upright * r
        if pr.pose_l2:
            q = p["pose"][1:]
            parts["pose_l2"] = float(np.sum(q * q))
            total += pr.pose_l2 * parts["pose_l2"]
            if want_grad:
                grads["pose"] = grads["pose"].copy()
                grads["pose"][1:] += 2.0 * pr.pose_l2 * q
        d = p["displacement"]
        if d is not None and pr.disp:
            parts["disp"] = float(np.sum(d * d) / len(d))
            total += pr.disp * parts["disp"]
            if want_grad:
                grads["displacement"] = grads["displacement"] + (2.0 * pr.disp / len(d)) * d
        if d is not None and pr.disp_lap:
            val, g = displacement_laplacian(self.L, self.LtL, d)
            parts["disp_lap"] = val
            total += pr.disp_lap * val
            if want_grad:
                grads["displacement"] = grads["displacement"] + pr.disp_lap * g
        if coarse and want_grad:
            grads["displacement"] = self.disp_basis.T @ grads["displacement"]
        return total, grads, parts


def _vertex_jacobian(body, params, groups, eps=1e-6):
    """Forward-difference Jacobian of the posed vertices w.r.t. the global parameter groups:
    (3V, n) with columns in group order; one forward per parameter (~100 of them).
    ``body`` may be a vertex subset (BodyModel.vertex_subset); displacement is then ignored."""
    if params.get("displacement") is not None and len(params["displacement"]) != body.V:
        params = dict(params, displacement=None)
    base = body.forward(params["pose"], params["betas"], params["transl"],
                        params["displacement"], params["scale"]).vertices.reshape(-1)
    cols = []
    for g in groups:
        x = np.array(params[g] if params[g] is not None else np.ones(3), dtype=np.float64)
        flat = x.reshape(-1)
        for i in range(x.size):
            xx = flat.copy()
            xx[i] += eps
            p = dict(params)
            p[g] = xx.reshape(x.shape)
            v = body.forward(p["pose"], p["betas"], p["transl"], p["displacement"],
                             p["scale"]).vertices.reshape(-1)
            cols.append((v - base) / eps)
    return np.stack(cols, axis=1)


def whitening(body, params: dict, groups: tuple, data_weight: float = 1.0,
              prior_diag: dict | None = None, jac_body=None, axis_weight=None) -> np.ndarray:
    """Linear change of variables p = p0 + A y for the global parameters (pose, betas, transl,
    scale) that makes the Gauss-Newton Hessian of a mean-squared vertex term the identity
    (A = H^-1/2 via an eigendecomposition, H = 2 w J^T J / V + prior curvature).

    Why: the 98 global parameters are badly scaled (a finger rotation or the 20th beta moves the
    surface 100x less than the root translation) and strongly coupled (stature beta vs the y
    scale), and L-BFGS alone then needs thousands of evaluations. In these coordinates it
    converges in tens. ``jac_body``: a vertex subset of ``body`` to estimate the Hessian on
    (10x cheaper; the mean over a uniform sample estimates the mean over all vertices).
    ``axis_weight`` (3,): per-axis weights of the squared residuals (CorrespondenceTerm).
    Returns A (n, n)."""
    jb = jac_body if jac_body is not None else body
    Jm = _vertex_jacobian(jb, params, groups)
    if axis_weight is None:
        H = 2.0 * data_weight * (Jm.T @ Jm) / jb.V
    else:
        aw = np.tile(np.asarray(axis_weight, np.float64), jb.V)[:, None]   # rows are x,y,z per vertex
        H = 2.0 * data_weight * (Jm.T @ (aw * Jm)) / jb.V
    if prior_diag:
        d = np.concatenate([np.broadcast_to(np.asarray(prior_diag.get(g, 0.0), dtype=np.float64),
                                            np.shape(params[g] if params[g] is not None else np.ones(3))).reshape(-1)
                            for g in groups])
        H = H + np.diag(d)
    H = 0.5 * (H + H.T)
    lam, U = np.linalg.eigh(H)
    lam = np.maximum(lam, 1e-10 * max(lam.max(), 1e-30))       # ridge for flat directions
    return U / np.sqrt(lam)[None, :] @ U.T


def diag_scales(n_vertices: int, data_weight: float, prior_curv: float = 0.0) -> float:
    """Scale of displacement entries (each touches one vertex): 1/sqrt(2 w / V + prior)."""
    return float(1.0 / np.sqrt(2.0 * data_weight / n_vertices + prior_curv))


@dataclass
class StageReport:
    """What one NLopt run did."""
    name: str
    stop_reason: str
    n_evals: int
    seconds: float
    f_start: float
    f_end: float
    parts: dict = field(default_factory=dict)

    def as_dict(self):
        return dict(name=self.name, stop_reason=self.stop_reason, n_evals=self.n_evals,
                    seconds=round(self.seconds, 4), f_start=self.f_start, f_end=self.f_end,
                    parts=self.parts)


def run_lbfgs(objective: Objective, params: dict, active: tuple, scales: dict | None = None, *,
              whiten: np.ndarray | None = None, bounds: dict | None = None,
              maxeval: int = 200, ftol_rel: float = 1e-10,
              xtol_rel: float = 1e-10, maxtime: float | None = None, vector_storage: int = 10,
              name: str = "stage", backend: str = "nlopt") -> tuple[dict, StageReport]:
    """Minimise ``objective`` over the ``active`` parameter groups with NLopt LD_LBFGS.

    ``scales[g]`` divides group g into the optimiser's variables (conditioning). ``whiten``: an
    (n,n) matrix A from :func:`whitening` for the leading non-displacement groups of ``active``
    (their variables become y with p = p0 + A y; bounds then apply to the other groups only).
    ``bounds[g] = (lo, hi)`` arrays in parameter units. Returns (best params, report); never returns
    non-finite parameters (a non-finite evaluation stops the run with FORCED_STOP and the best
    finite point is kept)."""
    shapes = {g: np.shape(params[g]) for g in active}
    sizes = {g: int(np.prod(shapes[g])) for g in active}
    n = sum(sizes.values())
    scales = scales or {}
    sc = {g: np.broadcast_to(np.asarray(scales.get(g, 1.0), dtype=np.float64),
                             shapes[g]).reshape(-1) for g in active}
    wg = ()
    if whiten is not None:
        wg = tuple(g for g in active if g != "displacement")
        nw = sum(sizes[g] for g in wg)
        if whiten.shape != (nw, nw):
            raise RegistrationError(f"{name}: whitening matrix {whiten.shape} != ({nw},{nw})")
        p0w = np.concatenate([np.asarray(params[g], dtype=np.float64).reshape(-1) for g in wg])
    rest = tuple(g for g in active if g not in wg)
    nw = sum(sizes[g] for g in wg)

    def unpack(x):
        p = dict(params)
        if wg:
            pw = p0w + whiten @ x[:nw]
            o = 0
            for g in wg:
                p[g] = pw[o:o + sizes[g]].reshape(shapes[g])
                o += sizes[g]
        o = nw
        for g in rest:
            p[g] = (x[o:o + sizes[g]] * sc[g]).reshape(shapes[g])
            o += sizes[g]
        return p

    def pack_grad(gr):
        parts = []
        if wg:
            parts.append(whiten.T @ np.concatenate([np.asarray(gr[g]).reshape(-1) for g in wg]))
        parts += [np.asarray(gr[g]).reshape(-1) * sc[g] for g in rest]
        return np.concatenate(parts)

    x0 = np.concatenate([np.zeros(nw)] + [np.asarray(params[g], dtype=np.float64).reshape(-1)
                                          / sc[g] for g in rest])
    best = {"f": np.inf, "x": x0.copy(), "parts": {}}
    state = {"nonfinite": False, "f0": None}

    def f(x, grad):
        p = unpack(x)
        val, gr, parts = objective(p, want_grad=grad.size > 0)
        if state["f0"] is None:
            state["f0"] = val
        if grad.size > 0:
            gx = pack_grad(gr)
            if not np.all(np.isfinite(gx)):
                val = np.nan
            else:
                grad[:] = gx
        if not np.isfinite(val):
            state["nonfinite"] = True
            raise nlopt.ForcedStop("non-finite objective")
        if val < best["f"]:
            best.update(f=val, x=x.copy(), parts=parts)
        return float(val)

    if backend == "scipy":
        return _run_scipy(f, x0, n, objective, unpack, best, state, active, maxeval, ftol_rel,
                          vector_storage, name)
    opt = nlopt.opt(nlopt.LD_LBFGS, n)
    opt.set_vector_storage(vector_storage)
    opt.set_min_objective(f)
    opt.set_maxeval(maxeval)
    opt.set_ftol_rel(ftol_rel)
    opt.set_xtol_rel(xtol_rel)
    if maxtime:
        opt.set_maxtime(maxtime)
    if bounds:
        lo = np.full(n, -np.inf)
        hi = np.full(n, np.inf)
        o = nw
        for g in rest:
            if g in bounds:
                b_lo, b_hi = bounds[g]
                lo[o:o + sizes[g]] = np.broadcast_to(b_lo, shapes[g]).reshape(-1) / sc[g]
                hi[o:o + sizes[g]] = np.broadcast_to(b_hi, shapes[g]).reshape(-1) / sc[g]
            o += sizes[g]
        x0 = np.clip(x0, lo, hi)
        opt.set_lower_bounds(lo)
        opt.set_upper_bounds(hi)
    e0 = objective.n_evals
    t0 = time.perf_counter()
    try:
        opt.optimize(x0)
        reason = NLOPT_RESULTS.get(opt.last_optimize_result(), str(opt.last_optimize_result()))
    except nlopt.RoundoffLimited:
        reason = "ROUNDOFF_LIMITED"
    except nlopt.ForcedStop:
        reason = "FORCED_STOP_NONFINITE" if state["nonfinite"] else "FORCED_STOP"
    except (RuntimeError, ValueError, nlopt.exception) as e:   # nlopt.runtime_error & co
        reason = "FORCED_STOP_NONFINITE" if state["nonfinite"] else f"FAILURE ({type(e).__name__})"
    if not np.isfinite(best["f"]):
        raise RegistrationError(f"{name}: NLopt found no finite objective value (stop: {reason})")
    p = unpack(best["x"])
    for g in active:
        if not np.all(np.isfinite(p[g])):
            raise RegistrationError(f"{name}: non-finite '{g}' after optimisation ({reason})")
    rep = StageReport(name=name, stop_reason=reason, n_evals=objective.n_evals - e0,
                      seconds=time.perf_counter() - t0, f_start=float(state["f0"] or np.nan),
                      f_end=float(best["f"]), parts={k: float(v) for k, v in best["parts"].items()})
    return p, rep


def _run_scipy(f, x0, n, objective, unpack, best, state, active, maxeval, ftol_rel, m, name):
    """scipy's L-BFGS-B on the same packed objective (a measured comparison, bench only)."""
    from scipy.optimize import minimize

    def fg(x):
        g = np.empty(n)
        try:
            v = f(x, g)
        except nlopt.ForcedStop:
            raise FloatingPointError from None
        return v, g
    e0 = objective.n_evals
    t0 = time.perf_counter()
    try:
        r = minimize(fg, x0, jac=True, method="L-BFGS-B",
                     options=dict(maxcor=m, maxfun=maxeval, maxiter=maxeval, ftol=ftol_rel, gtol=0.0))
        reason = "MAXEVAL_REACHED" if r.nfev >= maxeval else ("SUCCESS" if r.success else "FAILURE")
    except FloatingPointError:
        reason = "FORCED_STOP_NONFINITE"
    if not np.isfinite(best["f"]):
        raise RegistrationError(f"{name}: L-BFGS-B found no finite objective value (stop: {reason})")
    p = unpack(best["x"])
    return p, StageReport(name=name, stop_reason=reason, n_evals=objective.n_evals - e0,
                          seconds=time.perf_counter() - t0, f_start=float(state["f0"] or np.nan),
                          f_end=float(best["f"]), parts={k: float(v) for k, v in best["parts"].items()})
