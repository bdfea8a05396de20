"""Garments of the realistic corpus (NumPy + SciPy + OpenCV, no torch), deterministic from
their spec, cached as .npz under an ignored folder.

* ``draped``: a garment of our flat-panel generator (``tools/synth/garments.py``,
  seeds 5.5e6+, never the training seeds 1e6+ or the validation seeds 9e6+) cut around a
  posed proxy body, then draped on that body under gravity by our own cloth solver (bottoms
  held at the waistband, tops and dresses at their top band, as on a dress form): the rest
  shape a studio's garment has after simulation (hanging cloth, folds, loose where it is loose).
* ``box``: a box mesh (flat front / back panels joined by seam slivers, GarmentCode's
  pre-simulation layout) of a synthetic garment (``tools.synth.cases``).
* ``garmentcode``: the four public GarmentCode samples in ``shared/data/external/garments``.

Each comes with what the bench needs to judge a drape without the SDK: the body it was made on
(pelvis / neck heights, height), its anchor vertices (waistband of a bottom, else neckline and
shoulders) and which vertices are on its front. Metres, y-up, front +z.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass

import numpy as np

BOTTOMS = ("trousers", "shorts", "skirt_straight", "skirt_flared", "skirt_aline")
WAIST_BAND = 0.03   # m below a bottom's highest open edge: its waistband
TOP_BAND = 0.05     # m below a top's highest vertex: neckline and shoulders
SHOULDER_HALF_WIDTH = 0.13   # x body height: a top's anchor ends this far to either side of its middle
HOOD_CLEARANCE = 0.05   # m above the body's neck: higher is a hood (every other corpus top ends at most 2.5 cm over it)
DRAPE_FRAMES = 36   # static frames under gravity (1.2 s at 30 fps): loose cloth has settled
GC_BODIES = {  # GarmentCode measurement bodies of the samples (MANIFEST.md): height, hip / crotch / neck levels (m)
    "sample_shirt_longsleeve": (1.88, 0.939, 0.835, 1.599), "sample_shorts": (1.88, 0.939, 0.835, 1.599),
    "sample_skirt_pencil_slit": (1.58, 0.777, 0.702, 1.332), "sample_dress_wrap": (1.58, 0.777, 0.702, 1.332)}


@dataclass(frozen=True)
class GarmentSpec:
    """source: draped | box | garmentcode. kind: a garment_synth category (plus 'skirt_aline',
    a flared skirt with a small flare), a synthetic box kind (shirt, longsleeve, shorts,
    trousers, dress) or a GarmentCode sample name. select: an optional rule the seed scan must
    meet (sleeveless, long, short, aline, flared). n_vertices: generator target."""
    name: str
    source: str
    kind: str
    seed: int = 0
    select: str = ""
    n_vertices: int = 6000


@dataclass
class CorpusGarment:
    """vertices (N,3) m, faces (F,3); body_height / pelvis_y / neck_y of the body it was made
    and draped on (m); anchor (K,) vertex ids; front (N,) bool; bottom: held at the waist."""
    vertices: np.ndarray
    faces: np.ndarray
    body_height: float
    pelvis_y: float
    neck_y: float
    anchor: np.ndarray
    front: np.ndarray
    bottom: bool
    info: dict


def anchor_of(vertices: np.ndarray, faces: np.ndarray, bottom: bool, body_height: float,
              neck_y: float = np.inf) -> np.ndarray:
    """Waistband (open-edge vertices within WAIST_BAND of the highest) of a bottom, else the
    neckline and shoulders: vertices within TOP_BAND of the highest and SHOULDER_HALF_WIDTH of
    the middle, a hood (what rises over HOOD_CLEARANCE above the body's neck, ``neck_y``) left
    out.  (Without the width, the sleeves of a garment draped with its arms out counted:
    they lie as high as the shoulders, so a long robe whose sleeves hung down on a character
    with lowered arms was judged slid 0.13 body heights while its shoulders had stayed put.
    Without the hood rule the hoodie's anchor was the crown of its hood, 31 cm over the neck,
    which settles lower on a robot's small head while the shoulders stay put.)"""
    from sdk.solve.register.geom import boundary_vertices

    y = vertices[:, 1]
    if bottom:
        b = np.nonzero(boundary_vertices(faces, len(vertices)))[0]
        return b[y[b] >= y[b].max() - WAIST_BAND]
    x = vertices[:, 0] - 0.5 * (vertices[:, 0].min() + vertices[:, 0].max())
    worn = y <= neck_y + HOOD_CLEARANCE
    top = y[worn].max()
    return np.nonzero(worn & (y >= top - TOP_BAND) & (np.abs(x) <= SHOULDER_HALF_WIDTH * body_height))[0]


def _category(kind: str) -> str:
    return "skirt_flared" if kind == "skirt_aline" else kind


def _selected(g, kind: str, select: str, lm: dict) -> bool:
    """Does generated garment g meet the seed-scan rule?"""
    arm = np.isin(g.part, (16, 17, 18, 19, 20, 21, 22, 23)).mean()
    low = float(g.vertices[:, 1].min())
    ratio = g.meta["params"].get("hem_ratio", 1.0)
    rules = {"": True, "sleeveless": arm < 0.01, "long": low < lm["knee"] - 0.1, "short": low > lm["knee"],
             "aline": ratio < 1.6, "flared": ratio > 1.9}
    ok = rules[select]
    if kind == "skirt_aline":
        ok = ok and ratio < 1.6
    return bool(ok)


def _body_instance(body, seed: int, category: str):
    """The posed proxy garment_synth cut garment ``seed`` around (its first random draws)."""
    from tools.synth import garments as gs

    rng = np.random.default_rng(seed)
    arm = float(rng.uniform(0.0, 60.0))
    bottoms = category in ("trousers", "shorts")
    leg = float(rng.uniform(4.0, 9.0) if bottoms else rng.uniform(0.0, 4.0))
    return gs.pose_body(body, rng, arm, leg)


MAX_DROP = 0.03   # m: a drape whose upper half (front or back) sank more than this fell off its body: next seed


def held_vertices(V: np.ndarray, F: np.ndarray, bottom: bool, z_mid: float) -> np.ndarray:
    """What holds a garment while it drapes, as a dress form does: a bottom's waistband; a top's
    or dress's top band on its front and on its back separately (a deep front neckline sits
    lower than the back). Free, today's solver lets every top kind sink 4-27 cm down the posed
    body in the 36 frames (its upper half, the first four seeds of the tank, jacket and hoodie),
    so no tank seed in 40 met MAX_DROP and the corpus could not be generated."""
    if bottom:
        return anchor_of(V, F, True, 0.0)
    front = V[:, 2] > z_mid
    return np.nonzero(np.where(front, V[:, 1] >= V[front, 1].max() - TOP_BAND,
                               V[:, 1] >= V[~front, 1].max() - TOP_BAND))[0]


def _drape(body, bi, V, F, bottom: bool):
    """Our cloth solver, DRAPE_FRAMES static frames under gravity on the posed proxy ``bi``,
    the held band (:func:`held_vertices`) riding on the body (soft)."""
    from sdk.solve.cloth import ClothOptions, Pins, simulate
    from sdk.solve.transition import BodySequence

    seq = BodySequence(np.repeat(bi.vertices[None], DRAPE_FRAMES, axis=0), np.asarray(body.faces, np.int64))
    pins = Pins(held_vertices(V, F, bottom, float(bi.joints[0, 2])), attach_to_body=True, compliance=1e-6)
    res = simulate(V, F, V, seq, ClothOptions(material="cotton"), pins=pins)
    return res.vertices, {k: float(np.asarray(v)[-1]) for k, v in res.stats.items()
                          if k in ("mean_abs_strain", "penetrations")}


def _draped(spec: GarmentSpec, body) -> dict:
    from tools.synth import garments as gs

    cat = _category(spec.kind)
    ov = dict(seam_mode="welded", pockets=False, tsplit=False, flip=False, flatten=0.0)
    for k in range(40):     # seed scan: the first garment that meets the rule
        seed = 5_500_000 + 1000 * spec.seed + k
        g = gs.generate_garment(body, seed, category=cat, n_vertices=spec.n_vertices, overrides=ov)
        bi = _body_instance(body, seed, cat)
        lm = dict(knee=float(bi.joints[[4, 5], 1].mean()))
        if not _selected(g, spec.kind, spec.select, lm):
            continue
        if g.meta["label_dist_mean"] > 0.1:
            raise RuntimeError(f"{spec.name}: the body instance does not match the generator's")
        V = np.asarray(g.vertices, np.float64)
        F = np.asarray(g.faces, np.int64)
        bottom = spec.kind in BOTTOMS
        D, st = _drape(body, bi, V, F, bottom)
        # the upper half of the garment, front and back, must stay where it was cut
        up = V[:, 1] > np.median(V[:, 1])
        front = V[:, 2] > bi.joints[0, 2]
        st["anchor_drop_m"] = float(max((V[m, 1] - D[m, 1]).mean() for m in (up & front, up & ~front)))
        if st["anchor_drop_m"] <= MAX_DROP:
            break
    else:
        raise RuntimeError(f"{spec.name}: no seed in 40 meets rule {spec.select!r} and stays up when draped")
    J = bi.joints
    return dict(vertices=D, faces=F, body_height=float(np.ptp(bi.vertices[:, 1])), pelvis_y=float(J[[1, 2], 1].mean()),
                neck_y=float(J[12, 1]), front=V[:, 2] > J[0, 2], bottom=bottom,
                info=dict(seed=seed, category=cat, drape=st, n_vertices=len(V), body_floor=float(bi.vertices[:, 1].min())))


def _box(spec: GarmentSpec, body) -> dict:
    from tools.synth.cases import make_box_garment

    g = make_box_garment(body, 5_600_000 + spec.seed, spec.kind)
    out = body.forward(g.params["pose"], g.params["betas"], g.params["transl"])
    J = out.joints
    return dict(vertices=np.asarray(g.vertices, np.float64), faces=np.asarray(g.faces, np.int64),
                body_height=float(np.ptp(out.vertices[:, 1])), pelvis_y=float(J[[1, 2], 1].mean()),
                neck_y=float(J[12, 1]), front=g.vertices[:, 2] > J[0, 2], bottom=spec.kind in ("shorts", "trousers"),
                info=dict(seed=5_600_000 + spec.seed, kind=spec.kind, body_floor=float(out.vertices[:, 1].min())))


def _garmentcode(spec: GarmentSpec, shared: str) -> dict:
    from sdk.io import load_garment

    g = load_garment(f"{shared}/shared/data/external/garments/{spec.kind}.obj")
    h, hip, crotch, neck = GC_BODIES[spec.kind]
    V = np.asarray(g.vertices, np.float64)
    return dict(vertices=V, faces=np.asarray(g.faces, np.int64), body_height=h, pelvis_y=0.5 * (hip + crotch),
                neck_y=neck, front=V[:, 2] > 0.0, bottom=spec.kind in ("sample_shorts", "sample_skirt_pencil_slit"),
                info=dict(sample=spec.kind, body_floor=0.0))


def spec_key(spec: GarmentSpec) -> str:
    """Cache key: the spec plus the source of the recipe (this module) and of the garment
    generator (tools/synth/garments.py, box meshes' tools/synth/cases.py). A recipe edit that the
    key did not see once left a stale corpus on the machine that made it, and a clean checkout
    could not regenerate it. The cloth solver's own changes do not invalidate a drape (the corpus
    is data; delete the cache folder to redrape): every bench row records the fingerprint of the
    files it was measured on (``corpus.materialise``)."""
    from tools.synth import cases, garments as gs

    h = hashlib.sha256(json.dumps(asdict(spec), sort_keys=True).encode())
    if spec.source != "garmentcode":
        for path in (__file__, gs.__file__, cases.__file__):
            with open(path, "rb") as f:
                h.update(f.read())
    return h.hexdigest()[:16]


def make_garment(spec: GarmentSpec, body, shared: str, cache_dir: str) -> CorpusGarment:
    """Build (or load from ``cache_dir``) one corpus garment. Raises on any failure."""
    path = os.path.join(cache_dir, f"{spec.name}-{spec_key(spec)}.npz")
    if os.path.exists(path):
        z = np.load(path, allow_pickle=False)
        d = {k: z[k] for k in z.files}
        d["info"] = json.loads(str(d["info"]))
    else:
        d = {"draped": lambda: _draped(spec, body), "box": lambda: _box(spec, body),
             "garmentcode": lambda: _garmentcode(spec, shared)}[spec.source]()
        if not np.all(np.isfinite(d["vertices"])):
            raise RuntimeError(f"{spec.name}: generated garment is not finite")
        os.makedirs(cache_dir, exist_ok=True)
        tmp = f"{path}.{os.getpid()}.tmp.npz"
        np.savez(tmp, **{k: v for k, v in d.items() if k != "info"}, info=json.dumps(d["info"], default=float))
        os.replace(tmp, path)
    V = np.asarray(d["vertices"], np.float64)
    F = np.asarray(d["faces"], np.int64)
    bottom = bool(d["bottom"])
    return CorpusGarment(vertices=V, faces=F, body_height=float(d["body_height"]), pelvis_y=float(d["pelvis_y"]),
                         neck_y=float(d["neck_y"]), anchor=anchor_of(V, F, bottom, float(d["body_height"]), float(d["neck_y"])), front=np.asarray(d["front"], bool),
                         bottom=bottom, info=d["info"])
