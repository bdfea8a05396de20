"""Cloth-body contact inside one frame: active set, candidate faces, and the per-substep
projection with thickness, capped push-out, friction and inelastic normal response.

Per frame the solver hands over the frame-start projection of every cloth vertex; vertices
within ``band`` of the body become active.  Each substep:

* conservative advancement: an active vertex is tested only when its last known distance to
  the body minus the motion since then (its own plus the body's uncarried motion) could be
  under the contact thickness; vertices resting on the body are tested every substep,
  vertices hovering a centimetre away every few;
* candidate refresh: a tested vertex that slid more than half a sample spacing relative to
  its body anchor since its last search gets new candidate faces from the KD tree;
* exact closest point over the candidates, push-out to the thickness (capped per substep for
  points that were already inside), Coulomb friction on the substep's tangential motion
  relative to the body point, and the velocity bookkeeping (see ``apply``).
"""
from __future__ import annotations

import numpy as np

from .collider import SurfaceFrame, SurfaceTopology, project

_EPS = 1e-12


def interp_T(BT: np.ndarray, fv: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Barycentric points (M,3) on a component-major body BT (3,V); fv (M,3), bary (M,3)."""
    out = np.take(BT, fv[:, 0], axis=1) * bary[:, 0]
    out += np.take(BT, fv[:, 1], axis=1) * bary[:, 1]
    out += np.take(BT, fv[:, 2], axis=1) * bary[:, 2]
    return out.T


class BodyContact:
    """Contact state of one frame.  mu_s, mu_k (N,) friction; free (N,) bool (not pinned)."""

    def __init__(self, opts, mu_s, mu_k, free, k_sub: int):
        self.o = opts
        self.mu_s, self.mu_k, self.free = mu_s, mu_k, free
        self.k_sub = k_sub
        self.n_refresh = 0
        self.n_tests = 0
        # substeps each vertex has stayed inside despite its capped push-out: the cap grows
        # with it, so taut cloth pulling the vertex back cannot hold it inside for ever
        self.stuck = np.zeros(len(free))

    def begin_frame(self, topo: SurfaceTopology, start: SurfaceFrame, end: SurfaceFrame,
                    x, pr0, band: float):
        self.topo, self.start, self.end = topo, start, end
        self.act = np.nonzero(pr0.dist < band)[0]
        a = self.act
        self.cand = pr0.cand_sub[a]
        self.x_q = x[a].copy()                       # where candidates were last searched
        self.anc_f, self.anc_b = pr0.face[a].copy(), pr0.bary[a].copy()
        self.anc_q = pr0.closest[a].copy()           # the body point there, at that time
        self.gap = pr0.dist.copy()                   # (N,) distance after the last test
        self.safe = pr0.dist[a].copy()               # lower bound of the current distance

    def apply(self, xp, x, x_old, BsT, dBsT, ns, t1: float, body_step: float, moving: bool):
        """One substep, in place on xp (N,3).  x: positions at the substep start; x_old: the
        reference for the velocity update (x plus the carried motion), may be replaced by a
        copy.  BsT (3,V) body now, dBsT (3,V) its motion this substep (None when static),
        ns (V,3) body normals now, body_step: bound on the body's uncarried motion per substep.
        Returns (x_old, contact) with contact = (vertex ids, normals, body displacement) of
        the vertices pushed this substep, or None."""
        o = self.o
        a = self.act
        if len(a) == 0:
            return x_old, None
        move = np.sqrt(np.einsum("ij,ij->i", xp[a] - x[a], xp[a] - x[a]))
        self.safe -= move + body_step
        loc = np.nonzero(self.safe <= o.body_thickness)[0]
        if len(loc) == 0:
            return x_old, None
        ids = a[loc]
        self.n_tests += len(loc)
        topo = self.topo
        # refresh candidates of tested vertices that slid away from their anchor
        anc = interp_T(BsT, topo.faces[self.anc_f[loc]], self.anc_b[loc]) if moving \
            else self.anc_q[loc]
        dr = (xp[ids] - self.x_q[loc]) - (anc - self.anc_q[loc])
        stale = np.nonzero(np.einsum("ij,ij->i", dr, dr) > (0.5 * o.sample_spacing) ** 2)[0]
        if len(stale):
            Bs = BsT.T
            sl = loc[stale]
            surf = self.start if t1 < 0.5 else self.end
            c_new, _ = surf.candidates(xp[a[sl]], o.k_candidates, 2 * o.k_candidates,
                                       np.inf)
            pq = project(xp[a[sl]], c_new, topo, Bs, ns, BsT)
            self.cand[sl] = pq.nearest_candidates(c_new, self.cand.shape[1])
            self.x_q[sl] = xp[a[sl]]
            self.anc_f[sl], self.anc_b[sl], self.anc_q[sl] = pq.face, pq.bary, pq.closest
            self.n_refresh += len(sl)
        pr = project(xp[ids], self.cand[loc], topo, BsT.T, ns, BsT)
        pen = o.body_thickness - pr.dist
        hit = (pen > 0) & self.free[ids]
        g_last = self.gap[ids]
        self.gap[ids] = pr.dist
        self.safe[loc] = pr.dist
        if not np.any(hit):
            return x_old, None
        ia = ids[hit]
        g0 = g_last[hit]                  # distance after the previous test of the vertex
        cap = o.max_pushout * (1.0 + 0.1 * self.stuck[ia])
        push = np.where(g0 < 0, np.minimum(pen[hit], cap), pen[hit])
        nrm = pr.normal[hit]
        xp[ia] += nrm * push[:, None]
        # friction: tangential motion relative to the body point this substep
        if moving and dBsT is not None:
            dBc = interp_T(dBsT, topo.faces[pr.face[hit]], pr.bary[hit])
        else:
            dBc = np.zeros((len(ia), 3))
        rel = xp[ia] - x[ia] - dBc
        tan = rel - nrm * np.einsum("ij,ij->i", rel, nrm)[:, None]
        tl = np.sqrt(np.einsum("ij,ij->i", tan, tan))
        stick = tl < self.mu_s[ia] * push
        scale = np.where(stick, 1.0, np.minimum(self.mu_k[ia] * push / np.maximum(tl, _EPS), 1.0))
        xp[ia] -= tan * scale[:, None]
        # the part of the push that undoes a violation already present at the start of the
        # substep moves the cloth without giving it speed (otherwise resolving an overlap
        # launches the cloth off the body)
        pre = np.clip(o.body_thickness - g0, 0.0, push)
        if x_old is x:
            x_old = x.copy()
        x_old[ia] += nrm * pre[:, None]
        after = pr.dist[hit] + push
        self.gap[ia] = after
        self.safe[loc[hit]] = after
        self.stuck[ia] = np.where(after < 0, self.stuck[ia] + 1, 0)
        return x_old, (ia, nrm, dBc)
