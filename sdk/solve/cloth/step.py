"""One frame of the XPBD cloth solver: :class:`ClothState` and :func:`step_frame`.

The split follows warp.sim / Newton: a :class:`~sdk.solve.cloth.solver.ClothModel` holds
everything built once from the scene (constraint sets, masses, colliders, pins, options);
a :class:`ClothState` holds what changes (positions, velocities, contact state, the
previous frame's body query, per-frame statistics); :func:`step_frame` advances the state
by one frame of the body sequence.  ``simulate`` is the loop over frames.

Per substep (see the solver's module docstring): gravity, damping and a speed clamp;
predicted positions with the carried body motion; pins; stretch and bending sweeps; the
per-substep motion limit; body contact; cloth-cloth contact; velocity update.

Settling: in a static frame (the body does not move) the substeps stop early once the
cloth has settled - no vertex moved faster than ``settle_speed`` (m/s) over the last
substep, push-outs and pin pulls included, so cloth still being pushed out of the body
or pulled by a pin is not "settled".
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ...errors import SimulationError
from .collider import Projection, SurfaceFrame, full_projection, project
from .contact import BodyContact, interp_T
from .face_contact import FaceContact
from .proximity import find_pairs, project_pairs

if TYPE_CHECKING:                                   # pragma: no cover
    from .solver import ClothModel

_EPS = 1e-12
STAT_NAMES = ("max_speed", "penetrations", "mean_abs_strain", "max_strain", "substeps",
              "cloth_contacts", "collider_is_character", "seconds")
_FAR = 0.1        # m: KD search bound; points without a sample this close get their single
                  # nearest face from an unbounded search (slower, but such points are few)
_K_SUB = 6        # candidate faces per vertex kept for the per-substep tests (fewer lets
                  # points slide under an uncovered face next to a mesh vertex)
TIMING_NAMES = ("frame_queries", "constraints", "body_contact", "face_contact", "cloth_contact", "integrate")


@dataclass
class ClothState:
    """What the solver changes from frame to frame.

    frame: index of the next frame to run.  x, v (N,3): positions m and velocities m/s.
    contact: the body-contact state (active set, candidates, certificates, stuck counters);
    face: the long faces' sample contact (None when the garment has no long edge).
    carry: the previous frame's end query, reused as the next frame's start query.
    prev_topo / prev_body / start_surf: the collider at the end of the previous frame.
    attach: body binding of attached pins (made when they start); pin_gain (K,) 0/1: attached
    pins bound within their bind radius (None: all); last_target: their last target; pin_targets (T,K,3) per-frame pin targets ("hold" pins rebind at start_frame).
    stats: per-frame arrays named in STAT_NAMES; frames (T,N,3) float32 or None;
    timings: seconds per phase; projections: constraint projections so far.
    """
    x: np.ndarray
    v: np.ndarray
    contact: BodyContact
    stats: dict
    timings: dict
    pin_targets: np.ndarray | None
    prev_topo: object
    prev_body: np.ndarray
    start_surf: SurfaceFrame
    frames: np.ndarray | None = None
    frame: int = 0
    carry: object = None
    attach: tuple | None = None
    pin_gain: np.ndarray | None = None
    last_target: np.ndarray | None = None
    projections: int = 0
    settled_substeps_skipped: int = 0
    face: FaceContact | None = None
    extra: dict = field(default_factory=dict)


def collider(model: "ClothModel", k: int):
    """(topology, body vertices (V,3), is the character) colliding in frame k."""
    seq = model.body
    if seq.uses_character(k):
        return model.char_topo, seq.character_vertices, True
    return model.proxy_topo, seq.vertices[k], False


def init_state(model: "ClothModel") -> ClothState:
    """The state before frame 0: the garment at rest where it was placed."""
    T, N = model.body.n_frames, len(model.x0)
    topo, B, _ = collider(model, 0)
    o = model.opts
    contact = BodyContact(o, model.garment.mu_s, model.garment.mu_k, model.free, _K_SUB, o.k_near)
    tm = dict(setup=model.setup_s, character_sdf=model.sdf_s, **{k: 0.0 for k in TIMING_NAMES})
    samples = model.garment.samples
    face = FaceContact(samples, o.face_thickness, o.max_pushout, model.free) if samples is not None else None
    return ClothState(x=model.x0.copy(), v=np.zeros_like(model.x0), contact=contact,
                      stats={k: np.zeros(T) for k in STAT_NAMES}, timings=tm,
                      pin_targets=model.pin_targets, prev_topo=topo, prev_body=B,
                      start_surf=SurfaceFrame(topo, B),
                      frames=np.zeros((T, N, 3), np.float32) if o.keep_frames else None, face=face)


@dataclass
class _Frame:
    """Per-frame quantities shared by the substeps of one frame."""
    k: int
    topo: object
    is_char: bool
    moving: bool
    B1: np.ndarray
    B0T: np.ndarray
    dBT: np.ndarray | None
    dBsT: np.ndarray | None
    end_surf: SurfaceFrame
    nsub: int
    h: float
    sweeps: int
    pins_on: bool
    fol: np.ndarray | None
    shift: np.ndarray | None
    pairs: object
    n0: np.ndarray
    dn: np.ndarray | None


def step_frame(model: "ClothModel", state: ClothState) -> ClothState:
    """Advance ``state`` by one frame of the body sequence (in place; also returned)."""
    k = state.frame
    t_frame = time.perf_counter()
    fr = _begin_frame(model, state, k)
    o = model.opts
    decay = np.exp(-model.garment.damping * fr.h)[:, None]
    gstep = (model.g if k >= o.weightless_frames else 0.0 * model.g) * fr.h * model.free[:, None]
    n_cc, done = 0, fr.nsub
    settle = o.settle_speed > 0 and not fr.moving
    for s in range(1, fr.nsub + 1):
        n_cc, moved2 = _substep(model, state, fr, s, decay, gstep, n_cc, settle)
        if settle and s >= o.settle_min_substeps and moved2 < (o.settle_speed * fr.h) ** 2:
            done = s
            break
    state.settled_substeps_skipped += fr.nsub - done
    _end_frame(model, state, fr, done, n_cc, t_frame)
    state.frame = k + 1
    return state


def _begin_frame(model: "ClothModel", state: ClothState, k: int) -> _Frame:
    """Frame-start query (candidates, exact projection, activity band, follow binding) and the
    frame's substep count."""
    tf = time.perf_counter()
    o, G, x, v = model.opts, model.garment, state.x, state.v
    dt = model.dt
    topo, B1, is_char = collider(model, k)
    if topo is not state.prev_topo:
        state.start_surf = SurfaceFrame(topo, B1)
        B0 = B1
        state.carry = None
    else:
        B0 = state.prev_body
    start_surf = state.start_surf
    moving = B0 is not B1 and not np.array_equal(B0, B1)
    end_surf = SurfaceFrame(topo, B1) if moving else start_surf
    B0T = np.ascontiguousarray(B0.T)
    dBT = np.ascontiguousarray((B1 - B0).T) if moving else None
    body_disp = float(np.sqrt(np.max(_dot(dBT, dBT)))) if moving else 0.0

    speed = np.sqrt(np.einsum("ij,ij->i", v, v))
    vmax_dt = float(speed.max(initial=0.0)) * dt
    band = o.collision_band + body_disp + vmax_dt
    pr0 = state.carry if state.carry is not None else _query(start_surf, x, o, max(band, _FAR))
    contact = state.contact
    contact.begin_frame(topo, start_surf, end_surf, x, pr0, band)
    act = contact.act
    N = len(x)
    wf = np.zeros(N)
    if moving and o.follow_body > 0:
        wf = o.follow_body * np.clip(1 - np.maximum(pr0.dist, 0) / o.follow_radius, 0, 1)
    # substeps: the body may move at most half the contact thickness per substep relative
    # to the cloth near it (the part of its motion the cloth is not carried along with)
    rel_disp = 0.0
    if moving and len(act):
        db = interp_T(dBT, topo.faces[pr0.face[act]], pr0.bary[act])
        rel_disp = float(np.max(np.sqrt(np.einsum("ij,ij->i", db, db)) * (1 - wf[act])))
    least = (o.moving_substeps or o.substeps) if moving else o.substeps
    nsub = int(np.clip(np.ceil(rel_disp / max(0.5 * o.body_thickness, 1e-6)), least, o.max_substeps))
    sweeps = (o.moving_stretch_iterations or o.stretch_iterations) if moving else o.stretch_iterations
    pins_on = model.pin_idx is not None and k >= model.pins.start_frame
    if pins_on and k == model.pins.start_frame > 0 and model.pins.targets is None:
        # "hold" = where they are now
        state.pin_targets = np.repeat(x[model.pin_idx][None], model.body.n_frames, axis=0)
    if state.attach is None and pins_on and model.pins.attach_to_body:
        pi = model.pin_idx
        off = x[pi] - pr0.closest[pi]
        cap = np.asarray(model.pins.max_offset, np.float64)
        if np.any(np.isfinite(cap)):
            off = capped_offsets(off, cap)
        state.attach = (pr0.face[pi], pr0.bary[pi], off, topo, ~np.isfinite(pr0.dist[pi]))
        r = np.asarray(model.pins.bind_radius, np.float64)
        if np.any(np.isfinite(r)):
            state.pin_gain = (np.abs(pr0.dist[pi]) <= r).astype(np.float64)
    fol = shift = None
    dBsT = dBT * (1.0 / nsub) if moving else None      # body motion per substep (3,V)
    if moving and o.follow_body > 0:
        fol = np.nonzero(wf > 0)[0]
        # the carried motion is the same every substep of the frame
        shift = interp_T(dBsT, topo.faces[pr0.face[fol]], pr0.bary[fol] * wf[fol, None])
    contact.begin_substeps(dBsT)
    if state.face is not None:
        state.face.begin_frame(_sample_query(start_surf, G.samples, x, pr0.dist, o, band), x,
                               band, body_disp / nsub)
    pairs = None
    if model.use_cc:
        pairs = find_pairs(x, G.faces, G.rest, G.face_piece, G.face_layer, G.vertex_piece,
                           G.vertex_layer, np.where((pr0.dist < band)[:, None], pr0.normal, 0.0),
                           o.cloth_thickness, 2 * o.cloth_thickness + vmax_dt,
                           o.self_collision == "all", o.layer_weight)
    n0 = start_surf.normals
    dn = end_surf.normals - n0 if moving else None
    state.timings["frame_queries"] += time.perf_counter() - tf
    return _Frame(k, topo, is_char, moving, B1, B0T, dBT, dBsT, end_surf, nsub, dt / nsub, sweeps,
                  pins_on, fol, shift, pairs, n0, dn)


def _substep(model: "ClothModel", state: ClothState, fr: _Frame, s: int, decay, gstep, n_cc: int,
             measure: bool):
    """Substep s (1-based) of frame fr, in place on state.x / state.v.  Returns (cloth contacts
    so far this frame, the largest squared vertex motion this substep (0 unless measure))."""
    o, G, tm = model.opts, model.garment, state.timings
    h = fr.h
    h2 = h * h
    t1 = s / fr.nsub
    x, v = state.x, state.v
    ti = time.perf_counter()
    BsT = fr.B0T + fr.dBT * t1 if fr.moving else fr.B0T
    v += gstep
    v *= decay
    _clamp_speed(v, o.max_velocity ** 2)
    x_old = x
    xp = x + v * h
    if fr.fol is not None:
        xp[fr.fol] += fr.shift
        x_old = x.copy()
        x_old[fr.fol] += fr.shift          # moving frame: carried motion is not velocity
    pin_idx = model.pin_idx
    if fr.pins_on:
        tgt = _pin_target_at(state.pin_targets, fr.k, t1, state.attach, BsT, fr.topo,
                             state.last_target)
        state.last_target = tgt
        if model.hard:
            xp[pin_idx] = tgt
    tm["integrate"] += time.perf_counter() - ti

    tc = time.perf_counter()
    G.stretch.begin_substep()
    G.bend.begin_substep()
    do_bend = (s - 1) % o.bend_every == 0
    hb2 = h2 * min(o.bend_every, fr.nsub - s + 1) ** 2
    if G.tacks is not None:
        G.tacks.begin_substep()
    for _ in range(o.iterations):
        G.stretch.project(xp, h2, fr.sweeps)
        if G.tacks is not None:
            G.tacks.project(xp, h2, fr.sweeps)
        if do_bend:
            G.bend.project(xp, hb2)
        if fr.pins_on and not model.hard:
            wp = model.w[pin_idx]
            gain = wp / (wp + model.pin_compliance / h2 + _EPS)
            if state.pin_gain is not None:
                gain = gain * state.pin_gain
            d = tgt - xp[pin_idx]
            lift = model.pin_lift
            if lift is not None:       # pull up only: no sideways or downward correction
                d[lift, 0] = 0.0
                d[lift, 2] = 0.0
                np.maximum(d[:, 1], np.where(lift, 0.0, -np.inf), out=d[:, 1])
            xp[pin_idx] += d * gain[:, None]
    state.projections += o.iterations * (fr.sweeps * (len(G.stretch.edges) + len(G.tacks or ()))
                                         + do_bend * len(G.bend.stencils))
    # substep-limited motion: no vertex moves more than max_velocity * h (this also
    # bounds constraint snaps, so nothing can jump through a limb)
    max_step2 = (o.max_velocity * h) ** 2
    dx = xp - x_old
    d2 = np.einsum("ij,ij->i", dx, dx)
    far_move = d2 > max_step2
    if np.any(far_move):
        xp[far_move] = x_old[far_move] + dx[far_move] * (
            np.sqrt(max_step2 / d2[far_move]))[:, None]
    tm["constraints"] += time.perf_counter() - tc

    tb = time.perf_counter()
    ns = fr.n0 + fr.dn * t1 if fr.moving else fr.n0
    x_old, hits = state.contact.apply(xp, x, x_old, BsT, fr.dBsT, ns, t1, fr.moving)
    tm["body_contact"] += time.perf_counter() - tb

    if state.face is not None:
        # after vertex contact: the faces' shape between their corners has the last word
        # (a vertex it moves into the body is pushed out again next substep)
        tf = time.perf_counter()
        x_old = state.face.apply(xp, x, x_old, fr.topo, BsT, ns)
        tm["face_contact"] += time.perf_counter() - tf

    if model.use_cc:
        tcc = time.perf_counter()
        n_cc = max(n_cc, project_pairs(xp, G.faces, model.w, fr.pairs, o.cloth_thickness,
                                       o.max_pushout))
        tm["cloth_contact"] += time.perf_counter() - tcc

    ti = time.perf_counter()
    v = (xp - x_old) * (1.0 / h)
    if hits is not None:
        # inelastic contact: no velocity into the body survives the substep (the
        # velocity-free push-out would otherwise leave it in place forever)
        ia, nrm, dBc = hits
        vr = v[ia] - dBc * (1.0 / h)
        vn = np.einsum("ij,ij->i", vr, nrm)
        v[ia] -= nrm * np.minimum(vn, 0.0)[:, None]
    # clamp again: collision push-outs and constraint snaps must not become speed
    _clamp_speed(v, o.max_velocity ** 2)
    moved2 = 0.0
    if measure:
        dxs = xp - x
        moved2 = float(np.max(np.einsum("ij,ij->i", dxs, dxs), initial=0.0))
    state.x, state.v = xp, v
    tm["integrate"] += time.perf_counter() - ti
    return n_cc, moved2


def _end_frame(model: "ClothModel", state: ClothState, fr: _Frame, nsub: int, n_cc: int,
               t_frame: float) -> None:
    """End-of-frame check against the end body (also the next frame's start query) and the
    frame's statistics."""
    k, x, v = fr.k, state.x, state.v
    if not np.all(np.isfinite(x)):
        raise SimulationError(f"cloth solver diverged at frame {k} (non-finite positions)")
    tf = time.perf_counter()
    pre = _query(fr.end_surf, x, model.opts, _FAR)
    state.carry = pre
    state.timings["frame_queries"] += time.perf_counter() - tf
    strain = model.garment.stretch.strain(x)
    st = state.stats
    st["max_speed"][k] = float(np.sqrt(np.max(np.einsum("ij,ij->i", v, v), initial=0.0)))
    st["penetrations"][k] = int(np.sum(pre.dist < 0))
    st["mean_abs_strain"][k] = float(np.mean(np.abs(strain))) if len(strain) else 0.0
    st["max_strain"][k] = float(np.max(strain, initial=0.0))
    st["substeps"][k] = nsub
    st["cloth_contacts"][k] = n_cc
    st["collider_is_character"][k] = float(fr.is_char)
    st["seconds"][k] = time.perf_counter() - t_frame
    if state.frames is not None:
        state.frames[k] = x
    state.prev_topo, state.prev_body, state.start_surf = fr.topo, fr.B1, fr.end_surf


def _query(surf: SurfaceFrame, x, opts, max_distance):
    """Closest body points of all cloth vertices (far ones get dist = inf), plus the
    per-substep candidate subset ``cand_sub`` (N,_K_SUB)."""
    cand, dnear = surf.candidates(x, opts.k_candidates, 2 * opts.k_candidates, max_distance)
    near = np.nonzero(np.isfinite(dnear))[0]
    pr = project(x[near], cand[near], surf.topo, surf.vertices, surf.normals, surf.vertices_T)
    full = full_projection(len(x), near, pr)
    sub = np.zeros((len(x), min(_K_SUB, cand.shape[1])), np.int64)
    sub[near] = pr.nearest_candidates(cand[near], _K_SUB)
    sub_d2 = np.full(sub.shape, np.inf)
    sub_d2[near] = pr.nearest_d2(cand[near], _K_SUB)
    full.cand_sub = sub
    full.cand_sub_d2 = sub_d2
    return full


def _sample_query(surf: SurfaceFrame, samples, x, vdist, opts, band: float):
    """:func:`_query` of the face samples that can be within ``band`` of the body. Distance is
    1-Lipschitz, so a point p blended from vertices v_k is at least d(v_k) - |p - v_k| away:
    points whose bound is >= band are out of reach this frame (dist = inf). The frame-start
    query of the far ones was a third of the frame's face-contact cost. The same answer as a
    full query wherever the projection's sign is right (the demo: bit-identical); a far point
    that the field's sign calls inside (thin parts, coarse fields) is not queried, so not
    pushed (corpus flared skirt: strain 1.31 -> 1.48 %; on a thin robot poke 78 -> 7.6 mm)."""
    P = samples.points(x)
    lower = np.max(vdist[samples.vid] - np.linalg.norm(P[:, None] - x[samples.vid], axis=2), axis=1)
    near = np.nonzero(lower < band)[0]
    k = min(_K_SUB, opts.k_candidates)
    pr = Projection(np.zeros(len(P), np.int64), np.zeros((len(P), 3)), np.zeros((len(P), 3)),
                    np.full(len(P), np.inf), np.zeros((len(P), 3)))
    pr.cand_sub = np.zeros((len(P), k), np.int64)
    if len(near):
        sub = _query(surf, P[near], opts, max(band, _FAR))
        pr.dist[near] = sub.dist
        pr.cand_sub[near] = sub.cand_sub
    return pr


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _clamp_speed(v, vmax2):
    sp2 = np.einsum("ij,ij->i", v, v)
    fast = sp2 > vmax2
    if np.any(fast):
        v[fast] *= np.sqrt(vmax2 / sp2[fast])[:, None]


def capped_offsets(off: np.ndarray, cap) -> np.ndarray:
    """Offsets (K,3) m from body points, each shortened along its direction to at most ``cap``
    (m, scalar or (K,): ``Pins.max_offset``)."""
    n = np.sqrt(np.einsum("ij,ij->i", off, off))
    return off * np.minimum(1.0, cap / np.maximum(n, 1e-12))[:, None]


def _pin_target_at(pin_tg, k, t, attach, BsT, topo, last):
    a = pin_tg[max(k - 1, 0)]
    fixed = a + (pin_tg[k] - a) * t
    if attach is not None:
        face, bary, off, atopo, far = attach
        if atopo is not topo:            # collider switched to the character mesh: hold
            return last
        ride = interp_T(BsT, atopo.faces[face], bary) + off
        return np.where(far[:, None], fixed, ride)    # pins far from the body stay put
    return fixed
