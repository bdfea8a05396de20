"""Small batch-job fixtures: two garments and two characters made from the bundled demo assets."""
import json
import os

import numpy as np

from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT
from sdk.io import load_mesh, save_mesh

# a draft-quality drape: enough to exercise every stage in seconds
FAST_OPTIONS = {"quality": "draft", "frames": 4, "static_frames": 2, "character_frames": 2,
                "correspondence": "nearest"}


def scaled_copy(src: str, dst: str, factor: float, what: str) -> str:
    """``src`` scaled by ``factor`` about its centroid, written to ``dst`` (its own stage keys)."""
    m = load_mesh(src, what=what)
    c = m.vertices.mean(0)
    return save_mesh(m, dst, vertices=c + factor * (m.vertices - c))


def make_assets(folder: str) -> dict:
    """tee (demo), tee_big (4 % larger); hero (demo, skinned GLB), slim (96 %, unskinned OBJ)."""
    os.makedirs(folder, exist_ok=True)
    return {"garments": [DEMO_GARMENT, scaled_copy(DEMO_GARMENT, os.path.join(folder, "tee_big.obj"), 1.04, "garment")],
            "characters": [DEMO_CHARACTER, scaled_copy(DEMO_CHARACTER, os.path.join(folder, "slim.obj"), 0.96,
                                                       "character")]}


def write_job(path: str, garments: list, characters: list, output_dir: str, cache_dir: str,
              options: dict | None = None) -> str:
    job = {"version": 1, "output_dir": output_dir, "cache_dir": cache_dir,
           "characters": [{"path": c, "name": n} for c, n in zip(characters, ("hero", "slim", "c3", "c4"))],
           "outfits": [{"name": os.path.splitext(os.path.basename(g))[0], "garments": [{"path": g}]} for g in garments],
           "options": dict(FAST_OPTIONS, **(options or {}))}
    with open(path, "w", encoding="utf-8") as f:
        json.dump(job, f, indent=1)
    return path


def obj_vertices(path: str) -> np.ndarray:
    return load_mesh(path).vertices
