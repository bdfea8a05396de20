"""Run the cloth solver on one captured scene (see bench/cloth_capture.py) and save the result.

Imports ``sdk`` from whatever tree ``PYTHONPATH`` names, so ``bench/cloth.py`` can run a
previous version of the solver on exactly the same inputs as the current one, in the same run.
Uses only ``simulate`` (present in every version).

    PYTHONPATH=<tree> python bench/cloth_scene_run.py SCENE.pkl OUT.npz ['{"option": value}']
"""
from __future__ import annotations

import dataclasses
import json
import pickle
import sys
import time

import numpy as np


def main(argv):
    scene, out = argv[0], argv[1]
    over = json.loads(argv[2]) if len(argv) > 2 else {}
    with open(scene, "rb") as f:
        args, kw = pickle.load(f)
    args = list(args)
    from sdk.solve.cloth import ClothOptions, simulate
    opts = args[4] if len(args) > 4 else ClothOptions()
    known = {f.name for f in dataclasses.fields(ClothOptions)}
    args[4] = dataclasses.replace(opts, **{k: v for k, v in over.items() if k in known})
    t = time.process_time()
    w = time.perf_counter()
    r = simulate(*args, **kw)
    cpu, wall = time.process_time() - t, time.perf_counter() - w
    np.savez(out, vertices=r.vertices, cpu_s=cpu, wall_s=wall,
             substeps=r.stats["substeps"], penetrations=r.stats["penetrations"],
             timings=json.dumps(r.timings), projections_per_s=r.info.get("projections_per_s", 0.0))


if __name__ == "__main__":
    main(sys.argv[1:])
