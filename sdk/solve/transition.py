"""Body transition for the cloth stage: the proxy fitted inside the garment morphs into the
proxy+D fitted to the character, then holds still while the garment settles; optionally the
last frames collide with the real character mesh instead of its proxy.

``make_transition`` samples the body model along a smoothstep schedule alpha(k):
betas, displacement d, scale s and root translation go linearly in alpha; every joint's
local rotation goes by quaternion slerp (shortest arc).  The result, :class:`BodySequence`,
holds surface vertices per frame and is what :func:`sdk.solve.cloth.simulate` consumes.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import OptionsError, InvalidMeshError

#: m: the proxy grows this far beyond the character's surface where it covers it
#: (cover_character). Measured on the captured GR3 shorts / GR2 shirt / demo scenes: 3 and 5 mm
#: (and 2 or 5 smoothing passes) agree within the scenes' run-to-run spread.
COVER_MARGIN = 0.003
#: frames over which the cover grows in, just before the collider switches to the character
COVER_FRAMES = 4
#: m: character points farther outside the proxy than this are not a bulge of the body the
#: proxy missed (a prop, a far-out accessory): the cover leaves them alone
COVER_REACH = 0.10
COVER_SMOOTH = 2   # passes that spread each proxy vertex's offset to its neighbours (max-mean)


def smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def slerp_axis_angle(pose0: np.ndarray, pose1: np.ndarray, t: float) -> np.ndarray:
    """Per-joint slerp of local rotations given as axis-angle (J,3) -> (J,3)."""
    r0 = Rotation.from_rotvec(pose0)
    rel = (r0.inv() * Rotation.from_rotvec(pose1)).as_rotvec()
    return (r0 * Rotation.from_rotvec(t * rel)).as_rotvec()


@dataclass
class BodySequence:
    """A collider sequence for the cloth solver.

    vertices (T,V,3) m: the proxy surface at every frame (same faces throughout).
    faces (F,3) int64.
    scale (3,): the final fitted xyz scale s (used by ``resize="auto"``).
    alpha (T,): transition parameter per frame (1 on the static frames).
    character_vertices (Vc,3) / character_faces (Fc,3): the real character mesh, or None.
    character_frames: how many of the last frames collide with the character mesh instead
    of the proxy (0 when there is no character mesh).
    character_sdf: a prebuilt ``VoxelSDF`` of that character mesh (optional; the solver builds
    one when None, so a caller dressing many garments on one character builds it once).
    character_index: a :class:`sdk.solve.cloth.unclip.IndexMemo` that keeps the final clean-up's
    indices of that mesh between runs (optional: a resize, or the next garment, then skips
    their 0.3 s build on a 13k-vertex character).
    """
    vertices: np.ndarray
    faces: np.ndarray
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    alpha: np.ndarray | None = None
    character_vertices: np.ndarray | None = None
    character_faces: np.ndarray | None = None
    character_frames: int = 0
    character_sdf: object | None = None
    character_index: object | None = None

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim == 2:
            v = v[None]
        if v.ndim != 3 or v.shape[-1] != 3 or v.shape[0] < 1:
            raise InvalidMeshError(f"BodySequence.vertices must be (T,V,3), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise InvalidMeshError("BodySequence.vertices holds non-finite coordinates")
        self.vertices = v
        self.faces = np.asarray(self.faces, dtype=np.int64)
        self.scale = np.broadcast_to(np.asarray(self.scale, dtype=np.float64), (3,)).copy()
        if self.alpha is None:
            self.alpha = np.linspace(0.0, 1.0, len(v)) if len(v) > 1 else np.ones(1)
        self.alpha = np.asarray(self.alpha, dtype=np.float64)
        if (self.character_vertices is None) != (self.character_faces is None):
            raise OptionsError("BodySequence: give both character_vertices and character_faces")
        if self.character_vertices is None:
            self.character_frames = 0
        else:
            self.character_vertices = np.asarray(self.character_vertices, dtype=np.float64)
            self.character_faces = np.asarray(self.character_faces, dtype=np.int64)
            if not 0 <= int(self.character_frames) <= len(v):
                raise OptionsError(f"BodySequence.character_frames must be in [0, {len(v)}], "
                                   f"got {self.character_frames}")
            self.character_frames = int(self.character_frames)

    @property
    def n_frames(self) -> int:
        return len(self.vertices)

    def uses_character(self, k: int) -> bool:
        return self.character_frames > 0 and k >= self.n_frames - self.character_frames

    @classmethod
    def static(cls, vertices, faces, n_frames: int = 1) -> "BodySequence":
        v = np.asarray(vertices, dtype=np.float64)
        return cls(np.repeat(v[None], n_frames, axis=0), faces)

    def digest(self) -> str:
        """Content hash of the sequence (sdk.results.hash_arrays)."""
        from ..results import hash_arrays

        return hash_arrays(self.vertices, self.faces, self.scale, self.character_vertices, self.character_faces,
                           self.character_frames)[:16]

    def save(self, path) -> None:
        arrays = dict(vertices=self.vertices.astype(np.float32), faces=self.faces,
                      scale=self.scale, alpha=self.alpha)
        if self.character_vertices is not None:
            arrays.update(character_vertices=self.character_vertices,
                          character_faces=self.character_faces)
        header = dict(kind="BodySequence", schema_version=1,
                      character_frames=self.character_frames, digest=self.digest())
        np.savez_compressed(path, header_json=np.array(json.dumps(header)), **arrays)

    @classmethod
    def load(cls, path) -> "BodySequence":
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header_json"]))
            if header.get("kind") != "BodySequence":
                raise OptionsError(f"{path}: not a BodySequence file")
            return cls(z["vertices"].astype(np.float64), z["faces"], z["scale"], z["alpha"],
                       z["character_vertices"] if "character_vertices" in z else None,
                       z["character_faces"] if "character_faces" in z else None,
                       header["character_frames"])


# names used by sdk.solve.register's ProxyFit (theta_c, beta_c) and ProxyDFit (theta_b,
# beta_b, d, s) beside the body-model names
_ALIASES = {"pose": ("pose", "theta_c", "theta_b", "theta"),
            "betas": ("betas", "beta_c", "beta_b", "beta"),
            "transl": ("transl",), "displacement": ("displacement", "d"), "scale": ("scale", "s")}


def _get(obj, name, default=None):
    for n in _ALIASES.get(name, (name,)):
        v = obj.get(n) if isinstance(obj, dict) else getattr(obj, n, None)
        if v is not None:
            return v
    return default


def _params(obj, which: str, n_joints: int, n_betas: int, n_verts: int):
    pose = _get(obj, "pose")
    if pose is None:
        raise OptionsError(f"{which}.pose is required (J,3 axis-angle)")
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    if len(pose) != n_joints:
        raise OptionsError(f"{which}.pose: expected {n_joints} joints, got {len(pose)}")
    betas = _get(obj, "betas")
    betas = np.zeros(n_betas) if betas is None else np.asarray(betas, dtype=np.float64).reshape(-1)
    if len(betas) != n_betas:
        raise OptionsError(f"{which}.betas: expected {n_betas} values, got {len(betas)}")
    transl = _get(obj, "transl")
    transl = np.zeros(3) if transl is None else np.asarray(transl, dtype=np.float64).reshape(3)
    d = _get(obj, "displacement")
    d = np.zeros((n_verts, 3)) if d is None else np.asarray(d, dtype=np.float64)
    if d.shape != (n_verts, 3):
        raise OptionsError(f"{which}.displacement: expected ({n_verts}, 3), got {d.shape}")
    s = _get(obj, "scale")
    s = np.ones(3) if s is None else np.broadcast_to(np.asarray(s, dtype=np.float64), (3,))
    for nm, a in (("pose", pose), ("betas", betas), ("transl", transl), ("displacement", d),
                  ("scale", s)):
        if not np.all(np.isfinite(a)):
            raise OptionsError(f"{which}.{nm} holds non-finite values")
    return pose, betas, transl, d, np.array(s)


def _start_end(body, start, end) -> tuple:
    """The validated (pose, betas, transl, displacement, scale) of the start and end fits."""
    J = int(getattr(body, "J", 24))
    B = int(getattr(body, "B", None) or np.asarray(body.shapedirs).shape[-1])
    V = int(getattr(body, "V", None) or len(body.v_template))
    return _params(start, "start", J, B, V), _params(end, "end", J, B, V)


def make_transition(body, start, end, n_transition: int = 30, n_static: int = 10,
                    character_vertices=None, character_faces=None,
                    character_frames: int | None = None) -> BodySequence:
    """Sample the body model from ``start`` to ``end``.

    body: anything with ``forward(pose, betas, transl, displacement, scale)`` returning an
      object with ``.vertices`` (V,3), plus ``faces``, ``J``/``B`` or ``v_template``
      (sdk.body contract).
    start: the proxy fitted inside the garment, with ``pose`` (J,3), ``betas`` (B,),
      optional ``transl`` (a register ProxyFit works: theta_c, beta_c); its displacement and
      scale are ignored (d = 0, s = 1 by design).
    end: the proxy+D fitted to the character: ``pose``, ``betas``, ``transl``,
      ``displacement`` (V,3), ``scale`` (3,) (or a ProxyDFit: theta_b, beta_b, d, s).
      Attributes or dict keys.
    n_transition frames go from alpha = 0 (frame 0, exactly ``start``) to alpha = 1 along a
    smoothstep; n_static frames repeat the end body.  With a character mesh the last
    ``character_frames`` frames (default: all static frames) collide with it instead.
    """
    if int(n_transition) < 2:
        raise OptionsError(f"n_transition must be >= 2, got {n_transition}")
    if int(n_static) < 0:
        raise OptionsError(f"n_static must be >= 0, got {n_static}")
    faces = np.asarray(body.faces, dtype=np.int64)
    (p0, b0, t0, _, _), (p1, b1, t1, d1, s1) = _start_end(body, start, end)
    V = len(d1)
    alpha = smoothstep(np.arange(n_transition) / (n_transition - 1))
    alpha = np.concatenate([alpha, np.ones(int(n_static))])
    verts = np.empty((len(alpha), V, 3))
    for k, a in enumerate(alpha[:n_transition]):          # one body evaluation per frame
        out = body.forward(slerp_axis_angle(p0, p1, a), (1 - a) * b0 + a * b1,
                           (1 - a) * t0 + a * t1, a * d1, (1 - a) * np.ones(3) + a * s1)
        verts[k] = np.asarray(out.vertices, dtype=np.float64)
    verts[n_transition:] = verts[n_transition - 1]
    if character_vertices is not None and character_frames is None:
        character_frames = int(n_static)
    return BodySequence(verts, faces, s1, alpha, character_vertices, character_faces,
                        character_frames or 0)


@dataclass(frozen=True)
class RigidAlignment:
    """The rigid part of a transition, applied before the cloth solver starts: the root's
    rotation ``R`` (3,3) and the pelvis moving from ``c0`` (3,) m to ``c1`` (3,) m.

    A garment made at the origin and worn by a character standing 0.9 m higher (or turned by
    30°) would otherwise be carried there by the solver: the cloth near the body follows it,
    the rest lags by inertia and pulls the garment down off the shoulders. Moving body and
    garment together first leaves the solver only the articulation and shape change."""
    R: np.ndarray
    c0: np.ndarray
    c1: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N,3) m points of the start frame -> the aligned start frame."""
        return (np.asarray(points, np.float64) - self.c0) @ self.R.T + self.c1


def rigid_alignment(body, start: dict, end: dict) -> tuple[dict, RigidAlignment]:
    """(start with the end's root rotation and pelvis position, the rigid map between them).

    start / end as for :func:`make_transition` (dicts of body-model parameters). The new start
    body is exactly the old one moved rigidly: the root rotation turns the whole body about its
    pelvis joint, and the translation moves that joint to where the end body has it."""
    (p0, b0, t0, _, _), (p1, b1, t1, d1, s1) = _start_end(body, start, end)
    c0 = np.asarray(body.forward(p0, b0, t0).joints[0], np.float64)
    c1 = np.asarray(body.forward(p1, b1, t1, d1, s1).joints[0], np.float64)
    R = (Rotation.from_rotvec(p1[0]) * Rotation.from_rotvec(p0[0]).inv()).as_matrix()
    pose = p0.copy()
    pose[0] = p1[0]
    aligned = dict(start, pose=pose, betas=b0, transl=t0 + (c1 - c0), displacement=None, scale=None)
    return aligned, RigidAlignment(R, c0, c1)


def cover_offsets(proxy_vertices, proxy_faces, character_vertices, character_faces,
                  margin: float = COVER_MARGIN, reach: float = COVER_REACH,
                  smooth: int = COVER_SMOOTH) -> np.ndarray:
    """(V,3) m outward offsets of the proxy's vertices (along their normals) that put the
    character's vertices and face centres at least ``margin`` inside the proxy: each character
    point outside the proxy by s (along the normal of its closest proxy face, s <= ``reach``)
    lifts that face's three corners by s + margin; ``smooth`` max-mean passes then spread each
    lift to the neighbours so the grown surface has no single-vertex spikes."""
    from ..geometry import SurfaceIndex
    from ..mesh import face_normals, vertex_normals
    from .register.geom import neighbour_mean

    P, PF = np.asarray(proxy_vertices, np.float64), np.asarray(proxy_faces, np.int64)
    C, CF = np.asarray(character_vertices, np.float64), np.asarray(character_faces, np.int64)
    S = np.concatenate([C, C[CF].mean(axis=1)])
    _, q, face, _ = SurfaceIndex.build(P, PF).query(S)
    n = face_normals(P, PF)[face]
    out = np.einsum("ij,ij->i", S - q, n) / np.maximum(np.linalg.norm(n, axis=1), 1e-30)
    lift = np.where(out <= reach, out + margin, 0.0)
    o = np.zeros(len(P))
    for j in range(3):
        np.maximum.at(o, PF[face, j], lift)
    mean = neighbour_mean(PF, len(P))
    for _ in range(int(smooth)):
        o = np.maximum(o, mean @ o)
    return o[:, None] * vertex_normals(P, PF)


def cover_character(seq: BodySequence, margin: float = COVER_MARGIN, frames: int = COVER_FRAMES) -> BodySequence:
    """``seq`` with its proxy grown over the character's surface (:func:`cover_offsets` at the
    final pose) over the ``frames`` frames before the collider switches to the character, and
    kept grown after it (pins riding on the proxy stay on the grown surface).

    Why: proxy+D is a least-squares fit, so wherever the character stands out of it (a robot's
    hip actuators and box corners stand 1-8 cm out; the demo character's surface up to 2 cm)
    cloth resting on the proxy is inside the character when the switch comes, all at once,
    and tension holds much of it there. Grown in over a few frames, the proxy pushes the cloth
    out first. Captured scenes, without -> with: GR3 shorts clipping faces 1.82 -> 1.45 %,
    interpenetration 0.79 -> 0.55 %, mean |strain| 3.25 -> 2.85 %; GR2 shirt 1.46 -> 0.81 %,
    0.61 -> 0.12 %, 4.78 -> 3.96 %; the demo equal within its run-to-run spread (median of runs
    moved by 1e-12 m: clipping 0.06 -> 0.07 %, strain 3.47 -> 3.37 %).
    A sequence without character frames is returned as it is."""
    if seq.character_frames == 0:
        return seq
    delta = cover_offsets(seq.vertices[-1], seq.faces, seq.character_vertices, seq.character_faces, margin)
    first = seq.n_frames - seq.character_frames - int(frames)
    w = np.clip((np.arange(seq.n_frames) - first + 1) / max(int(frames), 1), 0.0, 1.0)
    return replace(seq, vertices=seq.vertices + w[:, None, None] * delta[None])
