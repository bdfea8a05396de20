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
from sdk.errors import OptionsError  # noqa: E402
from sdk.results import hash_arrays  # noqa: E402
from sdk.solve.register import CharacterFit, CharacterFitOptions, ProxyDFit  # noqa: E402
from sdk.solve.register.dstep import displacement_step  # noqa: E402
from sdk.solve.register.geom import coarse_basis, uniform_laplacian  # noqa: E402
from sdk.solve.register.optim import StageReport, diag_scales, run_lbfgs  # noqa: E402
from tools.synth.cases import corrupt_correspondences, make_character  # noqa: E402

# each variant: runtime CharacterFitOptions fields + this bench's d-stage knobs (DSTAGE_KNOBS)
VARIANTS = {
    "baseline_nlopt_60x2": dict(),
    "nlopt_until_converged": dict(maxeval_disp=400),
    "nlopt_ftol1e-5_max100": dict(disp_ftol=1e-5, maxeval_disp=100),
    "scipy_lbfgsb_max150": dict(disp_backend="scipy", maxeval_disp=150),
    "linear_solve_alternating": dict(disp_solver="linear"),
    "linear_solve_then_nlopt30": dict(disp_solver="linear+lbfgs", disp_sweeps=1, maxeval_disp=30),
    "coarse_d_1500": dict(disp_coarse=1500),
}
# the d-stage experiments (bench only; the runtime runs L-BFGS over d with NLopt)
DSTAGE_KNOBS = dict(disp_solver="lbfgs", disp_backend="nlopt", disp_ftol=1e-10, disp_coarse=0,
                    disp_sweeps=3, disp_tol=1e-3)


class DStageFit(CharacterFit):
    """CharacterFit whose displacement stage is one of the compared solvers (``knobs``)."""
    knobs: dict = DSTAGE_KNOBS

    def run_lbfgs(self, obj, params, active, scales, A, maxeval, name):
        k = self.knobs
        return run_lbfgs(obj, params, active, scales, whiten=A, maxeval=maxeval, name=name,
                         backend=k["disp_backend"] if scales else "nlopt",
                         ftol_rel=k["disp_ftol"] if scales else 1e-10)

    def icp(self, params, rounds, active, s2b_idx, maxeval, label, scales=None, w_corres=None,
            with_displacement=False):
        info = {}
        for r in range(rounds):
            terms, info = self.surface_terms(params, s2b_idx, self.opt.w_corres if w_corres is None else w_corres)
            obj = self.last_objective = self.objective(terms, with_displacement)
            obj.disp_basis = getattr(self, "U", None)
            A = self.whiten(params, obj.priors)
            f_before = obj(params, want_grad=False)[0]
            params, rep = self.run_lbfgs(obj, params, active, scales, A, maxeval, f"{label}{r}")
            self.reports.append(rep)
            if f_before - rep.f_end < self.opt.icp_tol * max(f_before, 1e-12):
                break
        return params, info

    def fit_displacement(self, params):
        k, o, V = self.knobs, self.opt, self.body.V
        if k["disp_solver"] == "lbfgs" and not k["disp_coarse"]:
            return super().fit_displacement(params)
        self.L = uniform_laplacian(self.body.faces, V)
        self.LtL = (self.L.T @ self.L).tocsr()
        if k["disp_coarse"]:
            # d = U d_c on a smooth partition of unity: 10x fewer variables for NLopt
            self.U, _ = coarse_basis(self.body.canonical, self.body.faces, k["disp_coarse"], seed=o.seed)
            mass = np.asarray(self.U.multiply(self.U).sum(0)).ravel()
            params = dict(params, displacement=np.zeros((self.U.shape[1], 3)))
            sc = dict(displacement=(1.0 / np.sqrt(2.0 * (self.w_data + o.w_disp) * mass / V))[:, None])
            params, info = self.icp(params, o.outer_disp, ("pose", "betas", "transl", "scale", "displacement"),
                                    np.arange(V), o.maxeval_disp, "disp_icp", sc, with_displacement=True)
            return dict(params, displacement=self.U @ params["displacement"]), info
        params = dict(params, displacement=np.zeros((V, 3)))
        polish = dict(displacement=diag_scales(V, self.w_data, 2 * o.w_disp / V)) \
            if k["disp_solver"] == "linear+lbfgs" else None
        return self.alternate(params, polish)

    def alternate(self, params, polish):
        """Per pairing, alternate the exact d solve (dstep.py) with whitened L-BFGS on the
        global parameters (d fixed) until a sweep gains < disp_tol; optionally polish jointly."""
        k, o, V = self.knobs, self.opt, self.body.V
        glob = ("pose", "betas", "transl", "scale")
        info = {}
        for r in range(o.outer_disp):
            terms, info = self.surface_terms(params, np.arange(V), o.w_corres)
            obj = self.last_objective = self.objective(terms, True)
            f_round = obj(params, want_grad=False)[0]
            rep = None
            for s in range(k["disp_sweeps"]):
                f0 = obj(params, want_grad=False)[0]
                t0 = time.perf_counter()
                dnew, _ = displacement_step(self.body, params, obj.terms, o.w_disp, o.w_lap, obj.LtL)
                params = dict(params, displacement=dnew)
                self.reports.append(StageReport(name=f"disp_solve{r}.{s}", stop_reason="LINEAR_SOLVE", n_evals=2,
                                                seconds=time.perf_counter() - t0, f_start=float(f0),
                                                f_end=float(obj(params, want_grad=False)[0])))
                params, rep = run_lbfgs(obj, params, glob, whiten=self.whiten(params, obj.priors),
                                        maxeval=o.maxeval_pose, name=f"disp_globals{r}.{s}")
                self.reports.append(rep)
                if f0 - rep.f_end < k["disp_tol"] * max(f0, 1e-12):
                    break
            if polish is not None:
                params, rep = run_lbfgs(obj, params, glob + ("displacement",), polish,
                                        whiten=self.whiten(params, obj.priors), maxeval=o.maxeval_disp,
                                        name=f"disp_joint{r}")
                self.reports.append(rep)
            if f_round - rep.f_end < o.icp_tol * max(f_round, 1e-12):
                break
        return params, info


def fit_variant(body, case, fid, bary, variant: dict) -> ProxyDFit:
    """fit_to_character with the variant's d stage (runtime options validated, knobs checked)."""
    knobs = dict(DSTAGE_KNOBS)
    for k in set(variant) & set(knobs):
        knobs[k] = variant[k]
    if knobs["disp_solver"] not in ("lbfgs", "linear", "linear+lbfgs"):
        raise OptionsError(f"disp_solver: must be lbfgs, linear or linear+lbfgs, got {knobs['disp_solver']!r}")
    opt = CharacterFitOptions.from_dict({k: v for k, v in variant.items() if k not in knobs})
    t0 = time.perf_counter()
    w = np.ones(len(fid))
    fit = DStageFit.build(body, case.vertices, case.faces, case.corr_index, fid, bary, w, opt)
    fit.knobs = knobs
    params, info = fit.run()
    return ProxyDFit(theta_b=params["pose"], beta_b=params["betas"], d=params["displacement"],
                     s=params["scale"], transl=params["transl"],
                     stats=fit.stats(params, info, time.perf_counter() - t0, fit.similarity_scale),
                     input_hash=hash_arrays(case.vertices, fid, bary))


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
                fit = fit_variant(body, case, fid, bary, VARIANTS[name])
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
