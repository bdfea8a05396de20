"""XPBD cloth fitting along a body sequence (NumPy, vectorised).

One frame of the body sequence = ``n`` substeps ("small steps": one constraint iteration
per substep by default).  Per substep::

    v += g h;  v *= exp(-damping h);  |v| <= max_velocity
    x* = x + v h  (+ body motion near the body, applied in a moving frame: see follow_body)
    pins;  stretch (tension / compression compliances);  dihedral bending
    body contact (closest point on the body triangles at this substep, thickness, capped
                  push-out for points already inside, static / dynamic friction)
    cloth-cloth contact (vertex-triangle, layer order)
    v = (x* - x) / h

Per frame: the collider surface is sampled into a ``cKDTree`` once; substeps test a few
candidate triangles per cloth vertex against the body blended linearly between frames.
The substep count grows with the body's motion in the frame so no body point moves more
than half the contact thickness per substep (thin limbs do not tunnel through cloth).

Structure: :func:`build_model` makes the :class:`ClothModel` (built once from the scene),
:func:`sdk.solve.cloth.step.init_state` the :class:`~sdk.solve.cloth.step.ClothState`,
:func:`~sdk.solve.cloth.step.step_frame` advances it by one frame and :func:`finish` makes
the :class:`ClothResult`; :func:`simulate` is that loop with a per-frame progress callback.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from ...errors import InvalidMeshError, OptionsError, SimulationError
from ..transition import BodySequence
from .collider import SurfaceTopology
from .constraints import BendSet, StretchSet, dihedral_and_gradients
from .face_contact import LONG_EDGE_FACTOR, FaceSamples
from .unclip import unclip
from .materials import Material, resolve_material
from .sdf import VoxelSDF
from .step import STAT_NAMES, ClothState, init_state, step_frame
from .topology import (bending_stencils, closed_surface, face_areas, face_pieces,
                       nondegenerate_faces, tack_pairs, unique_edges, validate_faces, validate_vertices,
                       vertex_from_faces)

_EPS = 1e-12


# ----------------------------------------------------------------------------- inputs
@dataclass
class Pins:
    """Pinned / attached vertices.

    indices (K,) int.  targets: None (hold the initial positions), (K,3) fixed world
    positions, or (T,K,3) one per frame (blended over substeps).  attach_to_body: the pins
    ride on the body surface point they start nearest to (plus their initial offset), e.g.
    a waistband.  compliance 0 = hard pins (infinite mass); > 0 = soft attachment (m/N);
    scalar, or (K,) per pin (soft pins only).
    start_frame: the pins act from this frame on (attached pins bind to the body where the
    garment is then, e.g. after a box mesh's sewing frames); before it they are free.
    bind_radius: m, scalar or (K,): soft attached pins farther than this from the body when
    they bind stay free (a neckline held where it rests on the shoulders, not where it hangs).
    lift_only: bool or (K,): soft pins that only pull up (+y) towards their target, never
    sideways or down: they stop a garment sliding down the body without pinning it in place.
    max_offset: m, scalar or (K,): an attached pin farther than this from its body point when it
    binds keeps the offset's direction at this length (a band that starts above the shoulders
    is held where it will rest on them, not where it started).
    """
    indices: np.ndarray
    targets: np.ndarray | None = None
    attach_to_body: bool = False
    compliance: object = 0.0
    start_frame: int = 0
    bind_radius: object = np.inf
    lift_only: object = False
    max_offset: object = np.inf


@dataclass
class ClothOptions:
    """Solver options (all JSON-serialisable; defaults tuned for garment fitting).

    Lengths in metres, times in seconds.
    material: preset name, or dict {"preset": name, **overrides}, or a full parameter dict.
    piece_materials: {piece id or piece name: material spec} overriding ``material``.
    fps: frames per second of the body sequence (sets the frame time step).
    substeps / max_substeps: substeps per frame (more when the body moves fast).
    moving_substeps / moving_stretch_iterations: the same for frames in which the body moves
      (the transition), 0 = as the static frames; the body's motion still raises the count
      (see ``max_substeps``).  Half the substeps there (10) were measured and are not the
      default: faster, less strain on most corpus pairs, but arms pushed through sleeve walls
      on others (docs/cloth-speed-notes.md, session 10).
    iterations: constraint passes per substep; each pass runs ``stretch_iterations``
      stretch sweeps (stretch converges slowest and is the cheapest set) and, on every
      ``bend_every``-th substep, one bending sweep with the matching time step.
    method: "jacobi" | "gauss_seidel".
    relaxation: Jacobi over-relaxation factor (1 = plain averaging).
    body_thickness: cloth-body contact distance.  max_pushout: per-substep cap on the
      push-out of points that are already inside the body (initial penetration is undone
      gradually while the body morphs); the cap grows by 10 % for every substep a point
      stays inside, so taut cloth cannot hold it there.
    friction_scale: multiplies the material friction coefficients.
    damping: None (material) or a velocity decay rate 1/s.  max_velocity: speed clamp m/s.
    self_collision: "auto" (between pieces / layers when there are several), "pieces" (same),
      "all" (also within a piece), or "off".  cloth_thickness: cloth-cloth contact distance.
    layer_weight: inverse-mass factor of the inner side in layer contacts (<1 = the outer
      layer gives way).
    follow_body: 0..1, how much cloth near the body is carried along with the body's motion
      (in a moving frame, so it adds no momentum); fades to 0 at follow_radius from it.
    resize: None, a uniform factor, [sx, sy, sz], or "auto" (the sequence's fitted scale s):
      scales the rest shape (rest lengths and rest bending angles).
    weightless_frames: no gravity on the first this many frames (a box mesh's seams close on
      the body before its weight can pull it down the legs).
    collision_band: cloth vertices farther than this (plus the frame's motion) from the body
      skip the per-substep contact test.
    k_candidates: candidate triangles per vertex per frame.  sample_spacing: surface sample
      spacing of the collider search tree.
    k_near: of a vertex's candidates, how many nearest are tested every substep; the others
      only when their distance bound (distance at the last full test minus the motion since)
      cannot rule them out, so the answer is the same as testing all of them.  >= the
      candidate count tests all of them every substep (slower, same result).
    character_sdf_voxel: voxel size of the signed-distance field that decides inside/outside
      for the real character mesh (robots: many parts, two-sided sheets); 0 = trust its face
      normals instead.  A character that is one closed, consistently wound surface gets a field
      CLOSED_FIELD_FACTOR x coarser (:func:`sdf_voxel`); ``info["character_inside_test"]`` says
      which.
    keep_frames: store every frame's positions (float32) in the result.
    settle_speed: m/s; a static frame (the body does not move) stops its substeps once no
      vertex moved faster than this over a substep (push-outs and pin pulls included), but
      not before ``settle_min_substeps``; 0 = always run every substep.
    face_samples: rest edges longer than this x the median rest edge, and the faces that have
      one, get contact sample points between their vertices (see face_contact.py: a long flat
      face otherwise cuts through the body between its corners); 0 = off.
      face_thickness: the distance kept between those points and the body.
    unclip: after the last frame, when it is on the real character, move the corners of cloth
      faces that cut through it between them (a robot's box edges; see unclip.py).
    tack_radius: x the median rest edge: an open-edge vertex of one piece this close to a
      vertex of another piece of the same layer at rest is tied to it at that distance
      (a collar or pocket modelled as its own mesh island is sewn on where it lies); 0 = off.
    """
    material: object = "cotton"
    piece_materials: dict = field(default_factory=dict)
    fps: float = 30.0
    substeps: int = 20
    max_substeps: int = 60
    moving_substeps: int = 0
    iterations: int = 1
    stretch_iterations: int = 4
    moving_stretch_iterations: int = 0
    bend_every: int = 2
    method: str = "gauss_seidel"
    relaxation: float = 1.5
    gravity: tuple = (0.0, -9.81, 0.0)
    weightless_frames: int = 0
    body_thickness: float = 0.004
    max_pushout: float = 0.001
    friction_scale: float = 1.0
    damping: float | None = None
    max_velocity: float = 3.0
    self_collision: str = "auto"
    cloth_thickness: float = 0.003
    layer_weight: float = 0.25
    follow_body: float = 1.0
    follow_radius: float = 0.05
    resize: object = None
    collision_band: float = 0.03
    k_candidates: int = 6
    k_near: int = 2
    sample_spacing: float = 0.02
    character_sdf_voxel: float = 0.006
    keep_frames: bool = False
    settle_speed: float = 0.0
    settle_min_substeps: int = 4
    face_samples: float = LONG_EDGE_FACTOR
    face_thickness: float = 0.0015
    tack_radius: float = 1.5
    unclip: bool = True

    def validate(self) -> "ClothOptions":
        def num(name, lo=None, hi=None, integer=False, strict_lo=False):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise OptionsError(f"options.{name}: must be a number, got {v!r}")
            if integer and int(v) != v:
                raise OptionsError(f"options.{name}: must be an integer, got {v}")
            if not np.isfinite(v):
                raise OptionsError(f"options.{name}: must be finite, got {v}")
            if lo is not None and (v < lo or (strict_lo and v == lo)):
                raise OptionsError(f"options.{name}: must be {'>' if strict_lo else '>='} {lo}, got {v}")
            if hi is not None and v > hi:
                raise OptionsError(f"options.{name}: must be <= {hi}, got {v}")

        num("fps", 0, strict_lo=True)
        num("substeps", 1, 1000, integer=True)
        num("max_substeps", 1, 1000, integer=True)
        num("moving_substeps", 0, 1000, integer=True)
        num("moving_stretch_iterations", 0, 100, integer=True)
        num("iterations", 1, 100, integer=True)
        num("stretch_iterations", 1, 100, integer=True)
        num("bend_every", 1, 100, integer=True)
        num("relaxation", 0, 2, strict_lo=True)
        num("body_thickness", 0)
        num("max_pushout", 0, strict_lo=True)
        num("friction_scale", 0)
        num("max_velocity", 0, strict_lo=True)
        num("cloth_thickness", 0)
        num("layer_weight", 0, 1)
        num("follow_body", 0, 1)
        num("follow_radius", 0, strict_lo=True)
        num("collision_band", 0)
        num("k_candidates", 1, 32, integer=True)
        num("k_near", 1, 32, integer=True)
        num("sample_spacing", 0, strict_lo=True)
        num("character_sdf_voxel", 0)
        num("weightless_frames", 0, integer=True)
        num("settle_speed", 0)
        num("settle_min_substeps", 1, 1000, integer=True)
        num("face_samples", 0)
        num("face_thickness", 0)
        num("tack_radius", 0)
        if self.damping is not None:
            num("damping", 0)
        if not isinstance(self.unclip, (bool, np.bool_)):
            raise OptionsError(f"options.unclip: must be true or false, got {self.unclip!r}")
        if self.method not in ("jacobi", "gauss_seidel"):
            raise OptionsError(f"options.method: must be 'jacobi' or 'gauss_seidel', got {self.method!r}")
        if self.self_collision not in ("auto", "pieces", "all", "off"):
            raise OptionsError("options.self_collision: must be 'auto', 'pieces', 'all' or 'off', "
                               f"got {self.self_collision!r}")
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise OptionsError(f"options.gravity: must be 3 finite numbers, got {self.gravity!r}")
        if self.resize is not None and not (isinstance(self.resize, str) and self.resize == "auto"):
            r = np.asarray(self.resize, dtype=float) if not isinstance(self.resize, str) else None
            if r is None or r.shape not in ((), (3,)) or not np.all(np.isfinite(r)) or np.any(r <= 0):
                raise OptionsError("options.resize: must be None, 'auto', a factor > 0 or 3 "
                                   f"factors > 0, got {self.resize!r}")
        if not isinstance(self.piece_materials, dict):
            raise OptionsError("options.piece_materials: must be a dict {piece: material}")
        return self

    def to_dict(self) -> dict:
        d = asdict(self)
        for k, v in list(d.items()):
            if isinstance(v, Material):
                d[k] = v.to_dict()
            elif isinstance(v, np.ndarray):
                d[k] = v.tolist()
        d["piece_materials"] = {str(k): (v.to_dict() if isinstance(v, Material) else v)
                                for k, v in self.piece_materials.items()}
        d["gravity"] = list(map(float, self.gravity))
        if isinstance(self.resize, (tuple, list, np.ndarray)):
            d["resize"] = [float(r) for r in self.resize]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ClothOptions":
        known = {f.name for f in fields(cls)}
        bad = set(d) - known
        if bad:
            raise OptionsError(f"options: unknown field(s) {sorted(bad)}")
        return cls(**d).validate()


# ----------------------------------------------------------------------------- result


@dataclass
class ClothResult:
    """Output of :func:`simulate`.

    vertices (N,3) float64 final positions (same count and order as the input);
    faces (F,3) int64 (the input faces, unchanged); frames (T,N,3) float32 or None;
    stats: per-frame arrays (T,) named in STAT_NAMES (penetrations = cloth vertices
    inside the collider at the end of the frame; strain = |edge| / rest - 1);
    timings: seconds per phase; info: counts and hashes (JSON-able).
    """
    vertices: np.ndarray
    faces: np.ndarray
    stats: dict
    timings: dict
    info: dict
    frames: np.ndarray | None = None

    def __post_init__(self):
        # after a load the per-frame stats come back from the JSON header as lists
        self.stats = {k: np.asarray(v) for k, v in self.stats.items()}

    def save(self, path) -> str:
        """One .npz (arrays) + JSON header (stats, timings, info; schema and SDK versions,
        input/option hashes as the cache key) via :func:`sdk.results.save_result`."""
        from ...results import save_result
        return save_result(self, str(path), key=self.info.get("cache_key"))

    @classmethod
    def load(cls, path) -> "ClothResult":
        from ...results import load_result
        return load_result(cls, str(path))

    def with_positions(self, mesh):
        """A copy of ``mesh`` (a dataclass such as sdk.mesh.Mesh, or a trimesh.Trimesh) whose
        vertex positions are the result; faces, UVs, groups and materials untouched."""
        if len(mesh.vertices) != len(self.vertices):
            raise InvalidMeshError(f"mesh has {len(mesh.vertices)} vertices, result has "
                                   f"{len(self.vertices)}")
        import dataclasses
        if dataclasses.is_dataclass(mesh):
            return dataclasses.replace(mesh, vertices=self.vertices.copy())
        out = mesh.copy()
        out.vertices = self.vertices.copy()
        return out


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        if a is not None:
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- setup
@dataclass
class _Garment:
    faces: np.ndarray          # non-degenerate faces used by the physics
    face_piece: np.ndarray
    face_layer: np.ndarray
    vertex_piece: np.ndarray
    vertex_layer: np.ndarray
    rest: np.ndarray
    w: np.ndarray
    damping: np.ndarray
    mu_s: np.ndarray
    mu_k: np.ndarray
    stretch: StretchSet
    bend: BendSet
    tacks: StretchSet | None   # distance constraints where separate pieces touch at rest
    samples: FaceSamples | None  # contact points between the corners of long faces
    n_pieces: int
    n_layers: int
    piece_mass: np.ndarray


def _resize_factor(resize, body: BodySequence) -> np.ndarray:
    if resize is None:
        return np.ones(3)
    if isinstance(resize, str):
        return np.asarray(body.scale, dtype=float)
    return np.broadcast_to(np.asarray(resize, dtype=float), (3,)).copy()


def _setup_garment(x0, faces, rest, opts: ClothOptions, face_piece, face_layer, piece_names,
                   resize, rest_triangles=None) -> _Garment:
    N = len(x0)
    good = nondegenerate_faces(faces)
    f = faces[good]
    if len(f) == 0:
        raise InvalidMeshError("garment has only degenerate faces")
    if face_piece is None:
        fp = face_pieces(f, N)
    else:
        fp_in = np.asarray(face_piece)
        if fp_in.shape != (len(faces),):
            raise OptionsError(f"face_piece: expected ({len(faces)},) ints, got {fp_in.shape}")
        _, fp = np.unique(fp_in[good], return_inverse=True)
        piece_keys = np.unique(fp_in[good])
    fl = np.zeros(len(f), np.int64) if face_layer is None else np.asarray(face_layer)[good]
    if face_layer is not None and np.asarray(face_layer).shape != (len(faces),):
        raise OptionsError(f"face_layer: expected ({len(faces)},) ints, got "
                           f"{np.asarray(face_layer).shape}")
    fl = fl.astype(np.int64)
    n_pieces = int(fp.max()) + 1
    # materials per piece
    base = resolve_material(opts.material, "options.material")
    mats = [base] * n_pieces
    for key, spec in opts.piece_materials.items():
        idx = None
        if piece_names is not None and isinstance(key, str) and key in piece_names:
            idx = piece_names.index(key)
        else:
            try:
                idx = int(key)
            except (TypeError, ValueError):
                raise OptionsError(f"options.piece_materials: unknown piece {key!r}"
                                   + (f"; pieces: {piece_names}" if piece_names else "")) from None
        if face_piece is not None:       # keys refer to the caller's piece ids
            hits = np.nonzero(piece_keys == idx)[0]
            if len(hits) == 0:
                raise OptionsError(f"options.piece_materials: piece {key!r} has no faces")
            idx = int(hits[0])
        if not 0 <= idx < n_pieces:
            raise OptionsError(f"options.piece_materials: piece {key!r} out of range "
                               f"[0, {n_pieces})")
        mats[idx] = resolve_material(spec, f"options.piece_materials.{key}")
    table = {k: np.array([getattr(m, k) for m in mats]) for k in
             ("stretch_compliance", "compression_compliance", "bend_compliance", "density",
              "friction_static", "friction_dynamic", "damping")}
    per_face = {k: v[fp] for k, v in table.items()}

    rest = rest - rest.mean(axis=0)
    rest = rest * resize
    edges, he_edge = unique_edges(f)
    if rest_triangles is None:
        area = face_areas(rest, f)
        L = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    else:
        # per-face rest triangles (a sewing pattern): lengths and areas come from them; an
        # edge shared by two faces gets the mean of its two pattern lengths
        rt = rest_triangles[good] * resize
        area = 0.5 * np.linalg.norm(np.cross(rt[:, 1] - rt[:, 0], rt[:, 2] - rt[:, 0]), axis=1)
        he_len = np.linalg.norm(np.roll(rt, -1, axis=1) - rt, axis=2).reshape(-1)
        L = (np.bincount(he_edge, weights=he_len, minlength=len(edges))
             / np.maximum(np.bincount(he_edge, minlength=len(edges)), 1))
    if not np.any(area > 0):
        raise InvalidMeshError("garment rest shape has zero area")
    mass = np.bincount(f.reshape(-1), weights=np.repeat(area * per_face["density"] / 3.0, 3),
                       minlength=N)
    used = mass > 0
    w = np.where(used, 1.0 / np.maximum(mass, _EPS), 0.0)

    # per-vertex averages of face parameters
    cnt = np.bincount(f.reshape(-1), minlength=N).astype(float)

    def vavg(a):
        return np.bincount(f.reshape(-1), weights=np.repeat(a, 3), minlength=N) / np.maximum(cnt, 1)

    damping = vavg(per_face["damping"]) if opts.damping is None else np.full(N, float(opts.damping))
    mu_s = vavg(per_face["friction_static"]) * opts.friction_scale
    mu_k = vavg(per_face["friction_dynamic"]) * opts.friction_scale

    # stretch: per-edge compliance from the membrane compliance and the edge's area share
    edge_area = np.bincount(he_edge, weights=np.repeat(area / 3.0, 3), minlength=len(edges))
    edge_face = np.zeros(len(edges), np.int64)
    edge_face[he_edge] = np.repeat(np.arange(len(f)), 3)
    geo = L ** 2 / np.maximum(edge_area, _EPS)
    keep = L > 1e-9
    stretch = StretchSet(edges[keep], L[keep],
                         per_face["stretch_compliance"][edge_face][keep] * geo[keep],
                         per_face["compression_compliance"][edge_face][keep] * geo[keep],
                         N, opts.method, opts.relaxation)

    st, fpair = bending_stencils(f)
    if rest_triangles is None:
        th0, _, ok = dihedral_and_gradients(rest[st])
        st, fpair, th0 = st[ok], fpair[ok], th0[ok]
    else:
        th0 = np.zeros(len(st))                  # a pattern is flat: every hinge rests at 0
    hinge_edge = np.searchsorted(edges[:, 0] * N + edges[:, 1], st[:, 0] * N + st[:, 1])
    le = L[hinge_edge]
    a2 = area[fpair[:, 0]] + area[fpair[:, 1]]
    # discrete-shell hinge weight: k_hinge = k_bend * 3 |e|^2 / (A1 + A2)
    alpha_b = per_face["bend_compliance"][fpair[:, 0]] * a2 / np.maximum(3 * le ** 2, _EPS)
    # bending is soft: Jacobi converges fine for it and has no per-colour overhead
    bend = BendSet(st, th0, alpha_b, N, "jacobi", opts.relaxation)
    tacks = None
    if opts.tack_radius > 0 and n_pieces > 1:
        tp = tack_pairs(rest, f, fp, fl, opts.tack_radius * float(np.median(L)))
        if len(tp):
            # as stiff as the typical cloth edge, at the pieces' rest distance
            a = np.full(len(tp), float(np.median(stretch.alpha_tension)))
            tacks = StretchSet(tp, np.linalg.norm(rest[tp[:, 0]] - rest[tp[:, 1]], axis=1), a, a, N,
                               opts.method, opts.relaxation)

    samples = FaceSamples.build(f, stretch.edges, stretch.rest, L[he_edge].reshape(-1, 3), opts.face_samples)
    return _Garment(f, fp.astype(np.int64), fl, vertex_from_faces(fp, f, N),
                    vertex_from_faces(fl, f, N), rest, w, damping, mu_s, mu_k, stretch, bend, tacks, samples,
                    n_pieces, int(len(np.unique(fl))),
                    np.bincount(fp, weights=area * per_face["density"], minlength=n_pieces))


def _pin_targets(pins: Pins | None, x0, n_frames):
    if pins is None:
        return None, None
    idx = np.asarray(pins.indices, dtype=np.int64).reshape(-1)
    if len(idx) and (idx.min() < 0 or idx.max() >= len(x0)):
        raise OptionsError(f"pins.indices: out of range [0, {len(x0)})")
    if pins.targets is None:
        tg = np.repeat(x0[idx][None], n_frames, axis=0)
    else:
        t = np.asarray(pins.targets, dtype=np.float64)
        if t.shape == (len(idx), 3):
            tg = np.repeat(t[None], n_frames, axis=0)
        elif t.shape == (n_frames, len(idx), 3):
            tg = t
        else:
            raise OptionsError(f"pins.targets: expected ({len(idx)},3) or ({n_frames},{len(idx)},3), "
                               f"got {t.shape}")
        if not np.all(np.isfinite(tg)):
            raise OptionsError("pins.targets holds non-finite values")
    c = np.asarray(pins.compliance, dtype=np.float64)
    if c.shape not in ((), (len(idx),)) or not np.all(c >= 0) or (c.ndim and np.any(c == 0)):
        raise OptionsError(f"pins.compliance: a scalar >= 0 or ({len(idx)},) array > 0, got {pins.compliance!r}")
    if np.asarray(pins.lift_only).shape not in ((), (len(idx),)):
        raise OptionsError(f"pins.lift_only: a bool or ({len(idx)},) array")
    r = np.asarray(pins.bind_radius, dtype=np.float64)
    if r.shape not in ((), (len(idx),)) or np.any(np.isnan(r)) or np.any(r <= 0):
        raise OptionsError(f"pins.bind_radius: a positive scalar or ({len(idx)},) array, got shape {r.shape}")
    m = np.asarray(pins.max_offset, dtype=np.float64)
    if m.shape not in ((), (len(idx),)) or np.any(np.isnan(m)) or np.any(m < 0):
        raise OptionsError(f"pins.max_offset: a scalar >= 0 or ({len(idx)},) array, got shape {m.shape}")
    if not (0 <= int(pins.start_frame) < n_frames) or (pins.start_frame > 0 and np.all(c == 0)):
        raise OptionsError(f"pins.start_frame: must be in [0, {n_frames}) and needs soft pins "
                           f"(compliance > 0) when > 0, got {pins.start_frame}")
    return idx, tg


# ----------------------------------------------------------------------------- simulate
#: a closed character's field is built this many times coarser than ``character_sdf_voxel``
#: (its inside is unambiguous: no open shells, two-sided sheets or buried parts to resolve)
CLOSED_FIELD_FACTOR = 2.0


def character_sdf(vertices, faces, voxel: float = ClothOptions.character_sdf_voxel) -> VoxelSDF:
    """The signed-distance grid :func:`simulate` builds for a character mesh (same face
    cleaning), for callers that dress several garments on one character
    (``BodySequence.character_sdf``): see :func:`sdf_voxel`."""
    topo = SurfaceTopology(faces, vertices, sample_spacing=1.0, name="character")
    closed, h = _field_spec(vertices, topo, voxel)
    return _build_field(vertices, topo, closed, h)


def _field_spec(vertices, topo: SurfaceTopology, voxel: float) -> tuple[bool, float]:
    """(the character is one closed surface, voxel size m of its field; 0: none)."""
    closed = not needs_fine_sdf(vertices, topo)
    return closed, sdf_voxel(closed, voxel)


def _build_field(vertices, topo: SurfaceTopology, closed: bool, h: float) -> VoxelSDF:
    return VoxelSDF(np.asarray(vertices, dtype=np.float64), topo.faces, h, enclosure=not closed)


def sdf_voxel(closed: bool, voxel: float) -> float:
    """Voxel size m of a character's field: ``voxel`` for one that needs a fine field to tell
    inside from outside, CLOSED_FIELD_FACTOR x coarser for a closed one (built without the
    open-shell enclosure rule, which would fill the gap under its arms).  (The exact closest
    point on the triangles always gives the distance; the field gives the sign and, deep
    inside, the way out.  On the demo character the coarse field takes 0.46 s instead of
    2.8 s, and its drapes were no worse: see docs/cloth-speed-notes.md.)"""
    return voxel * (CLOSED_FIELD_FACTOR if closed else 1.0)


def needs_fine_sdf(vertices, topo: SurfaceTopology) -> bool:
    """Whether a character collider needs the fine voxel field: unless its cleaned triangles
    are one closed, consistently wound surface (whose inside is unambiguous), it does."""
    return bool(topo.two_sided.any()) or not closed_surface(np.asarray(vertices, np.float64), topo.faces)


@dataclass
class ClothModel:
    """Everything the solver builds once from the scene (warp.sim / Newton style): the
    validated inputs, the garment's constraint sets, masses and materials, pins, colliders.

    x0 (N,3) m start positions; faces (F,3) the input faces; rest (N,3) m and rest_triangles
    the rest inputs (for the cache key); body: the BodySequence; garment: constraint sets and
    per-vertex parameters; w (N,) inverse masses with hard pins zeroed; free (N,) not pinned;
    pin_idx / pin_targets (T,K,3) or None; proxy_topo / char_topo the colliders; use_cc:
    cloth-cloth contact on; dt frame time s; g (3,) gravity m/s^2; setup_s / sdf_s seconds;
    pin_compliance (K,) m/N and pin_lift (K,) bool or None: the pins' per-pin hold.
    The constraint sets keep per-substep multipliers: one model drives one state at a time.
    """
    opts: ClothOptions
    x0: np.ndarray
    faces: np.ndarray
    rest: np.ndarray
    rest_triangles: np.ndarray | None
    body: BodySequence
    garment: _Garment
    resize: np.ndarray
    w: np.ndarray
    free: np.ndarray
    hard: bool
    pins: Pins | None
    pin_idx: np.ndarray | None
    pin_targets: np.ndarray | None
    proxy_topo: SurfaceTopology
    char_topo: SurfaceTopology | None
    use_cc: bool
    dt: float
    g: np.ndarray
    setup_s: float = 0.0
    sdf_s: float = 0.0
    pin_compliance: np.ndarray | None = None
    pin_lift: np.ndarray | None = None


def build_model(garment_verts, faces, rest_verts, body_sequence: BodySequence,
                options: ClothOptions | None = None, *, face_piece=None, face_layer=None,
                piece_names=None, pins: Pins | None = None, rest_triangles=None) -> ClothModel:
    """Validate the inputs and build the :class:`ClothModel` (arguments as :func:`simulate`)."""
    t_start = time.perf_counter()
    opts = (options or ClothOptions()).validate()
    x0 = validate_vertices(garment_verts, "garment_verts")
    rest_in = validate_vertices(rest_verts, "rest_verts")
    if rest_in.shape != x0.shape:
        raise InvalidMeshError(f"rest_verts {rest_in.shape} and garment_verts {x0.shape} differ")
    faces_in = validate_faces(faces, len(x0), "garment")
    if not isinstance(body_sequence, BodySequence):
        raise OptionsError("body_sequence: expected a sdk.solve.transition.BodySequence")
    T = body_sequence.n_frames
    resize = _resize_factor(opts.resize, body_sequence)
    if rest_triangles is not None:
        rest_triangles = np.asarray(rest_triangles, dtype=np.float64)
        if rest_triangles.shape != (len(faces_in), 3, 3) or not np.all(np.isfinite(rest_triangles)):
            raise InvalidMeshError(f"rest_triangles must be finite ({len(faces_in)},3,3), got "
                                   f"{rest_triangles.shape}")
    G = _setup_garment(x0, faces_in, rest_in, opts, face_piece, face_layer, piece_names, resize,
                       rest_triangles)
    pin_idx, pin_tg = _pin_targets(pins, x0, T)
    w = G.w.copy()
    hard = pin_idx is not None and np.all(np.asarray(pins.compliance) == 0)
    if hard:
        w[pin_idx] = 0.0
    G.stretch.prepare(w)
    G.bend.prepare(w)
    if G.tacks is not None:
        G.tacks.prepare(w)
    proxy_topo, char_topo, tm_sdf = _colliders(body_sequence, opts)
    sc = opts.self_collision
    use_cc = sc == "all" or (sc in ("auto", "pieces") and (G.n_pieces > 1 or G.n_layers > 1))
    return ClothModel(opts, x0, faces_in, rest_in, rest_triangles, body_sequence, G, resize, w,
                      w > 0, hard, pins, pin_idx, pin_tg, proxy_topo, char_topo, use_cc,
                      1.0 / opts.fps, np.asarray(opts.gravity, dtype=np.float64),
                      time.perf_counter() - t_start, tm_sdf, *_pin_hold(pins, pin_idx))


def _pin_hold(pins: Pins | None, pin_idx):
    """(per-pin compliance (K,), lift-only mask (K,) or None when no pin is lift-only)."""
    if pin_idx is None:
        return None, None
    lift = np.broadcast_to(np.asarray(pins.lift_only, bool), pin_idx.shape).copy()
    return np.broadcast_to(np.asarray(pins.compliance, np.float64), pin_idx.shape).copy(), \
        (lift if lift.any() else None)


def _colliders(seq: BodySequence, opts: ClothOptions):
    """Proxy and (optional) character collider topologies, the character's SDF attached
    (prebuilt when the sequence carries one of the right voxel size)."""
    proxy_topo = SurfaceTopology(seq.faces, seq.vertices[0], opts.sample_spacing, "body")
    char_topo, tm_sdf = None, 0.0
    if seq.character_frames > 0:
        char_topo = SurfaceTopology(seq.character_faces, seq.character_vertices,
                                    opts.sample_spacing, "character")
        prebuilt = seq.character_sdf
        closed, h = _field_spec(seq.character_vertices, char_topo, opts.character_sdf_voxel)
        if prebuilt is not None and h > 0 and abs(prebuilt.h - h) < 1e-9:
            char_topo.sdf = prebuilt
        elif h > 0:
            ts = time.perf_counter()
            char_topo.sdf = _build_field(seq.character_vertices, char_topo, closed, h)
            tm_sdf = time.perf_counter() - ts
        char_topo.closed = closed
    return proxy_topo, char_topo, tm_sdf


def simulate(garment_verts, faces, rest_verts, body_sequence: BodySequence,
             options: ClothOptions | None = None, *, face_piece=None, face_layer=None,
             piece_names=None, pins: Pins | None = None, rest_triangles=None,
             progress=None) -> ClothResult:
    """Fit a garment to a body sequence with XPBD.  Pure function: inputs are not modified.

    garment_verts (N,3) m: the garment placed on the body of frame 0.
    faces (F,3) int: any triangle mesh (non-manifold edges, several components and
      duplicate faces are fine; index-degenerate faces are ignored by the physics).
    rest_verts (N,3) m: the rest shape (lengths, angles, masses); often = garment_verts.
    body_sequence: the collider per frame (see sdk.solve.transition).
    face_piece (F,) ints: garment pieces (default: connected components); piece_names
      lets ``options.piece_materials`` use names.  face_layer (F,) ints: 0 = innermost.
    pins: optional :class:`Pins`.
    rest_triangles (F,3,3) m: optional per-face rest triangles (e.g. sewing-pattern panels
      laid out in 3D); then rest lengths, areas and masses come from them, every hinge rests
      flat, and rest_verts only centres the resize.
    progress: optional ``callable(frames_done, n_frames)``, called after every frame with the
      number of frames finished so far (1 .. n_frames).
    Returns a :class:`ClothResult`; output vertex count/order equal the input's.
    """
    t_start = time.perf_counter()
    model = build_model(garment_verts, faces, rest_verts, body_sequence, options,
                        face_piece=face_piece, face_layer=face_layer, piece_names=piece_names,
                        pins=pins, rest_triangles=rest_triangles)
    state = init_state(model)
    T = body_sequence.n_frames
    for k in range(T):
        step_frame(model, state)
        if progress is not None:
            progress(k + 1, T)
    report = unclip_final(model, state)
    res = finish(model, state, time.perf_counter() - t_start)
    if report is not None:
        res.info["unclip"] = report.to_dict()
    return res


def unclip_final(model: ClothModel, state: ClothState):
    """The face-level clean-up (:func:`unclip.unclip`) of a state whose last frame was on the
    real character, in place on ``state.x`` (and its last stored frame); its report, or None."""
    seq = model.body
    if not model.opts.unclip or model.char_topo is None or seq.character_frames == 0:
        return None
    from .unclip import IndexMemo

    t = time.perf_counter()
    C, CF, closed = seq.character_vertices, model.char_topo.faces, bool(model.char_topo.closed)
    idx = (seq.character_index or IndexMemo()).get(C, CF, closed)
    state.x, report = unclip(state.x, model.faces, idx.winding, idx.surface, movable=model.free,
                             segments=idx.segments)
    if state.frames is not None:
        state.frames[-1] = state.x
    state.timings["unclip"] = time.perf_counter() - t
    return report


def _inside_test_name(topo) -> str | None:
    """How the solver told inside from outside on the real character (None: never used)."""
    if topo is None:
        return None
    if topo.sdf is None:
        return "face_normals"
    return "voxel_sdf_coarse (closed surface)" if topo.closed else "voxel_sdf"


def finish(model: ClothModel, state: ClothState, total_s: float | None = None) -> ClothResult:
    """The :class:`ClothResult` of a state after its last frame (info: counts, hashes, the
    cache key)."""
    G, opts, contact = model.garment, model.opts, state.contact
    tm = dict(state.timings)
    tm["total"] = total_s if total_s is not None else sum(tm.values())
    opt_hash = hashlib.sha256(json.dumps(opts.to_dict(), sort_keys=True,
                                         default=str).encode()).hexdigest()[:16]
    info = dict(n_vertices=len(model.x0), n_faces=int(len(model.faces)),
                n_edges=int(len(G.stretch.edges)), n_hinges=int(len(G.bend.stencils)),
                n_tacks=int(len(G.tacks)) if G.tacks is not None else 0,
                n_pins=int(len(model.pin_idx)) if model.pin_idx is not None else 0,
                pins_bound=(int(state.pin_gain.sum()) if state.pin_gain is not None
                            else int(len(model.pin_idx)) if model.pin_idx is not None else 0),
                n_pieces=G.n_pieces, n_layers=G.n_layers, piece_mass_kg=G.piece_mass.tolist(),
                n_frames=model.body.n_frames, cloth_contact=bool(model.use_cc),
                resize=model.resize.tolist(), projections=int(state.projections),
                candidate_refreshes=int(contact.n_refresh), contact_tests=int(contact.n_tests),
                full_contact_tests=int(contact.n_full_total),
                face_samples=len(G.samples) if G.samples is not None else 0,
                face_sample_tests=int(state.face.n_tests) if state.face is not None else 0,
                face_sample_pushes=int(state.face.n_pushes) if state.face is not None else 0,
                settled_substeps_skipped=int(state.settled_substeps_skipped),
                projections_per_s=float(state.projections / max(tm["constraints"], 1e-9)),
                body_duplicate_faces_removed=int(model.proxy_topo.n_duplicates_removed),
                character_duplicate_faces_removed=(int(model.char_topo.n_duplicates_removed)
                                                   if model.char_topo is not None else 0),
                character_inside_test=_inside_test_name(model.char_topo),
                options=opts.to_dict(),
                inputs=dict(garment=_digest(model.x0, model.faces),
                            rest=_digest(model.rest, model.rest_triangles),
                            body=model.body.digest(), options=opt_hash))
    info["cache_key"] = _digest(np.frombuffer(json.dumps(info["inputs"], sort_keys=True).encode(),
                                              np.uint8))
    return ClothResult(state.x, model.faces.copy(), state.stats, tm, info, state.frames)
