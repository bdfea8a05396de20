"""Capture the cloth solver's inputs from real pipeline runs, for ``bench/cloth.py --scenes``.

Runs ``dress`` (and a resize) on a few pairs with :func:`sdk.solve.cloth.simulate` wrapped so
that every call's arguments are pickled to ``DIR/<pair>_<n>.pkl`` (garment, faces, rest, body
sequence with its character SDF, options, pieces, layers, pins, rest triangles).  The
benchmark then runs the current solver and a previous version's solver on exactly the same
inputs, so the cloth stage can be timed without the rest of the pipeline.

    PYTHONPATH=. .venv/bin/python bench/cloth_capture.py DIR [--pairs demo,shorts_gr3]
"""
from __future__ import annotations

import argparse
import pickle
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

EXT = ROOT.parent / "shared" / "data" / "external"
if not EXT.exists():
    EXT = Path("/work/shared/data/external")


def pairs():
    from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT
    g, b = EXT / "garments", EXT / "bodies"
    return {"demo": (DEMO_GARMENT, DEMO_CHARACTER),
            "shorts_gr3": (str(g / "sample_shorts.obj"), str(b / "fourier_gr3_walking.obj")),
            "shirt_gr2": (str(g / "sample_shirt_longsleeve.obj"), str(b / "fourier_gr2_arm_raised_knees_bent.obj")),
            "skirt_gr3": (str(g / "sample_skirt_pencil_slit.obj"), str(b / "fourier_gr3_walking.obj"))}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--pairs", default="demo,shorts_gr3")
    a = ap.parse_args(argv)
    out = Path(a.dir)
    out.mkdir(parents=True, exist_ok=True)
    import sdk.solve.cloth as cloth
    from sdk.pipeline import DressOptions, dress, resize

    real = cloth.simulate
    state = {"name": None}

    def capture(*args, **kw):
        kw.pop("progress", None)
        path = out / f"{state['name']}.pkl"
        with open(path, "wb") as f:
            pickle.dump((args, kw), f)
        print("captured", path, flush=True)
        return real(*args, **kw)

    cloth.simulate = capture
    import sdk.stages as stages
    if hasattr(stages, "simulate"):          # imported by name into the stages module
        stages.simulate = capture
    table = pairs()
    for name in a.pairs.split(","):
        g, c = table[name]
        with tempfile.TemporaryDirectory() as cache:
            state["name"] = name
            res = dress(g, c, DressOptions(cache_dir=cache, quiet=True))
            state["name"] = f"{name}_resize"
            resize(res, 1.05)


if __name__ == "__main__":
    main()
