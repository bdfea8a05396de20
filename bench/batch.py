"""Batch throughput: a 4 garments x 3 characters job, cold, on three engines in one run.

    Ray, 2 workers   (ray.init(num_cpus=2): this machine's cores)
    local sequential (the simplest alternative: one process, the graph in order)
    Ray, 1 worker    (ray.init(num_cpus=1): the Ray overhead at equal parallelism)

(in that order, each row written as soon as it is measured).

Each engine starts from an empty stage cache, so all of them compute 4 garment nodes, 3 character
nodes and 12 cloth/output pairs. Reported: wall time, pairs per minute, and the stage reuse
factor (stages a pair-by-pair run without sharing would compute / stages the graph computed).
Assets: the bundled demo t-shirt at 4 sizes (0.97, 1, 1.03, 1.06: distinct stage keys) and the
demo character at 3 (1, 0.96, 1.04); the options are draft quality with a short transition so
the bench finishes on a shared machine (--frames / --quality to change); OBJ + rigged GLB per pair,
no preview render (--preview to add it).

    PYTHONPATH=. .venv/bin/python bench/batch.py [--frames 8 --quality draft --correspondence auto]
Writes bench/results/batch.json.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from tests.batch_assets import scaled_copy  # noqa: E402

from sdk.batch import run_job  # noqa: E402
from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT  # noqa: E402

GARMENT_SIZES = (1.0, 0.97, 1.03, 1.06)
CHARACTER_SIZES = (1.0, 0.96, 1.04)


def make_job(folder: str, options: dict) -> dict:
    garments = [DEMO_GARMENT if f == 1.0 else scaled_copy(DEMO_GARMENT, f"{folder}/tee_{f}.obj", f, "garment")
                for f in GARMENT_SIZES]
    chars = [DEMO_CHARACTER if f == 1.0 else scaled_copy(DEMO_CHARACTER, f"{folder}/char_{f}.obj", f, "character")
             for f in CHARACTER_SIZES]
    return {"version": 1, "output_dir": "", "options": options,
            "characters": [{"path": c, "name": f"char{i}"} for i, c in enumerate(chars)],
            "outfits": [{"name": f"tee{i}", "garments": [{"path": g}]} for i, g in enumerate(garments)]}


def run_engine(job: dict, folder: str, name: str, engine: str, workers: int | None) -> dict:
    job = dict(job, output_dir=f"{folder}/{name}/out", cache_dir=f"{folder}/{name}/cache")
    if engine == "ray":
        from sdk.batch_ray import init_ray

        ray = init_ray(workers=workers)
    t = time.perf_counter()
    try:
        s = run_job(job, engine=engine, workers=None if engine == "ray" else workers)
    finally:
        if engine == "ray":
            ray.shutdown()
    wall = time.perf_counter() - t
    if not s["ok"] or s["counts"]["done"] != len(s["pairs"]):
        bad = [(p["name"], p.get("error"), p.get("message")) for p in s["pairs"] if p["status"] != "done"]
        raise SystemExit(f"{name}: not every pair was dressed: {bad}")
    node_s = {k: round(sum(n["seconds"] for n in s["nodes"] if n["kind"] == k), 2)
              for k in ("outfit", "character", "pair")}
    return {"engine": engine, "workers": workers, "wall_s": round(wall, 2),
            "pairs_per_minute": round(60 * len(s["pairs"]) / wall, 3), "pairs": len(s["pairs"]),
            "stage_runs": s["stage_runs"], "stage_runs_pair_by_pair": s["stage_runs_pair_by_pair"],
            "reuse_factor": s["reuse_factor"], "node_seconds": node_s,
            "metrics_interpenetration": sorted(round(p["metrics"]["interpenetration_ratio"], 5) for p in s["pairs"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--static-frames", type=int, default=4)
    ap.add_argument("--quality", default="draft")
    ap.add_argument("--correspondence", default="nearest")
    ap.add_argument("--preview", action=argparse.BooleanOptionalAction, default=False,
                    help="render each pair's preview (off: the bench times dressing, not rendering)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "batch.json"))
    a = ap.parse_args()
    options = {"quality": a.quality, "frames": a.frames, "static_frames": a.static_frames,
               "character_frames": min(4, a.frames + a.static_frames), "correspondence": a.correspondence,
               "formats": ["obj", "glb"], "preview": a.preview}
    rows = {}
    with tempfile.TemporaryDirectory() as folder:
        job = make_job(folder, options)
        for name, engine, workers in ENGINES:
            rows[name] = run_engine(job, folder, name, engine, workers)
            rows[name]["load_avg_1min_after"] = round(os.getloadavg()[0], 2)
            print(f"{name:<18s} {rows[name]['wall_s']:8.1f} s  {rows[name]['pairs_per_minute']:6.2f} pairs/min  "
                  f"reuse x{rows[name]['reuse_factor']}", flush=True)
            write(a.out, options, rows)   # after every engine: a long run keeps what it measured
    print(f"{'engine':<18s} {'wall s':>8s} {'pairs/min':>10s} {'x local':>8s} {'reuse':>6s}")
    for k, r in rows.items():
        print(f"{k:<18s} {r['wall_s']:8.1f} {r['pairs_per_minute']:10.2f} "
              f"{r.get('speedup_vs_local_sequential', float('nan')):8.2f} {r['reuse_factor']:6.2f}")
    print(f"wrote {a.out}")


# the fastest first: on a busy machine the run may be cut short and keeps the rows it finished
ENGINES = (("ray_2_workers", "ray", 2), ("local_sequential", "local", 1), ("ray_1_worker", "ray", 1))


def write(path: str, options: dict, rows: dict) -> None:
    base = rows.get("local_sequential", {}).get("pairs_per_minute")
    for r in rows.values():
        if base:
            r["speedup_vs_local_sequential"] = round(r["pairs_per_minute"] / base, 3)
    out = {"info": {"job": "4 garments x 3 characters, cold cache per engine", "options": options,
                    "cpu_count": os.cpu_count(), "engines_measured": list(rows),
                    "note": "one run, engines one after another on a machine shared with other work: "
                            "compare the rows with each other, not with other runs"},
           "runs": rows}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
