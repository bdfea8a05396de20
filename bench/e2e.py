"""End-to-end benchmark: per-stage and total times, cold and warm, resize, peak memory.

Cold = empty stage cache; warm = the same pair again (every stage cached); resize = a new size on
the warm cache (only the cloth stage runs). Baseline in the same run: the "nearest-point"
pipeline (both correspondence networks replaced by nearest-point projection onto the proxy),
reported with its interpenetration ratio so accuracy and time read as ratios.

Pairs: the bundled demo (6k-vertex t-shirt, 13k-vertex stylised character) and, for the goal
sizes (10k-vertex garment, 20k-vertex character), the third-party GarmentCode shorts (9,216 v,
box mesh) on the Fourier GR3 robot (18,599 v) from shared/data/external.

    OMP_NUM_THREADS=2 PYTHONPATH=. .venv/bin/python bench/e2e.py [--garment G --character C] [--pairs demo]
        [--old-rev REV]   (the previous version's bench on the same pairs, in a subprocess, same run)
Writes bench/results/e2e.json.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
from guard import write_result  # noqa: E402  (bench/guard.py)

from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT  # noqa: E402
from sdk.errors import LuivitonError  # noqa: E402
from sdk.pipeline import DressOptions, dress, resize  # noqa: E402


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


EXT = ROOT.parent / "shared" / "data" / "external"
PAIRS = {"demo": (DEMO_GARMENT, DEMO_CHARACTER),
         "goal_size": (str(EXT / "garments" / "sample_shorts.obj"), str(EXT / "bodies" / "fourier_gr3_walking.obj"))}
STAGES = ["garment_corr", "garment_fit", "body_corr", "character_fit", "cloth", "cloth_resize"]


def run_pair(garment: str, character: str) -> tuple[dict, dict]:
    rows = {}
    with tempfile.TemporaryDirectory() as cache:
        opts = DressOptions(cache_dir=cache, quiet=True)
        t = time.perf_counter()
        cold = dress(garment, character, opts)
        rows["cold"] = dict(total_s=time.perf_counter() - t, stages=cold.log.timings_s, cache=cold.log.cache,
                            metrics=cold.metrics, fallbacks=cold.log.fallbacks)
        t = time.perf_counter()
        warm = dress(garment, character, opts)
        rows["warm"] = dict(total_s=time.perf_counter() - t, stages=warm.log.timings_s, cache=warm.log.cache)
        t = time.perf_counter()
        rs = resize(warm, 1.05)
        rows["resize_1.05"] = dict(total_s=time.perf_counter() - t, stages=rs.log.timings_s, cache=rs.log.cache,
                                   metrics=rs.metrics)
    # baseline: nearest-point correspondences for both sides, same registration and solver
    with tempfile.TemporaryDirectory() as cache:
        t = time.perf_counter()
        try:
            base = dress(garment, character, DressOptions(cache_dir=cache, quiet=True, correspondence="nearest"))
            rows["baseline_nearest_point"] = dict(total_s=time.perf_counter() - t, stages=base.log.timings_s,
                                                  metrics=base.metrics)
        except LuivitonError as e:  # the baseline may not even produce a result
            rows["baseline_nearest_point"] = dict(total_s=time.perf_counter() - t, stages={},
                                                  error=f"{type(e).__name__}: {e}")
    info = dict(garment=os.path.relpath(garment, ROOT), character=os.path.relpath(character, ROOT),
                garment_vertices=int(sum(len(x.vertices) for x in cold.garments)),
                character_vertices=int(len(cold.character.vertices)),
                peak_memory_mb_so_far=peak_mb(), goals=dict(cold_s=60, resize_s=5))
    return info, rows


def print_pair(name: str, info: dict, rows: dict) -> None:
    print(f"\n[{name}] garment {info['garment']} ({info['garment_vertices']} v) on {info['character']} "
          f"({info['character_vertices']} v); peak memory so far {info['peak_memory_mb_so_far']:.0f} MB")
    print(f"{'run':24s}" + "".join(f"{s:>14s}" for s in STAGES) + f"{'total s':>10s}{'interpen.':>11s}")
    for k, r in rows.items():
        ip = r.get("metrics", {}).get("interpenetration_ratio")
        if "error" in r:
            print(f"{k}: failed ({r['error'][:120]})")
            continue
        print(f"{k:24s}" + "".join(f"{r['stages'].get(s, float('nan')):14.2f}" for s in STAGES)
              + f"{r['total_s']:10.2f}" + (f"{ip:11.4f}" if ip is not None else f"{'':11s}"))
    print(f"resize / cold time ratio: {rows['resize_1.05']['total_s'] / rows['cold']['total_s']:.3f}")


def run_old(rev: str, garment: str, character: str) -> dict:
    """The previous version's e2e bench on one pair, in a subprocess importing its own sdk."""
    from oldtree import old_tree

    tree = old_tree(rev)
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "e2e.json")
        subprocess.run([sys.executable, str(tree / "bench" / "e2e.py"), "--garment", garment, "--character", character,
                        "--out", out], check=True, env=dict(os.environ, PYTHONPATH=str(tree)), cwd=tmp)
        with open(out) as f:
            return json.load(f)["custom"]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garment", help="one pair instead of the default two")
    ap.add_argument("--character")
    ap.add_argument("--pairs", default=",".join(PAIRS), help="subset of the default pairs")
    ap.add_argument("--old-rev", help="also run this commit's e2e bench on every pair (previous version, same run)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "e2e.json"))
    a = ap.parse_args(argv)
    pairs = ({"custom": (a.garment, a.character)} if a.garment and a.character
             else {k: PAIRS[k] for k in a.pairs.split(",")})
    out = {}
    for name, (g, c) in pairs.items():
        if a.old_rev:
            prev = run_old(a.old_rev, g, c)
            print_pair(f"{name}, previous version {a.old_rev}", prev["info"], prev["runs"])
        info, rows = run_pair(g, c)
        print_pair(name, info, rows)
        out[name] = dict(info=info, runs=rows)
        if a.old_rev:
            out[name]["previous"] = dict(rev=a.old_rev, **prev)
            ratio = {k: prev["runs"][k]["stages"][st] / max(rows[k]["stages"][st], 1e-9)
                     for k, st in (("cold", "cloth"), ("resize_1.05", "cloth_resize"))}
            out[name]["cloth_stage_speedup"] = ratio
            print(f"cloth stage previous/new: cold {ratio['cold']:.2f}x, resize {ratio['resize_1.05']:.2f}x")
    write_result(a.out, out, "e2e")
    return out


if __name__ == "__main__":
    main()
