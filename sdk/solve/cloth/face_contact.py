"""Contact of long cloth faces with the body: sample points between the vertices.

Body contact keeps cloth *vertices* a thickness outside the body, but a face whose edges are
several times the mesh's typical edge is flat between its corners and cuts a chord through
any curved body part it lies on (sag ~ L^2 / 8R: 5 mm for a 6 cm edge on a 9 cm limb). Such
faces are common in real garment meshes (seam strips, darts, hems triangulated as slivers):
they were every clipped face of the demo (46 faces, 4-7x the median edge) and of the corpus
garments measured (202-250 faces a garment).

:class:`FaceSamples` places points along every long rest edge (one per median edge length)
and inside faces whose every edge is long (their level-n barycentric grid), each a fixed blend
of two or three vertices. Each substep :class:`FaceContact` projects the points near the body
onto it (the same exact closest point over candidate faces as vertex contact) and moves the
blend's vertices so that the point comes back to ``thickness`` outside (each vertex by the
weight-averaged move of the points it carries). The part of a push that undoes a violation
already there at the substep's start gives the cloth no speed, as for vertex contact. Metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .collider import project

#: rest edges longer than this x the median rest edge get contact samples (0 = off)
LONG_EDGE_FACTOR = 2.5
EDGE_SPACING = 1.0  # median rest edges between samples
_MAX_LEVEL = 8      # samples per long edge at most _MAX_LEVEL - 1


@dataclass(frozen=True)
class FaceSamples:
    """Contact sample points as blends of cloth vertices: vid (S,3) vertex ids, w (S,3)
    weights summing to 1 (unused slots weight 0)."""
    vid: np.ndarray
    w: np.ndarray

    @classmethod
    def build(cls, faces, edges, rest_lengths, face_lengths,
              factor: float = LONG_EDGE_FACTOR) -> "FaceSamples | None":
        """Samples of the long edges (rest length > ``factor`` x median) and of the faces whose
        every edge is long; None when there are none. faces (F,3), edges (E,2) sorted pairs,
        rest_lengths (E,) m, face_lengths (F,3) m: the rest length of each face's edges."""
        L = np.asarray(rest_lengths, np.float64)
        if factor <= 0 or len(L) == 0:
            return None
        med = float(np.median(L))
        long_e = L > factor * med
        if not long_e.any():
            return None
        vid, w = [], []
        # along each long edge: a point every EDGE_SPACING median lengths, corners excluded
        e = edges[long_e]
        n = np.minimum(np.ceil(L[long_e] / (EDGE_SPACING * med)).astype(np.int64), _MAX_LEVEL)
        for k in np.unique(n[n > 1]):                   # loop over levels (<= _MAX_LEVEL)
            ek = e[n == k]
            t = np.arange(1, k) / k
            vid.append(np.repeat(np.stack([ek[:, 0], ek[:, 1], ek[:, 0]], 1), len(t), 0))
            w.append(np.tile(np.stack([1 - t, t, np.zeros_like(t)], 1), (len(ek), 1)))
        # inside faces whose every edge is long (a sliver's inside is never farther from its
        # long edges than its short edge): the interior of the face's level-n grid
        f = np.asarray(faces, np.int64)
        Lmin, Lmax = face_lengths.min(1), face_lengths.max(1)
        lf = np.nonzero(Lmin > factor * med)[0]
        nf = np.minimum(np.ceil(Lmax[lf] / (EDGE_SPACING * med)).astype(np.int64), _MAX_LEVEL)
        for k in np.unique(nf[nf > 2]):                 # loop over levels (<= _MAX_LEVEL)
            fk = f[lf[nf == k]]
            g = np.array([(i, j, k - i - j) for i in range(1, k) for j in range(1, k - i)], np.float64) / k
            vid.append(np.repeat(fk, len(g), 0))
            w.append(np.tile(g, (len(fk), 1)))
        if not vid:
            return None
        vid = np.concatenate(vid).astype(np.int64)
        w = np.concatenate(w)
        return cls(vid, w)

    def __len__(self):
        return len(self.vid)

    def points(self, x, rows=None) -> np.ndarray:
        """Sample positions (S,3) (or of ``rows``) for cloth positions x (N,3)."""
        vid, w = (self.vid, self.w) if rows is None else (self.vid[rows], self.w[rows])
        return (x[vid] * w[:, :, None]).sum(1)


class FaceContact:
    """Per-frame state of the sample contact. thickness m (kept between a sample point and
    the skin), max_pushout m per substep for points already inside, free (N,) bool."""

    def __init__(self, samples: FaceSamples, thickness: float, max_pushout: float, free):
        self.s = samples
        self.thickness = thickness
        self.max_pushout = max_pushout
        self.free = free
        self.n_pushes = 0
        self.n_tests = 0
        # substeps each point has stayed inside despite its capped push: the cap grows with
        # it (as for vertex contact), so the cloth's stretch cannot hold a face in the body
        self.stuck = np.zeros(len(samples))

    def begin_frame(self, pr0, x, band: float, body_step: float):
        """pr0: the frame-start query of all sample points (step._query) at cloth positions x;
        the points within ``band`` of the body can be tested in the frame's substeps;
        body_step: m, the most any body vertex moves in one substep of the frame."""
        self.x_seen = x.copy()                     # the cloth when the bounds were last updated
        self.act = np.nonzero(pr0.dist < band)[0]
        self.cand = pr0.cand_sub[self.act]
        self.gap = pr0.dist[self.act].copy()       # distance at the last test
        self.safe = self.gap.copy()                # lower bound of the distance now
        self.body_step = body_step

    def apply(self, xp, x, x_old, topo, BsT, ns):
        """One substep in place on xp (N,3); x: positions at the substep start, x_old the
        velocity reference (may be replaced by a copy; returned). Only points whose distance
        bound (last distance minus their own and the body's motion since) is under the
        thickness are tested."""
        if len(self.act) == 0:
            return x_old
        s, a = self.s, self.act
        d = xp - self.x_seen
        self.safe -= np.sqrt(np.einsum("ij,ij->i", d, d))[s.vid[a]].max(1) + self.body_step
        # from here on: the pushes below (and every later move) count in the next bound
        self.x_seen = xp.copy()
        loc = np.nonzero(self.safe <= self.thickness)[0]
        if len(loc) == 0:
            return x_old
        rows = a[loc]
        self.n_tests += len(loc)
        pr = project(s.points(xp, rows), self.cand[loc], topo, BsT.T, ns, BsT)
        pen = self.thickness - pr.dist
        self.stuck[rows] = np.where(pr.dist < 0, self.stuck[rows] + 1, 0)
        g_last = self.gap[loc]
        self.gap[loc] = self.safe[loc] = pr.dist
        hit = np.nonzero(pen > 0)[0]
        if len(hit) == 0:
            return x_old
        self.n_pushes += len(hit)
        # shallow dips (the usual sag between corners) are undone at once, deep crossings a
        # millimetre a substep
        cap = self.thickness + self.max_pushout * (1.0 + 0.1 * self.stuck[rows[hit]])
        push = np.where(g_last[hit] < 0, np.minimum(pen[hit], cap), pen[hit])
        pre = np.clip(self.thickness - g_last[hit], 0.0, push)
        nrm = pr.normal[hit]
        dx, ids = self._spread(rows[hit], nrm * push[:, None], len(xp))
        if len(ids) == 0:
            return x_old
        xp[ids] += dx
        if x_old is x:
            x_old = x.copy()
        x_old[ids] += self._spread(rows[hit], nrm * pre[:, None], len(xp))[0]
        return x_old

    def _spread(self, rows, d, n):
        """Vertex moves for point moves d (R,3) of sample ``rows``: each vertex moves by the
        weight-averaged moves its points need (exact for one point, and for points along a
        face that all need the same lift; a least-norm share per point would leave every
        point of a uniformly sunk edge short of the surface). (moves (K,3), free ids (K,))."""
        vid, w = self.s.vid[rows].reshape(-1), self.s.w[rows].reshape(-1)
        acc = np.zeros((n, 3))
        for c in range(3):
            acc[:, c] = np.bincount(vid, weights=w * np.repeat(d[:, c], 3), minlength=n)
        wsum = np.bincount(vid, weights=w, minlength=n)
        ids = np.nonzero((wsum > 0) & self.free)[0]
        return acc[ids] / wsum[ids, None], ids
