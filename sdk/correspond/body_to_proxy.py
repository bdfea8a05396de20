"""Character mesh -> proxy surface point per vertex (body->proxy correspondence).

    render N views (depth + normals, sdk.render)  ->  body_corr.onnx per pixel
    (canonical |x|, y, z; side; sided part)  ->  unproject to vertices (visibility, view-angle
    weights, average over views; unseen vertices by diffusion)  ->  apply the side to x  ->
    nearest point on the proxy's canonical surface (face + barycentrics)  ->  confidence  ->
    noise filter (sdk.correspond.noise_filter, as in the paper).

Inputs are metres, y-up, facing +z (sdk.io normalises files to that).
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass

import numpy as np

from ..errors import CharacterFacingError, OptionsError
from ..body.parts import LR_PAIRS
from ..geometry import SurfaceIndex
from ..mesh import check_arrays
from ..solve.humanoid import check_upright
from ..models import OnnxSession
from ..render import Renderer, fit_rig
from ..render.netinput import WORLD_LEFT, body_net_input
from ..render.unproject import diffuse_features, sample_vertices
from .noise_filter import noise_filter
from .types import BodyCorrespondence  # noqa: F401  (re-exported: the result type)

DEFAULT_MODEL_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models",
                                  "body_corr.onnx")
N_PARTS = 24
_LEFT = np.array([l for l, _ in LR_PAIRS])
_RIGHT = np.array([r for _, r in LR_PAIRS])
_MIRROR_PART = np.arange(N_PARTS)
_MIRROR_PART[_LEFT], _MIRROR_PART[_RIGHT] = _RIGHT, _LEFT


@dataclass(frozen=True)
class BodyCorrOptions:
    """size: render resolution (multiple of 16); n_azimuth x elevations_deg views, framed
    tightly (orthographic); filter_iters: noise filter iterations (0 disables it);
    part_constrained: snap each vertex to the proxy surface of its predicted part only;
    facing_hint: tell the network the SDK's convention (the character faces +z, so its left is
    world +x); the network was trained with facing errors up to 35 degrees and also without the
    hint (False), which is the fallback for characters that may face anywhere;
    mirror_tta: also run every view mirrored and average (run_network: the task is
    mirror-equivariant, and this cancels the network's left/right bias); side_vote: one side
    per limb segment (see limb_side_vote); filter_relative: the noise
    filter's scale-free energy variant (noise_filter(relative=True), not in the paper)."""

    size: int = 128
    n_azimuth: int = 8
    elevations_deg: tuple = (0.0, 35.0)
    filter_iters: int = 4
    part_constrained: bool = False
    model_path: str | None = None
    facing_hint: bool = True
    mirror_tta: bool = True
    side_vote: bool = True
    vote_whole_limb: bool = True
    filter_relative: bool = False
    check_facing: bool = True


class BodyCorrModel(OnnxSession):
    """onnxruntime session of body_corr.onnx (create once, reuse for many characters); file,
    checksum and runtime set-up: :class:`sdk.models.OnnxSession`."""

    name = "body_corr"

    def __init__(self, path: str | None = None, threads: int = 1):
        super().__init__(path, threads)
        self.hash = self.sha256[:20]   # the id stored in results (as before: 20 hex digits)

    def __call__(self, x: np.ndarray, batch: int = 8):
        """x (n,8,H,W) f32 -> coord (n,3,H,W), side (n,1,H,W), part (n,25,H,W)."""
        outs = [self.session.run(["coord", "side", "part"], {"input": x[a:a + batch].astype(np.float32)})
                for a in range(0, len(x), batch)]
        return tuple(np.concatenate([o[i] for o in outs]) for i in range(3))


_MIRROR25 = np.r_[_MIRROR_PART, N_PARTS]


def mirror_input(x: np.ndarray) -> np.ndarray:
    """The network input of the mirrored scene: flip columns, negate the normal's x and the
    hint's y and z (the mirrored character's left is (lx, -ly, -lz) in camera space)."""
    xf = x[..., ::-1].copy()
    xf[:, 2] *= -1.0
    xf[:, 6:8] *= -1.0
    return xf


def run_network(model: "BodyCorrModel", x: np.ndarray, mirror_tta: bool = True):
    """Per-pixel outputs for inputs (n,8,H,W): coord (n,H,W,3), side logit (n,H,W), part
    log-probabilities or logits (n,H,W,25). With ``mirror_tta`` the mirrored views' outputs are
    mapped back (side -> 1 - p, left <-> right part channels) and averaged with the direct ones."""
    coord, side, part = model(x)
    if mirror_tta:
        cf, sf, pf = model(mirror_input(x))
        coord = 0.5 * (coord + cf[..., ::-1])
        p = 0.5 * (1.0 / (1.0 + np.exp(-side)) + 1.0 - 1.0 / (1.0 + np.exp(-sf[..., ::-1])))
        p = np.clip(p, 1e-6, 1 - 1e-6)
        side = np.log(p / (1.0 - p))
        part = 0.5 * (_log_softmax(part, 1) + _log_softmax(pf[:, _MIRROR25, :, ::-1], 1))
    return coord.transpose(0, 2, 3, 1), side[:, 0], part.transpose(0, 2, 3, 1)


def _log_softmax(z: np.ndarray, axis: int) -> np.ndarray:
    z = z - z.max(axis=axis, keepdims=True)
    return z - np.log(np.exp(z).sum(axis=axis, keepdims=True))


def _check_character(vertices, faces):
    v, f = check_arrays(vertices, faces, "character", min_vertices=4)
    check_upright(v)
    return v, f


def fuse_vertex_predictions(samples, coord, side, part, vertices, faces):
    """View-angle-weighted vertex fusion of per-pixel outputs.

    Returns coord (N,3) mirror-invariant (|x|, y, z)/height, side_prob (N,), part_logp (N,24),
    spread (N,) weighted std of the coordinate across views, seen (N,).
    """
    n = len(vertices)
    c = samples.gather(coord).astype(np.float64)
    s = 1.0 / (1.0 + np.exp(-samples.gather(side).astype(np.float64)))
    lp = _log_softmax(samples.gather(part).astype(np.float64)[:, :N_PARTS], axis=1)
    feats = np.concatenate([c, s[:, None], lp, (c * c).sum(1, keepdims=True)], axis=1)
    acc, wsum = samples.weighted_mean(feats, n)
    seen = wsum > 0
    spread = np.sqrt(np.maximum(acc[:, -1] - (acc[:, :3] ** 2).sum(1), 0.0))
    filled = diffuse_features(acc, seen, vertices, faces) if not seen.all() else acc
    return filled[:, :3], filled[:, 3], filled[:, 4:4 + N_PARTS], np.where(seen, spread, 1.0), seen


#: limb of each part (0 = central): arm chain collar..hand, leg chain hip..toes
_LIMB = np.zeros(N_PARTS, np.int64)
_LIMB[[13, 14, 16, 17, 18, 19, 20, 21, 22, 23]] = 1
_LIMB[[1, 2, 4, 5, 7, 8, 10, 11]] = 2


def limb_side_vote(faces: np.ndarray, part: np.ndarray, side_p: np.ndarray, weight: np.ndarray,
                   agree: float = 0.7, whole_limb: bool = True) -> np.ndarray:
    """One side per limb: side probabilities (N,) after voting.

    Vertices predicted on sided parts form limbs: connected components of the mesh graph
    restricted to edges whose ends are both on an arm part (collar to hand) or both on a leg
    part (hip to toes), whatever their predicted side (``whole_limb=False``: the same part up to
    side, i.e. one segment such as a forearm). A component whose weighted side vote is at least
    ``agree`` one way takes that side entirely (a limb does not change sides half-way); mixed
    components (e.g. two clasped hands joining both arms) are left per vertex. Central parts are
    not touched.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(part)
    uns = np.where(np.isin(part, _RIGHT), _MIRROR_PART[part], part)
    sided = np.isin(part, _LEFT) | np.isin(part, _RIGHT)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = _LIMB[part] if whole_limb else uns
    keep = sided[e[:, 0]] & sided[e[:, 1]] & (key[e[:, 0]] == key[e[:, 1]])
    e = e[keep]
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    w = np.where(sided, weight, 0.0)
    wl = np.bincount(comp, weights=w * side_p, minlength=comp.max() + 1)
    wt = np.bincount(comp, weights=w, minlength=comp.max() + 1)
    frac = np.where(wt > 0, wl / np.maximum(wt, 1e-12), 0.5)
    out = side_p.copy()
    left, right = frac >= agree, frac <= 1.0 - agree
    out[sided & left[comp]] = np.maximum(side_p[sided & left[comp]], 0.999)
    out[sided & right[comp]] = np.minimum(side_p[sided & right[comp]], 0.001)
    return out


_CENTRAL = np.array([0, 3, 6, 9, 12, 15])   # pelvis, spine1-3, neck, head
#: a turned facing wins only when its residual is below this share of the as-given one: on the
#: realistic corpus three unturned characters (arms forward, child, long limbs walking) lost to
#: a turn by 0.4 %, 4 % and 4.2 %, while the demo turned 90 degrees wins by 6 % and the corpus'
#: turned characters by 25-67 %. The margin is thin: DressOptions.facing="as_given" (CLI
#: --facing as-given) is the way out when a character is refused wrongly
FACING_MARGIN = 0.95
#: m: above this best residual the network does not recognise the character well enough to
#: tell its facing (child proportions: 21.5 cm; recognised characters: 3-12 cm)
FACING_MAX_RESIDUAL = 0.15
_AXES = {0: "+z", 90: "+x", 180: "-z", -90: "-x", -180: "-z"}


def _yaw_fit(pred, v, w):
    """Weighted Kabsch of canonical points ``pred`` onto world points ``v`` (both (N,3) m):
    (yaw degrees of the fitted rotation, +z towards +x; weighted median residual m)."""
    ww = w / w.sum()
    P, Q = pred - ww @ pred, v - ww @ v
    U, _, Vt = np.linalg.svd((Q * ww[:, None]).T @ P)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    r = np.linalg.norm(P @ R.T - Q, axis=1)
    o = np.argsort(r)
    med = float(r[o][np.searchsorted(np.cumsum(ww[o]), 0.5)])
    fwd = R @ np.array([0.0, 0.0, 1.0])
    return float(np.degrees(np.arctan2(fwd[0], fwd[2]))), med


def facing_yaw(samples, model, g, cams, v, f, body_height: float) -> tuple[float, dict]:
    """Which way the character faces, from the network told each of four facings (+z, +x, -z,
    -x: the hint is the character's left in camera space, so the same renders serve): each
    candidate's canonical predictions are fitted rigidly to the character; told the wrong
    facing, the network's sides contradict the geometry and the fit's residual grows. Returns
    (yaw in degrees, +z towards +x; per-candidate residuals m, and "undetermined": True when the
    best residual is above FACING_MAX_RESIDUAL). A turn is reported only when it beats the
    as-given facing by FACING_MARGIN; otherwise the character is taken as given (yaw 0). On the
    demo character told the right facing the residual is 7.8 cm, 90 degrees off 8.3 / 12.2 cm
    (the two sides), backwards 13.8 cm; turned +-30 degrees the nearest candidate still wins."""
    res = {}
    for cand in (0, 90, 180, -90):
        a = np.radians(cand)
        coord, side, part = run_network(model, body_net_input(g, cams, (np.cos(a), 0.0, -np.sin(a))),
                                        mirror_tta=False)
        c, sp, _, spread, seen = fuse_vertex_predictions(samples, coord, side, part, v, f)
        pred = np.c_[np.abs(c[:, 0]) * np.where(sp >= 0.5, 1.0, -1.0), c[:, 1:]] * body_height
        w = np.where(seen, np.exp(-spread / 0.03), 0.0) + 1e-12
        res[cand] = _yaw_fit(pred, v, w)
    return decide_facing({k: r[1] for k, r in res.items()})


def decide_facing(residuals: dict) -> tuple[float, dict]:
    """(yaw degrees, scores) from each candidate yaw's residual (m): the best candidate when it
    is recognised (below FACING_MAX_RESIDUAL) and beats the as-given facing (0) by FACING_MARGIN,
    else 0 (scores["undetermined"] says when no candidate was recognised)."""
    best = min(residuals, key=residuals.get)
    scores = {str(k): round(float(r), 4) for k, r in residuals.items()}
    if residuals[best] > FACING_MAX_RESIDUAL:
        return 0.0, dict(scores, undetermined=True)
    if residuals[best] >= FACING_MARGIN * residuals[0]:
        best = 0
    return float(best), scores


def check_facing(yaw: float) -> None:
    """Raise CharacterFacingError unless ``yaw`` (degrees, a multiple of 90) is 0."""
    if yaw == 0:
        return
    facing = _AXES[int(yaw)]
    raise CharacterFacingError(
        f"character faces {facing} (turned about {yaw:.0f} degrees about the vertical axis from +z); "
        f"it would be dressed backwards or sideways: rotate it by {-yaw:.0f} degrees about y so it faces +z "
        f"(if it does face +z, the measurement is wrong: pass --facing as-given, DressOptions.facing='as_given')",
        yaw_deg=yaw, facing=facing)


def body_to_proxy(vertices: np.ndarray, faces: np.ndarray, body, options: BodyCorrOptions | None = None,
                  model: BodyCorrModel | None = None, renderer: Renderer | None = None) -> BodyCorrespondence:
    """Correspondence of every character vertex (N,3) m to the proxy ``body`` (sdk.body model)."""
    opt = options or BodyCorrOptions()
    if opt.size % 16 or opt.size < 32:
        raise OptionsError(f"body_to_proxy: size must be a multiple of 16 and >= 32, got {opt.size}")
    t0 = time.perf_counter()
    tm = {}
    v, f = _check_character(vertices, faces)
    model = model or BodyCorrModel(opt.model_path)
    own_r = renderer is None
    renderer = renderer or Renderer()
    try:
        cams = fit_rig(v, opt.n_azimuth, tuple(opt.elevations_deg), orthographic_proj=True, tight=True,
                       margin=1.05)
        t = time.perf_counter()
        g = renderer.render(v, f, cams, opt.size)
        tm["render"] = time.perf_counter() - t
        t = time.perf_counter()
        x = body_net_input(g, cams, WORLD_LEFT if opt.facing_hint else None)
        coord, side, part = run_network(model, x, opt.mirror_tta)
        tm["network"] = time.perf_counter() - t
    finally:
        if own_r:
            renderer.release()
    t = time.perf_counter()
    samples = sample_vertices(g, cams, v, f)
    c_abs, side_p, part_lp, spread, seen = fuse_vertex_predictions(samples, coord, side, part, v, f)
    tm["unproject"] = time.perf_counter() - t
    yaw, facing_res = None, {}
    if opt.facing_hint and opt.check_facing:
        t = time.perf_counter()
        yaw, facing_res = facing_yaw(samples, model, g, cams, v, f, body.height)

        tm["facing"] = time.perf_counter() - t
        check_facing(yaw)

    t = time.perf_counter()
    part_id = part_lp.argmax(1).astype(np.uint8)
    side_raw = side_p
    if opt.side_vote:
        side_p = limb_side_vote(f, part_id, side_p, np.where(seen, 1.0, 0.1), whole_limb=opt.vote_whole_limb)
    sgn = np.where(side_p >= 0.5, 1.0, -1.0)
    # a sided part takes the decided side
    flip = (np.isin(part_id, _LEFT) & (sgn < 0)) | (np.isin(part_id, _RIGHT) & (sgn > 0))
    part_id = np.where(flip, _MIRROR_PART[part_id], part_id).astype(np.uint8)
    pred = np.c_[np.abs(c_abs[:, 0]) * sgn, c_abs[:, 1:]] * body.height
    canon = np.asarray(body.canonical, np.float64)
    bfaces = np.asarray(body.faces, np.int64)
    if opt.part_constrained:
        fpart = np.asarray(body.vertex_part24)[bfaces].max(1)  # a face's part: any of its vertices
        face_id = np.zeros(len(v), np.int64)
        bary = np.zeros((len(v), 3))
        dist = np.zeros(len(v))
        for p in np.unique(part_id):  # 24 parts at most
            sel = part_id == p
            fids = np.nonzero(fpart == p)[0]
            if len(fids) == 0:
                fids = np.arange(len(bfaces))
            idx = SurfaceIndex.build(canon, bfaces[fids])
            d, _, fi, b = idx.query(pred[sel])
            face_id[sel], bary[sel], dist[sel] = fids[fi], b, d
    else:
        dist, _, face_id, bary = SurfaceIndex.build(canon, bfaces).query(pred)
    matched = np.einsum("nk,nkc->nc", bary, canon[bfaces[face_id]])
    tm["match"] = time.perf_counter() - t

    # confidence: certain side, certain part, views agreeing, prediction near the proxy surface
    side_cert = np.abs(2.0 * side_raw - 1.0)
    part_cert = np.exp(part_lp.max(1))
    h = body.height
    conf = side_cert * part_cert * np.exp(-spread / 0.03) * np.exp(-dist / (0.03 * h))
    conf = np.where(seen, np.clip(conf, 0.0, 1.0), 0.0)

    t = time.perf_counter()
    if opt.filter_iters > 0 and seen.sum() >= 4:
        nf = noise_filter(v, f, matched, valid=seen, max_iters=opt.filter_iters, relative=opt.filter_relative)
        valid, energy, kept = nf.valid, nf.energy, nf.kept_per_iteration
    else:
        valid, energy, kept = seen.copy(), np.zeros(len(v)), []
    tm["filter"] = time.perf_counter() - t
    tm["total"] = time.perf_counter() - t0
    return BodyCorrespondence(face_id=face_id, bary=bary, canonical=matched, predicted=pred, part=part_id,
                              side_prob=side_p, confidence=conf, seen=seen, valid=valid, energy=energy,
                              n_views=len(cams), filter_kept=kept, facing_yaw_deg=yaw, facing_residuals=facing_res,
                              timings={k: round(x, 4) for k, x in tm.items()},
                              model=getattr(model, "hash", ""), options=dataclasses.asdict(opt))
