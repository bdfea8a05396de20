"""The pipeline's stage functions and the typed values they pass each other.

Each ``*_stage`` function is pure: it reads its inputs (meshes, the proxy body, the results of
the stages it consumes) and its options dataclass, and returns a cacheable result. The graph
(:mod:`sdk.graph`) declares which stage consumes which, derives their cache keys and runs them.
The geometry they call lives in the modules named for it: ``sdk.correspond`` (correspondences),
``sdk.solve.register`` (fits), ``sdk.solve.humanoid``, ``sdk.solve.waistband``,
``sdk.solve.sewing``, ``sdk.solve.transition`` and ``sdk.solve.cloth``.
Units: metres, y-up.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import numpy as np

from .correspond.baseline import character_nearest_proxy, garment_nearest_proxy
from .correspond.types import BodyCorrespondence, GarmentCorrespondence
from .defaults import TRANSITION_FRAMES
from .errors import OptionsError
from .solve.cloth import ClothOptions, ClothResult, Pins, simulate
from .solve.cloth.rest import RestRepair, repair_box_mesh_rest
from .solve.humanoid import check_fit, check_pairs, check_upright, fit_chamfer
from .solve.register import (CharacterFitOptions, GarmentFitOptions, ProxyDFit, ProxyFit, fit_inside_garment,
                             fit_to_character)
from .solve.sewing import RAISE_ARMS_MAX_ARM_SHARE, SEW_FRAMES, arm_coverage, sewing_pose
from .solve.waistband import (SHOULDER_BIND, SHOULDER_COMPLIANCE, SHOULDER_LIFT_ONLY, SHOULDER_REACH, WAIST_COMPLIANCE,
                              anchor_vertices, outfit_shoulders, outfit_waistbands)
from .models import model_path  # shipped files, or the user's re-exports in $LUIVITON_MODELS

# solver effort per quality level (standard = the solver's defaults, measured in bench/cloth.py)
QUALITY = {"draft": dict(substeps=10, stretch_iterations=3, bend_every=3),
           "standard": dict(),
           "high": dict(substeps=30, stretch_iterations=6, bend_every=1)}
def garment_model() -> str:
    """The garment network file the stage reads (shipped, or the user's in $LUIVITON_MODELS)."""
    return model_path("garment_corr")


def body_model() -> str:
    """The body network file the stage reads (shipped, or the user's in $LUIVITON_MODELS)."""
    return model_path("body_corr")


#: static frames on the character to re-settle a resized garment. 6 instead of 8, on the captured
#: resize scenes (median of 2-5 runs each, inputs moved by 1e-12 m to expose the spread):
#: demo mean |strain| 2.66 -> 2.70 %, clipping faces 0.14 -> 0.115 %; GR3 shorts 2.50 -> 2.51 %,
#: 1.56 -> 1.52 %; GR2 shirt 3.70 -> 3.69 %, 1.42 -> 1.44 %; 1.2-1.3x less cloth time (10: +1.3 s,
#: same result)
RESIZE_FRAMES = 6


# ----------------------------------------------------------------------------- values

@dataclass(frozen=True)
class Outfit:
    """Garments concatenated into one simulation mesh, inner layer first.

    vertices (N,3) m and faces (F,3) of all garments; piece (N,) and layer (N,) per vertex
    (outfit numbering: explicit layer ids win, else list order); piece_names ("garment:piece");
    offsets (G+1,): garment i owns vertices offsets[i]..offsets[i+1]. The garments are not
    modified.
    """

    garments: tuple
    vertices: np.ndarray
    faces: np.ndarray
    piece: np.ndarray
    layer: np.ndarray
    piece_names: tuple
    offsets: tuple

    @classmethod
    def combine(cls, garments) -> "Outfit":
        garments = tuple(garments)
        by_order = len(garments) > 1 and all(int(g.layer.max()) == 0 for g in garments)
        V, F, piece, layer, names, offs = [], [], [], [], [], [0]
        for i, g in enumerate(garments):
            V.append(g.vertices)
            F.append(g.faces + offs[-1])
            piece.append(g.piece + len(names))
            layer.append(np.full(len(g.vertices), i, np.int64) if by_order else g.layer)
            names += [f"{g.mesh.name}:{n}" for n in g.piece_names]
            offs.append(offs[-1] + len(g.vertices))
        return cls(garments=garments, vertices=np.concatenate(V), faces=np.concatenate(F),
                   piece=np.concatenate(piece), layer=np.concatenate(layer), piece_names=tuple(names),
                   offsets=tuple(offs))

    def split(self, vertices) -> list:
        """Per-garment rows of an (N,...) array in outfit numbering."""
        return [vertices[a:b] for a, b in zip(self.offsets[:-1], self.offsets[1:])]

    def piece_materials(self, materials) -> dict:
        """{piece name: material spec}: a garment's own per-piece materials, else its material."""
        return {f"{g.mesh.name}:{p}": g.materials.get(p, materials[gi])
                for gi, g in enumerate(self.garments) for p in g.piece_names}

    def key_items(self) -> list:
        """What the cloth stage reads of the outfit, for its cache key."""
        pins = outfit_user_pins(self)
        return [self.vertices, self.faces, self.piece, self.layer, list(self.piece_names), list(self.offsets),
                [g.materials for g in self.garments], *(pins if sum(map(len, pins)) else ())]


@dataclass
class CharacterSDF:
    """The cloth solver's signed-distance grid of a character (a cached stage: 2-6 s to build on
    a 13-20k-vertex character, reused by every garment and every resize on it; 0.5 s at twice
    the voxel for a character that is one closed, consistently wound surface:
    ``sdk.solve.cloth.sdf_voxel``).
    phi (X,Y,Z) float32 m (negative inside), origin (3,) m (centre of voxel 0), h m."""

    phi: np.ndarray
    origin: np.ndarray
    h: float

    @classmethod
    def build(cls, character, voxel: float = ClothOptions.character_sdf_voxel) -> "CharacterSDF":
        from .solve.cloth import character_sdf

        g = character_sdf(character.vertices, character.faces, voxel)
        return cls(phi=g.phi, origin=g.origin, h=g.h)

    def grid(self):
        from .solve.cloth.sdf import VoxelSDF

        return VoxelSDF.from_grid(self.phi, self.origin, self.h)

    def index_memo(self):
        """The solver's clean-up indices of this character, kept with this result in memory
        (not on disk): every drape and resize on the character in one process builds them once."""
        if "_index_memo" not in self.__dict__:
            from .solve.cloth.unclip import IndexMemo

            self.__dict__["_index_memo"] = IndexMemo()
        return self.__dict__["_index_memo"]


@dataclass
class ClothScene:
    """The cloth problem of one outfit, built once and shared by :func:`drape` and
    :func:`settle_resized`: rest shape (the outfit's vertices), faces, pieces and layers,
    per-piece materials and solver effort (``options``), the box-mesh rest repair, the
    waistband vertices held at the body and the tops' shoulder bands held where they rest on
    it (outfit numbering)."""

    outfit: Outfit
    repair: RestRepair
    options: ClothOptions
    waist: np.ndarray
    shoulders: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def box_mesh(self) -> bool:
        return self.repair.rest_triangles is not None

    @classmethod
    def build(cls, outfit: Outfit, materials, size, quality: str, gcorr, body,
              solver: ClothOptions | None = None) -> "ClothScene":
        base = solver or ClothOptions()
        copts = replace(base, material=materials[0], piece_materials=outfit.piece_materials(materials), resize=size,
                        **QUALITY[quality])
        # bottoms are held at the waist (as a waistband or belt would): without it a loose waist
        # on a slim character slides down the legs
        waist = outfit_waistbands(outfit.offsets, outfit.garments, gcorr, body)
        return cls(outfit=outfit, repair=repair_box_mesh_rest(outfit.vertices, outfit.faces), options=copts,
                   waist=waist, shoulders=outfit_shoulders(outfit.offsets, outfit.garments, gcorr, body))

    def simulate(self, start, seq, weightless_frames: int = 0, pin_start: int = 0, progress=None) -> ClothResult:
        """Run the solver from ``start`` (N,3) m along the body sequence ``seq``;
        ``progress(frame, n_frames)`` is called after every frame."""
        o = self.outfit
        pins = cloth_pins(o, self.waist, seq, np.asarray(start, np.float64), pin_start, self.shoulders)
        res = simulate(start, o.faces, o.vertices, seq, replace(self.options, weightless_frames=weightless_frames),
                       face_piece=o.piece[o.faces[:, 0]], face_layer=o.layer[o.faces[:, 0]],
                       piece_names=list(o.piece_names), rest_triangles=self.repair.rest_triangles, pins=pins,
                       progress=progress)
        res.info["waistband_vertices"] = int(len(self.waist))
        res.info["shoulder_band_vertices"] = int(len(self.shoulders))
        return res


class CharacterColliders:
    """What the metrics of every garment dressed on one character reuse (memory only, made on
    first use): the inside tester of the character mesh."""

    def __init__(self, character):
        self._character = character
        self._memo = None
        self._inside = None

    def offer(self, memo) -> None:
        """The cloth stage's clean-up indices (:meth:`CharacterSDF.index_memo`): when the tester
        is not made yet and they are of this closed mesh, it is made of them (the same winding
        number, segment and closest-point indices, not built twice)."""
        if self._inside is None:
            self._memo = memo

    @property
    def inside(self):
        if self._inside is None:
            from .geometry import InsideTester

            V, F = np.asarray(self._character.vertices, np.float64), np.asarray(self._character.faces, np.int64)
            idx = self._memo.built(V, F) if self._memo is not None else None
            self._inside = (InsideTester(idx.winding, None, idx.segments, idx.surface) if idx is not None
                            else InsideTester.build(V, F))
        return self._inside


# ----------------------------------------------------------------------------- stage options

@dataclass(frozen=True)
class CorrespondenceStageOptions:
    """method: "auto" (the network; nearest-point fallback when its file is missing) or
    "nearest"; net: the network's own options (GarmentCorrOptions / BodyCorrOptions, defaults
    included in the key)."""

    method: str
    net: object

    def validate(self) -> "CorrespondenceStageOptions":
        if self.method not in ("auto", "nearest"):
            raise OptionsError(f"options.correspondence: must be 'auto' or 'nearest', got {self.method!r}")
        return self


@dataclass(frozen=True)
class GarmentFitStageOptions:
    """The inside-garment fit's options for ordinary garments and for box meshes."""

    default: GarmentFitOptions = field(default_factory=GarmentFitOptions)
    box_mesh: GarmentFitOptions = field(default_factory=GarmentFitOptions.box_mesh)

    def validate(self) -> "GarmentFitStageOptions":
        return self


@dataclass(frozen=True)
class CharacterFitStageOptions:
    fit: CharacterFitOptions = field(default_factory=CharacterFitOptions)

    def validate(self) -> "CharacterFitStageOptions":
        if hasattr(self.fit, "validate"):
            self.fit.validate()
        return self


@dataclass(frozen=True)
class SDFStageOptions:
    voxel: float = ClothOptions.character_sdf_voxel   # m

    def validate(self) -> "SDFStageOptions":
        if not self.voxel > 0:
            raise OptionsError(f"character_sdf.voxel: must be > 0, got {self.voxel!r}")
        return self


@dataclass(frozen=True)
class ClothStageOptions:
    """materials: per garment (preset names or specs); size, frames, static_frames,
    character_frames, quality: as in :class:`sdk.DressOptions`; solver: the solver options the
    stage starts from (its defaults are part of the key)."""

    materials: tuple = ("cotton",)
    size: object = None
    frames: int = TRANSITION_FRAMES
    static_frames: int = 10
    character_frames: int = 6
    quality: str = "standard"
    solver: ClothOptions = field(default_factory=ClothOptions)

    def validate(self) -> "ClothStageOptions":
        if self.quality not in QUALITY:
            raise OptionsError(f"options.quality: must be one of {sorted(QUALITY)}, got {self.quality!r}")
        return self


# ----------------------------------------------------------------------------- stages

def garment_correspondence(vertices, faces, body, method: str = "auto", net=None) -> GarmentCorrespondence:
    """Network correspondences, or nearest-point projection (forced, or when the model is missing)."""
    if method == "auto" and os.path.exists(model_path("garment_corr")):
        from .correspond.garment_to_proxy import garment_to_proxy

        return garment_to_proxy(vertices, faces, body, options=net)
    f, b = garment_nearest_proxy(vertices, body)
    why = "nearest-point baseline" if method == "nearest" else "nearest-point fallback (garment_corr.onnx missing)"
    return GarmentCorrespondence.from_surface_points(body, f, b, why)


def body_correspondence(vertices, faces, body, method: str = "auto", net=None) -> BodyCorrespondence:
    check_upright(vertices)
    if method == "auto" and os.path.exists(model_path("body_corr")):
        from .correspond.body_to_proxy import body_to_proxy

        return body_to_proxy(vertices, faces, body, options=net)
    f, b = character_nearest_proxy(vertices, body)
    why = "nearest-point baseline" if method == "nearest" else "nearest-point fallback (body_corr.onnx missing)"
    return BodyCorrespondence.from_surface_points(body, f, b, why)


#: share of a garment's faces the inside fit may pass through before it is redone with the
#: cloth-point term on (the realistic corpus: 39-62 % on the five gross failures, undersized
#: shorts and tanks, against at most 2.1 % on the other 39 garments)
FIT_RETRY_CLIPPING = 0.10
#: the cloth-point term's weight for that retry (GarmentFitOptions.w_cloth_inside; session 8's)
FIT_RETRY_CLOTH_INSIDE = 100.0


def fit_garment(vertices, faces, corr: GarmentCorrespondence, body,
                options: GarmentFitStageOptions | None = None) -> ProxyFit:
    """Proxy inside the garment; box meshes (flat panels joined by seam slivers, detected as the
    cloth stage does) get the box-mesh preset, which keeps the proxy a plausible body. A fit
    that passes through more than FIT_RETRY_CLIPPING of an ordinary garment's faces is redone
    with the cloth-point term on, and the one that passes through fewer is kept
    (``stats['cloth_inside_retry']`` says so); ``stats['fit_clipping']`` is the kept fit's
    :func:`fit_clipping`."""
    o = options or GarmentFitStageOptions()
    box = repair_box_mesh_rest(vertices, faces).rest_triangles is not None
    opts = o.box_mesh if box else o.default

    def attempt(fit_options):
        f = fit_inside_garment(body, vertices, faces, corr.face_id, corr.bary, corr.confidence, options=fit_options)
        return f, fit_clipping(vertices, faces, f.vertices(body), body.faces)

    fit, clip = attempt(opts)
    if not box and opts.w_cloth_inside == 0 and clip["fit_clipping_faces"] > FIT_RETRY_CLIPPING:
        again, clip2 = attempt(replace(opts, w_cloth_inside=FIT_RETRY_CLOTH_INSIDE))
        kept = clip2["fit_clipping_faces"] < clip["fit_clipping_faces"]
        retry = dict(first=clip["fit_clipping_faces"], retried=clip2["fit_clipping_faces"],
                     kept="retried" if kept else "first")
        if kept:
            fit, clip = again, clip2
        fit.stats["cloth_inside_retry"] = retry
    fit.stats["options_preset"] = opts.preset
    fit.stats["fit_clipping"] = clip
    return fit


def fit_character(vertices, faces, corr: BodyCorrespondence, body,
                  options: CharacterFitStageOptions | None = None) -> ProxyDFit:
    """Proxy+D fit; raises NotHumanoidError when even the best fit stays far from the character."""
    o = options or CharacterFitStageOptions()
    w = corr.weight
    check_pairs(w)
    fit = fit_to_character(body, vertices, faces, np.arange(len(w)), corr.face_id, corr.bary, w, options=o.fit)
    cd = fit_chamfer(fit.vertices(body), vertices)
    fit.stats["chamfer_height_norm"] = cd
    check_fit(cd, corr.method)
    return fit


def outfit_user_pins(outfit: Outfit) -> tuple[np.ndarray, np.ndarray]:
    """(attach ids, fix ids) of the garments' user pins (:mod:`sdk.pins`), outfit numbering."""
    from .pins import pin_vertices

    att, fix = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for g, o in zip(outfit.garments, outfit.offsets[:-1]):
        a, f = pin_vertices(g)
        att.append(o + a)
        fix.append(o + f)
    return np.concatenate(att), np.concatenate(fix)


def riding_targets(x0: np.ndarray, seq) -> np.ndarray:
    """(T,K,3) targets of points ``x0`` (K,3) that ride on the sequence's body: the proxy surface
    point each starts nearest to (same face and barycentrics every frame), lifted by its initial
    distance along that face's normal *as the face turns*, so a strap on a shoulder that rotates
    stays on the outside of it (a fixed world offset would end up inside the body)."""
    from .geometry import SurfaceIndex

    _, q, face, bary = SurfaceIndex.build(seq.vertices[0], seq.faces).query(x0)
    tri = np.asarray(seq.vertices)[:, np.asarray(seq.faces)[face]]          # (T,K,3 corners,3)
    on_body = np.einsum("tkcd,kc->tkd", tri, bary)
    n = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-12)
    off = x0 - q
    lift = np.einsum("kd,kd->k", off, n[0])                                  # signed distance along n
    return on_body + lift[None, :, None] * n + (off - lift[:, None] * n[0])[None]


def cloth_pins(outfit: Outfit, waist: np.ndarray, seq, x0: np.ndarray, start_frame: int = 0,
               shoulders: np.ndarray | None = None):
    """One solver :class:`Pins` for the waistbands, the tops' shoulder bands and the user's pins
    (None when there are none).

    Without user pins the waistbands and shoulder bands are attached by the solver itself (bound
    where they are at ``start_frame``; shoulder-band vertices only within SHOULDER_REACH of the
    body then, held at most SHOULDER_BIND off it). With user pins every pin gets per-frame
    targets: attached ones (waistbands, shoulder bands within reach at frame 0, ``attach``) ride
    on the proxy by :func:`riding_targets` (bound where they start, shoulder bands at most
    SHOULDER_BIND off it), ``fix`` ones hold their start position.
    Waistbands and user pins share a soft-but-stiff compliance (they reach their targets within
    micrometres at the solver's substep, and can start after a box mesh's sewing frames);
    shoulder bands are softer and lift-only (:func:`_hold`).
    """
    att, fix = outfit_user_pins(outfit)
    sh = np.setdiff1d(np.zeros(0, np.int64) if shoulders is None else shoulders, np.concatenate([waist, att, fix]))
    if not len(att) and not len(fix):
        idx = np.concatenate([waist, sh])
        return Pins(idx, attach_to_body=True, start_frame=start_frame, **_hold(len(waist), len(sh), SHOULDER_REACH)) \
            if len(idx) else None
    x_sh = x0[sh]
    if len(sh):       # targets are bound at frame 0 here, so the reach and the cap apply now
        from .geometry import SurfaceIndex

        from .solve.cloth.step import capped_offsets

        d, q, _, _ = SurfaceIndex.build(seq.vertices[0], seq.faces).query(x_sh)
        near = np.abs(d) <= SHOULDER_REACH
        sh, q = sh[near], q[near]
        x_sh = q + capped_offsets(x0[sh] - q, SHOULDER_BIND)   # as the solver caps Pins.max_offset
    att = np.union1d(np.setdiff1d(waist, fix), att)
    idx = np.concatenate([att, sh, fix])
    ride = np.concatenate([x0[att], x_sh])
    targets = np.concatenate([riding_targets(ride, seq) if len(ride) else np.zeros((seq.n_frames, 0, 3)),
                              np.repeat(x0[fix][None], seq.n_frames, axis=0)], axis=1)
    hold = _hold(len(att), len(sh), np.inf)
    return Pins(idx, targets=targets, start_frame=start_frame,
                compliance=np.r_[hold["compliance"], np.full(len(fix), WAIST_COMPLIANCE)],
                lift_only=np.r_[hold["lift_only"], np.zeros(len(fix), bool)])


def _hold(n_waist: int, n_shoulder: int, shoulder_radius: float) -> dict:
    """Per-pin compliance, bind radius and lift-only flags of n_waist waistband-like pins (stiff,
    full hold) followed by n_shoulder shoulder-band pins (soft, lift-only)."""
    return dict(compliance=np.r_[np.full(n_waist, WAIST_COMPLIANCE), np.full(n_shoulder, SHOULDER_COMPLIANCE)],
                bind_radius=np.r_[np.full(n_waist, np.inf), np.full(n_shoulder, shoulder_radius)],
                lift_only=np.r_[np.zeros(n_waist, bool), np.full(n_shoulder, SHOULDER_LIFT_ONLY)],
                max_offset=np.r_[np.full(n_waist, np.inf), np.full(n_shoulder, SHOULDER_BIND)])


def drape(scene: ClothScene, gfit: ProxyFit, cfit: ProxyDFit, character, body, opts: ClothStageOptions,
          gcorr: GarmentCorrespondence | None = None, sdf=None, progress=None) -> ClothResult:
    """Transition proxy → proxy+D (+ static frames, the last ones against the real character)
    and run the cloth solver along it. Rest shape = the input garments (scaled by ``opts.size``).

    Box meshes (flat panels joined by seam slivers, e.g. GarmentCode) get repaired rest
    triangles and SEW_FRAMES static frames on the fitted proxy first, so their seams close
    around the body before it starts to move. ``sdf``: a function returning the character's
    :class:`CharacterSDF` (called only when frames collide with the character).
    """
    from .solve.transition import cover_character, make_transition, rigid_alignment

    start, x0 = gfit.params(), scene.outfit.vertices
    if not len(outfit_user_pins(scene.outfit)[1]):   # "fix" pins keep the garment file's frame
        start, align = rigid_alignment(body, start, cfit.params())
        x0 = align.apply(x0)
    raised = scene.box_mesh and gcorr is not None and arm_coverage(gcorr, body) < RAISE_ARMS_MAX_ARM_SHARE
    if raised:
        start = sewing_pose(body, start)
    seq = cover_character(make_transition(body, start, cfit.params(), n_transition=opts.frames,
                                          n_static=opts.static_frames, character_vertices=character.vertices,
                                          character_faces=character.faces, character_frames=opts.character_frames))
    if sdf is not None and seq.character_frames > 0:
        seq.character_sdf, seq.character_index = sdf().grid(), sdf().index_memo()
    sew = SEW_FRAMES if scene.box_mesh else 0
    if sew:
        seq = replace(seq, vertices=np.concatenate([np.repeat(seq.vertices[:1], sew, axis=0), seq.vertices]),
                      alpha=np.concatenate([np.zeros(sew), seq.alpha]))
    res = scene.simulate(x0, seq, weightless_frames=sew, pin_start=sew, progress=progress)
    if scene.box_mesh:
        r = scene.repair
        res.info["seam_repair"] = {"sliver_edges": r.n_sliver_edges, "median_edge_m": r.median_edge,
                                   "sew_frames": SEW_FRAMES, "arms_raised": bool(raised)}
    return res


def settle_resized(scene: ClothScene, prev: ClothResult, cfit: ProxyDFit, character, body, sdf=None,
                   progress=None) -> ClothResult:
    """Resize without re-running the transition: start from the previous drape (already on the
    character), give the garment its new rest size and let it settle for RESIZE_FRAMES static
    frames against the real character mesh. Same physics as :func:`drape`, a fraction of the work."""
    from .solve.transition import BodySequence

    end = cfit.vertices(body)
    seq = BodySequence(np.repeat(end[None], RESIZE_FRAMES, axis=0), body.faces, scale=np.asarray(cfit.s),
                       alpha=np.ones(RESIZE_FRAMES), character_vertices=character.vertices,
                       character_faces=character.faces, character_frames=RESIZE_FRAMES,
                       character_sdf=sdf().grid() if sdf is not None else None,
                       character_index=sdf().index_memo() if sdf is not None else None)
    res = scene.simulate(prev.vertices, seq, progress=progress)
    res.info["resized_from_previous_drape"] = True
    return res


#: bump when dressing_metrics changes what it measures (cached metrics are keyed by it)
METRICS_VERSION = 5
#: mean |edge strain| above which a drape is reported as over-stretched (cotton stretches
#: ~1 %; the corpus's undersized garments, XS shorts or an L skirt on a heavy character, 24-35 %)
STRAIN_WARNING = 0.10


#: slid (body heights, the anchor's worse side) above which a drape is reported as slipped: the
#: corpus judges 0.05 a failure (the long robes whose fitted proxy does not reach their
#: shoulders end at 0.13-0.21)
SLID_WARNING = 0.05


def drape_warnings(metrics: dict, garment_names) -> list:
    """One warning per garment whose mean |edge strain| in ``metrics`` exceeds STRAIN_WARNING,
    and one per garment whose anchor slid more than SLID_WARNING down the body."""
    out = []
    for name in garment_names:
        s = metrics.get(f"{name}.mean_abs_strain")
        if s is not None and s > STRAIN_WARNING:
            out.append(f"{name}: mean edge strain {100 * s:.0f} % (the cloth is stretched or compressed far "
                       f"beyond its rest shape): the garment may be too small for this character (try a larger "
                       f"--size or --auto-size) or its rest shape may be wrong")
        sl = metrics.get(f"{name}.slid")
        if sl is not None and sl > SLID_WARNING:
            out.append(f"{name}: slid {sl:.2f} body heights down the body from where it is worn (its waistband, "
                       f"or its neckline and shoulders, on the worse side): it may be too loose there for this "
                       f"character (try a smaller --size), or pin it (--pin)")
    return out


@dataclass
class DrapeMetrics:
    """The cached :func:`dressing_metrics` of one drape (values: name -> number or None)."""

    values: dict


def dressing_metrics(verts: list, garments, character, colliders: CharacterColliders | None = None,
                     gfit: ProxyFit | None = None, cfit: ProxyDFit | None = None, body=None,
                     gcorr: GarmentCorrespondence | None = None, rest_scale=(1.0, 1.0, 1.0)) -> dict:
    """Metrics of a drape against the real character: interpenetration (vertices inside), the
    viewer-level ``clipping_faces`` / ``poke_through_*`` / ``slid`` (sdk.metrics), mean and p95
    |edge strain| against the rest shape without box-mesh seam bridges. ``slid`` needs both fits,
    the body and the garment correspondence (None when they are not given).

    rest_scale: the size factors (x, y, z) the cloth stage gave the rest shape (a resize or
    ``size``): strain is measured against the garment the user asked for, not the input's
    size (a 5 % larger t-shirt re-settled on the demo is 3.6 % strained against its own rest
    shape, 7.1 % against the input's)."""
    from . import metrics as M

    tester = (colliders or CharacterColliders(character)).inside
    out = {}
    allv = np.concatenate(verts)
    allf = np.concatenate([g.faces + o for g, o in zip(garments, np.cumsum([0] + [len(v) for v in verts])[:-1])])
    clipped, vin = M.clipped_faces(allv, allf, tester, with_vertices=True)
    out["interpenetration_ratio"] = float(vin.mean())
    out["clipping_faces"] = float(clipped.mean())
    out["clipping_faces_count"] = int(clipped.sum())
    poke = M.poke_through(allv, allf, character.vertices, tester)
    out["poke_through_count"] = poke["count"]
    out["poke_through_max_mm"] = poke["max_depth_mm"]
    fits = gfit is not None and cfit is not None and body is not None
    if fits:
        rest_proxy, final_proxy = gfit.vertices(body), cfit.vertices(body)
        height = float(np.ptp(np.asarray(character.vertices)[:, 1]))
    offs = np.cumsum([0] + [len(v) for v in verts])
    slids = []
    for g, v, a, b in zip(garments, verts, offs[:-1], offs[1:]):
        edges = g.mesh.edges_unique()
        rest = g.vertices * np.asarray(rest_scale, np.float64)
        s = M.strain_stats(v, rest, edges, exclude=M.seam_bridge_edges(rest, g.faces, edges))
        out[f"{g.mesh.name}.mean_abs_strain"] = s["mean_abs"]
        out[f"{g.mesh.name}.p95_abs_strain"] = s["p95_abs"]
        if fits:
            sub = None if gcorr is None else gcorr.subset(a, b)
            sl = M.slid(g.vertices, v, anchor_vertices(g, sub, body), rest_proxy, final_proxy, body.faces, height)
            out[f"{g.mesh.name}.slid"] = sl
            slids.append(sl)
    out["slid"] = float(max(slids)) if slids else None
    return out


#: m: a garment point this little inside the proxy fitted in it touches the proxy (fit_metrics)
FIT_TOUCH = 0.002


def fit_metrics(outfit: Outfit, gfit: ProxyFit, body) -> dict:
    """How well the proxy fitted inside the garments sits inside them, as a viewer of the
    preview's first row sees it: ``fit_clipping_faces``, the share of garment triangles (rest
    shape, as given) with a sample point inside that proxy by more than ``FIT_TOUCH`` (the
    proxy bursting through the cloth, :func:`sdk.metrics.clipped_faces`); cloth resting on the
    proxy touches it, it is not clipped."""
    known = gfit.stats.get("fit_clipping")    # measured by fit_garment on the same meshes
    return dict(known) if known else fit_clipping(outfit.vertices, outfit.faces, gfit.vertices(body), body.faces)


def fit_clipping(garment_vertices, garment_faces, proxy_vertices, proxy_faces) -> dict:
    """``fit_clipping_faces`` (share) and ``_count`` of the garment's triangles with a sample
    point more than FIT_TOUCH inside the proxy (:func:`sdk.metrics.clipped_faces`)."""
    from . import metrics as M
    from .geometry import InsideTester, SurfaceIndex

    clipped = M.clipped_faces(garment_vertices, garment_faces, InsideTester.build(proxy_vertices, proxy_faces),
                              SurfaceIndex.build(proxy_vertices, proxy_faces), FIT_TOUCH)
    return {"fit_clipping_faces": float(clipped.mean()), "fit_clipping_faces_count": int(clipped.sum())}
