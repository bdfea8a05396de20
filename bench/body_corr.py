"""Benchmark: body->proxy correspondence (sdk.correspond.body_to_proxy) on held-out bodies.

Held-out set: bodies from seeds never used for training (3_000_000 + i), every style family
(the held-out `robot_prim` included) x every pose family, facing +z within +-30 degrees (as
characters are delivered). Ground truth per vertex: the proxy canonical point it was built
from. Reported (heights normalised to 1):
  * MEE (mean Euclidean error of the matched canonical proxy point) and MGE (mean geodesic
    error on the proxy, on a 300-vertex sample per body) before the noise filter (all
    vertices) and after it (kept vertices), and the fraction kept;
  * left/right swap rate per sided part: predicted side (sign of canonical x) != true side,
    over vertices at least 4 % of the height off the mid-plane;
  * time per character, and for a 20k-vertex character.
Baselines in the same run (what a user would try first): align bounding boxes (per-axis scale)
and take the nearest proxy point; the same followed by similarity ICP.
Robots (/work/shared/data/external/bodies, no ground truth): per-link plausibility of the
predicted parts against the *_layout.json link ranges, and a part-coloured preview PNG.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/body_corr.py [--n 56]
Writes bench/results/body_corr.json (+ body_corr_robots.png).
"""
from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from guard import write_result  # noqa: E402  (bench/guard.py)

from tools.synth import bodies as synth  # noqa: E402
from sdk.body import load_default_body  # noqa: E402
from sdk.correspond.body_to_proxy import (LR_PAIRS, BodyCorrModel, BodyCorrOptions,  # noqa: E402
                                          body_to_proxy)
from sdk.correspond.noise_filter import noise_filter  # noqa: E402
from sdk.geometry import SurfaceIndex  # noqa: E402
from sdk.metrics import GeodesicOracle  # noqa: E402
from sdk.render import Renderer, fit_rig  # noqa: E402

SIDE_THR = 0.04
EXTERNAL = ROOT.parent / "shared" / "data" / "external" / "bodies"
SIDED = sorted(p for pr in LR_PAIRS for p in pr)


def bbox_baseline(v, canon, index, icp_iters=0):
    """Nearest proxy point after per-axis bounding-box alignment (+ optional similarity ICP)."""
    lo, hi = v.min(0), v.max(0)
    plo, phi = canon.min(0), canon.max(0)
    x = (v - 0.5 * (lo + hi)) * ((phi - plo) / np.maximum(hi - lo, 1e-9)) + 0.5 * (plo + phi)
    for _ in range(icp_iters):
        _, q, _, _ = index.query(x, k=4)
        mx, mq = x.mean(0), q.mean(0)
        H = (x - mx).T @ (q - mq)
        U, S, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(Vt.T @ U.T))
        D = np.diag([1.0, 1.0, d])
        R = Vt.T @ D @ U.T
        s = (S * np.diag(D)).sum() / max(((x - mx) ** 2).sum(), 1e-12)
        x = s * (x - mx) @ R.T + mq
    _, q, f, b = index.query(x)
    return q


def side_stats(pred, gt, gt_part, h, mask):
    """Per sided part: (n vertices, n swapped) over mask & |gt x| > SIDE_THR h."""
    sel = mask & (np.abs(gt[:, 0]) > SIDE_THR * h)
    sw = sel & (np.sign(pred[:, 0]) != np.sign(gt[:, 0]))
    return {p: (int((sel & (gt_part == p)).sum()), int((sw & (gt_part == p)).sum())) for p in SIDED}


def mge(oracle, a, b, h, rng, n=300):
    if len(a) == 0:
        return float("nan")
    idx = rng.choice(len(a), min(n, len(a)), replace=False)
    return float(oracle.between(a[idx], b[idx]).mean() / h)


# links of the Fourier robots -> plausible SMPL-24 parts (left side; right mirrored)
ROBOT_LINK_PARTS = [
    ("base_link", {0, 1, 2, 3}), ("waist", {0, 3, 6}), ("torso_link", {3, 6, 9, 12, 13, 14, 16, 17}),
    ("head", {12, 15}), ("camera_link", {12, 15}),
    ("upper_arm_pitch", {9, 13, 16}), ("upper_arm_roll", {13, 16}), ("upper_arm_yaw", {16, 18}),
    ("lower_arm", {18, 20}), ("hand", {20, 22}),
    ("thigh_pitch", {0, 1}), ("thigh_roll", {0, 1}), ("thigh_yaw", {1}), ("shank", {4}),
    ("foot", {7, 10}),
]
_MIRROR = np.arange(24)
for _l, _r in LR_PAIRS:
    _MIRROR[_l], _MIRROR[_r] = _r, _l


def robot_report(res, layout):
    rows = []
    for p in layout["parts"]:
        name = p["link"]
        exp = next((s for k, s in ROBOT_LINK_PARTS if k in name), None)
        if exp is None:
            continue
        side = 1 if name.startswith("left_") else -1 if name.startswith("right_") else 0
        if side < 0:
            exp = {int(_MIRROR[e]) for e in exp}
        sl = slice(p["vertex_start"], p["vertex_end"])
        pp = res.part[sl]
        ok = np.isin(pp, list(exp)).mean()
        side_ok = float((np.sign(res.canonical[sl, 0]) == side).mean()) if side else float("nan")
        rows.append({"link": name, "n": int(len(pp)), "majority_part": synth.JOINTS[int(np.bincount(pp).argmax())],
                     "part_plausible": float(ok), "side_correct": side_ok,
                     "kept": float(res.valid[sl].mean())})
    n = np.array([r["n"] for r in rows])
    summ = {"part_plausible": float(np.average([r["part_plausible"] for r in rows], weights=n)),
            "side_correct": float(np.nanmean([r["side_correct"] for r in rows if r["side_correct"] == r["side_correct"]]))}
    return rows, summ


def part_preview(renderer, v, f, part, size=320):
    # left parts warm, right parts cool, central parts grey/yellow: swaps are easy to spot
    pal = np.zeros((24, 3))
    central = {0: (0.55, 0.55, 0.55), 3: (0.7, 0.7, 0.65), 6: (0.8, 0.8, 0.7), 9: (0.9, 0.9, 0.75),
               12: (0.95, 0.85, 0.4), 15: (1.0, 0.95, 0.55)}
    for p, c in central.items():
        pal[p] = c
    warm = np.linspace([1.0, 0.15, 0.1], [0.95, 0.75, 0.2], 9)
    cool = np.linspace([0.1, 0.25, 1.0], [0.2, 0.85, 0.75], 9)
    for k, (l, r) in enumerate(LR_PAIRS):
        pal[l], pal[r] = warm[k], cool[k]
    fp = part[f[:, 0]]
    meshes = [(v, f[fp == p], pal[p]) for p in range(24) if (fp == p).any()]
    cams = fit_rig(v, 4, (10.0,), margin=1.02)
    img = renderer.render_shaded(meshes, cams, size)
    return np.concatenate(list(img), axis=1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=56)
    ap.add_argument("--model", default=None)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "body_corr.json"))
    ap.add_argument("--no-robots", action="store_true")
    a = ap.parse_args(argv)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    body = load_default_body()
    h = body.height
    canon = np.asarray(body.canonical, np.float64)
    index = SurfaceIndex.build(canon, body.faces)
    oracle = GeodesicOracle(canon, body.faces)
    model = BodyCorrModel(a.model)
    renderer = Renderer()
    opts = BodyCorrOptions(model_path=a.model)
    rng = np.random.default_rng(0)
    per_body = []
    agg = {k: {p: [0, 0] for p in SIDED} for k in ("before", "after", "after_rel", "bbox", "icp")}
    for i in range(a.n):
        fam = synth.FAMILIES[i % len(synth.FAMILIES)]
        pf = synth.POSE_FAMILIES[i % len(synth.POSE_FAMILIES)]
        sb = synth.make_body(body, 3_000_000 + i, fam, pf, yaw_deg=30.0)
        _, gt, _, _ = index.query(sb.canonical)
        t = time.perf_counter()
        res = body_to_proxy(sb.vertices, sb.faces, body, opts, model=model, renderer=renderer)
        dt = time.perf_counter() - t
        # the scale-free filter variant (not the paper's) on the same matches, for comparison
        t = time.perf_counter()
        rel = noise_filter(sb.vertices, sb.faces, res.canonical, valid=res.seen, relative=True).valid
        dt_rel = time.perf_counter() - t
        e = np.linalg.norm(res.canonical - gt, axis=1) / h
        q_bb = bbox_baseline(sb.vertices, canon, index)
        q_icp = bbox_baseline(sb.vertices, canon, index, icp_iters=15)
        allm = np.ones(len(e), bool)
        rec = {"i": i, "family": fam, "pose": pf, "V": int(len(sb.vertices)), "seconds": dt,
               "timings": res.timings, "seen": float(res.seen.mean()), "kept": float(res.valid.mean()),
               "mee_before": float(e.mean()), "mee_after": float(e[res.valid].mean()) if res.valid.any() else float("nan"),
               "mee_after_rel": float(e[rel].mean()) if rel.any() else float("nan"), "kept_rel": float(rel.mean()),
               "filter_rel_seconds": dt_rel,
               "mge_before": mge(oracle, res.canonical, gt, h, rng),
               "mge_after": mge(oracle, res.canonical[res.valid], gt[res.valid], h, rng),
               "mge_after_rel": mge(oracle, res.canonical[rel], gt[rel], h, rng),
               "mee_bbox": float((np.linalg.norm(q_bb - gt, axis=1) / h).mean()),
               "mee_icp": float((np.linalg.norm(q_icp - gt, axis=1) / h).mean()),
               "mge_bbox": mge(oracle, q_bb, gt, h, rng), "mge_icp": mge(oracle, q_icp, gt, h, rng)}
        for k, pred, m in (("before", res.canonical, allm), ("after", res.canonical, res.valid),
                           ("after_rel", res.canonical, rel), ("bbox", q_bb, allm), ("icp", q_icp, allm)):
            st = side_stats(pred, gt, sb.part, h, m)
            n_, s_ = sum(x[0] for x in st.values()), sum(x[1] for x in st.values())
            rec[f"swap_{k}"] = s_ / max(n_, 1)
            for p, (nn, ss) in st.items():
                agg[k][p][0] += nn
                agg[k][p][1] += ss
        per_body.append(rec)
        print(f"{i:3d} {fam:12s} {pf:7s} V={rec['V']:6d} {dt:5.2f}s  MEE {rec['mee_before']:.3f} -> "
              f"{rec['mee_after']:.3f} (kept {rec['kept']:.2f}) / rel {rec['mee_after_rel']:.3f} (kept "
              f"{rec['kept_rel']:.2f})  swap {rec['swap_before']:.3f} -> {rec['swap_after']:.3f} / "
              f"{rec['swap_after_rel']:.3f} | bbox {rec['mee_bbox']:.3f} icp {rec['mee_icp']:.3f}", flush=True)

    def mean(key, rows):
        return float(np.nanmean([r[key] for r in rows]))
    keys = ["mee_before", "mee_after", "mge_before", "mge_after", "kept", "swap_before", "swap_after",
            "mee_after_rel", "mge_after_rel", "kept_rel", "swap_after_rel",
            "mee_bbox", "mee_icp", "mge_bbox", "mge_icp", "swap_bbox", "swap_icp", "seconds"]
    summary = {"all": {k: mean(k, per_body) for k in keys}}
    for fam in synth.FAMILIES:
        rows = [r for r in per_body if r["family"] == fam]
        summary[fam] = {k: mean(k, rows) for k in keys}
    train_rows = [r for r in per_body if r["family"] not in synth.HELD_OUT_FAMILIES]
    summary["train_families"] = {k: mean(k, train_rows) for k in keys}
    held = [r for r in per_body if r["family"] in synth.HELD_OUT_FAMILIES]
    summary["held_out_families"] = {k: mean(k, held) for k in keys}
    per_part = {k: {synth.JOINTS[p]: (v[1] / v[0] if v[0] else None) for p, v in d.items()} for k, d in agg.items()}
    pooled = {k: sum(v[1] for v in d.values()) / max(sum(v[0] for v in d.values()), 1) for k, d in agg.items()}

    # 20k-vertex timing: the proxy subdivided, then clustered back to ~20k vertices
    import trimesh
    sb = synth.make_body(body, 3_999_999, "plain", "walk", yaw_deg=30.0)
    m = trimesh.Trimesh(sb.vertices, sb.faces, process=False).subdivide()
    rm = synth.RigMesh(m.vertices, m.faces, np.zeros((len(m.vertices), 24)), np.zeros((24, 3)),
                       m.vertices, np.zeros(len(m.vertices), np.uint8))
    cell = 0.006
    rm2 = synth.vertex_cluster(rm, cell)
    t20 = []
    for _ in range(3):
        t = time.perf_counter()
        r20 = body_to_proxy(rm2.vertices, rm2.faces, body, opts, model=model, renderer=renderer)
        t20.append(time.perf_counter() - t)
    timing20k = {"V": int(len(rm2.vertices)), "median_s": float(np.median(t20)), "runs_s": t20,
                 "stages_last_run": r20.timings}

    robots = {}
    if not a.no_robots and EXTERNAL.exists():
        from PIL import Image

        from sdk.io import load_mesh
        imgs = []
        for name in ("fourier_gr2_arm_raised_knees_bent", "fourier_gr3_walking"):
            mesh = load_mesh(str(EXTERNAL / f"{name}.obj"))
            layout = json.loads((EXTERNAL / f"{name}_layout.json").read_text())
            t = time.perf_counter()
            res = body_to_proxy(mesh.vertices, mesh.faces, body, opts, model=model, renderer=renderer)
            dt = time.perf_counter() - t
            rows, summ = robot_report(res, layout)
            robots[name] = {"V": int(len(mesh.vertices)), "seconds": dt, "kept": float(res.valid.mean()),
                            "seen": float(res.seen.mean()), "summary": summ, "links": rows}
            imgs.append(part_preview(renderer, mesh.vertices, np.asarray(mesh.faces), res.part))
        Image.fromarray(np.concatenate(imgs, 0)).save(Path(a.out).with_name("body_corr_robots.png"))

    print()
    print(f"held-out bodies: {a.n}; model {model.path} ({model.hash}); views {per_body[0]['timings']}")
    print("after = the paper's filter; rel = its scale-free variant (noise_filter(relative=True))")
    hdr = f"{'subset':18s} {'MEE bef':>7s} {'aft':>6s} {'rel':>6s} {'kept':>5s} {'krel':>5s} {'MGE bef':>7s} " \
          f"{'aft':>6s} {'rel':>6s} {'swap bef':>8s} {'aft':>6s} {'rel':>6s} | {'bbox MEE':>8s} {'ICP MEE':>7s} " \
          f"{'bbox MGE':>8s} {'ICP MGE':>7s} {'bbox swp':>8s} {'ICP swp':>7s} {'s/char':>6s}"
    print(hdr)
    for k, s in summary.items():
        print(f"{k:18s} {s['mee_before']:7.4f} {s['mee_after']:6.4f} {s['mee_after_rel']:6.4f} {s['kept']:5.2f} "
              f"{s['kept_rel']:5.2f} {s['mge_before']:7.4f} {s['mge_after']:6.4f} {s['mge_after_rel']:6.4f} "
              f"{s['swap_before']:8.4f} {s['swap_after']:6.4f} {s['swap_after_rel']:6.4f} | {s['mee_bbox']:8.4f} "
              f"{s['mee_icp']:7.4f} {s['mge_bbox']:8.4f} {s['mge_icp']:7.4f} {s['swap_bbox']:8.4f} "
              f"{s['swap_icp']:7.4f} {s['seconds']:6.2f}")
    print("pooled swap rate (vertices):", {k: round(v, 4) for k, v in pooled.items()})
    for k in ("before", "after", "after_rel"):
        print(f"swap rate per part ({k}):", {p: (round(v, 3) if v is not None else None)
                                              for p, v in per_part[k].items()})
    print(f"20k-vertex character: V={timing20k['V']} median {timing20k['median_s']:.2f} s  {timing20k['stages_last_run']}")
    for name, r in robots.items():
        print(f"robot {name}: V={r['V']} {r['seconds']:.2f}s kept {r['kept']:.2f} part plausible "
              f"{r['summary']['part_plausible']:.3f} side correct {r['summary']['side_correct']:.3f}")
    out = {"n_bodies": a.n, "model": str(model.path), "model_hash": model.hash, "options": opts.__dict__,
           "machine": {"platform": platform.platform(), "python": platform.python_version()},
           "goals": {"mee_after": 0.05, "swap": 0.02, "seconds_20k": 8.0},
           "summary": summary, "swap_pooled": pooled, "swap_per_part": per_part, "timing_20k": timing20k,
           "robots": robots, "per_body": per_body}
    write_result(a.out, out, "body_corr")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
