"""The proxy (theta_c, beta_c) fitted inside a rest-posed garment.

L = l_c2s L_c2s + priors + l_lap L_lap + l_pene L_pene + l_cloth L_cloth, where L_pene penalises
proxy vertices in front of the garment (signed distance to the plane of the nearest garment face,
outward normal) — robust to open, non-watertight garments — and L_cloth the garment's own sample
points that the proxy swallows (by winding number against the posed proxy: the cuffs, hems and
necklines L_pene's pairing skips, and garments smaller than the proxy; off by default, see
GarmentFitOptions.w_cloth_inside). Box-mesh garments (flat GarmentCode panels) use
GarmentFitOptions.box_mesh(): cross-section centroid pairs L_slices instead of full-weight
per-vertex pulls, which would inflate the shape.

The garment only says where the body is under it, so the priors keep the rest a body of the
proxy's population: a hard-ish shape box and Mahalanobis ball (a loose, short or wide garment
otherwise inflates the shoulders to |beta| ~ 15), firm joint limits, an upright root (a loose
robe otherwise lets the body lean back in it), and every joint whose body
part the garment does not cover held at the rest pose (the optimiser otherwise throws the head
back or crosses the legs, and the transition then sweeps them through the cloth). A fit that
still ends outside the population is retried from the mean body with stricter priors; the
result's ``stats['plausibility']`` says whether it is plausible (the pipeline warns if not).
Units: metres, y-up.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ...errors import OptionsError
from ...geometry import InsideTester, SurfaceIndex, face_sample_chain
from ...mesh import vertex_normals
from ...results import hash_arrays
from ..cloth.rest import SLIVER_FACTOR as _SLIVER_FACTOR
from .common import (check_corr, check_mesh, initial_alignment, jac_body, plausibility,
                     points_parts, population_norm, prior_curvature, sigma_schedule,
                     whitened_rounds, POPULATION_BETA_ABS)
from .geom import boundary_vertices, surface_pairs, uniform_laplacian, unit_face_normals
from .limits import joint_limits
from .optim import Objective, Priors, run_lbfgs, whitening
from .results import ProxyFit
from .terms import (CorrespondenceTerm, LaplacianPreservationTerm, OutsidePenaltyTerm, PointsBehindTerm,
                    bary_matrix)


@dataclass
class GarmentFitOptions:
    """Weights and schedule of fit_inside_garment (:meth:`box_mesh` for box-mesh garments).

    Prior weights are in the data terms' units (mean squared metres, ~1e-4 for a fitted
    garment): 1.0 on a squared sd or radian of excess is a wall, not a nudge."""
    w_c2s: float = 1.0
    w_shape: float = 1e-4                  # ||beta||^2: the Mahalanobis pull to the population mean
    w_shape_box: float = 1.0               # relu(|beta| - shape_radius)^2
    shape_radius: float = POPULATION_BETA_ABS
    w_shape_ball: float = 1.0              # relu(||beta|| - shape_norm)^2
    shape_norm: float | None = None        # None: the population's bound (common.population_norm)
    w_pose_limits: float = 1.0
    w_pose_l2: float = 1e-8
    w_neutral: float = 1.0                 # |theta_j|^2 on joints of parts the garment leaves bare
    w_upright: float = 1e-2                # root pitch^2 + roll^2: the body stands upright in it
    neutral_coverage: float = 0.25         # parts with less of their surface covered are bare
    w_lap: float = 1e-3
    w_pene: float = 300.0
    w_stay: float = 1.0                    # pushing inside: mean |v - v_c2s|^2 to the stage-1 fit
    w_cloth_inside: float = 0.0            # pushing inside: cloth points the proxy swallows (PointsBehindTerm;
                                           # off: see docs/design-notes.md, 100 is the measured setting)
    cloth_touch: float = 0.002             # ... beyond this depth (m): cloth resting on the proxy touches it
    corres_sigma: float | None = 0.05
    margin: float = 0.003                  # keep the proxy this far behind the garment (m)
    cover_radius: float = 0.03             # proxy vertices this close (canonical) to a match are covered
    pair_radius: float = 0.12              # ignore coverage pairs farther than this (m)
    boundary_clearance: float = 0.02       # ... or whose garment point is this near an open edge
    min_facing: float = 0.2                # ... or whose garment face does not face the proxy's way
    outer: int = 4
    corres_rounds: int = 6
    maxeval_corres: int = 40
    maxeval_pene: int = 40
    c2s_axis_weight: tuple | None = None   # weights of the squared x, y, z c2s residuals (None = 1)
    w_slices: float = 0.0                  # cross-section centroid term (see _slice_groups); 0 = off
    slice_height: float = 0.05             # canonical height of one cross-section slab (m)
    slice_min_points: int = 10             # slabs with fewer matched garment vertices are ignored
    sliver_edge: float | None = None       # faces with an edge > this x median: see sliver_faces
    retry_prior_factor: float = 100.0      # an implausible fit is retried with priors x this (0 = no retry)
    preset: str = "default"

    @classmethod
    def box_mesh(cls, **overrides) -> "GarmentFitOptions":
        """Preset for box meshes (GarmentCode's pre-simulation layout: flat front and back
        panels ~0.45 m apart, joined by long seam slivers; detected by
        sdk.solve.cloth.rest.repair_box_mesh_rest).

        Pulling every garment vertex onto such panels inflates the proxy (|beta| up to 4 on the
        GarmentCode samples, 13 on synthetic box meshes). Instead: cross-section centroids carry
        the correspondences (they fix each part's height, centre and direction but not its
        girth); the per-vertex term keeps full weight on y only (a panel's vertical layout is
        the body's) and 2 % on x/z (a tie-break for the twists the centroids cannot see); the
        shape stays near the mean (L2 1e-4, box at 1.5 sd) and the non-root joints near
        the rest A-pose (the garment's own pose; uncovered legs fold otherwise); the inside
        test pairs seam slivers only with points that project inside them (see
        proxy_outside_garment). Measured in bench/register_boxmesh.py."""
        base = dict(c2s_axis_weight=(0.02, 1.0, 0.02), w_slices=1.0, w_shape=1e-4,
                    shape_radius=1.5, w_pose_l2=1e-3, sliver_edge=_SLIVER_FACTOR, w_cloth_inside=0.0,
                    preset="box_mesh")
        base.update(overrides)
        return cls(**base)

    def validate(self) -> "GarmentFitOptions":
        for k in ("w_c2s", "w_shape", "w_shape_box", "w_shape_ball", "w_pose_limits", "w_pose_l2",
                  "w_neutral", "w_upright", "w_lap", "w_pene", "w_cloth_inside", "cloth_touch", "w_slices",
                  "margin", "retry_prior_factor"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise OptionsError(f"GarmentFitOptions.{k}: must be a finite number >= 0, got {v!r}")
        for k in ("cover_radius", "pair_radius", "slice_height", "shape_radius"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not v > 0:
                raise OptionsError(f"GarmentFitOptions.{k}: must be > 0, got {v!r}")
        if not 0 <= self.neutral_coverage <= 1:
            raise OptionsError(f"GarmentFitOptions.neutral_coverage: must be in [0, 1], got {self.neutral_coverage!r}")
        for k in ("outer", "corres_rounds", "maxeval_corres", "maxeval_pene", "slice_min_points"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 0:
                raise OptionsError(f"GarmentFitOptions.{k}: must be an integer >= 0, got {v!r}")
        if self.c2s_axis_weight is not None and np.shape(self.c2s_axis_weight) != (3,):
            raise OptionsError("GarmentFitOptions.c2s_axis_weight: must be None or three weights")
        return self

    def priors(self, n_betas: int, pose_rest: np.ndarray | None, factor: float = 1.0) -> Priors:
        """The fit's parameter priors. A retry (``factor`` > 1) makes every plausibility wall
        (shape box, Mahalanobis ball, joint limits, rest hold) at least ``factor`` x 1.0."""
        norm = population_norm(n_betas) if self.shape_norm is None else self.shape_norm

        def wall(w):
            return w if factor == 1.0 else factor * max(w, 1.0)
        return Priors(shape=self.w_shape, shape_box=wall(self.w_shape_box), shape_radius=self.shape_radius,
                      shape_ball=wall(self.w_shape_ball), shape_norm=norm, pose_limits=wall(self.w_pose_limits),
                      pose_l2=self.w_pose_l2, upright=self.w_upright,
                      pose_rest=None if pose_rest is None else wall(self.w_neutral) * (pose_rest > 0))


# ---- geometry of the garment ------------------------------------------------------------

def _slice_groups(body, S, w, height: float, min_points: int):
    """Cross-section groups of garment-to-proxy correspondences: the matched proxy points are
    binned by (body part, slab of ``height`` m along the canonical y axis); each bin holds the
    garment vertices matched around one ring of the body (front, back and sides). Returns
    (G (K,M) sparse confidence-weighted averaging matrix, group weights (K,) = summed
    confidence). Pairing bin centroids, G S verts <-> G garment, fixes where each part sits
    (height, centre, orientation of the limbs) but not the girth: a box mesh's flat panels are
    far wider than the body, and pulling every point onto them inflates the shape."""
    M = S.shape[0]
    canon = S @ body.canonical
    corner = np.asarray(S[np.arange(M)].argmax(axis=1)).ravel()      # dominant vertex per point
    part = np.asarray(body.vertex_part24, dtype=np.int64)[corner]
    slab = np.floor(canon[:, 1] / height).astype(np.int64)
    key = part * 100_000 + (slab - slab.min())
    _, gid = np.unique(key, return_inverse=True)
    K = int(gid.max()) + 1
    cnt = np.bincount(gid, weights=(w > 0).astype(np.float64), minlength=K)
    Wk = np.bincount(gid, weights=w, minlength=K)
    keep = (cnt >= min_points) & (Wk > 0)
    sel = keep[gid] & (w > 0)
    remap = np.cumsum(keep) - 1
    rows = remap[gid[sel]]
    G = sp.csr_matrix((w[sel] / Wk[gid[sel]], (rows, np.nonzero(sel)[0])), shape=(int(keep.sum()), M))
    return G, Wk[keep]


def _orient_normals(gv, gf, targets_posed):
    """Outward unit face normals of the garment: flip a connected component's winding when most
    of its vertices' normals point towards the matched proxy points instead of away."""
    fn = unit_face_normals(gv, gf)
    e = gf[:, [0, 1, 1, 2]].reshape(-1, 2)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(gv), len(gv)))
    n_comp, vlab = connected_components(adj, directed=False)
    lab = vlab[gf[:, 0]]
    cen = gv[gf].mean(1)
    tgt = targets_posed[gf].mean(1)
    vote = np.einsum("ij,ij->i", fn, cen - tgt)
    flip = np.bincount(lab, weights=np.sign(vote), minlength=n_comp) < 0
    return np.where(flip[lab][:, None], -fn, fn), int(flip.sum())


def sliver_faces(gv, gf, max_edge: float | None) -> np.ndarray | None:
    """(F,) bool: faces whose longest edge exceeds ``max_edge`` x the median edge (a box mesh's
    seam slivers, spanning the 0.45 m between its front and back panels), or None."""
    if max_edge is None:
        return None
    L = np.linalg.norm(gv[gf[:, [1, 2, 0]]] - gv[gf], axis=2)
    return L.max(1) > max_edge * np.median(L)


def _arm_pose(body, params, part, w):
    """The garment's arm pose as fitted: mean upper-arm angle below horizontal (deg) and 'A'
    (> 25 deg) or 'T'; None when the garment has no sleeves (no matches on the upper arms)."""
    names = body.joint_names
    try:
        js = [(names.index(f"{s}_shoulder"), names.index(f"{s}_elbow")) for s in ("left", "right")]
    except ValueError:
        return None
    if sum(int(np.sum((part == a) & (w > 0))) for a, _ in js) < 20:
        return None
    J = body.forward(params["pose"], params["betas"], params["transl"]).joints
    ang = [np.degrees(np.arcsin(np.clip((J[a, 1] - J[b, 1]) / max(np.linalg.norm(J[a] - J[b]), 1e-9),
                                        -1, 1))) for a, b in js]
    a = float(np.mean(ang))
    return dict(below_horizontal_deg=round(a, 1), kind="A" if a > 25 else "T")


def proxy_outside_garment(proxy_vertices, proxy_faces, covered, gv, gf, outward,
                          pair_radius=0.12, boundary_clearance=0.02, min_facing=0.2,
                          surface_index=None, boundary_tree=None, sliver=None):
    """Which covered proxy vertices lie in front of (outside) the garment.

    Each covered proxy vertex is paired with its nearest garment face; a pair counts only if it
    is close (``pair_radius`` m), away from the garment's open edges (``boundary_clearance``)
    and facing the same way as the proxy there (garment outward normal . proxy normal >
    ``min_facing``) — which rejects the sleeve's inner side seen from the torso in an armpit,
    or the other leg in a crotch. The signed distance is to the plane of that face (> 0 =
    outside). ``sliver`` (F,) bool marks seam slivers (see :func:`sliver_faces`): they pair only
    with points that project inside them, as their plane extended past the narrow strip cuts
    through the neck beside a shoulder seam or the torso below an armpit. ``surface_index``: a
    prebuilt SurfaceIndex of the garment (gv, gf), reused across rounds. Returns (sd (M,),
    valid (M,) bool, face (M,)) for the covered vertices."""
    index = SurfaceIndex.build(gv, gf) if surface_index is None else surface_index
    p = proxy_vertices[covered]
    fid, fb, q, d2 = surface_pairs(index, p)
    sd = np.einsum("ij,ij->i", p - gv[gf[fid, 0]], outward[fid])
    npx = vertex_normals(proxy_vertices, proxy_faces)[covered]
    valid = (np.sqrt(d2) <= pair_radius) & (np.einsum("ij,ij->i", npx, outward[fid]) > min_facing)
    if boundary_tree is not None:
        db, _ = boundary_tree.query(q)
        valid &= db > boundary_clearance
    if sliver is not None:
        valid &= ~sliver[fid] | (fb.min(1) > 0.02)
    return sd, valid, fid


def part_coverage(body, S, cover_radius: float):
    """Which proxy vertices the garment covers (canonical distance to a matched point <=
    ``cover_radius`` m) and, per joint, the covered share of its part's vertices (J,)."""
    dcov, _ = cKDTree(S @ body.canonical).query(body.canonical)
    covered = dcov <= cover_radius
    part = np.asarray(body.vertex_part24, np.int64)
    n = np.bincount(part, minlength=body.J)
    share = np.bincount(part, weights=covered.astype(np.float64), minlength=body.J) / np.maximum(n, 1)
    return np.nonzero(covered)[0], share


def bare_joints(share: np.ndarray, threshold: float) -> np.ndarray:
    """(J,) bool: non-root joints whose body part the garment leaves (mostly) bare."""
    bare = share < threshold
    bare[0] = False
    return bare


# ---- the fit ----------------------------------------------------------------------------

@dataclass
class _GarmentGeometry:
    """What the penetration rounds query, built once per fit: garment outward normals, seam
    slivers, a surface index and the open-edge tree."""
    outward: np.ndarray
    n_flipped: int
    sliver: np.ndarray | None
    index: SurfaceIndex
    boundary_tree: cKDTree | None
    samples: tuple | None = None       # (points, links) of the garment's faces (face_sample_chain)


@dataclass
class InsideFit:
    """One inside-garment fit problem: the correspondence terms, the coverage (which proxy
    vertices the garment covers, which joints it leaves bare) and the schedule's stages."""
    body: object
    gv: np.ndarray
    gf: np.ndarray
    S: sp.csr_matrix
    w: np.ndarray
    opt: GarmentFitOptions
    limits: tuple
    corr: CorrespondenceTerm
    base_terms: dict
    n_slices: int
    covered: np.ndarray
    share: np.ndarray
    bare: np.ndarray

    @classmethod
    def build(cls, body, gv, gf, face_id, bary, w, opt: GarmentFitOptions) -> "InsideFit":
        S = bary_matrix(body.faces, face_id, bary, body.V)
        aw = None if opt.c2s_axis_weight is None else np.asarray(opt.c2s_axis_weight, np.float64)
        corr = CorrespondenceTerm(S=S, targets=gv, weight=w, sigma=opt.corres_sigma, axis_weight=aw)
        L = uniform_laplacian(body.faces, body.V)
        lap = LaplacianPreservationTerm(L=L, rest_norm=np.linalg.norm(L @ body.v_template, axis=1))
        terms = {"c2s": (opt.w_c2s, corr), "lap": (opt.w_lap, lap)}
        n_slices = 0
        if opt.w_slices > 0:
            G, Wk = _slice_groups(body, S, w, opt.slice_height, opt.slice_min_points)
            n_slices = len(Wk)
            if n_slices:
                terms["slices"] = (opt.w_slices, CorrespondenceTerm(
                    S=(G @ S).tocsr(), targets=G @ gv, weight=Wk, sigma=opt.corres_sigma))
        covered, share = part_coverage(body, S, opt.cover_radius)
        return cls(body=body, gv=gv, gf=gf, S=S, w=w, opt=opt, limits=joint_limits(body.joint_names),
                   corr=corr, base_terms=terms, n_slices=n_slices, covered=covered, share=share,
                   bare=bare_joints(share, opt.neutral_coverage))

    # -- pieces shared by the stages
    def objective(self, factor: float = 1.0) -> Objective:
        rest = self.bare.astype(np.float64)
        return Objective(body=self.body, terms=dict(self.base_terms),
                         priors=self.opt.priors(self.body.B, rest, factor), limits=self.limits)

    def prior_diag(self, factor: float = 1.0) -> dict:
        """Curvature of the quadratic pose priors for the whitening (pose_l2 acts on the non-root
        joints, the rest-pose hold on the bare ones)."""
        curv = np.full((self.body.J, 3), 2 * self.opt.w_pose_l2)
        curv[0] = 0.0
        curv[0, [0, 2]] = 2 * self.opt.w_upright
        curv[self.bare] += 2 * self.objective(factor).priors.pose_rest[self.bare, None]
        return dict(betas=2 * self.opt.w_shape, pose=curv)

    def axis_weight(self) -> np.ndarray:
        """Per-axis curvature of the data terms for the whitening (both act on matched points)."""
        aw = self.corr.axis_weight
        return self.opt.w_c2s * (np.ones(3) if aw is None else aw) + (self.opt.w_slices if self.n_slices else 0.0)

    def start(self) -> dict:
        """Rigid alignment (the garment's size is the body's: no free scale), per-part pose,
        bare joints at rest."""
        lo, hi = self.limits
        p = initial_alignment(self.body, self.S, self.gv, self.w, lo, hi, with_scale=False)
        p["pose"][self.bare] = 0.0
        return dict(p, scale=None)

    def geometry(self, params) -> _GarmentGeometry:
        verts = self.body.forward(params["pose"], params["betas"], params["transl"]).vertices
        outward, n_flipped = _orient_normals(self.gv, self.gf, self.S @ verts)
        bnd = boundary_vertices(self.gf, len(self.gv))
        samples = face_sample_chain(self.gv, self.gf)[:2] if self.opt.w_cloth_inside > 0 else None
        return _GarmentGeometry(outward=outward, n_flipped=n_flipped,
                                sliver=sliver_faces(self.gv, self.gf, self.opt.sliver_edge),
                                index=SurfaceIndex.build(self.gv, self.gf),
                                boundary_tree=cKDTree(self.gv[bnd]) if bnd.any() else None, samples=samples)

    def outside(self, params, geo: _GarmentGeometry, verts=None):
        if verts is None:
            verts = self.body.forward(params["pose"], params["betas"], params["transl"]).vertices
        o = self.opt
        return proxy_outside_garment(verts, self.body.faces, self.covered, self.gv, self.gf, geo.outward,
                                     o.pair_radius, o.boundary_clearance, o.min_facing, geo.index,
                                     geo.boundary_tree, geo.sliver)

    def cloth_inside(self, verts, geo: _GarmentGeometry) -> PointsBehindTerm | None:
        """The garment's sample points (corners, edge thirds, centroids) inside the posed proxy
        ``verts``, each paired with its closest proxy point; None when there are none."""
        if geo.samples is None:
            return None
        P, links = geo.samples
        F = self.body.faces
        inside = InsideTester.build(verts, F).along(P, links)
        if not inside.any():
            return None
        depth, _, f, bary = SurfaceIndex.build(verts, F).query(P[inside])
        # every inside point is paired, and one up to half cloth_touch deep costs nothing: the
        # term is continuous in the points' depths (a depth threshold on the pairing made the fit
        # jump with them), and what it leaves is clear of the touch tolerance
        return PointsBehindTerm(S=bary_matrix(F, f, bary, self.body.V), anchor=P[inside],
                                normal=unit_face_normals(verts, F)[f], margin=-0.5 * self.opt.cloth_touch,
                                n_deep=int(np.sum(depth > self.opt.cloth_touch)))

    # -- the stages
    def fit_correspondences(self, obj, params, reports, factor: float = 1.0) -> dict:
        """Stage 1: correspondences (+ priors), whitened L-BFGS rounds with robust-scale annealing."""
        return whitened_rounds(self.body, obj, params, ("pose", "betas", "transl"), 1.0,
                               self.prior_diag(factor), self.opt.corres_rounds, self.opt.maxeval_corres,
                               "c2s", reports, self.corr, sigma_schedule(self.opt.corres_sigma),
                               axis_weight=self.axis_weight())

    def push_inside(self, obj, params, geo, reports, factor: float = 1.0):
        """Stage 2: + penetration term, ICP-style rounds re-pairing covered vertices with garment
        faces. Re-pairing can also escalate: a round that pushes vertices behind their faces may
        push others out through the next ones (conflicting seams of a box mesh), so the
        parameters after the round with the fewest outside vertices are returned, with
        (sd, valid) of that round and its number."""
        opt, active = self.opt, ("pose", "betas", "transl")
        terms = dict(self.base_terms)
        if opt.w_stay > 0:
            v0 = self.body.forward(params["pose"], params["betas"], params["transl"]).vertices
            terms["stay"] = (opt.w_stay, CorrespondenceTerm(S=sp.identity(self.body.V, format="csr"), targets=v0,
                                                            weight=np.ones(self.body.V)))
        best, stop = None, False
        for r in range(opt.outer + 1):
            verts = self.body.forward(params["pose"], params["betas"], params["transl"]).vertices
            sd, valid, fid = self.outside(params, geo, verts)
            swallowed = self.cloth_inside(verts, geo)
            # both ways through the cloth count: proxy vertices in front of it, cloth points inside
            n_out = int(np.sum(sd[valid] > 0)) + (0 if swallowed is None else swallowed.n_deep)
            if best is None or n_out <= best[0]:
                best = (n_out, r, params, sd, valid)
            if r == opt.outer or stop:
                break
            pene = OutsidePenaltyTerm(idx=self.covered[valid], anchor=self.gv[self.gf[fid[valid], 0]],
                                      normal=geo.outward[fid[valid]], margin=opt.margin)
            obj.terms = dict(terms, pene=(opt.w_pene, pene))
            if swallowed is not None:
                obj.terms["cloth_inside"] = (opt.w_cloth_inside, swallowed)
            f_before = obj(params, want_grad=False)[0]
            A = whitening(self.body, params, active, 1.0,
                          prior_curvature(self.prior_diag(factor), params, obj.priors),
                          jac_body=jac_body(self.body), axis_weight=self.axis_weight() + opt.w_stay)
            params, rep = run_lbfgs(obj, params, active, whiten=A, maxeval=opt.maxeval_pene, name=f"pene{r}")
            reports.append(rep)
            stop = f_before - rep.f_end < 1e-4 * max(f_before, 1e-12) and r > 0
        _, kept, params, sd, valid = best
        return params, sd, valid, kept

    def solve(self, start: dict, factor: float = 1.0):
        """Both stages from ``start`` with the priors' walls scaled by ``factor``. Returns
        (params, objective, reports, geometry, (sd, valid, kept round))."""
        obj, reports = self.objective(factor), []
        params = self.fit_correspondences(obj, start, reports, factor)
        geo = self.geometry(params)
        params, sd, valid, kept = self.push_inside(obj, params, geo, reports, factor)
        return params, obj, reports, geo, (sd, valid, kept)


def fit_inside_garment(body, garment_vertices, garment_faces, face_id, bary, weight=None,
                       options: GarmentFitOptions | None = None) -> ProxyFit:
    """Fit the proxy (theta_c, beta_c, transl) inside a rest-posed garment.

    garment_vertices (N,3) m, garment_faces (F,3) (open meshes fine); correspondences per garment
    vertex: face_id (N,), bary (N,3) on the proxy, weight (N,) confidences (None = 1).
    Returns ProxyFit with ``stats['proxy_outside']`` (covered proxy vertices in front of the
    garment), ``stats['plausibility']`` (within the proxy's population; ``retried``: the first
    fit was not and was redone from the mean body with stricter priors), ``stats['bare_joints']``
    (held at the rest pose) and per-stage NLopt stop reasons.
    """
    opt = (options or GarmentFitOptions()).validate()
    t_start = time.perf_counter()
    gv, gf = check_mesh(garment_vertices, garment_faces, "garment")
    face_id, bary, w = check_corr(body, face_id, bary, weight, len(gv), "garment correspondences")
    prob = InsideFit.build(body, gv, gf, face_id, bary, w, opt)
    start = prob.start()
    params, obj, reports, geo, (sd, valid, kept) = prob.solve(start)
    plaus = plausibility(body, params, *prob.limits)
    retried = False
    if not plaus.ok and opt.retry_prior_factor > 0:
        retried = True
        mean_start = dict(start, betas=np.zeros(body.B))
        out = prob.solve(mean_start, opt.retry_prior_factor)
        plaus2 = plausibility(body, out[0], *prob.limits)
        if plaus2.ok or plaus2.beta_norm < plaus.beta_norm:
            (params, obj, more, geo, (sd, valid, kept)), plaus = out, plaus2
            reports = reports + more
    return ProxyFit(theta_c=params["pose"], beta_c=params["betas"], transl=params["transl"],
                    stats=_inside_stats(prob, params, obj, reports, geo, sd, valid, kept, plaus, retried,
                                        t_start),
                    input_hash=hash_arrays(gv, gf, face_id, bary, w),
                    options_hash=hash_arrays(asdict(opt)))


def _inside_stats(prob, params, obj, reports, geo, sd, valid, kept, plaus, retried, t_start) -> dict:
    final = obj(params, want_grad=False)
    names = prob.body.joint_names
    return dict(stop_reason=reports[-1].stop_reason, stages=[r.as_dict() for r in reports],
                n_evals=int(sum(r.n_evals for r in reports)),
                seconds=round(time.perf_counter() - t_start, 3), loss=float(final[0]),
                parts={k: float(v) for k, v in final[2].items()},
                arm_pose=_arm_pose(prob.body, params, points_parts(prob.body, prob.S), prob.w),
                covered_vertices=int(len(prob.covered)), checked_pairs=int(valid.sum()),
                bare_joints=[names[j] for j in np.nonzero(prob.bare)[0]],
                slice_groups=prob.n_slices, penetration_rounds_kept=kept,
                sliver_faces=int(geo.sliver.sum()) if geo.sliver is not None else 0,
                proxy_outside=int(np.sum(sd[valid] > 0)),
                max_outside_m=float(max(sd[valid].max(), 0.0)) if valid.any() else 0.0,
                flipped_components=geo.n_flipped,
                plausibility=dict(plaus.as_dict(), retried=retried), plausible=plaus.ok)
