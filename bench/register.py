"""Benchmark of the registration on held-out synthetic cases with known parameters.

Inside-garment fit (synthetic garments: part of a posed, shaped proxy offset outward by a smooth
1-2.5 cm ease, open at the cuts), per correspondence source:
  * no-penetration rate: share of garments where no covered proxy vertex is outside the garment
    (sdk.solve.register.proxy_outside_garment);
  * interpenetration ratio: share of garment vertices inside the fitted proxy (sdk.metrics);
  * time per fit.
Character fit (posed, shaped, per-axis scaled proxies, plain or stylised: big head, short legs,
long arms; 1 mm vertex noise, 2 % of faces dropped):
  * Chamfer distance (mean squared, both ways, vertices / character height) between the fitted
    proxy+D and the character; time per fit.
Correspondence sources: ground truth; "network_predicted" (the shipped garment_corr.onnx /
body_corr.onnx through sdk.stages, exactly as the pipeline calls them, renders and noise filter
included; their time is added to the fit's); "corrupted" (simulated prediction errors: left/right
swaps, random outliers, jitter); corrupted + the paper's noise filter
(sdk.correspond.noise_filter, characters only); the nearest-point baseline of
sdk.correspond.baseline (garments).
Baselines in the same run: the initial alignment alone (robust similarity + per-part Procrustes,
no optimisation), and for corrupted character correspondences the fit without the robust kernel.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/register.py [--quick]
Writes bench/results/register.json.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from guard import write_result  # noqa: E402  (bench/guard.py)

import sdk.body as sb  # noqa: E402
from sdk.metrics import chamfer_distance, interpenetration_ratio  # noqa: E402
from sdk.solve.register import (CharacterFitOptions, GarmentFitOptions,  # noqa: E402
                                fit_inside_garment, fit_to_character, proxy_outside_garment)
from sdk.solve.register.fit import _orient_normals, initial_alignment  # noqa: E402
from sdk.solve.register.geom import boundary_vertices  # noqa: E402
from sdk.solve.register.limits import joint_limits  # noqa: E402
from tools.synth.cases import (corrupt_correspondences, make_character,  # noqa: E402
                               make_garment)
from sdk.solve.register.terms import bary_matrix  # noqa: E402


def garment_outside(body, verts, g, face_id, bary):
    """Outside count of a proxy (verts) w.r.t. garment g, with the fit's coverage rule (from the
    correspondences used) — the same test the fit reports."""
    from scipy.spatial import cKDTree
    S = bary_matrix(body.faces, face_id, bary, body.V)
    dcov, _ = cKDTree(S @ body.canonical).query(body.canonical)
    covered = np.where(dcov <= GarmentFitOptions.cover_radius)[0]
    outward, _ = _orient_normals(g.vertices, g.faces, S @ verts)
    bnd = boundary_vertices(g.faces, len(g.vertices))
    sd, valid, _ = proxy_outside_garment(verts, body.faces, covered, g.vertices, g.faces, outward,
                                         boundary_tree=cKDTree(g.vertices[bnd]))
    return int(np.sum(valid & (sd > 0)))


def init_only(body, S, targets, w, with_scale):
    """The alignment a user gets without optimisation: similarity + per-part Procrustes
    (the character fit's own starting point)."""
    lo, hi = joint_limits(body.joint_names)
    p = initial_alignment(body, S, targets, w, lo, hi, with_scale=with_scale)
    return body.forward(p["pose"], None, p["transl"], None, p["scale"] if with_scale else None).vertices


def summarise(rows, keys):
    out = {}
    for k in keys:
        vals = np.array([r[k] for r in rows], dtype=np.float64)
        out[k] = dict(mean=float(vals.mean()), median=float(np.median(vals)), max=float(vals.max()))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer cases (smoke run)")
    args = ap.parse_args()
    body = sb.load_default_body()
    t_all = time.time()
    results = dict(machine=dict(python=platform.python_version(), numpy=np.__version__,
                                cpu_count=os.cpu_count(),
                                threads=os.environ.get("OPENBLAS_NUM_THREADS")))

    # ---- inside-garment fits --------------------------------------------------------------
    kinds = ["shirt", "longsleeve", "shorts", "trousers", "dress"]
    seeds = [101] if args.quick else [101, 102]
    gcases = [(k, s) for s in seeds for k in kinds]
    from sdk.correspond.baseline import garment_nearest_proxy
    from sdk.stages import body_correspondence, garment_correspondence
    grows = {"ground_truth": [], "network_predicted": [], "corrupted_simulated": [], "nearest_point_baseline": [],
             "init_only_gt_baseline": []}
    gt_ref = []
    for kind, seed in gcases:
        g = make_garment(body, seed, kind)
        gt_verts = body.forward(g.params["pose"], g.params["betas"], g.params["transl"]).vertices
        gt_ref.append(garment_outside(body, gt_verts, g, g.face_id, g.bary))
        cf, cb, _ = corrupt_correspondences(body, g.face_id, g.bary, seed=seed, swap_frac=0.03,
                                            outlier_frac=0.02, jitter=0.2)
        nf, nb = garment_nearest_proxy(g.vertices, body)
        t = time.perf_counter()
        net = garment_correspondence(g.vertices, g.faces, body)
        t_net = time.perf_counter() - t
        assert net.method == "network", net.method
        for src, (fid, bary, conf) in (("ground_truth", (g.face_id, g.bary, None)),
                                       ("network_predicted", (net.face_id, net.bary, net.confidence)),
                                       ("corrupted_simulated", (cf, cb, None)),
                                       ("nearest_point_baseline", (nf, nb, None))):
            t = time.perf_counter()
            fit = fit_inside_garment(body, g.vertices, g.faces, fid, bary, conf)
            dt = time.perf_counter() - t + (t_net if src == "network_predicted" else 0.0)
            v = fit.vertices(body)
            grows[src].append(dict(case=f"{kind}/{seed}", seconds=dt,
                                   proxy_outside=int(fit.stats["proxy_outside"]),
                                   no_penetration=float(fit.stats["proxy_outside"] == 0),
                                   interpenetration=interpenetration_ratio(g.vertices, v, body.faces),
                                   stop=fit.stop_reason, evals=fit.stats["n_evals"]))
            print(f"garment {kind:10s} {seed} {src:24s} outside {fit.stats['proxy_outside']:4d} "
                  f"interpen {grows[src][-1]['interpenetration']*100:6.2f}%  {dt:5.1f}s  "
                  f"{fit.stop_reason}", flush=True)
        S = bary_matrix(body.faces, g.face_id, g.bary, body.V)
        v0 = init_only(body, S, g.vertices, np.ones(len(g.vertices)), with_scale=False)
        out0 = garment_outside(body, v0, g, g.face_id, g.bary)
        grows["init_only_gt_baseline"].append(dict(
            case=f"{kind}/{seed}", seconds=0.0, proxy_outside=out0, no_penetration=float(out0 == 0),
            interpenetration=interpenetration_ratio(g.vertices, v0, body.faces), stop="-", evals=0))
    gsum = {src: dict(n=len(r), no_penetration_rate=float(np.mean([x["no_penetration"] for x in r])),
                      **summarise(r, ["interpenetration", "seconds", "proxy_outside"]))
            for src, r in grows.items()}
    results["inside_garment"] = dict(summary=gsum, rows=grows,
                                     ground_truth_proxy_outside_counts=gt_ref)

    # ---- character fits -------------------------------------------------------------------
    from sdk.correspond.noise_filter import noise_filter
    styles = [None, "big_head", "short_legs", "long_arms"]
    cseeds = [201] if args.quick else [201, 202]
    crows = {k: [] for k in ("ground_truth", "network_predicted", "corrupted_simulated", "corrupted_plus_noise_filter",
                             "corrupted_no_robust_kernel_baseline", "init_only_gt_baseline")}
    for seed in cseeds:
        for sty in styles:
            case = make_character(body, seed, stylise=sty, noise=0.001, drop_frac=0.02)
            h = float(np.ptp(case.vertices[:, 1]))
            cf, cb, bad = corrupt_correspondences(body, case.face_id, case.bary, seed=seed,
                                                  swap_frac=0.1, outlier_frac=0.05)
            S_c = bary_matrix(body.faces, cf, cb, body.V)
            # the filter runs on the whole character; vertices without a pair (dropped faces)
            # just carry their own canonical point and are ignored afterwards
            T = body.canonical[:len(case.vertices)].copy()
            T[case.corr_index] = S_c @ body.canonical
            t = time.perf_counter()
            nfres = noise_filter(case.vertices, case.faces, T)
            t_nf = time.perf_counter() - t
            w_nf = nfres.valid[case.corr_index].astype(np.float64)
            t = time.perf_counter()
            net = body_correspondence(case.vertices, case.faces, body)
            t_net = time.perf_counter() - t
            assert net.method == "network", net.method
            srcs = [("ground_truth", case.face_id, case.bary, None, CharacterFitOptions()),
                    ("network_predicted", net.face_id, net.bary, net.weight, CharacterFitOptions()),
                    ("corrupted_simulated", cf, cb, None, CharacterFitOptions()),
                    ("corrupted_plus_noise_filter", cf, cb, w_nf, CharacterFitOptions()),
                    ("corrupted_no_robust_kernel_baseline", cf, cb, None,
                     CharacterFitOptions(corres_sigma=None))]
            for src, fid, bary, w, opt in srcs:
                t = time.perf_counter()
                idx = np.arange(len(net.weight)) if src == "network_predicted" else case.corr_index
                fit = fit_to_character(body, case.vertices, case.faces, idx, fid, bary, w, options=opt)
                dt = time.perf_counter() - t + {"corrupted_plus_noise_filter": t_nf,
                                                "network_predicted": t_net}.get(src, 0.0)
                v = fit.vertices(body)
                cd = chamfer_distance(v / h, case.vertices / h)
                row = dict(case=f"{sty or 'plain'}/{seed}", seconds=dt, chamfer=cd,
                           stop=fit.stop_reason, evals=fit.stats["n_evals"])
                if src == "corrupted_plus_noise_filter":
                    row.update(filter_kept=float(w.mean()),
                               filter_recall_of_bad=float(1 - w[bad].mean()),
                               filter_seconds=t_nf)
                crows[src].append(row)
                print(f"character {sty or 'plain':10s} {seed} {src:36s} CD {cd:.2e}  {dt:5.1f}s  "
                      f"{fit.stop_reason}", flush=True)
            S = bary_matrix(body.faces, case.face_id, case.bary, body.V)
            v0 = init_only(body, S, case.vertices[case.corr_index], np.ones(len(case.corr_index)),
                           with_scale=True)
            crows["init_only_gt_baseline"].append(dict(
                case=f"{sty or 'plain'}/{seed}", seconds=0.0,
                chamfer=chamfer_distance(v0 / h, case.vertices / h), stop="-", evals=0))
    csum = {}
    for src, r in crows.items():
        if not r:
            continue
        csum[src] = dict(n=len(r), **summarise(r, ["chamfer", "seconds"]))
        for sty in ("plain", "big_head", "short_legs", "long_arms"):
            sel = [x["chamfer"] for x in r if x["case"].startswith(sty)]
            if sel:
                csum[src][f"chamfer_mean_{sty}"] = float(np.mean(sel))
    results["character"] = dict(summary=csum, rows=crows)
    results["total_seconds"] = time.time() - t_all

    # ---- table ----------------------------------------------------------------------------
    print("\nInside-garment fit (paper: 59 % / 0.17 % predicted, 65 % / 0.11 % ground truth)")
    print(f"{'correspondences':34s} {'no-pen. rate':>12s} {'interpen. mean':>15s} {'s/fit med':>10s} {'max':>6s}")
    for src, s in gsum.items():
        print(f"{src:34s} {s['no_penetration_rate']*100:11.0f}% {s['interpenetration']['mean']*100:14.3f}% "
              f"{s['seconds']['median']:10.1f} {s['seconds']['max']:6.1f}")
    print(f"ground-truth proxy outside counts (test sanity, should be 0): {gt_ref}")
    print("\nCharacter fit, Chamfer (mean squared, height-normalised; paper 1.19e-4)")
    print(f"{'correspondences':38s} {'CD mean':>9s} {'CD max':>9s} {'plain':>9s} {'big_head':>9s} "
          f"{'short_legs':>10s} {'long_arms':>9s} {'s/fit med':>9s} {'max':>6s}")
    for src, s in csum.items():
        print(f"{src:38s} {s['chamfer']['mean']:9.2e} {s['chamfer']['max']:9.2e} "
              f"{s.get('chamfer_mean_plain', np.nan):9.2e} {s.get('chamfer_mean_big_head', np.nan):9.2e} "
              f"{s.get('chamfer_mean_short_legs', np.nan):10.2e} {s.get('chamfer_mean_long_arms', np.nan):9.2e} "
              f"{s['seconds']['median']:9.1f} {s['seconds']['max']:6.1f}")
    nf = crows["corrupted_plus_noise_filter"]
    if nf:
        print(f"noise filter: kept {np.mean([x['filter_kept'] for x in nf])*100:.1f}% of pairs, "
              f"dropped {np.mean([x['filter_recall_of_bad'] for x in nf])*100:.1f}% of the corrupted ones, "
              f"{np.mean([x['filter_seconds'] for x in nf]):.1f}s")
    print(f"total {results['total_seconds']:.0f}s")
    outp = ROOT / "bench/results/register.json"
    write_result(outp, results, "register")
    print(f"wrote {outp}")


if __name__ == "__main__":
    main()
