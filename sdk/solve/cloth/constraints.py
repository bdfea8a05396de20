"""XPBD constraint sets (stretch per edge, dihedral bending per face pair) with two
vectorised projection schemes:

* ``jacobi``: all constraints of a set at once through prebuilt ``scipy.sparse`` gather and
  scatter operators, each vertex's summed correction scaled by ``relaxation / count``
  (averaged Jacobi with over-relaxation).
* ``gauss_seidel``: graph-coloured Gauss-Seidel; constraints of one colour share no vertex,
  so each colour is one gather / compute / indexed-add pass.

Positions are (N,3) float64 metres; ``w`` is the inverse mass (N,) in 1/kg (0 = pinned).
Compliances are XPBD compliances (inverse stiffness) per constraint; the time-step scaling
``alpha / h^2`` is applied here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .topology import colour_constraints, incidence_count

_EPS = 1e-12


def _colour_groups(colour: np.ndarray) -> list[np.ndarray]:
    order = np.argsort(colour, kind="stable")
    bounds = np.searchsorted(colour[order], np.arange(colour.max() + 2))
    return [order[bounds[c]:bounds[c + 1]] for c in range(colour.max() + 1)]


# ----------------------------------------------------------------------------- stretch
class StretchSet:
    """Distance constraints on edges; tension and compression have separate compliances.

    edges (E,2); rest (E,) m; alpha_tension, alpha_compression (E,) m/N.  For
    Gauss-Seidel the edges are stored sorted by colour, so each colour is a contiguous
    slice (views, no gathers of per-edge data inside the loop).
    """

    def __init__(self, edges, rest, alpha_tension, alpha_compression, n_vertices: int,
                 method: str = "jacobi", relaxation: float = 1.5):
        self.n_vertices = n_vertices
        self.method = method
        self.relaxation = relaxation
        E = len(edges)
        order = np.arange(E)
        self._slices = []
        if method == "gauss_seidel" and E:
            colour = colour_constraints(edges, n_vertices)
            order = np.argsort(colour, kind="stable")
            b = np.searchsorted(colour[order], np.arange(colour.max() + 2))
            self._slices = [slice(b[c], b[c + 1]) for c in range(colour.max() + 1)]
        self.edges = np.ascontiguousarray(edges[order])
        self.rest = np.ascontiguousarray(rest[order])
        self.alpha_tension = np.ascontiguousarray(alpha_tension[order])
        self.alpha_compression = np.ascontiguousarray(alpha_compression[order])
        self._i = self.edges[:, 0].copy()
        self._j = self.edges[:, 1].copy()
        r = np.repeat(np.arange(E), 2)
        self._D = sp.csr_matrix((np.tile([1.0, -1.0], E), (r, self.edges.reshape(-1))),
                                shape=(E, n_vertices))
        self.lam = np.zeros(E)
        self._fresh = False              # multipliers known to be zero (set per substep)
        self._h2 = None
        N = n_vertices
        # per colour, one gather index into the flat component-major positions (3N,): the
        # colour's i ends then its j ends, each as x, y, z blocks -> a (2,3,m) view
        self._kk = [np.concatenate([e[sl] + c * N for e in (self._i, self._j) for c in range(3)])
                    for sl in self._slices]

    def __len__(self):
        return len(self.edges)

    def prepare(self, w: np.ndarray):
        """Bind inverse masses (after pins are known)."""
        self._wi, self._wj = w[self._i], w[self._j]
        self._wsum = self._wi + self._wj
        # signed inverse masses per colour (2,1,m): +w_i moves the i end, -w_j the j end
        self._ws = [np.stack([self._wi[sl], -self._wj[sl]])[:, None, :] for sl in self._slices]
        if self.method == "jacobi":
            cnt = np.maximum(incidence_count(self.edges, self.n_vertices), 1.0)
            scale = w * self.relaxation / cnt
            self._S = (sp.diags(scale) @ self._D.T).tocsr()

    def begin_substep(self):
        self.lam[:] = 0.0
        self._fresh = True

    def project(self, x: np.ndarray, h2: float, sweeps: int = 1) -> None:
        """``sweeps`` passes over all edges, in place on x (N,3)."""
        if len(self.edges) == 0:
            return
        if self._h2 != h2:                  # time-step scaled compliances, once per step size
            self._h2 = h2
            self._at = self.alpha_tension * (1.0 / h2)
            self._ac = self.alpha_compression * (1.0 / h2)
        if self.method == "jacobi":
            for _ in range(sweeps):
                d = self._D @ x
                ln = np.sqrt(np.einsum("ij,ij->i", d, d))
                dlam = self._dlam(ln, slice(None))
                x += self._S @ (d * (dlam / np.maximum(ln, _EPS))[:, None])
            return
        # Gauss-Seidel on a flat component-major copy (3N,): one colour at a time, one 1-D
        # gather and one scatter of both ends (vertices are unique within a colour, so the
        # gathered values are still current when written back)
        xf = np.ascontiguousarray(x.T).reshape(-1)
        first, self._fresh = self._fresh, False
        for _ in range(sweeps):
            for sl, kk, ws in zip(self._slices, self._kk, self._ws):
                g = np.take(xf, kk).reshape(2, 3, -1)
                d = g[0] - g[1]
                ln = np.sqrt(np.einsum("ij,ij->j", d, d))
                dl = self._dlam(ln, sl, first)
                ln = np.maximum(ln, _EPS, out=ln)
                np.divide(dl, ln, out=dl)
                d *= dl
                g += d * ws
                xf[kk] = g.reshape(-1)
            first = False
        x[:] = xf.reshape(3, -1).T

    def _dlam(self, ln, sel, first=False):
        """XPBD multiplier increments; ``first``: the multipliers are still zero (the first
        sweep of a substep), which skips their term."""
        C = ln - self.rest[sel]
        alpha = np.where(C > 0, self._at[sel], self._ac[sel])
        lam = self.lam[sel]
        num = -C if first else -C - alpha * lam
        dlam = num / (self._wsum[sel] + alpha + _EPS)
        lam += dlam
        return dlam

    def strain(self, x: np.ndarray) -> np.ndarray:
        """Engineering strain per edge (E,) = length / rest - 1 (edges in stored order)."""
        d = x[self._i] - x[self._j]
        return np.sqrt(np.einsum("ij,ij->i", d, d)) / np.maximum(self.rest, _EPS) - 1.0


# ----------------------------------------------------------------------------- bending
def dihedral_and_gradients(p: np.ndarray):
    """Signed dihedral angle of hinge stencils and its gradient.

    p (H,4,3): hinge vertices p0, p1, wing of face A p2, wing of face B p3.
    Returns (theta (H,), grad (H,4,3), ok (H,) bool).  theta = 0 for a flat hinge; the
    sign tells which way it folds.  Degenerate stencils (zero-area faces) have ok False
    and zero gradient.
    """
    p0, p1, p2, p3 = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    e = p1 - p0
    le = np.sqrt(np.einsum("ij,ij->i", e, e))
    n1 = np.cross(p2 - p0, p2 - p1)
    n2 = np.cross(p3 - p1, p3 - p0)
    q1 = np.einsum("ij,ij->i", n1, n1)
    q2 = np.einsum("ij,ij->i", n2, n2)
    ok = (q1 > _EPS * _EPS) & (q2 > _EPS * _EPS) & (le > _EPS)
    q1s, q2s, les = np.where(ok, q1, 1.0), np.where(ok, q2, 1.0), np.where(ok, le, 1.0)
    u1 = n1 / np.sqrt(q1s)[:, None]
    u2 = n2 / np.sqrt(q2s)[:, None]
    cos = np.einsum("ij,ij->i", u1, u2)
    sin = np.einsum("ij,ij->i", np.cross(u1, u2), e) / les
    theta = np.arctan2(sin, cos)
    a1 = n1 / q1s[:, None]
    a2 = n2 / q2s[:, None]
    eh = e / les[:, None]
    g2 = les[:, None] * a1
    g3 = les[:, None] * a2
    g0 = (np.einsum("ij,ij->i", p2 - p1, eh)[:, None] * a1
          + np.einsum("ij,ij->i", p3 - p1, eh)[:, None] * a2)
    g1 = -(np.einsum("ij,ij->i", p2 - p0, eh)[:, None] * a1
           + np.einsum("ij,ij->i", p3 - p0, eh)[:, None] * a2)
    # the classic formulas give -d(theta)/dp for this sign convention
    grad = -np.stack([g0, g1, g2, g3], axis=1)
    grad *= ok[:, None, None]
    return np.where(ok, theta, 0.0), grad, ok


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _cross(a, b):
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def dihedral_soa(p0, p1, p2, p3):
    """Same as :func:`dihedral_and_gradients` on component-major (3,H) arrays (row-wise
    contiguous arithmetic is ~5x faster in NumPy than (H,3) einsum/cross).
    Returns (theta (H,), grads (4,3,H), ok (H,))."""
    e = p1 - p0
    le = np.sqrt(_dot(e, e))
    d20, d21, d30, d31 = p2 - p0, p2 - p1, p3 - p0, p3 - p1
    n1 = _cross(d20, d21)
    n2 = _cross(d31, d30)
    q1 = _dot(n1, n1)
    q2 = _dot(n2, n2)
    ok = (q1 > _EPS * _EPS) & (q2 > _EPS * _EPS) & (le > _EPS)
    q1 = np.where(ok, q1, 1.0)
    q2 = np.where(ok, q2, 1.0)
    les = np.where(ok, le, 1.0)
    r1, r2 = 1.0 / np.sqrt(q1), 1.0 / np.sqrt(q2)
    cos = _dot(n1, n2) * (r1 * r2)
    sin = _dot(_cross(n1, n2), e) * (r1 * r2 / les)
    theta = np.where(ok, np.arctan2(sin, cos), 0.0)
    a1 = n1 * np.where(ok, 1.0 / q1, 0.0)
    a2 = n2 * np.where(ok, 1.0 / q2, 0.0)
    inv_le = 1.0 / les
    g2 = -le * a1
    g3 = -le * a2
    g0 = -(_dot(d21, e) * inv_le * a1 + _dot(d31, e) * inv_le * a2)
    g1 = _dot(d20, e) * inv_le * a1 + _dot(d30, e) * inv_le * a2
    return theta, np.stack([g0, g1, g2, g3]), ok


@dataclass
class BendSet:
    """Dihedral-angle constraints, one per pair of faces sharing an edge.

    stencils (H,4); rest_angle (H,) rad; alpha (H,) per-hinge compliance (1/(N m)).
    """
    stencils: np.ndarray
    rest_angle: np.ndarray
    alpha: np.ndarray
    n_vertices: int
    method: str = "jacobi"
    relaxation: float = 1.5

    def __post_init__(self):
        H = len(self.stencils)
        # block layout: all p0, then all p1, p2, p3 (so each block is contiguous)
        self._order = np.ascontiguousarray(self.stencils.T).reshape(-1)
        self._groups = []
        if self.method == "gauss_seidel" and H:
            self._groups = [(g, np.ascontiguousarray(self.stencils[g].T).reshape(-1))
                            for g in _colour_groups(colour_constraints(self.stencils,
                                                                       self.n_vertices, seed=1))]

    def __len__(self):
        return len(self.stencils)

    def begin_substep(self):
        self.lam[:] = 0.0

    def prepare(self, w: np.ndarray):
        H = len(self.stencils)
        self.lam = np.zeros(H)
        self._w = w
        self._ws = w[self.stencils].T.copy()                        # (4,H)
        if self.method == "jacobi":
            cnt = np.maximum(incidence_count(self.stencils, self.n_vertices), 1.0)
            scale = w * self.relaxation / cnt
            self._S = sp.csr_matrix((scale[self._order], (self._order, np.arange(4 * H))),
                                    shape=(self.n_vertices, 4 * H))

    def project(self, x: np.ndarray, h2: float) -> None:
        H = len(self.stencils)
        lam = self.lam
        if H == 0:
            return
        xT = np.ascontiguousarray(x.T)
        if self.method == "jacobi":
            # float32 is accurate enough for angles and halves the memory traffic
            P = np.take(xT.astype(np.float32), self._order, axis=1).reshape(3, 4, H)
            corr = self._solve(P, lam, slice(None), h2, weighted=False)      # (4,3,H)
            corr = corr.transpose(1, 0, 2).reshape(3, 4 * H)
            for c in range(3):
                x[:, c] += self._S @ corr[c]
        else:
            for g, order in self._groups:
                m = len(g)
                P = np.take(xT, order, axis=1).reshape(3, 4, m)
                corr = self._solve(P, lam, g, h2, weighted=True)
                # vertices are unique within a colour: a plain indexed add is exact
                xT[:, order] += corr.transpose(1, 0, 2).reshape(3, 4 * m)
            x[:] = xT.T

    def _solve(self, P, lam, sel, h2, weighted):
        theta, grad, ok = dihedral_soa(P[:, 0], P[:, 1], P[:, 2], P[:, 3])   # grad (4,3,H)
        C = _wrap(theta - self.rest_angle[sel])
        ws = self._ws[:, sel]                                               # (4,H)
        gg = grad[:, 0] ** 2 + grad[:, 1] ** 2 + grad[:, 2] ** 2            # (4,H)
        denom = (ws * gg).sum(axis=0)
        alpha = self.alpha[sel] / h2
        dlam = (-C - alpha * lam[sel]) / (denom + alpha + _EPS)
        dlam = np.where(ok & (denom > 0), dlam, 0.0)
        lam[sel] += dlam
        corr = grad * dlam
        if weighted:
            corr = corr * ws[:, None, :]
        return corr

    def angles(self, x: np.ndarray) -> np.ndarray:
        p = x[self.stencils].transpose(1, 2, 0)
        return dihedral_soa(p[0], p[1], p[2], p[3])[0]
