"""Synthetic garments around the proxy body, labelled with the proxy surface point under every vertex.

Construction (all in the posed body's frame: metres, y-up, facing +z, +x = wearer's left):

1. Pose a random proxy body (random betas; shoulder abduction from T- to A-pose with the elbows
   straightened; legs slightly apart for trousers).
2. Sample its surface densely and splat the samples of the garment's body parts into a front
   view raster (x-y grid): per pixel the largest and smallest z, and the part of that sample.
3. Offset surface: a grey dilation of those depth maps with a hemisphere of radius ``ease``
   is exactly the front / back side of the union of balls around the covered body parts, i.e.
   the body's offset surface with concavities smaller than ``ease`` filled (loose cloth).
   Each body part group gets its own ease.  Skirts, dresses and coats replace everything below
   the hips by a surface swept from the hip cross-section (scaled towards the hem for flare),
   so they do not follow the legs.
4. The silhouette of that region is where the front and back panels meet (side seams, shoulder
   and underarm seams, inseam).  Openings (hem, neckline, cuffs, waist, leg openings, armholes,
   face opening of a hood, centre front of a jacket) are cuts of the region, defined per panel.
5. Each panel is triangulated in the x-y plane (boundary samples on seams and cuts + interior
   samples at a spacing chosen for a target vertex count, several sampling styles), lifted to
   3D on its depth field (seam vertices at mid-depth) and merged.  Variants: seam vertices
   welded / duplicated / split by a gap / non-conforming (T-junctions), edge-attached pockets
   (edges with three faces), split faces (T-junctions), flattened "pattern panel" look
   (GarmentCode box meshes), several pieces (lining, collar).
6. Labels: every vertex's generating position (before flattening) is matched to its closest
   point on the covered body surface -> (face id, barycentrics) -> canonical xyz
   (``body.canonical`` interpolated), UV (``body.uv`` through ``faces_uv``), part (24 parts).

Everything is deterministic from the integer seed.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import Delaunay, cKDTree

CATEGORIES = (
    "tshirt", "longsleeve", "tank", "hoodie", "jacket_open", "coat_lined",
    "trousers", "shorts", "skirt_straight", "skirt_flared", "dress",
)
# never in the training set; only in validation / test sets
HELD_OUT_CATEGORIES = ("tank", "skirt_flared")

# parts of the 24-joint SMPL-like layout (sdk.body joint order)
P_PELVIS, P_LHIP, P_RHIP, P_SPINE1, P_LKNEE, P_RKNEE, P_SPINE2, P_LANK, P_RANK, P_SPINE3 = range(10)
P_LFOOT, P_RFOOT, P_NECK, P_LCOL, P_RCOL, P_HEAD, P_LSH, P_RSH, P_LELB, P_RELB = range(10, 20)
P_LWR, P_RWR, P_LHAND, P_RHAND = range(20, 24)
TORSO = (P_PELVIS, P_SPINE1, P_SPINE2, P_SPINE3, P_NECK, P_LCOL, P_RCOL)
UPPER_ARMS = (P_LSH, P_RSH)
FOREARMS = (P_LELB, P_RELB)
ARMS = UPPER_ARMS + FOREARMS + (P_LWR, P_RWR, P_LHAND, P_RHAND)
THIGHS = (P_LHIP, P_RHIP)
CALVES = (P_LKNEE, P_RKNEE)
LEGS = THIGHS + CALVES + (P_LANK, P_RANK, P_LFOOT, P_RFOOT)
LEFT_ARM = (P_LSH, P_LELB, P_LWR, P_LHAND)
RIGHT_ARM = (P_RSH, P_RELB, P_RWR, P_RHAND)
LEFT_LEG = (P_LHIP, P_LKNEE, P_LANK, P_LFOOT)
RIGHT_LEG = (P_RHIP, P_RKNEE, P_RANK, P_RFOOT)

PX = 0.006  # raster pixel size (m)


# ---------------------------------------------------------------------------------------------
# body instance


@dataclass
class BodyInstance:
    """A posed proxy body. vertices (V,3) m; joints (24,3) m; plus the arm / leg angles used."""

    vertices: np.ndarray
    joints: np.ndarray
    betas: np.ndarray
    pose: np.ndarray
    arm_deg: float
    leg_deg: float


def _rot_between(a: np.ndarray, b: np.ndarray, frac: float = 1.0) -> np.ndarray:
    """Axis-angle rotating unit direction a onto b (a fraction of the way)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    ax = np.cross(a, b)
    s = np.linalg.norm(ax)
    ang = math.atan2(s, float(a @ b))
    if s < 1e-12:
        return np.zeros(3)
    return ax / s * ang * frac


def pose_body(body, rng: np.random.Generator, arm_deg: float, leg_deg: float,
              beta_scale: float = 1.0) -> BodyInstance:
    """Random shape; upper arms ``arm_deg`` below horizontal (0 = T-pose), elbows (nearly)
    straight, legs abducted by ``leg_deg`` each, small spine noise."""
    B = body.B
    betas = np.clip(rng.standard_normal(B) * beta_scale, -2.5, 2.5)
    J = body.J_template + np.einsum("jcb,b->jc", body.J_shapedirs, betas)
    pose = np.zeros((body.J, 3))
    for sh, el, wr, sign in ((16, 18, 20, 1.0), (17, 19, 21, -1.0)):
        du = J[el] - J[sh]
        cur = math.degrees(math.atan2(-du[1], abs(du[0])))  # current angle below horizontal
        pose[sh] = np.array([0.0, 0.0, sign * math.radians(cur - arm_deg)])
        # straighten the elbow (keep a little random bend), in the shoulder's rest frame
        pose[el] = _rot_between(J[wr] - J[el], du, frac=rng.uniform(0.85, 1.0))
    for hip, sign in ((1, 1.0), (2, -1.0)):
        pose[hip] = np.array([0.0, 0.0, sign * math.radians(leg_deg)])
    for sp in (3, 6, 9):
        pose[sp] = rng.normal(0.0, math.radians(1.5), 3)
    out = body.forward(pose=pose, betas=betas, transl=np.zeros(3))
    return BodyInstance(out.vertices, out.joints, betas, pose, arm_deg, leg_deg)


@dataclass
class SurfaceSamples:
    """Dense area-uniform samples of a posed body. pos (S,3); face (S,); bary (S,3); part (S,)."""

    pos: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    part: np.ndarray


def sample_surface(body, verts: np.ndarray, rng: np.random.Generator, spacing: float = 0.004) -> SurfaceSamples:
    f = body.faces
    tri = verts[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cnt = np.maximum(1, np.round(area / spacing**2).astype(np.int64))
    fid = np.repeat(np.arange(len(f)), cnt)
    r1 = np.sqrt(rng.random(len(fid)))
    r2 = rng.random(len(fid))
    bary = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], 1)
    # include the corners so thin parts never lose their extreme points
    fid = np.concatenate([fid, np.arange(len(f))])
    bary = np.concatenate([bary, np.tile([[1.0, 0.0, 0.0]], (len(f), 1))])
    pos = np.einsum("sk,skc->sc", bary, verts[f[fid]])
    corner = f[fid, np.argmax(bary, 1)]
    part = body.vertex_part24[corner].astype(np.int64)
    return SurfaceSamples(pos, fid, bary, part)


# ---------------------------------------------------------------------------------------------
# raster fields


@dataclass
class Grid:
    x0: float
    y0: float
    W: int
    H: int
    px: float = PX

    def xy(self):
        xs = self.x0 + (np.arange(self.W) + 0.5) * self.px
        ys = self.y0 + (np.arange(self.H) + 0.5) * self.px
        return np.meshgrid(xs, ys)  # (H,W) each; row = y

    def to_px(self, x, y):
        return (np.asarray(x) - self.x0) / self.px - 0.5, (np.asarray(y) - self.y0) / self.px - 0.5


def make_grid(verts: np.ndarray, margin: float = 0.25) -> Grid:
    lo = verts[:, :2].min(0) - margin
    hi = verts[:, :2].max(0) + margin
    W, H = (np.ceil((hi - lo) / PX)).astype(int)
    return Grid(float(lo[0]), float(lo[1]), int(W), int(H))


def splat(grid: Grid, s: SurfaceSamples, mask: np.ndarray):
    """Front (max z) and back (min z) depth maps of the masked samples + the part of that sample."""
    p = s.pos[mask]
    part = s.part[mask]
    j = np.clip(((p[:, 0] - grid.x0) / grid.px).astype(np.int64), 0, grid.W - 1)
    i = np.clip(((p[:, 1] - grid.y0) / grid.px).astype(np.int64), 0, grid.H - 1)
    lin = i * grid.W + j
    out = []
    for sign in (1.0, -1.0):
        z = sign * p[:, 2]
        order = np.lexsort((z, lin))  # per pixel ascending z: the last is the max
        lo_ = lin[order]
        last = np.r_[lo_[1:] != lo_[:-1], True]
        zm = np.full(grid.H * grid.W, -np.inf)
        pm = np.full(grid.H * grid.W, -1, dtype=np.int64)
        zm[lo_[last]] = z[order][last]
        pm[lo_[last]] = part[order][last]
        out.append((zm.reshape(grid.H, grid.W), pm.reshape(grid.H, grid.W)))
    return out  # [(zfront, part), (-zback, part)]


def dilate_ball(zmax: np.ndarray, part: np.ndarray, ease: float, px: float = PX):
    """max over pixels q within ``ease`` of zmax[q] + sqrt(ease^2 - |p-q|^2): the front side of
    the union of balls of radius ``ease`` centred on the surface (the offset surface)."""
    r = int(math.ceil(ease / px))
    H, W = zmax.shape
    pad = np.full((H + 2 * r, W + 2 * r), -np.inf)
    pad[r:r + H, r:r + W] = zmax
    ppad = np.full((H + 2 * r, W + 2 * r), -1, dtype=np.int64)
    ppad[r:r + H, r:r + W] = part
    out = np.full((H, W), -np.inf)
    opart = np.full((H, W), -1, dtype=np.int64)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            d2 = (dx * dx + dy * dy) * px * px
            if d2 > ease * ease:
                continue
            h = math.sqrt(ease * ease - d2)
            cand = pad[r + dy:r + dy + H, r + dx:r + dx + W] + h
            better = cand > out
            out[better] = cand[better]
            opart[better] = ppad[r + dy:r + dy + H, r + dx:r + dx + W][better]
    return out, opart


@dataclass
class Fields:
    """Front/back depth of the garment region (H,W); -inf / +inf outside. part maps of the source."""

    zf: np.ndarray
    zb: np.ndarray
    pf: np.ndarray
    pb: np.ndarray

    @property
    def mask(self):
        return np.isfinite(self.zf) & np.isfinite(self.zb) & (self.zf >= self.zb)


def offset_fields(grid: Grid, samples: SurfaceSamples, groups: list[tuple[tuple, float]]) -> Fields:
    """Union over part groups (parts, ease) of the offset surfaces."""
    zf = np.full((grid.H, grid.W), -np.inf)
    zb = np.full((grid.H, grid.W), np.inf)
    pf = np.full((grid.H, grid.W), -1, dtype=np.int64)
    pb = np.full((grid.H, grid.W), -1, dtype=np.int64)
    for parts, ease in groups:
        m = np.isin(samples.part, parts)
        if not m.any():
            continue
        (zmf, pmf), (zmb, pmb) = splat(grid, samples, m)
        a, ap = dilate_ball(zmf, pmf, ease)
        b, bp = dilate_ball(zmb, pmb, ease)
        b = -b
        upd = a > zf
        zf[upd], pf[upd] = a[upd], ap[upd]
        upd = b < zb
        zb[upd], pb[upd] = b[upd], bp[upd]
    return Fields(zf, zb, pf, pb)


def sweep_below(grid: Grid, F: Fields, y_top: float, y_hem: float, hem_ratio: float,
                rng: np.random.Generator, folds: float = 0.0) -> None:
    """Replace rows below ``y_top`` by the cross-section at y_top scaled about its centre by
    1 -> hem_ratio at y_hem (linear in height); optional sinusoidal folds (m amplitude at the hem)."""
    X, Y = grid.xy()
    it = int(np.clip(round((y_top - grid.y0) / grid.px - 0.5), 0, grid.H - 1))
    row_ok = F.mask[it]
    if row_ok.sum() < 3:
        return
    cols = np.nonzero(row_ok)[0]
    xs = X[it]
    zf_row, zb_row = F.zf[it].copy(), F.zb[it].copy()
    # a single outer profile: fill interior gaps of the row (e.g. between legs) by interpolation
    good = row_ok.copy()
    good[cols.min():cols.max() + 1] = True
    inner = good & ~row_ok
    if inner.any():
        zf_row[inner] = np.interp(xs[inner], xs[row_ok], zf_row[row_ok])
        zb_row[inner] = np.interp(xs[inner], xs[row_ok], zb_row[row_ok])
    xl, xr = xs[cols.min()], xs[cols.max()]
    cx = 0.5 * (xl + xr)
    cz = 0.5 * (zf_row[good] + zb_row[good]).mean()
    rows = np.arange(it)  # rows below y_top (row index grows with y)
    L = max(y_top - y_hem, 1e-3)
    t = np.clip((y_top - Y[rows, 0]) / L, 0.0, 1.5)
    s = 1.0 + (hem_ratio - 1.0) * t  # (R,)
    xsrc = cx + (X[rows] - cx) / s[:, None]
    inside = (xsrc >= xl) & (xsrc <= xr)
    gx = xs[good]
    zf_new = cz + s[:, None] * (np.interp(xsrc, gx, zf_row[good]) - cz)
    zb_new = cz + s[:, None] * (np.interp(xsrc, gx, zb_row[good]) - cz)
    if folds > 0:
        n_f = rng.integers(6, 14)
        ph = rng.uniform(0, 2 * np.pi)
        ang = (xsrc - cx) / max(xr - xl, 1e-3) * np.pi  # roughly the angle around the body
        # folds fade out towards the silhouette so front and back still meet there
        thick = np.clip((zf_new - zb_new) / 0.08, 0.0, 1.0)
        amp = folds * t[:, None] ** 1.5 * thick
        zf_new = zf_new + amp * np.sin(n_f * ang + ph)
        zb_new = zb_new - amp * np.sin(n_f * ang + ph + 1.3)
        zb_new = np.minimum(zb_new, zf_new)
    F.zf[rows] = np.where(inside, zf_new, -np.inf)
    F.zb[rows] = np.where(inside, zb_new, np.inf)
    # part maps of swept rows: keep what is there (labels come from closest points anyway)


# ---------------------------------------------------------------------------------------------
# garment specification


@dataclass
class PanelSpec:
    name: str
    keep: np.ndarray            # (H,W) bool cut mask (True = inside), independent of the region
    side: str                   # "front" or "back"
    layer_offset: float = 0.0   # extra outward offset (m) of this panel (overlapping fronts)


@dataclass
class PieceSpec:
    """One connected garment piece: depth fields + panels."""

    name: str
    fields: Fields
    panels: list[PanelSpec]
    n_vertices: int
    cover_parts: tuple


@dataclass
class GarmentSample:
    """A labelled synthetic garment.

    vertices (N,3) f32 m; faces (F,3) i32; face_id (N,) i32 proxy face; bary (N,3) f32;
    canonical (N,3) f32 m (body.canonical interpolated); part (N,) u8; uv (N,2) f32;
    piece (N,) u8 piece index; meta dict (category, seed, options, timings).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray
    canonical: np.ndarray
    part: np.ndarray
    uv: np.ndarray
    piece: np.ndarray
    meta: dict = field(default_factory=dict)


def _landmarks(bi: BodyInstance, body, grid: Grid, F_torso: Fields | None = None) -> dict:
    j = bi.joints
    v = bi.vertices
    part = body.vertex_part24
    neck = v[part == P_NECK]
    head = v[part == P_HEAD]
    lm = dict(
        pelvis=j[0], lhip=j[1], rhip=j[2], lknee=j[4], lankle=j[7], spine1=j[3], spine2=j[6],
        spine3=j[9], neck=j[12], head=j[15], lsh=j[16], rsh=j[17], lelb=j[18], lwr=j[20], rwr=j[21],
        relb=j[19], rknee=j[5], rankle=j[8],
        neck_halfw=float(np.percentile(np.abs(neck[:, 0]), 95)),
        head_top=float(head[:, 1].max()),
        head_front=float(head[:, 2].max()),
    )
    legs = v[np.isin(part, (P_LHIP, P_RHIP))]
    inner = legs[np.abs(legs[:, 0]) < 0.04]
    lm["crotch_y"] = float(inner[:, 1].max()) if len(inner) else float(j[1, 1] - 0.08)
    return lm


def _arm_coord(grid: Grid, sh: np.ndarray, wr: np.ndarray):
    X, Y = grid.xy()
    d = (wr - sh)[:2]
    L = np.linalg.norm(d)
    d = d / L
    u = (X - sh[0]) * d[0] + (Y - sh[1]) * d[1]
    return u, L


def _mask_parts(pmap: np.ndarray, parts) -> np.ndarray:
    return np.isin(pmap, parts)


def _neckline_keep(grid: Grid, F: Fields, w_n: float, depth: float, shape: str, neck_y: float):
    """Keep-mask below a neckline through the two shoulder-neck points (x=±w_n).

    w_n is widened if needed so that the shoulder-neck points sit outside the neck column; the
    neckline's top y_nb is the lowest shoulder-line point just outside them."""
    X, Y = grid.xy()
    m = F.mask
    # mid-neck row (the neck joint's own row can touch the shoulders' offset surface)
    r0 = int(np.clip(round((neck_y + 0.05 - grid.y0) / grid.px - 0.5), 0, grid.H - 1))
    c0 = int(np.clip(round((0.0 - grid.x0) / grid.px - 0.5), 0, grid.W - 1))
    row = m[r0]
    if row[c0]:
        lo = c0
        while lo > 0 and row[lo - 1]:
            lo -= 1
        hi = c0
        while hi < grid.W - 1 and row[hi + 1]:
            hi += 1
        neck_w = 0.5 * (hi - lo + 1) * grid.px
        w_n = max(w_n, min(neck_w, 0.12) + 0.01)
    tops = []
    for sx in (-1, 1):
        for off in (0.0, 0.02, 0.04):
            c = int(np.clip(round((sx * (w_n + off) - grid.x0) / grid.px - 0.5), 0, grid.W - 1))
            r = np.nonzero(m[:, c] & (Y[:, 0] > neck_y - 0.2))[0]
            if len(r):
                tops.append(Y[r.max(), 0])
    y_nb = (min(tops) if tops else neck_y) - 0.004
    xn = np.clip(np.abs(X) / w_n, 0, 1)
    if shape == "v":
        prof = 1.0 - xn
    elif shape == "square":
        prof = (xn < 0.85).astype(float) + (xn >= 0.85) * (1 - xn) / 0.15
    else:  # round / scoop
        prof = np.sqrt(np.maximum(0.0, 1.0 - xn**2))
    cut = y_nb - depth * prof
    return ~((np.abs(X) <= w_n) & (Y > cut)), y_nb


def build_garment_spec(category: str, body, bi: BodyInstance, samples: SurfaceSamples,
                       rng: np.random.Generator, n_target: int) -> tuple[list[PieceSpec], dict, Grid]:
    """Decide the garment's pieces, fields and cuts. Returns (pieces, parameters used)."""
    grid = make_grid(bi.vertices)
    X, Y = grid.xy()
    lm = _landmarks(bi, body, grid)
    prm: dict = {"category": category}
    pieces: list[PieceSpec] = []
    y_hip = float(lm["lhip"][1])
    crotch = lm["crotch_y"]
    u_l, L_l = _arm_coord(grid, lm["lsh"], lm["lwr"])
    u_r, L_r = _arm_coord(grid, lm["rsh"], lm["rwr"])

    def top_piece(name, sleeve: str, hem_y: float, ease_t: float, ease_a: float, neck_depth_f: float,
                  neck_depth_b: float, neck_shape: str, w_extra: float, open_front: float | None,
                  hood: bool, sweep: tuple | None, n_vert: int, cuff_shorten: float = 0.0):
        groups = [(TORSO + THIGHS, ease_t)]
        # the upper arms are covered even without sleeves: they carry the shoulders (acromion);
        # armhole cuts remove the arm-sourced pixels again
        groups.append((UPPER_ARMS + ((FOREARMS + (P_LWR, P_RWR)) if sleeve != "none" else ()), ease_a))
        if hood:
            groups.append(((P_HEAD,), ease_t + rng.uniform(0.01, 0.035)))
        F = offset_fields(grid, samples, groups)
        if sweep is not None:
            y_top, ratio, folds = sweep
            sweep_below(grid, F, y_top, hem_y, ratio, rng, folds)
        keep_common = Y >= hem_y
        # sleeves / armholes (only on arm-sourced pixels)
        if sleeve == "none":
            # armholes: an ellipse around each shoulder joint, reaching a little inside it and
            # down to the armpit
            arm_keep_f = ~(_mask_parts(F.pf, ARMS))
            arm_keep_b = ~(_mask_parts(F.pb, ARMS))
            a_in = rng.uniform(0.0, 0.06)
            depth = rng.uniform(0.12, 0.22)
            for sh in (lm["lsh"], lm["rsh"]):
                xs_ = abs(float(sh[0]))
                cut = (((np.abs(X) - (xs_ + 0.06)) / (0.06 + a_in)) ** 2
                       + ((Y - (sh[1] + 0.04)) / depth) ** 2) < 1.0
                cut &= np.sign(X) == np.sign(sh[0])
                arm_keep_f &= ~cut
                arm_keep_b &= ~cut
            prm[f"{name}_armhole"] = dict(a_in=float(a_in), depth=float(depth))
        else:
            if sleeve == "short":
                Ls = rng.uniform(0.08, 0.3)
                Ls_r = Ls
            elif sleeve == "three_quarter":
                Ls = rng.uniform(0.35, 0.5) * L_l
                Ls_r = Ls
            else:  # long
                Ls = L_l - rng.uniform(0.0, 0.05) - cuff_shorten
                Ls_r = L_r - (L_l - Ls)
            cut_l = (u_l > Ls) & (X > 0)
            cut_r = (u_r > Ls_r) & (X < 0)
            arm_keep_f = ~((cut_l | cut_r) & _mask_parts(F.pf, ARMS))
            arm_keep_b = ~((cut_l | cut_r) & _mask_parts(F.pb, ARMS))
            prm[f"{name}_sleeve_len"] = float(Ls)
        # neckline
        w_n = lm["neck_halfw"] + ease_t + w_extra
        if hood:
            head_c_y = lm["head"][1] + 0.07
            a, b = rng.uniform(0.08, 0.12), rng.uniform(0.11, 0.15)
            face = ((X / a) ** 2 + ((Y - head_c_y) / b) ** 2) < 1.0
            band_w = rng.uniform(0.02, 0.05)
            nk_f, y_nb = _neckline_keep(grid, F, w_n, neck_depth_f, neck_shape, lm["neck"][1])
            band = (np.abs(X) < band_w) & (Y > y_nb - neck_depth_f) & (Y < head_c_y)
            keep_f = ~face & ~band & (nk_f | (Y > y_nb + 0.02))
            keep_b = np.ones_like(keep_f)
        else:
            keep_f, y_nb = _neckline_keep(grid, F, w_n, neck_depth_f, neck_shape, lm["neck"][1])
            keep_b, _ = _neckline_keep(grid, F, w_n, neck_depth_b, "round", lm["neck"][1])
            # nothing above the neckline level is kept (the neck and head stay bare)
            keep_f &= Y < y_nb + 0.03
            keep_b &= Y < y_nb + 0.03
        prm[f"{name}_neck"] = dict(w=float(w_n), df=float(neck_depth_f), db=float(neck_depth_b), shape=neck_shape)
        panels = [PanelSpec("back", keep_common & arm_keep_b & keep_b, "back")]
        kf = keep_common & arm_keep_f & keep_f
        if open_front is None:
            panels.append(PanelSpec("front", kf, "front"))
        else:
            ov = open_front
            left_over = rng.random() < 0.5
            lo, hi = (0.006, 0.0) if left_over else (0.0, 0.006)
            panels.append(PanelSpec("front_l", kf & (X > -ov), "front", lo if ov > 0 else 0.0))
            panels.append(PanelSpec("front_r", kf & (X < ov), "front", hi if ov > 0 else 0.0))
        cover = TORSO + THIGHS + (ARMS if sleeve != "none" else UPPER_ARMS) + ((P_HEAD,) if hood else ())
        if sweep is not None:
            cover = cover + CALVES
        return PieceSpec(name, F, panels, n_vert, cover), y_nb

    def collar_piece(y_nb, ease, n_vert, front_gap):
        F = offset_fields(grid, samples, [((P_NECK, P_SPINE3, P_LCOL, P_RCOL), ease)])
        h = rng.uniform(0.025, 0.07)
        band = (Y > y_nb - 0.015) & (Y < y_nb + h)
        panels = [PanelSpec("collar_back", band, "back"),
                  PanelSpec("collar_front", band & (np.abs(X) > front_gap), "front")]
        return PieceSpec("collar", F, panels, n_vert, (P_NECK, P_SPINE3, P_LCOL, P_RCOL, P_HEAD))

    def bottom_piece(name, waist_y, leg_len: float | None, ease_l: float, sweep: tuple | None,
                     hem_y: float | None, n_vert: int):
        groups = [((P_PELVIS, P_SPINE1, P_SPINE2), ease_l + rng.uniform(0.0, 0.01)),
                  (THIGHS + CALVES, ease_l)]
        F = offset_fields(grid, samples, groups)
        keep = Y <= waist_y + 0.01 * (X / 0.2) ** 2
        if sweep is not None:
            y_top, ratio, folds = sweep
            sweep_below(grid, F, y_top, hem_y, ratio, rng, folds)
            keep &= Y >= hem_y
        if leg_len is not None:
            for hipk, ankk, side in (("lhip", "lankle", 1), ("rhip", "rankle", -1)):
                u, _ = _arm_coord(grid, lm[hipk], lm[ankk])
                keep &= ~((u > leg_len) & (np.sign(X) == side) & (Y < crotch + 0.02))
        panels = [PanelSpec("back", keep, "back"), PanelSpec("front", keep, "front")]
        return PieceSpec(name, F, panels, n_vert, (P_PELVIS, P_SPINE1, P_SPINE2) + THIGHS + CALVES)

    ease_t = rng.uniform(0.012, 0.05)
    neck_shape = str(rng.choice(["round", "v", "square"], p=[0.6, 0.25, 0.15]))
    hem_top = rng.uniform(crotch + 0.02, y_hip + 0.12)
    if category in ("tshirt", "longsleeve", "tank"):
        sleeve = {"tshirt": "short", "longsleeve": str(rng.choice(["long", "three_quarter"], p=[0.8, 0.2])),
                  "tank": "none"}[category]
        piece, y_nb = top_piece("top", sleeve, hem_top, ease_t, ease_t * rng.uniform(0.6, 1.2),
                                rng.uniform(0.01, 0.16), rng.uniform(0.0, 0.03), neck_shape,
                                rng.uniform(0.0, 0.05), None, False, None, n_target)
        pieces.append(piece)
        if category != "tank" and rng.random() < 0.25:
            n_c = max(200, int(0.06 * n_target))
            pieces.append(collar_piece(y_nb, ease_t + 0.005, n_c, rng.uniform(0.01, 0.04)))
    elif category == "hoodie":
        piece, _ = top_piece("top", "long", hem_top, ease_t + 0.01, ease_t * rng.uniform(0.7, 1.2),
                             rng.uniform(0.02, 0.1), 0.0, "round", rng.uniform(0.0, 0.03),
                             rng.uniform(-0.02, 0.0) if rng.random() < 0.3 else None, True, None, n_target)
        pieces.append(piece)
    elif category == "jacket_open":
        ov = rng.uniform(-0.04, 0.05)
        piece, y_nb = top_piece("jacket", "long", rng.uniform(crotch - 0.05, y_hip + 0.1), ease_t + 0.01,
                                ease_t * rng.uniform(0.8, 1.3), rng.uniform(0.08, 0.3), rng.uniform(0.0, 0.02),
                                "v", rng.uniform(0.0, 0.04), ov, False, None, n_target)
        pieces.append(piece)
        if rng.random() < 0.6:
            pieces.append(collar_piece(y_nb, ease_t + 0.015, max(200, int(0.07 * n_target)),
                                       max(ov, 0.0) + rng.uniform(0.03, 0.08)))
    elif category == "coat_lined":
        knee = float(lm["lknee"][1])
        hem = rng.uniform(knee - 0.15, knee + 0.15)
        ratio = rng.uniform(1.0, 1.3)
        y_sw = float(rng.uniform(crotch + 0.02, y_hip))
        ov = rng.uniform(-0.02, 0.06) if rng.random() < 0.7 else None
        e_out = ease_t + rng.uniform(0.015, 0.03)
        n_out = int(n_target * 0.55)
        outer, y_nb = top_piece("outer", "long", hem, e_out, e_out * 0.8, rng.uniform(0.1, 0.3), 0.01,
                                "v", rng.uniform(0.0, 0.04), ov, False, (y_sw, ratio, 0.0), n_out)
        lin_ease = max(0.008, e_out - rng.uniform(0.008, 0.02))
        lining, _ = top_piece("lining", "long", hem + rng.uniform(0.03, 0.08), lin_ease, lin_ease * 0.8,
                              rng.uniform(0.1, 0.3), 0.01, "v", rng.uniform(0.0, 0.04), ov, False,
                              (y_sw, ratio * 0.97, 0.0), n_target - n_out,
                              cuff_shorten=rng.uniform(0.02, 0.05))
        pieces += [outer, lining]
        if rng.random() < 0.5:
            pieces.append(collar_piece(y_nb, e_out + 0.01, max(200, int(0.05 * n_target)),
                                       max(ov or 0.0, 0.0) + rng.uniform(0.03, 0.08)))
    elif category in ("trousers", "shorts"):
        waist = rng.uniform(float(lm["pelvis"][1]) + 0.03, float(lm["spine1"][1]) + 0.08)
        hip_to_ank = float(np.linalg.norm((lm["lankle"] - lm["lhip"])[:2]))
        leg = (hip_to_ank - rng.uniform(0.03, 0.1)) if category == "trousers" else rng.uniform(0.12, 0.42)
        pieces.append(bottom_piece("bottom", waist, leg, rng.uniform(0.008, 0.04), None, None, n_target))
    elif category in ("skirt_straight", "skirt_flared"):
        waist = rng.uniform(float(lm["pelvis"][1]) + 0.03, float(lm["spine1"][1]) + 0.1)
        y_sw = float(rng.uniform(crotch + 0.02, y_hip - 0.02))
        if category == "skirt_straight":
            hem = rng.uniform(float(lm["lknee"][1]) - 0.25, crotch - 0.12)
            ratio, folds = rng.uniform(0.88, 1.12), 0.0
        else:
            hem = rng.uniform(float(lm["lankle"][1]) + 0.1, crotch - 0.1)
            ratio, folds = rng.uniform(1.3, 2.4), rng.uniform(0.0, 0.03)
        pieces.append(bottom_piece("skirt", waist, None, rng.uniform(0.008, 0.03), (y_sw, ratio, folds), hem,
                                   n_target))
        prm["hem_ratio"] = float(ratio)
    elif category == "dress":
        sleeve = str(rng.choice(["none", "short", "long"], p=[0.5, 0.35, 0.15]))
        hem = rng.uniform(float(lm["lankle"][1]) + 0.1, crotch - 0.12)
        y_sw = float(rng.uniform(crotch + 0.02, y_hip + 0.15))
        ratio = rng.uniform(0.95, 1.6)
        folds = rng.uniform(0.0, 0.02) if ratio > 1.25 else 0.0
        piece, y_nb = top_piece("dress", sleeve, hem, ease_t, ease_t * rng.uniform(0.6, 1.2), rng.uniform(0.02, 0.2),
                                rng.uniform(0.0, 0.06), neck_shape, rng.uniform(0.0, 0.06), None, False,
                                (y_sw, ratio, folds), n_target)
        pieces.append(piece)
    else:
        raise ValueError(f"unknown garment category {category!r}")
    prm["ease"] = float(ease_t)
    return pieces, prm, grid


# ---------------------------------------------------------------------------------------------
# triangulation


def _contours(mask: np.ndarray, grid: Grid, h: float, smooth: int = 2) -> list[np.ndarray]:
    """Closed boundary polylines of a mask, in metres, smoothed and resampled at spacing h."""
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in cs:
        c = c[:, 0, :].astype(np.float64)
        if len(c) < 8:
            continue
        # pixel centres -> metres
        pts = np.stack([grid.x0 + (c[:, 0] + 0.5) * grid.px, grid.y0 + (c[:, 1] + 0.5) * grid.px], 1)
        for _ in range(smooth):
            pts = 0.25 * np.roll(pts, 1, 0) + 0.5 * pts + 0.25 * np.roll(pts, -1, 0)
        seg = np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1)
        per = seg.sum()
        if per < 3 * h:
            continue
        s = np.r_[0, np.cumsum(seg)]
        n = max(int(round(per / h)), 3)
        t = (np.arange(n) + 0.5) * per / n
        closed = np.vstack([pts, pts[:1]])
        out.append(np.stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])], 1))
    return out


def _sample_lookup(arr: np.ndarray, grid: Grid, pts: np.ndarray, order: int = 1) -> np.ndarray:
    ci, ri = grid.to_px(pts[:, 0], pts[:, 1])
    return ndimage.map_coordinates(arr, [ri, ci], order=order, mode="nearest")


def _interior_points(mask: np.ndarray, grid: Grid, h: float, style: str, rng, dens: np.ndarray | None):
    """Interior samples (M,2) with spacing ~h, at least ~0.45 h from the mask boundary."""
    dist = ndimage.distance_transform_edt(mask) * grid.px
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return np.zeros((0, 2))
    xmin, xmax = grid.x0 + xs.min() * grid.px, grid.x0 + (xs.max() + 1) * grid.px
    ymin, ymax = grid.y0 + ys.min() * grid.px, grid.y0 + (ys.max() + 1) * grid.px
    if style in ("hex", "random"):
        # triangular lattice at a random angle; "random" jitters it strongly (irregular valences)
        ang = rng.uniform(0, np.pi / 3)
        R = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
        rad = 0.75 * math.hypot(xmax - xmin, ymax - ymin) + h
        dy = h * math.sqrt(3) / 2
        jj, ii = np.meshgrid(np.arange(-rad, rad, h), np.arange(-rad, rad, dy))
        gx = jj + (np.round((ii + rad) / dy).astype(int) % 2) * h / 2
        pts = np.stack([gx.ravel(), ii.ravel()], 1) @ R.T + [cx, cy]
        jit = 0.08 if style == "hex" else 0.3
        pts = pts + rng.normal(0, jit * h, pts.shape)
        # drop lattice points far outside the bounding box early
        pts = pts[(pts[:, 0] > xmin - h) & (pts[:, 0] < xmax + h) & (pts[:, 1] > ymin - h) & (pts[:, 1] < ymax + h)]
    else:  # "grid": square lattice at a random angle (Delaunay picks the diagonals)
        ang = rng.uniform(0, np.pi / 2)
        R = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
        rad = 0.75 * math.hypot(xmax - xmin, ymax - ymin) + h
        hq = h * 0.93  # same vertex density as the triangular lattice
        g = np.arange(-rad, rad, hq)
        gx, gy = np.meshgrid(g, g)
        pts = np.stack([gx.ravel(), gy.ravel()], 1) @ R.T + [cx, cy]
        pts = pts + rng.normal(0, 0.02 * h, pts.shape)
        pts = pts[(pts[:, 0] > xmin - h) & (pts[:, 0] < xmax + h) & (pts[:, 1] > ymin - h) & (pts[:, 1] < ymax + h)]
    d = _sample_lookup(dist, grid, pts, order=0)
    pts = pts[d > 0.45 * h + grid.px]
    return pts


def _inside_polys(pts: np.ndarray, polys: list[np.ndarray]) -> np.ndarray:
    """Even-odd point-in-polygon test of pts (m,2) against closed polylines."""
    inside = np.zeros(len(pts), bool)
    if len(pts) == 0:
        return inside
    yi = pts[:, 1][:, None]
    for a in polys:
        b = np.roll(a, -1, 0)
        cond = (a[None, :, 1] > yi) != (b[None, :, 1] > yi)
        den = np.where(np.abs(b[:, 1] - a[:, 1]) < 1e-15, 1e-15, b[:, 1] - a[:, 1])
        xint = a[None, :, 0] + (yi - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / den[None]
        inside ^= ((cond & (pts[:, 0][:, None] < xint)).sum(1) % 2) == 1
    return inside


def _triangulate(pts: np.ndarray, mask_d: np.ndarray, grid: Grid, h: float, n_seam: int = 0,
                 seam_polys: list | None = None) -> np.ndarray:
    """Delaunay of 2D points, keeping CCW triangles inside the (slightly dilated) mask.

    The first ``n_seam`` points lie on the region outline ``seam_polys``; triangles made of seam
    points only are kept only when their centroid is inside the outline polygon exactly (the
    raster test cannot tell the thin slivers Delaunay builds outside a concave outline).
    """
    if len(pts) < 3:
        return np.zeros((0, 3), np.int64)
    tri = Delaunay(pts).simplices.astype(np.int64)
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    cen = (a + b + c) / 3
    inside = _sample_lookup(mask_d.astype(np.float64), grid, cen, order=0) > 0.5
    if n_seam and seam_polys:
        all_seam = (tri < n_seam).all(1)
        idx = np.nonzero(all_seam & inside)[0]
        inside[idx] = _inside_polys(cen[idx], seam_polys)
    emax = np.maximum.reduce([np.linalg.norm(a - b, axis=1), np.linalg.norm(b - c, axis=1),
                              np.linalg.norm(c - a, axis=1)])
    tri = tri[inside & (emax < 2.6 * h)]
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    tri = tri[np.abs(cross) > 1e-12 * h * h]
    cross = cross[np.abs(cross) > 1e-12 * h * h]
    tri[cross < 0] = tri[cross < 0][:, [0, 2, 1]]
    return tri


def _fill_outside(F: Fields):
    """Extend fields outside the region with the nearest mid-depth (for interpolation at edges)."""
    m = F.mask
    zmid = np.where(m, 0.5 * (np.where(m, F.zf, 0) + np.where(m, F.zb, 0)), 0.0)
    _, (ri, ci) = ndimage.distance_transform_edt(~m, return_indices=True)
    zf = np.where(m, F.zf, zmid[ri, ci])
    zb = np.where(m, F.zb, zmid[ri, ci])
    return zf, zb, m


def _unroll_rows(z: np.ndarray, M: np.ndarray, grid: Grid) -> np.ndarray:
    """Per-row arc length of the depth profile z(x) from x = 0 (signed), as a field (H,W):
    where a flat pattern panel would put each point.  Outside the region it grows like x."""
    dzdx = np.gradient(z, grid.px, axis=1)
    ds = np.where(M, np.sqrt(1.0 + np.minimum(dzdx**2, 9.0)), 1.0) * grid.px
    c0 = int(np.clip(round((0.0 - grid.x0) / grid.px - 0.5), 0, grid.W - 1))
    out = np.zeros_like(z)
    x0 = grid.x0 + (c0 + 0.5) * grid.px
    out[:, c0 + 1:] = np.cumsum(ds[:, c0 + 1:], axis=1)
    out[:, :c0] = -np.cumsum(ds[:, :c0][:, ::-1], axis=1)[:, ::-1]
    return out + x0


def triangulate_piece(piece: PieceSpec, grid: Grid, rng: np.random.Generator, seam_mode: str,
                      style: str, flatten: float):
    """Mesh one piece. Returns vertices (N,3), faces (F,3), gen_pos (N,3) (unflattened)."""
    zf, zb, M = _fill_outside(piece.fields)
    if M.sum() < 20:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3))
    # 3D area of the region (both sides) to choose the spacing for the target vertex count
    gy_f, gx_f = np.gradient(zf, grid.px)
    gy_b, gx_b = np.gradient(zb, grid.px)
    elem_f = np.sqrt(1 + np.minimum(gx_f**2 + gy_f**2, 50.0))
    elem_b = np.sqrt(1 + np.minimum(gx_b**2 + gy_b**2, 50.0))
    # points are spread uniformly in the x-y plane, so the projected area sets the spacing
    area = 0.0
    for p in piece.panels:
        area += (M & p.keep).sum() * grid.px**2
    h = math.sqrt(2 * max(area, 1e-4) / (math.sqrt(3) * max(piece.n_vertices, 50)))
    h = max(h, 0.4 * grid.px)
    distM = ndimage.distance_transform_edt(M) * grid.px
    flat_f = flat_b = None
    unroll_f = unroll_b = None
    if flatten > 0:
        # GarmentCode-like box mesh: flat front/back planes well away from the body, panels as
        # wide as the unrolled cloth (arc length along each row, measured from x = 0)
        zf_max = zf[M].max() + rng.uniform(0.02, 0.15)
        zb_min = zb[M].min() - rng.uniform(0.02, 0.15)
        flat_f, flat_b = zf_max, zb_min
        unroll_f = _unroll_rows(zf, M, grid)
        unroll_b = _unroll_rows(zb, M, grid)
    seam = _contours(M, grid, h)
    seam_pts = np.concatenate(seam) if seam else np.zeros((0, 2))
    verts, gens, faces = [], [], []
    nbase = 0
    shared_idx = None
    if seam_mode == "welded" and len(seam_pts):
        zm = 0.5 * (_sample_lookup(zf, grid, seam_pts) + _sample_lookup(zb, grid, seam_pts))
        g3 = np.c_[seam_pts, zm]
        z_fl = 0.5 * (flat_f + flat_b) if flatten > 0 else None
        v3 = g3.copy()
        if flatten > 0:
            v3[:, 2] = (1 - flatten) * zm + flatten * z_fl
            su = 0.5 * (_sample_lookup(unroll_f, grid, seam_pts) + _sample_lookup(unroll_b, grid, seam_pts))
            v3[:, 0] = (1 - flatten) * v3[:, 0] + flatten * su
        verts.append(v3)
        gens.append(g3)
        shared_idx = np.arange(len(seam_pts))
        nbase = len(seam_pts)
    for k, p in enumerate(piece.panels):
        pm = M & p.keep
        if pm.sum() < 10:
            continue
        zfield = zf if p.side == "front" else zb
        elem = elem_f if p.side == "front" else elem_b
        # seam points of this panel
        if len(seam_pts):
            inside = _sample_lookup(p.keep.astype(np.float64), grid, seam_pts, order=0) > 0.5
        else:
            inside = np.zeros(0, bool)
        if seam_mode == "tjunction" and len(seam):
            fac = 1.0 if k % 2 == 0 else rng.uniform(1.3, 1.8)
            sp_ = _contours(M, grid, h * fac)
            sp_ = np.concatenate(sp_) if sp_ else np.zeros((0, 2))
            own_seam = sp_[_sample_lookup(p.keep.astype(np.float64), grid, sp_, order=0) > 0.5]
        elif seam_mode in ("duplicated", "gap"):
            own_seam = seam_pts[inside]
        else:
            own_seam = np.zeros((0, 2))
        # cut boundary points (panel contour away from the region outline)
        cut = _contours(pm, grid, h)
        cut = np.concatenate(cut) if cut else np.zeros((0, 2))
        if len(cut):
            cut = cut[_sample_lookup(distM, grid, cut) > 0.5 * h + 1.5 * grid.px]
        inner = _interior_points(pm, grid, h, style, rng, elem)
        loc = np.concatenate([own_seam, cut, inner])
        npts_seam_own = len(own_seam)
        if seam_mode == "welded":
            sidx = shared_idx[inside]
            pts2 = np.concatenate([seam_pts[inside], loc])
        else:
            sidx = np.zeros(0, np.int64)
            pts2 = loc
        pm_d = ndimage.binary_dilation(pm, iterations=1)
        n_seam_pts = len(sidx) if seam_mode == "welded" else npts_seam_own
        tri = _triangulate(pts2, pm_d, grid, h, n_seam_pts, seam if seam_mode != "tjunction" else None)
        if len(tri) == 0:
            continue
        # local -> global indices
        gl = np.concatenate([sidx, nbase + np.arange(len(loc))])
        tri_g = gl[tri]
        if p.side == "back":
            tri_g = tri_g[:, [0, 2, 1]]  # normals point away from the body (-z)
        # lift local points
        z = _sample_lookup(zfield, grid, loc)
        if npts_seam_own:
            zm = 0.5 * (_sample_lookup(zf, grid, own_seam) + _sample_lookup(zb, grid, own_seam))
            z[:npts_seam_own] = zm
            if seam_mode == "gap":
                sgn = 1.0 if p.side == "front" else -1.0
                z[:npts_seam_own] += sgn * rng.uniform(0.001, 0.003)
        g3 = np.c_[loc, z]
        v3 = g3.copy()
        if p.layer_offset:
            w = np.clip(_sample_lookup(distM, grid, loc) / 0.05, 0, 1)
            v3[:, 2] += (1 if p.side == "front" else -1) * p.layer_offset * w
        if flatten > 0:
            target = flat_f if p.side == "front" else flat_b
            zmid = 0.5 * (flat_f + flat_b)
            w = np.clip(_sample_lookup(distM, grid, loc) / (2 * h), 0, 1)
            if npts_seam_own:
                w[:npts_seam_own] = 0.0
            flat_z = zmid + w * (target - zmid)
            v3[:, 2] = (1 - flatten) * v3[:, 2] + flatten * flat_z
            un = unroll_f if p.side == "front" else unroll_b
            su = _sample_lookup(un, grid, loc)
            if npts_seam_own:
                su[:npts_seam_own] = 0.5 * (_sample_lookup(unroll_f, grid, own_seam)
                                           + _sample_lookup(unroll_b, grid, own_seam))
            v3[:, 0] = (1 - flatten) * v3[:, 0] + flatten * su
        verts.append(v3)
        gens.append(g3)
        faces.append(tri_g)
        nbase += len(loc)
    if not faces:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3))
    V = np.concatenate(verts)
    G = np.concatenate(gens)
    Fc = np.concatenate(faces)
    # drop unreferenced vertices (e.g. seam points of a panel that got no triangle)
    used = np.unique(Fc)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[Fc], G[used]


# ---------------------------------------------------------------------------------------------
# non-manifold / topology variants


def add_pockets(V, F, G, rng, n_pockets: int):
    """Attach small patches along chains of existing edges: those edges get a third face."""
    if n_pockets == 0 or len(F) < 50:
        return V, F, G
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V)
    for c in range(3):
        np.add.at(vn, F[:, c], fn)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True) + 1e-12
    tree = cKDTree(V)
    newV, newG, newF = [V], [G], [F]
    n = len(V)
    for _ in range(n_pockets):
        c = rng.integers(len(V))
        # chain: vertices near a horizontal line through c, ordered by x
        rad = rng.uniform(0.04, 0.09)
        cand = np.array(tree.query_ball_point(V[c], rad))
        cand = cand[np.abs(V[cand, 1] - V[c, 1]) < 0.01]
        if len(cand) < 3:
            continue
        cand = cand[np.argsort(V[cand, 0])]
        depth = rng.uniform(0.03, 0.08)
        rows = 3
        prev = cand
        for r in range(1, rows + 1):
            pos = V[cand] + vn[cand] * 0.004 - np.array([0.0, depth * r / rows, 0.0])
            gpos = G[cand] - np.array([0.0, depth * r / rows, 0.0])
            idx = n + np.arange(len(cand))
            newV.append(pos)
            newG.append(gpos)
            n += len(cand)
            q = np.stack([prev[:-1], prev[1:], idx[1:], idx[:-1]], 1)
            newF.append(np.concatenate([q[:, [0, 2, 1]], q[:, [0, 3, 2]]]))
            prev = idx
    return np.concatenate(newV), np.concatenate(newF), np.concatenate(newG)


def split_faces_tjunctions(V, F, G, rng, frac: float):
    """Split a fraction of faces by an edge midpoint without splitting the neighbour: T-junctions."""
    if frac <= 0:
        return V, F, G
    m = rng.random(len(F)) < frac
    idx = np.nonzero(m)[0]
    if len(idx) == 0:
        return V, F, G
    e = rng.integers(0, 3, len(idx))
    a = F[idx, e]
    b = F[idx, (e + 1) % 3]
    c = F[idx, (e + 2) % 3]
    mid = len(V) + np.arange(len(idx))
    V2 = np.concatenate([V, 0.5 * (V[a] + V[b])])
    G2 = np.concatenate([G, 0.5 * (G[a] + G[b])])
    keep = np.ones(len(F), bool)
    keep[idx] = False
    F2 = np.concatenate([F[keep], np.stack([a, mid, c], 1), np.stack([mid, b, c], 1)])
    return V2, F2, G2


# ---------------------------------------------------------------------------------------------
# labels


def label_points(body, bi: BodyInstance, samples: SurfaceSamples, pts: np.ndarray, parts) -> dict:
    """Closest covered-body sample to each point -> face, bary, canonical, part, uv."""
    m = np.isin(samples.part, parts)
    tree = cKDTree(samples.pos[m])
    d, i = tree.query(pts)
    sel = np.nonzero(m)[0][i]
    face = samples.face[sel]
    bary = samples.bary[sel]
    can = np.einsum("nk,nkc->nc", bary, body.canonical[body.faces[face]])
    uv = np.einsum("nk,nkc->nc", bary, body.uv[body.faces_uv[face]])
    part = samples.part[sel]
    return dict(face_id=face, bary=bary, canonical=can, uv=uv, part=part, dist=d)


# ---------------------------------------------------------------------------------------------
# top level


def generate_garment(body, seed: int, category: str | None = None, n_vertices: int | None = None,
                     categories=CATEGORIES, overrides: dict | None = None) -> GarmentSample:
    """One labelled garment, deterministic from ``seed``.

    overrides: optional fixed values for seam_mode / style / flatten / arm_deg / pockets / tsplit / flip
    (the random draws still happen, so the rest of the garment does not change)."""
    ov = overrides or {}
    import time

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    if category is None:
        category = str(rng.choice(list(categories)))
    if n_vertices is None:
        n_vertices = int(np.exp(rng.uniform(np.log(2000), np.log(20000))))
    arm = float(rng.uniform(0.0, 60.0))
    arm = float(ov.get("arm_deg", arm))
    bottoms = category in ("trousers", "shorts")
    leg = float(rng.uniform(4.0, 9.0) if bottoms else rng.uniform(0.0, 4.0))
    bi = pose_body(body, rng, arm, leg)
    samples = sample_surface(body, bi.vertices, rng)
    # pieces triangulate to ~85-100% of their target; aim a little higher
    pieces, prm, grid = build_garment_spec(category, body, bi, samples, rng, int(n_vertices * 1.05))
    seam_mode = str(rng.choice(["welded", "duplicated", "gap", "tjunction"], p=[0.55, 0.15, 0.1, 0.2]))
    style = str(rng.choice(["hex", "random", "grid"], p=[0.45, 0.35, 0.2]))
    flatten = float(rng.uniform(0.5, 1.0)) if rng.random() < 0.2 else 0.0
    seam_mode = ov.get("seam_mode", seam_mode)
    style = ov.get("style", style)
    flatten = float(ov.get("flatten", flatten))
    Vs, Fs, Gs, Ps, labs = [], [], [], [], []
    nb = 0
    for k, pc in enumerate(pieces):
        V, F, G = triangulate_piece(pc, grid, rng, seam_mode, style, flatten)
        if len(F) == 0:
            continue
        do_p, n_p = rng.random() < 0.25, int(rng.integers(1, 3))
        do_t, frac = rng.random() < 0.15, rng.uniform(0.01, 0.05)
        do_f = rng.random() < 0.08
        if ov.get("pockets", do_p):
            V, F, G = add_pockets(V, F, G, rng, n_p)
        if ov.get("tsplit", do_t):
            V, F, G = split_faces_tjunctions(V, F, G, rng, frac)
        if ov.get("flip", do_f):
            F = F[:, [0, 2, 1]]  # a piece exported with reversed winding
        lab = label_points(body, bi, samples, G, pc.cover_parts)
        Vs.append(V)
        Fs.append(F + nb)
        Gs.append(G)
        Ps.append(np.full(len(V), k))
        labs.append(lab)
        nb += len(V)
    if not Fs:
        raise RuntimeError(f"garment {seed} ({category}) produced no triangles")
    lab = {k: np.concatenate([d[k] for d in labs]) for k in labs[0]}
    meta = dict(category=category, seed=int(seed), n_target=int(n_vertices), arm_deg=arm, leg_deg=leg,
                seam_mode=seam_mode, style=style, flatten=flatten, pieces=[p.name for p in pieces],
                params=prm, betas=bi.betas.round(4).tolist(),
                label_dist_mean=float(lab["dist"].mean()), gen_seconds=time.perf_counter() - t0)
    return GarmentSample(
        vertices=np.concatenate(Vs).astype(np.float32), faces=np.concatenate(Fs).astype(np.int32),
        face_id=lab["face_id"].astype(np.int32), bary=lab["bary"].astype(np.float32),
        canonical=lab["canonical"].astype(np.float32), part=lab["part"].astype(np.uint8),
        uv=lab["uv"].astype(np.float32), piece=np.concatenate(Ps).astype(np.uint8), meta=meta)


def meta_json(meta: dict) -> str:
    return json.dumps(meta, sort_keys=True, default=float)
