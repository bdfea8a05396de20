"""Cloth-body contact inside one frame: active set, candidate faces, and the per-substep
projection with thickness, capped push-out, friction and inelastic normal response.

Per frame the solver hands over the frame-start projection of every cloth vertex; vertices
within ``band`` of the body become active.  Each substep:

* conservative advancement: an active vertex is tested only when its last known distance to
  the body minus the motion since then could be under the contact thickness.  The motion is
  the vertex's own relative to its body anchor point plus a bound on how far the corners of
  its candidate faces move relative to that anchor (per vertex, so cloth carried along by a
  fast limb is not re-tested for the limb's speed); vertices resting on the body are tested
  every substep, vertices hovering a centimetre away rarely;
* candidate refresh: a tested vertex that slid more than half a sample spacing relative to
  its body anchor since its last search gets new candidate faces from the KD tree;
* exact closest point over the candidates, push-out to the thickness (capped per substep for
  points that were already inside), Coulomb friction on the substep's tangential motion
  relative to the body point, and the velocity bookkeeping (see ``apply``);
* certified winner: the test over all candidates is only needed when the winner can change.
  After a full test a vertex keeps its ``k_near`` nearest candidates and its distance to the
  next one.  Distance to a triangle is 1-Lipschitz in the point and in the triangle's
  corners, and unchanged when both move by the same vector; so that distance, minus the
  vertex's motion since then relative to the motion of its body anchor point, minus the
  accumulated motion of the candidates' corners relative to that same anchor motion, bounds
  every other candidate from below.  A vertex nearer than that to one of its near candidates
  is tested against those alone, which gives the full test's answer bit for bit (ties
  resolve in the same column order); the others get the full test and a new bound.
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

    def __init__(self, opts, mu_s, mu_k, free, k_sub: int, k_near: int = 2):
        self.o = opts
        self.mu_s, self.mu_k, self.free = mu_s, mu_k, free
        self.k_sub = k_sub
        # candidates tested every substep; the other ones only when their distance bound
        # says they might win (two, because the two faces beside an edge tie for every point
        # whose closest point is on that edge: with one such points always need a full test)
        self.k_near = k_near
        self.n_refresh = 0
        self.n_tests = 0
        self.n_full_total = 0        # tests that had to try every candidate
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
        # winner certificates; the frame-start query was a full test of every candidate
        n = len(a)
        kn = min(self.k_near, self.cand.shape[1])
        self.near = np.zeros((n, kn), np.int64)      # nearest candidate columns, in column order
        self.other = np.zeros(n)                     # distance to the nearest other candidate
        self.p_ref = np.zeros((n, 3))                # where that was measured
        self.ref_acc = np.zeros((n, 3))              # anchor motion since then
        self.body_acc = np.zeros(n)                  # bound on corner motion relative to it
        self.dBsT = None
        self.ref_step = np.zeros((n, 3))             # anchor motion per substep
        self.body_bound = np.zeros(n)                # corner motion relative to it per substep
        self._set_full(np.arange(n), x[a], pr0.cand_sub_d2[a])

    def begin_substeps(self, dBsT):
        """Bind the body's motion per substep, dBsT (3,V) (None when static), once the frame's
        substep count is known."""
        self.dBsT = dBsT
        if dBsT is not None:
            self._bound_rows(np.arange(len(self.act)))

    def _bound_rows(self, rows):
        """Per-substep motion of each row's body anchor point and a bound on how far any
        corner of its candidate faces moves relative to it."""
        if self.dBsT is None or len(rows) == 0:
            return
        ref = interp_T(self.dBsT, self.topo.faces[self.anc_f[rows]], self.anc_b[rows])
        fv = self.topo.faces[self.cand[rows]].reshape(len(rows), -1)    # (R,3K)
        d = np.take(self.dBsT, fv, axis=1) - ref.T[:, :, None]          # (3,R,3K)
        self.ref_step[rows] = ref
        self.body_bound[rows] = np.sqrt((d * d).sum(0).max(1))

    def _set_full(self, rows, p, d2):
        """Record a full candidate test of ``rows`` (active-set rows) at positions p (R,3) with
        squared distances d2 (R,K) to their candidates: the k_near nearest distinct faces and
        the distance to the nearest face beyond them."""
        c = self.cand[rows]
        K, kn = c.shape[1], self.near.shape[1]
        # a column repeating a face of an earlier column is the same test: leave it out
        dup = np.zeros(c.shape, bool)
        for j in range(1, K):                       # loop over candidate columns (<= 32)
            dup[:, j] = np.any(c[:, :j] == c[:, j:j + 1], axis=1)
        d2 = np.where(dup, np.inf, d2)
        order = np.argsort(d2, axis=1, kind="stable")
        # the nearest columns in column order, so that ties resolve as in the full test
        self.near[rows] = np.sort(order[:, :kn], axis=1)
        self.other[rows] = (np.sqrt(np.take_along_axis(d2, order[:, kn:kn + 1], 1)[:, 0])
                            if K > kn else np.inf)
        self.p_ref[rows] = p
        self.ref_acc[rows] = 0.0
        self.body_acc[rows] = 0.0

    def apply(self, xp, x, x_old, BsT, dBsT, ns, t1: float, moving: bool):
        """One substep, in place on xp (N,3).  x: positions at the substep start; x_old: the
        reference for the velocity update (x plus the carried motion), may be replaced by a
        copy.  BsT (3,V) body now, dBsT (3,V) its motion this substep (None when static),
        ns (V,3) body normals now.
        Returns (x_old, contact) with contact = (vertex ids, normals, body displacement) of
        the vertices pushed this substep, or None."""
        o = self.o
        a = self.act
        if len(a) == 0:
            return x_old, None
        da = xp[a] - x[a]
        if self.dBsT is not None:
            # motion relative to the body anchor; the candidates' corners move at most
            # body_bound relative to that
            da -= self.ref_step
            self.safe -= np.sqrt(np.einsum("ij,ij->i", da, da)) + self.body_bound
            self.body_acc += self.body_bound
            self.ref_acc += self.ref_step
        else:
            self.safe -= np.sqrt(np.einsum("ij,ij->i", da, da))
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
            q = xp[a[sl]]
            if moving:
                # the search tree holds the body at the frame's start or end, up to half a frame
                # away from now: search from the point carried along with its anchor to then
                q = q + interp_T(surf.vertices_T, topo.faces[self.anc_f[sl]], self.anc_b[sl]) \
                    - anc[stale]
            c_new, _ = surf.candidates(q, o.k_candidates, 2 * o.k_candidates, np.inf)
            pq = project(xp[a[sl]], c_new, topo, Bs, ns, BsT)
            self.cand[sl] = pq.nearest_candidates(c_new, self.cand.shape[1])
            self.x_q[sl] = xp[a[sl]]
            self.anc_f[sl], self.anc_b[sl], self.anc_q[sl] = pq.face, pq.bary, pq.closest
            self.n_refresh += len(sl)
            self._set_full(sl, xp[a[sl]], pq.nearest_d2(c_new, self.cand.shape[1]))
            self._bound_rows(sl)
        pr = self._project(xp, ids, loc, BsT, ns)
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

    def _project(self, xp, ids, loc, BsT, ns):
        """Closest body point of the tested vertices ids (active rows loc): every row against
        its near candidates; the rows that bound cannot certify against all of them."""
        p = xp[ids]
        topo, Bs = self.topo, BsT.T
        near = np.take_along_axis(self.cand[loc], self.near[loc], 1)
        pr = project(p, near, topo, Bs, ns, BsT)
        rel = p - self.p_ref[loc] - self.ref_acc[loc]
        lower = self.other[loc] - np.sqrt(np.einsum("ij,ij->i", rel, rel)) - self.body_acc[loc]
        redo = np.nonzero(~(np.sqrt(pr.cand_d2.min(axis=1)) < lower))[0]
        if len(redo):
            rows = loc[redo]
            pf = project(p[redo], self.cand[rows], topo, Bs, ns, BsT)
            self._set_full(rows, p[redo], pf.cand_d2)
            self.n_full_total += len(redo)
            for k in ("face", "bary", "closest", "dist", "normal"):
                getattr(pr, k)[redo] = getattr(pf, k)
        pr.cand_d2 = None
        return pr
