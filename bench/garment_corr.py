"""Garment -> proxy correspondence benchmark: accuracy per category, speed, facing detection,
plausibility on the GarmentCode samples.

    PYTHONPATH=. .venv/bin/python bench/garment_corr.py [--data data_gen/garments/val] [--per-category 15]

Accuracy on the held-out synthetic set (other seeds than training; categories in
HELD_OUT_CATEGORIES never trained on): MEE = mean Euclidean distance between the predicted and
the true proxy surface point in the canonical proxy, MGE = mean geodesic distance on the
canonical proxy (on 256 random vertices per garment; MEE uses all), both divided by the proxy
height.  Baseline in the same run: the garment as
generated (in the body frame, pelvis at the origin), centred on the proxy's vertical axis, each
vertex projected to its nearest point on the rest proxy.
Speed: garment_to_proxy end to end (operators + two network runs for facing + projection) on
a ~10k-vertex garment, no operator cache.
Facing: every --facing-per-category garment is also fed turned by 180 degrees about y.
GarmentCode samples (third-party, never trained on): predicted parts per panel.
Writes bench/results/garment_corr.json.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from sdk.body import load_default_body  # noqa: E402
from sdk.correspond.garment_to_proxy import GarmentCorrOptions, garment_to_proxy, load_model  # noqa: E402
from sdk.geometry import SurfaceIndex  # noqa: E402
from sdk.metrics import GeodesicOracle  # noqa: E402

from guard import require, write_result  # noqa: E402

HELD_OUT = ("tank", "skirt_flared")  # = tools.synth.garments.HELD_OUT_CATEGORIES
ARM_PARTS = set(range(16, 24))
LEFT_PARTS = {1, 4, 7, 10, 13, 16, 18, 20, 22}
RIGHT_PARTS = {2, 5, 8, 11, 14, 17, 19, 21, 23}
LEG_PARTS = {1, 2, 4, 5, 7, 8, 10, 11}


def turn_180(v: np.ndarray) -> np.ndarray:
    c = 0.5 * (v.min(0) + v.max(0))
    return (v - c) * np.array([-1.0, 1.0, -1.0]) + c


def geodesics_to(oracle, b_pts, a_list):
    """Geodesic distances from each points array in a_list to b_pts (row-wise), with one
    Dijkstra pass from the nearest proxy vertices of b_pts (shared by all a's)."""
    from scipy.sparse.csgraph import dijkstra

    _, ib = oracle._tree.query(b_pts)
    src, inv = np.unique(ib, return_inverse=True)
    D = dijkstra(oracle.graph, directed=False, indices=src)
    out = []
    for a in a_list:
        _, ia = oracle._tree.query(a)
        d = D[inv, ia]
        out.append(np.maximum(d, np.linalg.norm(a - b_pts, axis=1)))
    return out


def eval_shard(path, body, oracle, index, opt, n_geo=256):
    d = np.load(path)
    meta = json.loads(str(d["meta"]))
    V, F = d["vertices"].astype(np.float64), d["faces"].astype(np.int64)
    gt = d["canonical"].astype(np.float64)
    H = body.height
    t0 = time.perf_counter()
    c = garment_to_proxy(V, F, body, opt)
    dt = time.perf_counter() - t0
    mee = float(np.linalg.norm(c.surface_point - gt, axis=1).mean() / H)
    mee_raw = float(np.linalg.norm(c.canonical - gt, axis=1).mean() / H)
    # baseline: nearest point of the (x/z-centred) garment on the rest proxy
    Vb = V.copy()
    cen = 0.5 * (V.min(0) + V.max(0))
    pc = body.canonical
    Vb[:, [0, 2]] += (0.5 * (pc.min(0) + pc.max(0)) - cen)[[0, 2]]
    _, bp, _, _ = index.query(Vb)
    b_mee = float(np.linalg.norm(bp - gt, axis=1).mean() / H)
    # baseline with the network's information (no body frame): bbox-centred on the proxy, then
    # translation-only ICP onto the rest proxy, then nearest point
    ip = icp_translate(V, index, pc)
    i_mee = float(np.linalg.norm(ip - gt, axis=1).mean() / H)
    # geodesic errors on a fixed random subset of vertices (Dijkstra per source is the cost)
    sub = np.random.default_rng(0).choice(len(V), size=min(n_geo, len(V)), replace=False)
    g_net, g_b, g_i = geodesics_to(oracle, gt[sub], [c.surface_point[sub], bp[sub], ip[sub]])
    mge, b_mge, i_mge = (float(x.mean() / H) for x in (g_net, g_b, g_i))
    part_acc = float((c.part_pred == d["part"]).mean())
    return dict(file=os.path.basename(path), category=meta["category"], n=int(len(V)), mee=mee,
                mee_raw=mee_raw, mge=mge, base_mee=b_mee, base_mge=b_mge, icp_mee=i_mee, icp_mge=i_mge,
                part_acc=part_acc,
                facing=c.facing, facing_scores=c.facing_scores, seconds=dt, seam_mode=meta["seam_mode"], flatten=meta["flatten"])


def icp_translate(V, index, proxy_vertices, iters: int = 30):
    """Nearest points on the proxy after aligning the garment by translation only (ICP)."""
    lo, hi = proxy_vertices.min(0), proxy_vertices.max(0)
    P = V - 0.5 * (V.min(0) + V.max(0)) + 0.5 * (lo + hi)
    for _ in range(iters):
        _, q, _, _ = index.query(P)
        step = (q - P).mean(0)
        P = P + step
        if np.linalg.norm(step) < 1e-4:
            break
    return index.query(P)[1]


def summarize(rows, keys=("mee", "mge", "base_mee", "base_mge", "icp_mee", "icp_mge", "part_acc")):
    return {k: float(np.mean([r[k] for r in rows])) for k in keys} | {"n": len(rows)}


def garmentcode(body, opt):
    import trimesh

    gdir = os.path.join(ROOT, "..", "shared", "data", "external", "garments")
    if not os.path.isdir(gdir):
        gdir = "/work/shared/data/external/garments"
    out = {}
    for p in sorted(glob.glob(os.path.join(gdir, "*.obj"))):
        name = os.path.basename(p)[:-4]
        m = trimesh.load(p, process=False, force="mesh", maintain_order=True)
        V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
        panels = [ln.strip().split(",") for ln in open(p[:-4] + "_vertex_panels.txt").read().splitlines()]
        t0 = time.perf_counter()
        c = garment_to_proxy(V, F, body, opt)
        dt = time.perf_counter() - t0
        single = np.array([len(x) == 1 for x in panels])
        names = np.array([x[0] if x else "" for x in panels])
        per = {}
        for pn in sorted(set(names[single])):
            sel = single & (names == pn)
            parts = c.part[sel]
            r = dict(n=int(sel.sum()), x_sign=float(np.sign(V[sel, 0].mean())),
                     arms=float(np.isin(parts, list(ARM_PARTS)).mean()),
                     legs=float(np.isin(parts, list(LEG_PARTS)).mean()),
                     left=float(np.isin(parts, list(LEFT_PARTS)).mean()),
                     right=float(np.isin(parts, list(RIGHT_PARTS)).mean()),
                     canon_front=float((c.surface_point[sel, 2] > 0.0).mean()),
                     top_parts=np.bincount(parts, minlength=24).argsort()[::-1][:3].tolist())
            # the expectation each panel should meet
            side = "left" if pn.endswith("_l") else "right" if pn.endswith("_r") else None
            checks = {}
            if "sleeve" in pn:
                checks["on_arms"] = r["arms"]
            if "shorts" in pn:
                checks["on_legs_or_pelvis"] = float(np.isin(parts, list(LEG_PARTS | {0, 3})).mean())
            if side:
                checks[f"on_{side}"] = r[side] / max(r["left"] + r["right"], 1e-9)
            if "front" in pn:
                checks["front_of_body"] = r["canon_front"]
            if "back" in pn:
                checks["back_of_body"] = 1.0 - r["canon_front"]
            r["checks"] = checks
            per[pn] = r
        out[name] = dict(n=int(len(V)), facing=c.facing, facing_scores=c.facing_scores, seconds=dt,
                         mean_confidence=float(c.confidence.mean()), panels=per)
    return out


def regenerate_val(data_dir: str, per_category: int) -> list:
    """The held-out validation garments, regenerated from their seeds (9_000_000 + i, categories
    in turn; tools/train_torch/make_garment_dataset.py) when a clean checkout has none: the
    same garments, hence the same numbers, as the set the README's table was measured on."""
    import subprocess

    import_path = os.path.join(ROOT, "tools", "train_torch", "make_garment_dataset.py")
    require(os.path.basename(os.path.normpath(data_dir)) == "val", "garment_corr",
            f"no validation garments (*.npz) in {data_dir}, and only a '.../val' folder can be regenerated")
    from tools.synth import garments as garment_synth

    n_val = per_category * len(garment_synth.CATEGORIES)
    print(f"garment_corr: no validation garments in {data_dir}; regenerating {n_val} from their seeds", flush=True)
    subprocess.run([sys.executable, import_path, "--out", os.path.dirname(os.path.normpath(data_dir)),
                    "--n-train", "0", "--first-train", "0", "--n-val", str(n_val)], check=True,
                   env=dict(os.environ, PYTHONPATH=ROOT))
    files = sorted(glob.glob(os.path.join(data_dir, "*.npz")))
    require(len(files) == n_val, "garment_corr", f"regeneration wrote {len(files)} of {n_val} garments to {data_dir}")
    return files


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.path.join(ROOT, "data_gen", "garments", "val"))
    ap.add_argument("--per-category", type=int, default=15)
    ap.add_argument("--facing-per-category", type=int, default=3)
    ap.add_argument("--model", default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache-dir", default=os.path.join(ROOT, "data_gen", "op_cache"),
                    help="operator cache for the accuracy runs (the speed run never uses it)")
    ap.add_argument("--out", default=os.path.join(ROOT, "bench", "results", "garment_corr.json"))
    a = ap.parse_args(argv)
    body = load_default_body()
    model = load_model(a.model, a.threads)
    opt = GarmentCorrOptions(model_path=a.model, threads=a.threads, cache_dir=a.cache_dir)
    opt_nocache = GarmentCorrOptions(model_path=a.model, threads=a.threads)
    oracle = GeodesicOracle(body.canonical, body.faces)
    index = SurfaceIndex.build(body.canonical, body.faces)
    files = sorted(glob.glob(os.path.join(a.data, "*.npz")))
    if not files:
        files = regenerate_val(a.data, a.per_category)
    by_cat: dict[str, list] = {}
    for f in files:
        cat = json.loads(str(np.load(f)["meta"]))["category"]
        by_cat.setdefault(cat, []).append(f)
    rows = []
    t_all = time.perf_counter()
    for cat in sorted(by_cat):
        for f in by_cat[cat][: a.per_category]:
            rows.append(eval_shard(f, body, oracle, index, opt))
    t_acc = time.perf_counter() - t_all

    # facing detection
    fac = []
    for cat in sorted(by_cat):
        for f in by_cat[cat][: a.facing_per_category]:
            d = np.load(f)
            c = garment_to_proxy(turn_180(d["vertices"].astype(float)), d["faces"], body, opt)
            gt = d["canonical"].astype(float)
            fac.append(dict(category=cat, detected=c.facing, facing_scores=c.facing_scores,
                            mee=float(np.linalg.norm(c.surface_point - gt, axis=1).mean() / body.height)))
    as_given_ok = float(np.mean([r["facing"] == "as_given" for r in rows])) if rows else float("nan")
    turned_ok = float(np.mean([r["detected"] == "turned_180" for r in fac])) if fac else float("nan")

    # speed at ~10k vertices: the held-out garment closest to 10k
    big = min((r for r in rows), key=lambda r: abs(r["n"] - 10000)) if rows else None
    speed = {}
    if big is not None:
        d = np.load(os.path.join(a.data, big["file"]))
        ts, tims = [], []
        for _ in range(3):
            t0 = time.perf_counter()
            c = garment_to_proxy(d["vertices"], d["faces"], body, opt_nocache)
            ts.append(time.perf_counter() - t0)
            tims.append(c.timings)
        speed = dict(n=big["n"], file=big["file"], seconds_median=float(np.median(ts)),
                     seconds_all=ts, timings_last=tims[-1], ort_threads=a.threads)

    gc = garmentcode(body, opt)

    seen = [r for r in rows if r["category"] not in HELD_OUT]
    held = [r for r in rows if r["category"] in HELD_OUT]
    res = dict(model=str(model.path), model_config=model.config, data=a.data,
               overall=summarize(rows), seen_categories=summarize(seen), held_out_categories=summarize(held),
               per_category={c: summarize([r for r in rows if r["category"] == c]) for c in sorted(by_cat)},
               facing=dict(as_given_correct=as_given_ok, turned_detected=turned_ok, n_turned=len(fac),
                           turned_rows=fac),
               speed_10k=speed, garmentcode=gc, accuracy_seconds=t_acc, rows=rows,
               goals=dict(mge=0.06, mee=0.04, seconds_10k=8.0))
    write_result(a.out, res, "garment_corr")

    print(f"model {model.path.name}: {model.config.get('trained_steps')} steps, val MEE at export "
          f"{model.config.get('val_mee', float('nan')):.4f}")
    print("baselines: 'placed' = garment in its true body frame (pelvis at origin), x/z-centred, nearest "
          "proxy point (an oracle the runtime does not have); 'icp' = bbox-centred on the proxy, "
          "translation-only ICP, nearest point (same information as the network)")
    print(f"{'category':16s} {'held':>4s} {'n':>3s} {'MEE':>7s} {'MGE':>7s} | {'placed MEE':>10s} {'MGE':>7s} | "
          f"{'icp MEE':>7s} {'MGE':>7s} | part acc")
    for c in sorted(by_cat):
        s = res["per_category"][c]
        print(f"{c:16s} {'yes' if c in HELD_OUT else '':>4s} {s['n']:3d} {s['mee']:7.4f} {s['mge']:7.4f} | "
              f"{s['base_mee']:10.4f} {s['base_mge']:7.4f} | {s['icp_mee']:7.4f} {s['icp_mge']:7.4f} | {s['part_acc']:.3f}")
    for lab, key in (("seen categories", "seen_categories"), ("held-out categories", "held_out_categories"),
                     ("overall", "overall")):
        s = res[key]
        if s["n"]:
            print(f"{lab:21s} {s['n']:3d} {s['mee']:7.4f} {s['mge']:7.4f} | {s['base_mee']:10.4f} {s['base_mge']:7.4f} | "
                  f"{s['icp_mee']:7.4f} {s['icp_mge']:7.4f} | {s['part_acc']:.3f}")
    print("goals: MGE <= 0.06, MEE <= 0.04 (overall)")
    print(f"facing: as-given kept on {as_given_ok:.1%} of {len(rows)}; turned garments detected on "
          f"{turned_ok:.1%} of {len(fac)}")
    if speed:
        print(f"time at {speed['n']} vertices (operators + 2 network runs + projection, ORT threads "
              f"{a.threads}): median {speed['seconds_median']:.2f} s  {speed['timings_last']}  (goal <= 8 s)")
    print("GarmentCode samples (never trained on):")
    for name, g in gc.items():
        checks = "; ".join(f"{pn}: " + ", ".join(f"{k} {v:.2f}" for k, v in r["checks"].items())
                           for pn, r in g["panels"].items())
        print(f"  {name} (N={g['n']}, facing {g['facing']}, {g['seconds']:.1f} s): {checks}")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
