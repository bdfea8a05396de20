"""Back-to-back comparison of solvers for the final displacement stage of the proxy+D fit.

Synthetic characters of bench/register.py (seed 201: plain, big_head, short_legs, long_arms;
1 mm noise, 2 % faces dropped) with ground-truth and corrupted correspondences. For every case
all variants run one after the other (same machine state), so their timings compare. Per
variant: Chamfer (mean squared, height normalised), seconds of the whole fit and of the d stage,
d-stage evaluations and stop reasons. The baseline is the shipped CharacterFitOptions().

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/register_dstage.py [--quick]
Writes bench/results/register_dstage.json.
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

import sdk.body as sb  # noqa: E402
from sdk.metrics import chamfer_distance  # noqa: E402
from sdk.solve.register import CharacterFitOptions, fit_to_character  # noqa: E402
from tools.synth.cases import corrupt_correspondences, make_character  # noqa: E402

VARIANTS = {
    "baseline_nlopt_60x2": dict(),
    "nlopt_until_converged": dict(maxeval_disp=400),
    "nlopt_ftol1e-5_max100": dict(disp_ftol=1e-5, maxeval_disp=100),
    "scipy_lbfgsb_max150": dict(disp_backend="scipy", maxeval_disp=150),
    "linear_solve_alternating": dict(disp_solver="linear"),
    "linear_solve_then_nlopt30": dict(disp_solver="linear+lbfgs", disp_sweeps=1, maxeval_disp=30),
    "coarse_d_1500": dict(disp_coarse=1500),
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="plain and big_head, ground truth only")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated subset")
    args = ap.parse_args()
    names = args.variants.split(",")
    body = sb.load_default_body()
    styles = [None, "big_head"] if args.quick else [None, "big_head", "short_legs", "long_arms"]
    sources = ["ground_truth"] if args.quick else ["ground_truth", "corrupted_simulated"]
    rows = []
    for sty in styles:
        case = make_character(body, 201, stylise=sty, noise=0.001, drop_frac=0.02)
        h = float(np.ptp(case.vertices[:, 1]))
        cf, cb, _ = corrupt_correspondences(body, case.face_id, case.bary, seed=201,
                                            swap_frac=0.1, outlier_frac=0.05)
        for src in sources:
            fid, bary = (case.face_id, case.bary) if src == "ground_truth" else (cf, cb)
            for name in names:
                t = time.perf_counter()
                fit = fit_to_character(body, case.vertices, case.faces, case.corr_index, fid, bary,
                                       options=CharacterFitOptions(**VARIANTS[name]))
                dt = time.perf_counter() - t
                cd = chamfer_distance(fit.vertices(body) / h, case.vertices / h)
                dst = [s for s in fit.stats["stages"] if s["name"].startswith("disp")]
                row = dict(case=f"{sty or 'plain'}/{src}", variant=name, chamfer=cd, seconds=dt,
                           disp_seconds=float(sum(s["seconds"] for s in dst)),
                           disp_evals=int(sum(s["n_evals"] for s in dst)),
                           disp_stops=[s["stop_reason"] for s in dst])
                rows.append(row)
                print(f"{row['case']:32s} {name:28s} CD {cd:.3e}  {dt:5.1f}s (d stage {row['disp_seconds']:4.1f}s, "
                      f"{row['disp_evals']:4d} evals) {','.join(sorted(set(row['disp_stops'])))}", flush=True)
    summary = {}
    base = {r["case"]: r for r in rows if r["variant"] == names[0]}
    for name in names:
        rs = [r for r in rows if r["variant"] == name]
        summary[name] = dict(
            chamfer_mean=float(np.mean([r["chamfer"] for r in rs])),
            chamfer_vs_first=float(np.mean([r["chamfer"] / base[r["case"]]["chamfer"] for r in rs])),
            seconds_mean=float(np.mean([r["seconds"] for r in rs])),
            seconds_vs_first=float(np.mean([r["seconds"] / base[r["case"]]["seconds"] for r in rs])),
            disp_seconds_mean=float(np.mean([r["disp_seconds"] for r in rs])),
            converged_share=float(np.mean([all(s not in ("MAXEVAL_REACHED",) for s in r["disp_stops"])
                                           for r in rs])))
    print(f"\n{'variant':30s} {'CD mean':>9s} {'CD/base':>8s} {'s/fit':>6s} {'s/base':>7s} {'d stage s':>9s} {'converged':>9s}")
    for name, s in summary.items():
        print(f"{name:30s} {s['chamfer_mean']:9.3e} {s['chamfer_vs_first']:8.3f} {s['seconds_mean']:6.1f} "
              f"{s['seconds_vs_first']:7.2f} {s['disp_seconds_mean']:9.1f} {s['converged_share']*100:8.0f}%")
    out = ROOT / "bench/results/register_dstage.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(machine=dict(python=platform.python_version(), numpy=np.__version__,
                                                cpu_count=os.cpu_count(),
                                                threads=os.environ.get("OPENBLAS_NUM_THREADS")),
                                   variants=VARIANTS, summary=summary, rows=rows), indent=1, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
