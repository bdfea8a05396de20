"""Exact displacement step of the proxy+D fit: with the pose, shape, scale and translation
fixed, the posed vertices are affine in the rest-frame displacement d (linear blend skinning),
every paired term is quadratic in the vertices for fixed pairings, and the d priors are
quadratic, so the best d is one sparse linear solve. The robust correspondence term enters
with its iteratively reweighted (IRLS) weights: Geman-McClure is concave in the squared
residual, so the reweighted problem majorises it and the step never increases the objective.

Compared with L-BFGS over the 3V displacement entries (40k variables, the smooth modes of the
Laplacian prior converge slowly and NLopt's own bookkeeping costs ~10-25 ms per evaluation), the
step is exact (to the conjugate-gradient tolerance). Units: metres; d (V,3) in the rest frame.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...errors import RegistrationError
from .terms import CorrespondenceTerm, PairedPlaneTerm, robust


def _pair_blocks(term, verts):
    """Per-pair 3x3 curvature blocks C (M,3,3) (of the term's mean, before its weight) and the
    posed-space gradient (V,3) of the quadratic model at ``verts``."""
    r = term.S @ verts - term.targets
    M = len(r)
    if isinstance(term, CorrespondenceTerm):
        a = np.ones(3) if term.axis_weight is None else np.asarray(term.axis_weight, np.float64)
        ra = r * a
        _, drho = robust(np.einsum("ij,ij->i", r, ra), term.sigma)
        c = term.weight * drho / term.weight.sum()
        C = c[:, None, None] * np.broadcast_to(np.diag(a), (M, 3, 3))
    elif isinstance(term, PairedPlaneTerm):
        c = term.weight / max(term.weight.sum(), 1e-12)
        n = term.normals
        C = c[:, None, None] * (n[:, :, None] * n[:, None, :] + term.mu * np.eye(3))
    else:
        raise RegistrationError(f"displacement step: no quadratic model for {type(term).__name__}")
    g = 2.0 * np.einsum("mab,mb->ma", C, r)
    return C, term.S.T @ g


def _kron3(S):
    """kron(S, I3) for a sparse (M,V) S: rows/cols 3i+c (vertex-major xyz)."""
    S = sp.coo_matrix(S)
    rows = (3 * S.row[:, None] + np.arange(3)).ravel()
    cols = (3 * S.col[:, None] + np.arange(3)).ravel()
    return sp.csr_matrix((np.repeat(S.data, 3), (rows, cols)), shape=(3 * S.shape[0], 3 * S.shape[1]))


def _block_diag(blocks):
    """(N,3,3) blocks -> sparse block-diagonal (3N,3N)."""
    N = len(blocks)
    return sp.bsr_matrix((np.ascontiguousarray(blocks), np.arange(N), np.arange(N + 1)),
                         shape=(3 * N, 3 * N)).tocsr()


def _solve_spd(H, b, rtol: float = 1e-8, maxiter: int = 2000):
    """Solve the SPD system H x = b by Jacobi-preconditioned conjugate gradients (~100
    iterations, ~0.1 s for the 13k-vertex proxy; a sparse LU with symmetric-mode ordering takes
    ~1.2 s and the default partial-pivoting LU ~160 s). Returns (x, iterations)."""
    dinv = 1.0 / np.maximum(H.diagonal(), 1e-300)
    it = [0]

    def count(_):
        it[0] += 1
    x, info = spla.cg(H, b, M=spla.LinearOperator(H.shape, matvec=lambda v: dinv * v),
                      rtol=rtol, maxiter=maxiter, callback=count)
    if info < 0:
        raise RegistrationError(f"displacement step: conjugate gradients broke down ({info})")
    return x, it[0]


def displacement_step(body, params: dict, terms: dict, w_disp: float, w_lap: float, LtL):
    """Minimise the objective over d alone (pose, betas, transl, scale fixed; pairings fixed).

    terms: name -> (weight, CorrespondenceTerm | PairedPlaneTerm) on posed vertices (V,3);
    priors (w_disp / V) |d|^2 + (w_lap / V) |L d|^2, LtL = L^T L (V,V). Returns (d (V,3),
    info dict with the model decrease and seconds)."""
    V = body.V
    d0 = np.zeros((V, 3)) if params["displacement"] is None else np.asarray(params["displacement"])
    out = body.forward(params["pose"], params["betas"], params["transl"], d0, params["scale"],
                       keep_cache=True)
    verts = out.vertices
    s = out._cache["s"]
    B = s[None, :, None] * out._cache["Mr"]                   # d verts_i / d d_i (V,3,3)
    Hp = sp.csr_matrix((3 * V, 3 * V))
    gp = np.zeros((V, 3))
    for w, term in terms.values():
        if w == 0:
            continue
        C, g = _pair_blocks(term, verts)
        P = _kron3(term.S)
        Hp = Hp + w * (P.T @ _block_diag(2.0 * C) @ P)
        gp += w * g
    Bm = _block_diag(B)
    H = (Bm.T @ Hp @ Bm + (2.0 * w_disp / V) * sp.identity(3 * V)
         + (2.0 * w_lap / V) * sp.kron(LtL, sp.identity(3)))
    g = np.einsum("vba,vb->va", B, gp) + (2.0 * w_disp / V) * d0 + (2.0 * w_lap / V) * (LtL @ d0)
    x, iters = _solve_spd(H.tocsr(), -g.reshape(-1))
    step = x.reshape(V, 3)
    if not np.all(np.isfinite(step)):
        raise RegistrationError("displacement step: the linear solve returned non-finite values")
    model_decrease = -float(g.reshape(-1) @ step.reshape(-1)) * 0.5
    return d0 + step, dict(model_decrease=model_decrease, max_step_m=float(np.abs(step).max()),
                           cg_iterations=iters)
