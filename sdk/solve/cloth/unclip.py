"""The final face-level clean-up: cloth triangles that cut through the character between corners.

The solver keeps cloth *vertices* ``body_thickness`` off the character, and long faces get
contact points of their own (``face_contact.py``).  A sharp feature (a robot's box edge or
corner, a thin cylinder) still passes through regular triangles between their corners: on the
corpus's box-and-cylinder robots 2-6 % of the garment's faces did, with no cloth vertex inside.
After the last frame, :func:`unclip` tests the same 7 points per face as the viewer-level
metric (``sdk.metrics.face_samples``) against the character's winding number and moves the
corners of every face with a point inside so that point lands ``margin`` outside, along the
way to its closest surface point (the point-triangle projection with the body point fixed:
corner i moves by ``b_i / sum(b^2)`` of the correction).  Rounds repeat on the faces touching
moved corners; a move that would put its corner inside is not taken, so no cloth vertex goes
in.  Lengths in metres.

The winding number alone decides "inside" here (|w| > 1/2: parts wound inwards count too).
Cloth that only the voxel enclosure rule calls inside sits in crevices walled in by parts
along the grid rays, outside every part; its closest surface point leads deeper into the crevice,
so it is left alone.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .step import capped_offsets

#: m: where a face's sample point ends, outside the character surface
UNCLIP_MARGIN = 0.0015
#: rounds of test-and-move (each tests only the faces next to the corners moved last round)
UNCLIP_ROUNDS = 8
#: the farthest a corner moves over all rounds, x its longest edge (at most the mesh's median
#: longest edge): a chord across a right-angled edge cuts at most ~0.35 of its length into it; a
#: face that needs more is through the body, not across an edge of it (on the corpus's jacket on
#: the big-headed character, uncapped corners of a few long faces went 57 mm and made a spike)
UNCLIP_MAX_MOVE = 0.5


@dataclass
class CharacterIndex:
    """What :func:`unclip` reads of the character mesh (vertices (V,3) m, faces (F,3)): its
    winding-number and closest-point indices and, on a closed surface, its segment index."""

    vertices: np.ndarray
    faces: np.ndarray
    winding: object
    surface: object
    segments: object | None

    @classmethod
    def build(cls, vertices, faces, closed: bool) -> "CharacterIndex":
        from ...geometry import SegmentIndex, SurfaceIndex, WindingIndex

        V, F = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
        return cls(V, F, WindingIndex.build(V, F), SurfaceIndex.build(V, F),
                   SegmentIndex.build(V, F) if closed else None)

    def matches(self, vertices, faces, closed: bool) -> bool:
        return ((self.segments is not None) == closed and np.array_equal(self.vertices, vertices)
                and np.array_equal(self.faces, faces))


class IndexMemo:
    """The clean-up indices of the last character mesh asked for, kept while that mesh is the
    one asked for (compared by content, so a changed mesh is rebuilt, never read stale)."""

    def __init__(self):
        self._last = None

    def get(self, vertices, faces, closed: bool) -> CharacterIndex:
        if self._last is None or not self._last.matches(vertices, faces, closed):
            self._last = CharacterIndex.build(vertices, faces, closed)
        return self._last

    def built(self, vertices, faces) -> CharacterIndex | None:
        """The kept index if it is of this closed mesh, else None (nothing is built)."""
        last = self._last
        return last if last is not None and last.matches(vertices, faces, True) else None


@dataclass
class UnclipReport:
    """faces_before / faces_after: faces with a sample point inside (winding number) before and
    after; rounds: rounds of moves; vertices_moved; max_move_m (the farthest a corner went)."""

    faces_before: int
    faces_after: int
    rounds: int
    vertices_moved: int
    max_move_m: float

    def to_dict(self) -> dict:
        return asdict(self)


def unclip(x, faces, winding, surface, movable=None, margin: float = UNCLIP_MARGIN,
           rounds: int = UNCLIP_ROUNDS, max_move: float = UNCLIP_MAX_MOVE, segments=None):
    """Move cloth corners so no face sample point is inside the character.

    x (N,3) m cloth positions (not modified); faces (F,3); winding: the character's
    :class:`sdk.geometry.WindingIndex`; surface: its :class:`sdk.geometry.SurfaceIndex`;
    movable (N,) bool (hard-pinned corners stay; default all); max_move: a corner's farthest
    move, x the longest edge of its faces (at most the median face's); segments: the
    character's :class:`sdk.geometry.SegmentIndex` when it is one closed surface (a sample
    point then takes its nearest tested corner's answer where nothing lies between them: the
    same answers, fewer winding numbers).  Returns (x (N,3), UnclipReport).
    """
    x = np.array(x, dtype=np.float64)
    F = np.asarray(faces, np.int64)
    n = len(x)
    can = np.ones(n, bool) if movable is None else np.asarray(movable, bool)
    reach = np.linalg.norm(x[F] - np.roll(x[F], 1, axis=1), axis=2).max(axis=1)
    cap = np.zeros(n)
    np.maximum.at(cap, F.ravel(), np.repeat(max_move * np.minimum(reach, np.median(reach)), 3))
    tested = np.ones(len(F), bool)
    clipped = np.zeros(len(F), bool)
    d = surface.query(x)[0]
    # corners known to be outside bound their faces' points; the few the solver leaves inside
    # (and the far ones, untested) do not
    known = d < reach.max(initial=0.0)
    out = known.copy()
    out[out] = ~winding.beyond(x[out], 0.5, absolute=True)
    start = x.copy()
    first = done = 0
    for k in range(rounds + 1):
        near = np.nonzero(tested & (d[F].min(axis=1) < reach))[0]
        S, inside = _inside_samples(x, d, out, F[near], winding, segments, known)
        clipped[tested] = False
        clipped[near] = inside.any(axis=1)
        first = int(clipped.sum()) if k == 0 else first
        if k == rounds or not clipped[near].any():
            break
        done = k + 1
        step, ids = _corner_steps(S, F[near], inside, surface, margin, n, can)
        new = start[ids] + capped_offsets(x[ids] + step - start[ids], cap[ids])
        ok = ~winding.beyond(new, 0.5, absolute=True) & np.any(new != x[ids], axis=1)
        x[ids[ok]] = new[ok]
        d[ids[ok]] = surface.query(new[ok])[0]
        out[ids[ok]] = True
        known[ids[ok]] = True
        changed = np.zeros(n, bool)
        changed[ids[ok]] = True
        tested = changed[F].any(axis=1)
        if not tested.any():
            break
    moved = np.linalg.norm(x - start, axis=1)
    return x, UnclipReport(first, int(clipped.sum()), done, int((moved > 0).sum()), float(moved.max(initial=0.0)))


def _inside_samples(x, d, out, fv, winding, segments=None, known=None):
    """Sample points (K,7,3) of the faces with corners fv (K,3), and which are inside (K,7).

    Only points that may be inside go to the (costly) winding number: distance to the surface
    is 1-Lipschitz, so a point nearer a corner outside the character (``out``) than that
    corner's distance d to the surface is on the corner's side of it.  d comes from the
    closest-point index, exact only up to its sample spacing, so the balls are shrunk (5 % and
    0.1 mm); the thin corpus robot's big box faces still hid 2 of its drape's 470 clipped faces.
    A point on an edge is the same for both faces of the edge: it is tested once, unless both
    faces' corners rule it out (the balls are not certified, so one face's word is not enough).
    With ``segments`` (a closed character) a point whose straight segment to its face's
    nearest corner meets no triangle takes that corner's answer where it is ``known``
    (``out``: outside; the winding number only changes across a closed surface).
    """
    from ...metrics import FACE_SAMPLE_BARY

    S = np.einsum("sk,fkd->fsd", FACE_SAMPLE_BARY, x[fv])
    gap = np.linalg.norm(S[:, :, None, :] - x[fv][:, None, :, :], axis=3)
    ball = np.where(out[fv], 0.95 * d[fv] - 1e-4, -np.inf)
    maybe = (gap >= ball[:, None, :]).all(axis=2)
    key = _point_keys(fv, len(x))
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    keep = np.zeros(len(first), bool)
    np.logical_or.at(keep, inv, maybe.ravel())
    hit = np.zeros(len(first), bool)
    todo = first[keep]
    P = S.reshape(-1, 3)[todo]
    if segments is not None and len(todo):
        corner = fv[todo // S.shape[1], np.argmax(FACE_SAMPLE_BARY, axis=1)[todo % S.shape[1]]]
        clear = known[corner] & segments.clear(x[corner], P)
        rows = np.nonzero(keep)[0]
        hit[rows[clear]] = ~out[corner[clear]]
        keep = keep.copy()
        keep[rows[clear]] = False
        P = P[~clear]
    hit[keep] = winding.beyond(P, 0.5, absolute=True)
    return S, hit[inv].reshape(maybe.shape)


def _point_keys(fv, n):
    """(K*7,) int64: one id per distinct sample point of the faces fv (K,3): an edge point by its
    edge (sorted corners) and which third of it; a centroid by its face."""
    from ...metrics import FACE_SAMPLE_BARY

    keys = np.empty((len(fv), len(FACE_SAMPLE_BARY)), np.int64)
    for s, b in enumerate(FACE_SAMPLE_BARY):
        p, q = np.nonzero(b)[0][:2]
        if b.all():                                   # the centroid: its face's own
            keys[:, s] = 2 * np.int64(n) * n + np.arange(len(fv))
            continue
        lo, hi = np.minimum(fv[:, p], fv[:, q]), np.maximum(fv[:, p], fv[:, q])
        nearer = fv[:, p] if b[p] > b[q] else fv[:, q]
        keys[:, s] = (lo.astype(np.int64) * n + hi) * 2 + (nearer == lo)
    return keys.ravel()


def _corner_steps(S, fv, inside, surface, margin, n, can):
    """Each inside sample's correction (to ``margin`` beyond its closest surface point) shared
    by its face's corners as a point-triangle projection; a corner's step is the mean over
    the samples that move it.  Returns (steps (K,3), corner ids (K,))."""
    from ...metrics import FACE_SAMPLE_BARY

    fi, si = np.nonzero(inside)
    s = S[fi, si]
    d, q, _, _ = surface.query(s)
    delta = (q - s) * (1.0 + margin / np.maximum(d, 1e-12))[:, None]
    b = FACE_SAMPLE_BARY[si]
    share = b / np.einsum("ij,ij->i", b, b)[:, None]
    corner = fv[fi].ravel()
    acc = np.zeros((n, 3))
    cnt = np.zeros(n)
    np.add.at(acc, corner, (share[:, :, None] * delta[:, None, :]).reshape(-1, 3))
    np.add.at(cnt, corner, 1.0)
    ids = np.nonzero((cnt > 0) & can)[0]
    return acc[ids] / cnt[ids, None], ids
