"""The realistic corpus: which garments meet which characters, at which size.

``materialise(pair, ...)`` writes the pair's garment and character OBJ files (plus what the
bench needs to judge the drape: anchor vertices, front vertices, landmarks) under a cache
folder; everything is deterministic from the specs below. Sizes XS-XXL scale the garment
relative to the wearer: the garment, made for its own body, is scaled so that body would be
``SIZES[size]`` times the character's height (GarmentCode samples keep their own size).
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass

import numpy as np

from .characters import CharacterSpec, make_character
from .garments import GarmentSpec, make_garment

SIZES = {"XS": 0.96, "S": 0.98, "M": 1.0, "L": 1.04, "XL": 1.09, "XXL": 1.16}
#: what a size letter is relative to: "height" (the corpus's rule: the garment's body made SIZES x
#: the wearer's height) or "torso" (its pelvis-to-neck length made SIZES x the wearer's; a lever
#: under test, ``bench/realistic.py --sizing torso``: a short-legged wearer's torso is not small)
SIZINGS = ("height", "torso")

G = {g.name: g for g in [
    GarmentSpec("d_tshirt", "draped", "tshirt", 1),
    GarmentSpec("d_longsleeve", "draped", "longsleeve", 2),
    GarmentSpec("d_tank", "draped", "tank", 3),
    GarmentSpec("d_dress_sleeveless", "draped", "dress", 4, "sleeveless"),
    GarmentSpec("d_dress_long", "draped", "dress", 5, "long"),
    GarmentSpec("d_skirt_straight", "draped", "skirt_straight", 6),
    GarmentSpec("d_skirt_aline", "draped", "skirt_aline", 7, "aline"),
    GarmentSpec("d_skirt_flared", "draped", "skirt_flared", 8, "flared"),
    GarmentSpec("d_trousers", "draped", "trousers", 9),
    GarmentSpec("d_shorts", "draped", "shorts", 10),
    GarmentSpec("d_jacket_open", "draped", "jacket_open", 11),
    GarmentSpec("d_hoodie", "draped", "hoodie", 12),
    GarmentSpec("b_shirt", "box", "shirt", 1),
    GarmentSpec("b_longsleeve", "box", "longsleeve", 2),
    GarmentSpec("b_shorts", "box", "shorts", 3),
    GarmentSpec("b_trousers", "box", "trousers", 4),
    GarmentSpec("b_dress", "box", "dress", 5),
    GarmentSpec("b_shirt2", "box", "shirt", 6),
    GarmentSpec("b_trousers2", "box", "trousers", 7),
    GarmentSpec("b_shorts2", "box", "shorts", 8),
    GarmentSpec("gc_shirt", "garmentcode", "sample_shirt_longsleeve"),
    GarmentSpec("gc_shorts", "garmentcode", "sample_shorts"),
    GarmentSpec("gc_skirt", "garmentcode", "sample_skirt_pencil_slit"),
    GarmentSpec("gc_dress", "garmentcode", "sample_dress_wrap"),
]}

C = {c.name: c for c in [
    CharacterSpec("plain_A", "plain", "A", seed=1),
    CharacterSpec("child_A", "child", "A", seed=2),
    CharacterSpec("bighead_T", "big_head", "T", seed=3),
    CharacterSpec("longlimbs_walk", "long_limbs", "walking", seed=4),
    CharacterSpec("shortlimbs_armsfwd", "short_limbs", "arms_forward", seed=5),
    CharacterSpec("heavy_A", "heavy", "A", seed=6),
    CharacterSpec("heavy_knees", "heavy", "knees_bent", seed=7),
    CharacterSpec("robot_narrow_A", "robot_narrow", "A", seed=8),
    CharacterSpec("robot_thin_walk", "robot_thin", "walking", seed=9),
    CharacterSpec("robot_narrow_knees", "robot_narrow", "knees_bent", seed=10),
    CharacterSpec("gr2", "gr2"),
    CharacterSpec("gr3", "gr3"),
    CharacterSpec("plain_yaw90", "plain", "A", 90.0, seed=1),
    CharacterSpec("plain_yaw180", "plain", "A", 180.0, seed=1),
    CharacterSpec("plain_yaw270", "plain", "A", 270.0, seed=1),
    CharacterSpec("plain_yaw+30", "plain", "A", 30.0, seed=1),
    CharacterSpec("plain_yaw-30", "plain", "A", -30.0, seed=1),
    CharacterSpec("gr3_yaw180", "gr3", yaw_deg=180.0),
]}


@dataclass(frozen=True)
class Pair:
    garment: str
    character: str
    size: str | None = "M"     # None: the garment's own size (GarmentCode samples)

    @property
    def name(self) -> str:
        return f"{self.garment}__{self.character}" + (f"__{self.size}" if self.size else "")


PAIRS = [Pair(*p) for p in [
    ("d_tshirt", "plain_A", "M"), ("d_tshirt", "heavy_A", "XL"), ("d_tshirt", "plain_yaw90", "M"),
    ("d_tshirt", "plain_yaw180", "M"), ("d_tshirt", "plain_yaw270", "M"), ("d_tshirt", "plain_yaw+30", "S"),
    ("d_tshirt", "plain_yaw-30", "L"), ("d_longsleeve", "longlimbs_walk", "L"),
    ("d_longsleeve", "shortlimbs_armsfwd", "M"), ("d_longsleeve", "gr2", "M"), ("d_tank", "bighead_T", "S"),
    ("d_tank", "robot_thin_walk", "M"), ("d_dress_sleeveless", "plain_A", "M"),
    ("d_dress_sleeveless", "robot_narrow_A", "L"), ("d_dress_long", "heavy_knees", "XXL"),
    ("d_dress_long", "longlimbs_walk", "M"), ("d_skirt_straight", "child_A", "M"),
    ("d_skirt_straight", "heavy_A", "L"), ("d_skirt_aline", "robot_narrow_knees", "S"),
    ("d_skirt_flared", "child_A", "L"), ("d_skirt_flared", "plain_A", "XS"), ("d_skirt_flared", "robot_thin_walk", "M"),
    ("d_trousers", "robot_narrow_A", "XL"), ("d_trousers", "heavy_knees", "XXL"), ("d_trousers", "gr3", "M"),
    ("d_shorts", "robot_thin_walk", "M"), ("d_shorts", "shortlimbs_armsfwd", "XS"), ("d_jacket_open", "plain_A", "L"),
    ("d_jacket_open", "bighead_T", "XL"), ("d_hoodie", "heavy_A", "XXL"), ("d_hoodie", "gr3", "M"),
    ("b_shirt", "plain_A", "M"), ("b_longsleeve", "longlimbs_walk", "M"), ("b_shorts", "robot_narrow_A", "M"),
    ("b_trousers", "robot_narrow_A", "M"), ("b_dress", "heavy_A", "L"), ("b_shirt2", "plain_yaw180", "M"),
    ("b_trousers2", "gr2", "M"), ("b_shorts2", "child_A", "S"),
    ("gc_shirt", "gr2", None), ("gc_shorts", "gr3", None), ("gc_skirt", "gr3", None), ("gc_dress", "gr2", None),
    ("gc_shirt", "gr3_yaw180", None),
]]


def write_obj(path: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Plain OBJ (v / f lines), written atomically."""
    tmp = f"{path}.{os.getpid()}.tmp"   # per process: two benches may materialise a pair at once
    with open(tmp, "w") as f:
        f.write("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertices))
        f.write("".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces))
    os.replace(tmp, path)


def size_scale(size: str | None, g, ch, sizing: str = "height") -> float:
    """The uniform scale of garment ``g`` (made for its own body) worn at ``size`` by ``ch``."""
    if size is None:
        return 1.0
    if sizing == "torso":
        return SIZES[size] * (ch.neck_y - ch.pelvis_y) / (g.neck_y - g.pelvis_y)
    return ch.height * SIZES[size] / g.body_height


def materialise(pair: Pair, body, shared: str, cache_dir: str, sizing: str = "height") -> dict:
    """Write the pair's OBJ files and judging data under ``cache_dir``; returns their paths
    and the landmarks (JSON-able) plus ``arrays``: anchor (K,), front (N,) bool, rest (N,3)."""
    g = make_garment(G[pair.garment], body, shared, os.path.join(cache_dir, "garments"))
    ch = make_character(C[pair.character], body, shared)
    s = size_scale(pair.size, g, ch, sizing)
    rest = g.vertices * s
    d = os.path.join(cache_dir, "pairs" if sizing == "height" else f"pairs-{sizing}", pair.name)
    os.makedirs(d, exist_ok=True)
    gp, cp = os.path.join(d, f"{pair.garment}.obj"), os.path.join(d, f"{pair.character}.obj")
    write_obj(gp, rest, g.faces)
    write_obj(cp, ch.vertices, ch.faces)
    # what the pair's drapes were measured on: a draped garment is made by our cloth solver
    # and cached without its version, so two checkouts can hold different corpora
    h = hashlib.sha256()
    for path in (gp, cp):
        with open(path, "rb") as f:
            h.update(f.read())
    meta = dict(pair=asdict(pair), garment_obj=gp, character_obj=cp, fingerprint=h.hexdigest()[:16],
                scale=s, sizing=sizing, bottom=g.bottom,
                garment_pelvis_y=g.pelvis_y * s, garment_neck_y=g.neck_y * s, character_pelvis_y=ch.pelvis_y,
                character_neck_y=ch.neck_y, character_height=ch.height, facing=ch.facing.tolist(),
                yaw_deg=C[pair.character].yaw_deg, garment_info=g.info,
                garment_spec=asdict(G[pair.garment]), character_spec=asdict(C[pair.character]))
    with open(os.path.join(d, "meta.json"), "w") as f:
        json.dump(meta, f, indent=1, default=float)
    meta["arrays"] = dict(anchor=g.anchor, front=g.front, rest=rest, faces=g.faces)
    return meta
