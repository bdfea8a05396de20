"""Loss terms of the registration. Each term maps the posed proxy vertices (V,3) — and for priors
the parameters — to a scalar and its gradient. Distances are metres; every data term is a
weighted *mean* of squared metres, so weights are comparable across meshes of any size.

Terms that pair points with triangles keep the pairing (which triangle) fixed for one inner
solve and re-project onto it at every evaluation, which keeps the objective smooth; the outer
loop of the fit refreshes the pairings (ICP-style).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp



def bary_matrix(faces: np.ndarray, face_id: np.ndarray, bary: np.ndarray, n_vertices: int):
    """Sparse (M,V) S with S @ vertices = the surface points (face_id, bary)."""
    f = np.asarray(faces)[np.asarray(face_id, dtype=np.int64)]          # (M,3)
    M = len(f)
    rows = np.repeat(np.arange(M), 3)
    return sp.csr_matrix((np.asarray(bary, dtype=np.float64).reshape(-1), (rows, f.reshape(-1))),
                         shape=(M, n_vertices))


def robust(e: np.ndarray, sigma: float | None):
    """Geman-McClure on squared residuals e: rho = s^2 e / (s^2 + e), returns (rho, drho/de).
    sigma None = plain least squares."""
    if sigma is None:
        return e, np.ones_like(e)
    s2 = sigma * sigma
    den = s2 + e
    return s2 * e / den, (s2 / den) ** 2


def _scatter_rows(idx: np.ndarray, g: np.ndarray, V: int) -> np.ndarray:
    """Sum rows g (M,3) into a (V,3) array at idx (M,) (repeated indices add up)."""
    return np.stack([np.bincount(idx, weights=g[:, c], minlength=V) for c in range(3)], axis=1)


@dataclass
class CorrespondenceTerm:
    """Known pairs: proxy surface point (face_id, bary) <-> target point. Robust (Geman-McClure,
    scale ``sigma`` m) and confidence-weighted mean of squared distances.

    ``axis_weight`` (3,) weighs the squared x, y, z residuals (None = 1, 1, 1): a box-mesh
    garment's flat panels fix the heights of the parts they cover but not the body's girth, so
    its fit constrains mostly y (see GarmentFitOptions.box_mesh)."""
    S: sp.csr_matrix            # (M,V)
    targets: np.ndarray         # (M,3)
    weight: np.ndarray          # (M,)
    sigma: float | None = None
    axis_weight: np.ndarray | None = None

    def __call__(self, verts):
        r = self.S @ verts - self.targets
        ra = r if self.axis_weight is None else r * np.asarray(self.axis_weight, np.float64)
        e = np.einsum("ij,ij->i", r, ra)
        rho, drho = robust(e, self.sigma)
        W = self.weight.sum()
        val = float(self.weight @ rho / W)
        g = (self.weight * drho * 2.0 / W)[:, None] * ra
        return val, self.S.T @ g

    def residuals(self, verts):
        return np.linalg.norm(self.S @ verts - self.targets, axis=1)


@dataclass
class PairedPlaneTerm:
    """One ICP round's point-to-surface pairs, linearised at pairing time: proxy points
    P = S @ verts (S fixed: a vertex selection for s2b, the barycentrics of the closest proxy
    point for b2s) against fixed target points c with fixed unit directions n (the direction of
    the closest-point offset at pairing, i.e. the distance gradient; the face normal when the
    offset is ~0):  e = ((P - c)·n)^2 + mu |P - c|^2, weighted mean.

    At pairing time e equals the squared exact point-to-triangle distance (mu=0 part) and has
    its gradient; the normal part lets surfaces slide along each other between re-pairings,
    which converges much faster than point-to-point ICP. The outer loop re-pairs."""
    S: sp.csr_matrix            # (M,V)
    targets: np.ndarray         # (M,3)
    normals: np.ndarray         # (M,3)
    weight: np.ndarray          # (M,)
    mu: float = 0.1

    def __call__(self, verts):
        r = self.S @ verts - self.targets
        rn = np.einsum("ij,ij->i", r, self.normals)
        e = rn * rn + self.mu * np.einsum("ij,ij->i", r, r)
        W = max(self.weight.sum(), 1e-12)
        val = float(self.weight @ e / W)
        g = (2.0 * self.weight / W)[:, None] * (rn[:, None] * self.normals + self.mu * r)
        return val, self.S.T @ g


def pairing_directions(p: np.ndarray, q: np.ndarray, face_normal: np.ndarray,
                       tol: float = 1e-5) -> np.ndarray:
    """Unit directions (M,3) of the offsets p - q; the face normal where |p - q| < tol."""
    d = p - q
    ln = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(ln > tol, d / np.maximum(ln, 1e-300), face_normal)


def selection_matrix(idx: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Sparse (M,V) rows picking vertices idx."""
    M = len(idx)
    return sp.csr_matrix((np.ones(M), (np.arange(M), np.asarray(idx))), shape=(M, n_vertices))


@dataclass
class OutsidePenaltyTerm:
    """Keeps proxy vertices ``idx`` behind the planes of their paired garment faces: penalty
    mean(relu((p - a)·n + margin)^2) over the pairs, n the outward unit normal, a a corner.
    The plane distance (not the distance to the triangle) keeps the term C1 and well defined on
    open garments."""
    idx: np.ndarray
    anchor: np.ndarray           # (M,3) a point of each paired face
    normal: np.ndarray           # (M,3) outward unit normals
    margin: float = 0.002

    def signed(self, verts):
        return np.einsum("ij,ij->i", verts[self.idx] - self.anchor, self.normal)

    def __call__(self, verts):
        viol = np.maximum(self.signed(verts) + self.margin, 0.0)
        n = max(len(self.idx), 1)
        val = float(np.sum(viol ** 2) / n)
        return val, _scatter_rows(self.idx, (2.0 * viol / n)[:, None] * self.normal, len(verts))


@dataclass
class PointsBehindTerm:
    """Moves proxy surface points P = S @ verts back behind fixed cloth points that the proxy
    has swallowed: mean(relu((P - a)·n + margin)^2), a the cloth point, n the proxy's outward
    unit normal at pairing (a negative margin lets a point sit that deep before it costs). The
    garment-side twin of :class:`OutsidePenaltyTerm`: it sees cloth the proxy passes through
    where no proxy vertex is in front of a garment face (a cuff or a hem ring the arm or leg runs
    through, next to the open edges that term skips)."""
    S: sp.csr_matrix             # (M,V) barycentrics of the closest proxy points
    anchor: np.ndarray           # (M,3) cloth points
    normal: np.ndarray           # (M,3) outward unit normals of the proxy there
    margin: float = 0.002
    n_deep: int = 0              # of them, how many are deeper than the fit's touch tolerance

    def __call__(self, verts):
        viol = np.maximum(np.einsum("ij,ij->i", self.S @ verts - self.anchor, self.normal) + self.margin, 0.0)
        n = max(len(self.anchor), 1)
        return float(np.sum(viol ** 2) / n), self.S.T @ ((2.0 * viol / n)[:, None] * self.normal)


@dataclass
class LaplacianPreservationTerm:
    """Rotation-invariant smoothness of the posed surface: mean over vertices of
    (|L v_posed| - |L v_rest|)^2 with L the uniform Laplacian. It penalises the creases and
    candy-wrapper collapses LBS makes at strongly bent joints (our reading of the paper's L_lap
    for the parametric fit, where there is no displacement to smooth)."""
    L: sp.csr_matrix
    rest_norm: np.ndarray        # (V,) |L v_rest|

    def __call__(self, verts):
        dl = self.L @ verts
        n = np.linalg.norm(dl, axis=1)
        diff = n - self.rest_norm
        V = len(verts)
        val = float(np.sum(diff ** 2) / V)
        coef = np.where(n > 1e-12, 2.0 * diff / np.maximum(n, 1e-12), 0.0) / V
        return val, self.L.T @ (coef[:, None] * dl)


def displacement_laplacian(L: sp.csr_matrix, LtL: sp.csr_matrix, d: np.ndarray):
    """mean_i |(L d)_i|^2 and its gradient w.r.t. d (V,3)."""
    Ld = L @ d
    V = len(d)
    return float(np.sum(Ld * Ld) / V), (2.0 / V) * (LtL @ d)
