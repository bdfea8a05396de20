"""End-to-end benchmark: per-stage and total times, cold and warm, resize, peak memory.

Cold = empty stage cache; warm = the same pair again (every stage cached); resize = a new size on
the warm cache (only the cloth stage runs). Baseline in the same run: the "nearest-point"
pipeline (both correspondence networks replaced by nearest-point projection onto the proxy),
reported with its interpenetration ratio so accuracy and time read as ratios.

    OMP_NUM_THREADS=2 PYTHONPATH=. .venv/bin/python bench/e2e.py [--garment G --character C]
Writes bench/results/e2e.json.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT  # noqa: E402
from sdk.errors import LuivitonError  # noqa: E402
from sdk.pipeline import DressOptions, dress, resize  # noqa: E402


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garment", default=DEMO_GARMENT)
    ap.add_argument("--character", default=DEMO_CHARACTER)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "e2e.json"))
    a = ap.parse_args(argv)
    rows = {}
    with tempfile.TemporaryDirectory() as cache:
        opts = DressOptions(cache_dir=cache, quiet=True)
        t = time.perf_counter()
        cold = dress(a.garment, a.character, opts)
        rows["cold"] = dict(total_s=time.perf_counter() - t, stages=cold.log.timings_s, cache=cold.log.cache,
                            metrics=cold.metrics, fallbacks=cold.log.fallbacks)
        t = time.perf_counter()
        warm = dress(a.garment, a.character, opts)
        rows["warm"] = dict(total_s=time.perf_counter() - t, stages=warm.log.timings_s, cache=warm.log.cache)
        t = time.perf_counter()
        rs = resize(warm, 1.05)
        rows["resize_1.05"] = dict(total_s=time.perf_counter() - t, stages=rs.log.timings_s, cache=rs.log.cache,
                                   metrics=rs.metrics)
    # baseline: nearest-point correspondences for both sides, same registration and solver
    with tempfile.TemporaryDirectory() as cache:
        t = time.perf_counter()
        try:
            base = dress(a.garment, a.character, DressOptions(cache_dir=cache, quiet=True, correspondence="nearest"))
            rows["baseline_nearest_point"] = dict(total_s=time.perf_counter() - t, stages=base.log.timings_s,
                                                  metrics=base.metrics)
        except LuivitonError as e:  # the baseline may not even produce a result
            rows["baseline_nearest_point"] = dict(total_s=time.perf_counter() - t, stages={},
                                                  error=f"{type(e).__name__}: {e}")
    info = dict(garment=os.path.relpath(a.garment, ROOT), character=os.path.relpath(a.character, ROOT),
                garment_vertices=int(sum(len(x.vertices) for x in cold.garments)),
                character_vertices=int(len(cold.character.vertices)), peak_memory_mb=peak_mb(),
                goals=dict(cold_s=60, resize_s=5))
    print(f"garment {info['garment']} ({info['garment_vertices']} v) on {info['character']} "
          f"({info['character_vertices']} v); peak memory {info['peak_memory_mb']:.0f} MB")
    stage_names = ["garment_corr", "garment_fit", "body_corr", "character_fit", "cloth"]
    print(f"{'run':24s}" + "".join(f"{s:>14s}" for s in stage_names) + f"{'total s':>10s}{'interpen.':>11s}")
    for k, r in rows.items():
        ip = r.get("metrics", {}).get("interpenetration_ratio")
        if "error" in r:
            continue
        print(f"{k:24s}" + "".join(f"{r['stages'].get(s, float('nan')):14.2f}" for s in stage_names)
              + f"{r['total_s']:10.2f}" + (f"{ip:11.4f}" if ip is not None else f"{'':11s}"))
    for k, r in rows.items():
        if "error" in r:
            print(f"{k}: failed ({r['error'][:120]})")
    print(f"resize / cold time ratio: {rows['resize_1.05']['total_s'] / rows['cold']['total_s']:.3f}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(dict(info=info, runs=rows), f, indent=1, default=float)
    return rows


if __name__ == "__main__":
    main()
