"""Stage functions of the pipeline: thin, pure wrappers that pick the method, call the stage
module and return a cacheable result. ``sdk.pipeline`` chains and caches them."""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .correspond.baseline import character_nearest_proxy, garment_nearest_proxy
from .solve.register import ProxyDFit, ProxyFit, fit_inside_garment, fit_to_character  # noqa: F401
from .solve.cloth import ClothResult  # noqa: F401

from .models import model_path  # shipped files, or the user's re-exports in $LUIVITON_MODELS


def _file_id(path: str) -> str:
    """Content id of a model file for cache keys (a retrained model of the same size must not
    hit results of the old one); ~30 ms for the 10 MB body model."""
    import hashlib

    if not os.path.exists(path):
        return f"{os.path.basename(path)}:missing"
    with open(path, "rb") as f:
        return f"{os.path.basename(path)}:{hashlib.sha256(f.read()).hexdigest()[:16]}"


def garment_model_id(method: str = "auto") -> str:
    return "nearest" if method == "nearest" else _file_id(model_path("garment_corr"))


def body_model_id(method: str = "auto") -> str:
    return "nearest" if method == "nearest" else _file_id(model_path("body_corr"))


@dataclass
class GarmentCorrespondence:
    """Per garment vertex: proxy face (N,), barycentrics (N,3), confidence (N,).
    ``method``: 'network' or the name of the fallback used."""

    face_id: np.ndarray
    bary: np.ndarray
    confidence: np.ndarray
    method: str
    info: dict = field(default_factory=dict)


@dataclass
class BodyCorrespondence:
    """Pairs character vertex ``char_index`` (M,) ↔ proxy point (face_id (M,), bary (M,3)),
    weight (M,) (0 for pairs the noise filter dropped). ``method`` as above."""

    char_index: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray
    weight: np.ndarray
    method: str
    info: dict = field(default_factory=dict)


@dataclass
class CharacterSDF:
    """The cloth solver's signed-distance grid of a character (a cached stage: 2-6 s to build on
    a 13-20k-vertex character, reused by every garment and every resize on it).
    phi (X,Y,Z) float32 m (negative inside), origin (3,) m (centre of voxel 0), h m."""

    phi: np.ndarray
    origin: np.ndarray
    h: float

    @classmethod
    def build(cls, character) -> "CharacterSDF":
        from .solve.cloth import character_sdf

        g = character_sdf(character.vertices, character.faces)
        return cls(phi=g.phi, origin=g.origin, h=g.h)

    def grid(self):
        from .solve.cloth.sdf import VoxelSDF

        return VoxelSDF.from_grid(self.phi, self.origin, self.h)


class CharacterColliders:
    """What every garment dressed on one character reuses, made on first use: the cloth
    solver's signed-distance grid (``load_sdf``: a function returning a :class:`CharacterSDF`,
    e.g. through the stage cache) and the inside tester of the metrics (memory only)."""

    def __init__(self, character, load_sdf=None):
        self._character = character
        self._load_sdf = load_sdf or (lambda: CharacterSDF.build(character))
        self._sdf = None
        self._inside = None

    @property
    def sdf(self):
        if self._sdf is None:
            self._sdf = self._load_sdf().grid()
        return self._sdf

    @property
    def inside(self):
        if self._inside is None:
            from .geometry import InsideTester
            self._inside = InsideTester.build(self._character.vertices, self._character.faces)
        return self._inside


def garment_correspondence(vertices, faces, body, method: str = "auto") -> GarmentCorrespondence:
    """Network correspondences, or nearest-point projection (forced, or when the model is missing)."""
    if method == "auto" and os.path.exists(model_path("garment_corr")):
        from .correspond.garment_to_proxy import garment_to_proxy

        gc = garment_to_proxy(vertices, faces, body)
        return GarmentCorrespondence(face_id=gc.face_id, bary=gc.bary, confidence=gc.confidence, method="network",
                                     info={"facing": gc.facing, "facing_scores": gc.facing_scores,
                                           "model": gc.model, "timings": gc.timings})
    f, b = garment_nearest_proxy(vertices, body)
    why = "nearest-point baseline" if method == "nearest" else "nearest-point fallback (garment_corr.onnx missing)"
    return GarmentCorrespondence(face_id=f, bary=b, confidence=np.ones(len(f)), method=why)


# Height-normalised Chamfer distance of the proxy+D fit above which the character is not
# treated as a humanoid (good fits: ~1e-4, the paper's 1.19e-4; a cube or a quadruped: >1e-2).
NOT_HUMANOID_CHAMFER = 3e-3


def check_upright(vertices) -> None:
    """Raise NotHumanoidError for a character lying down or far wider than tall."""
    from .errors import NotHumanoidError

    ext = np.ptp(np.asarray(vertices), axis=0)
    if ext[1] < 0.5 * max(ext[0], ext[2]):
        raise NotHumanoidError(
            f"character is {ext[1]:.2f} m tall but {max(ext[0], ext[2]):.2f} m wide: it does not look like an "
            "upright humanoid (y-up, standing). Pass up='z' for z-up files, or rotate it upright.")


def body_correspondence(vertices, faces, body, method: str = "auto") -> BodyCorrespondence:
    check_upright(vertices)
    if method == "auto" and os.path.exists(model_path("body_corr")):
        from .correspond.body_to_proxy import body_to_proxy

        bc = body_to_proxy(vertices, faces, body)
        # the noise filter's rejects keep a quarter weight: on corrupted synthetic cases hard
        # rejection lost more good pairs than it removed bad ones (bench/register.py)
        w = bc.confidence * np.where(bc.valid, 1.0, 0.25)
        return BodyCorrespondence(char_index=np.arange(len(w)), face_id=bc.face_id, bary=bc.bary, weight=w,
                                  method="network", info={"n_views": bc.n_views, "kept": float(bc.valid.mean()),
                                                          "model": bc.model, "timings": bc.timings})
    f, b = character_nearest_proxy(vertices, body)
    why = "nearest-point baseline" if method == "nearest" else "nearest-point fallback (body_corr.onnx missing)"
    return BodyCorrespondence(char_index=np.arange(len(f)), face_id=f, bary=b, weight=np.ones(len(f)), method=why)


def fit_garment(vertices, faces, corr: GarmentCorrespondence, body) -> ProxyFit:
    """Proxy inside the garment; box meshes (flat panels joined by seam slivers, detected as the
    cloth stage does) get the box-mesh preset, which keeps the proxy a plausible body."""
    from .solve.cloth.rest import repair_box_mesh_rest
    from .solve.register import GarmentFitOptions

    box = repair_box_mesh_rest(vertices, faces).rest_triangles is not None
    opts = GarmentFitOptions.box_mesh() if box else GarmentFitOptions()
    fit = fit_inside_garment(body, vertices, faces, corr.face_id, corr.bary, corr.confidence, options=opts)
    fit.stats["options_preset"] = opts.preset
    return fit


def fit_character(vertices, faces, corr: BodyCorrespondence, body) -> ProxyDFit:
    """Proxy+D fit; raises NotHumanoidError when even the best fit stays far from the character."""
    from .errors import NotHumanoidError
    from .metrics import chamfer_distance

    if (np.asarray(corr.weight) > 0).sum() < 50:
        raise NotHumanoidError(f"only {(np.asarray(corr.weight) > 0).sum()} reliable body correspondences: "
                               "the character does not look like a humanoid to the body network")
    fit = fit_to_character(body, vertices, faces, corr.char_index, corr.face_id, corr.bary, corr.weight)
    h = float(np.ptp(np.asarray(vertices)[:, 1]))
    cd = chamfer_distance(fit.vertices(body), vertices) / h ** 2
    fit.stats["chamfer_height_norm"] = float(cd)
    if not np.isfinite(cd) or cd > NOT_HUMANOID_CHAMFER:
        why = "" if corr.method == "network" else f" (correspondences came from the {corr.method})"
        raise NotHumanoidError(f"the proxy body cannot be fitted to this character (height-normalised Chamfer "
                               f"{cd:.2e} > {NOT_HUMANOID_CHAMFER:.0e}): it does not look like a humanoid{why}")
    return fit


SEW_FRAMES = 10  # static frames on the proxy inside the garment while box-mesh seams close (20 before: GarmentCode
#                  shorts on GR3 then 1.2x slower with strain 3.3 % vs 3.2 %, interpenetration 0.77 % vs 0.75 %)

# solver effort per quality level (standard = the solver's defaults, measured in bench/cloth.py)
QUALITY = {"draft": dict(substeps=10, stretch_iterations=3, bend_every=3),
           "standard": dict(),
           "high": dict(substeps=30, stretch_iterations=6, bend_every=1)}


ARM_PARTS = (16, 17, 18, 19, 20, 21, 22, 23)


def corr_parts(corr: GarmentCorrespondence, body) -> np.ndarray:
    """(N,) SMPL part of each garment vertex's proxy point (its face's dominant corner)."""
    return np.asarray(body.vertex_part24)[np.asarray(body.faces)[corr.face_id, np.argmax(corr.bary, 1)]]


def arm_coverage(corr: GarmentCorrespondence, body) -> float:
    """Share of garment vertices whose proxy point lies on an arm (shoulder joint and below)."""
    return float(np.isin(corr_parts(corr, body), ARM_PARTS).mean())


UPPER_PARTS = (6, 9, 12, 13, 14, 15) + ARM_PARTS   # spine2 and above
WAIST_BAND = 0.03        # m below the garment's highest open edge that counts as its waistband
WAIST_COMPLIANCE = 1e-6  # soft hold (m/N): the band follows the body, the cloth can still slide


def waistband(vertices, faces, corr: GarmentCorrespondence, body) -> np.ndarray:
    """Vertex ids of a bottom's waistband (trousers, shorts, skirts: < 5 % of the garment on the
    upper body): its open-edge vertices within WAIST_BAND of the highest one. Empty for other
    garments (shoulders hold tops and dresses up)."""
    from .solve.register.geom import boundary_vertices

    if np.isin(corr_parts(corr, body), UPPER_PARTS).mean() >= 0.05:
        return np.zeros(0, dtype=np.int64)
    bnd = np.nonzero(boundary_vertices(np.asarray(faces), len(vertices)))[0]
    if len(bnd) == 0:
        return bnd
    y = np.asarray(vertices)[bnd, 1]
    return np.sort(bnd[y >= y.max() - WAIST_BAND])


def outfit_waistbands(outfit: dict, garments: list, corr: GarmentCorrespondence | None, body) -> np.ndarray:
    """Waistband vertex ids (outfit numbering) of every bottom in the outfit (see :func:`waistband`)."""
    if corr is None:
        return np.zeros(0, np.int64)
    out = [np.zeros(0, np.int64)]
    for g, a, b in zip(garments, outfit["offsets"][:-1], outfit["offsets"][1:]):
        sub = GarmentCorrespondence(corr.face_id[a:b], corr.bary[a:b], corr.confidence[a:b], corr.method)
        out.append(a + waistband(g.vertices, g.faces, sub, body))
    return np.concatenate(out)


def outfit_user_pins(outfit: dict, garments: list) -> tuple[np.ndarray, np.ndarray]:
    """(attach ids, fix ids) of the garments' user pins (:mod:`sdk.pins`), outfit numbering."""
    from .pins import pin_vertices

    att, fix = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for g, o in zip(garments, outfit["offsets"][:-1]):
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


def cloth_pins(outfit: dict, garments: list, waist: np.ndarray, seq, x0: np.ndarray, start_frame: int = 0):
    """One solver :class:`Pins` for the waistbands and the user's pins (None when there are none).

    Without user pins the waistbands are attached by the solver itself (bound where they are at
    ``start_frame``). With user pins every pin gets per-frame targets: attached ones (waistbands,
    ``attach``) ride on the proxy by :func:`riding_targets` (bound where they start), ``fix``
    ones hold their start position. All share the waistband's soft-but-stiff compliance (pins
    reach their targets within micrometres at the solver's substep), so they can start after a
    box mesh's sewing frames.
    """
    from .solve.cloth import Pins

    att, fix = outfit_user_pins(outfit, garments)
    if not len(att) and not len(fix):
        return Pins(waist, attach_to_body=True, compliance=WAIST_COMPLIANCE, start_frame=start_frame) \
            if len(waist) else None
    att = np.union1d(np.setdiff1d(waist, fix), att)
    idx = np.concatenate([att, fix])
    targets = np.concatenate([riding_targets(x0[att], seq) if len(att) else np.zeros((seq.n_frames, 0, 3)),
                              np.repeat(x0[fix][None], seq.n_frames, axis=0)], axis=1)
    return Pins(idx, targets=targets, compliance=WAIST_COMPLIANCE, start_frame=start_frame)


def sewing_pose(body, params: dict) -> dict:
    """The fitted inside-garment pose with both upper arms raised to horizontal.

    Used only to sew box-mesh garments that cover no arm (shorts, skirts, sleeveless dresses):
    their flat panels are as wide as the pattern, so A-posed arms start inside them and the
    sewn waistband would close around the hands.
    """
    from scipy.spatial.transform import Rotation

    pose = np.array(params["pose"], dtype=np.float64)
    out = body.forward(pose, params["betas"], params["transl"])
    J, T = out.joints, out.transforms
    left = Rotation.from_rotvec(pose[0]).apply([1.0, 0.0, 0.0])
    left[1] = 0.0
    left /= max(np.linalg.norm(left), 1e-9)
    for sh, el, side in ((16, 18, 1.0), (17, 19, -1.0)):
        u = J[el] - J[sh]
        u /= max(np.linalg.norm(u), 1e-9)
        t = side * left
        axis = np.cross(u, t)
        ang = np.arctan2(np.linalg.norm(axis), float(u @ t))
        dR = Rotation.from_rotvec(axis / max(np.linalg.norm(axis), 1e-12) * ang).as_matrix()
        Gp = T[body.parents[sh]][:3, :3]
        R = Gp.T @ dR @ Gp @ Rotation.from_rotvec(pose[sh]).as_matrix()
        pose[sh] = Rotation.from_matrix(R).as_rotvec()
    return dict(params, pose=pose)


def drape(outfit: dict, garments: list, materials: list, gfit: ProxyFit, cfit: ProxyDFit, character,
          body, opts, progress, gcorr: GarmentCorrespondence | None = None,
          colliders: CharacterColliders | None = None) -> "ClothResult":
    """Transition proxy → proxy+D (+ static frames, the last ones against the real character)
    and run the cloth solver along it. Rest shape = the input garments (scaled by ``opts.size``).

    Box meshes (flat panels joined by seam slivers, e.g. GarmentCode) get repaired rest
    triangles and SEW_FRAMES static frames on the fitted proxy first, so their seams close
    around the body before it starts to move.
    """
    from .solve.cloth import ClothOptions, simulate
    from .solve.cloth.rest import repair_box_mesh_rest
    from .solve.transition import BodySequence, make_transition

    F = outfit["faces"]
    repair = repair_box_mesh_rest(outfit["vertices"], F)
    start = gfit.params()
    raised = repair.rest_triangles is not None and gcorr is not None and arm_coverage(gcorr, body) < 0.02
    if raised:
        start = sewing_pose(body, start)
    seq = make_transition(body, start, cfit.params(), n_transition=opts.frames, n_static=opts.static_frames,
                          character_vertices=character.vertices, character_faces=character.faces,
                          character_frames=opts.character_frames)
    if colliders is not None and seq.character_frames > 0:
        seq.character_sdf = colliders.sdf
    if repair.rest_triangles is not None:
        pre = np.repeat(seq.vertices[:1], SEW_FRAMES, axis=0)
        seq = BodySequence(np.concatenate([pre, seq.vertices]), seq.faces, seq.scale,
                           np.concatenate([np.zeros(SEW_FRAMES), seq.alpha]), seq.character_vertices,
                           seq.character_faces, seq.character_frames, seq.character_sdf)
    piece_mat = {f"{g.mesh.name}:{p}": g.materials.get(p, materials[gi])
                 for gi, g in enumerate(garments) for p in g.piece_names}
    copts = ClothOptions(material=materials[0], piece_materials=piece_mat, resize=opts.size,
                         weightless_frames=SEW_FRAMES if repair.rest_triangles is not None else 0,
                         **QUALITY[opts.quality])
    # bottoms are held at the waist (as a waistband or belt would): without it a loose waist
    # on a slim character slides down the legs
    waist = outfit_waistbands(outfit, garments, gcorr, body)
    pins = cloth_pins(outfit, garments, waist, seq, outfit["vertices"],
                      SEW_FRAMES if repair.rest_triangles is not None else 0)
    res = simulate(outfit["vertices"], F, outfit["vertices"], seq, copts,
                   face_piece=outfit["piece"][F[:, 0]], face_layer=outfit["layer"][F[:, 0]],
                   piece_names=outfit["piece_names"], rest_triangles=repair.rest_triangles, pins=pins,
                   progress=_frame_bar(progress))
    res.info["waistband_vertices"] = int(len(waist))
    if repair.rest_triangles is not None:
        res.info["seam_repair"] = {"sliver_edges": repair.n_sliver_edges, "median_edge_m": repair.median_edge,
                                   "sew_frames": SEW_FRAMES, "arms_raised": bool(raised)}
    return res


def _frame_bar(progress):
    """The solver's per-frame callback for the stage's progress reporter (None without one)."""
    if progress is None or not hasattr(progress, "frame_callback"):
        return None
    return progress.frame_callback("cloth")


RESIZE_FRAMES = 8  # static frames on the character to re-settle a resized garment (10: +1.3 s, same result)


def settle_resized(prev: "ClothResult", outfit: dict, garments: list, materials: list, cfit: ProxyDFit,
                   character, body, opts, colliders: CharacterColliders | None = None,
                   gcorr: GarmentCorrespondence | None = None) -> "ClothResult":
    """Resize without re-running the transition: start from the previous drape (already on the
    character), give the garment its new rest size and let it settle for RESIZE_FRAMES static
    frames against the real character mesh. Same physics as :func:`drape`, a fraction of the work."""
    from .solve.cloth import ClothOptions, simulate
    from .solve.cloth.rest import repair_box_mesh_rest
    from .solve.transition import BodySequence

    F = outfit["faces"]
    repair = repair_box_mesh_rest(outfit["vertices"], F)
    end = cfit.vertices(body)
    seq = BodySequence(np.repeat(end[None], RESIZE_FRAMES, axis=0), body.faces, np.asarray(cfit.s),
                       np.ones(RESIZE_FRAMES), character.vertices, character.faces, RESIZE_FRAMES,
                       colliders.sdf if colliders is not None else None)
    piece_mat = {f"{g.mesh.name}:{p}": g.materials.get(p, materials[gi])
                 for gi, g in enumerate(garments) for p in g.piece_names}
    copts = ClothOptions(material=materials[0], piece_materials=piece_mat, resize=opts.size, **QUALITY[opts.quality])
    waist = outfit_waistbands(outfit, garments, gcorr, body)
    res = simulate(prev.vertices, F, outfit["vertices"], seq, copts,
                   face_piece=outfit["piece"][F[:, 0]], face_layer=outfit["layer"][F[:, 0]],
                   piece_names=outfit["piece_names"], rest_triangles=repair.rest_triangles,
                   pins=cloth_pins(outfit, garments, waist, seq, prev.vertices))
    res.info["resized_from_previous_drape"] = True
    res.info["waistband_vertices"] = int(len(waist))
    return res


TOP_BAND = 0.05  # m below a top's or dress's highest rest vertex: its neckline and shoulders


def anchor_vertices(garment, corr: GarmentCorrespondence | None, body) -> np.ndarray:
    """Vertex ids that hold the garment up: a bottom's waistband (:func:`waistband`), else the
    rest vertices within TOP_BAND of the highest one (neckline and shoulders)."""
    V = np.asarray(garment.vertices)
    if corr is not None:
        w = waistband(V, garment.faces, corr, body)
        if len(w):
            return w
    return np.nonzero(V[:, 1] >= V[:, 1].max() - TOP_BAND)[0]


def dressing_metrics(verts: list, garments: list, character, cloth,
                     colliders: CharacterColliders | None = None, gfit: ProxyFit | None = None,
                     cfit: ProxyDFit | None = None, body=None, gcorr: GarmentCorrespondence | None = None) -> dict:
    """Metrics of a drape against the real character: interpenetration (vertices inside), the
    viewer-level ``clipping_faces`` / ``poke_through_*`` / ``slid`` (sdk.metrics), mean and p95
    |edge strain| against the rest shape without box-mesh seam bridges. ``slid`` needs both fits,
    the body and the garment correspondence (None when they are not given)."""
    from . import metrics as M

    tester = (colliders or CharacterColliders(character)).inside
    out = {}
    allv = np.concatenate(verts)
    allf = np.concatenate([g.faces + o for g, o in zip(garments, np.cumsum([0] + [len(v) for v in verts])[:-1])])
    out["interpenetration_ratio"] = float(tester(allv).mean())
    clipped = M.clipped_faces(allv, allf, tester)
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
        s = M.strain_stats(v, g.vertices, edges, exclude=M.seam_bridge_edges(g.vertices, g.faces, edges))
        out[f"{g.mesh.name}.mean_abs_strain"] = s["mean_abs"]
        out[f"{g.mesh.name}.p95_abs_strain"] = s["p95_abs"]
        if fits:
            sub = None if gcorr is None else GarmentCorrespondence(gcorr.face_id[a:b], gcorr.bary[a:b],
                                                                   gcorr.confidence[a:b], gcorr.method)
            sl = M.slid(g.vertices, v, anchor_vertices(g, sub, body), rest_proxy, final_proxy, body.faces, height)
            out[f"{g.mesh.name}.slid"] = sl
            slids.append(sl)
    out["slid"] = float(max(slids)) if slids else None
    return out
