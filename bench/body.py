"""Benchmark: forward and vjp of the default proxy body (goals: forward <= 5 ms, vjp <= 15 ms).

Baselines measured in the same run:
  * forward: the "textbook" LBS a user would write first — blend full 4x4 matrices per vertex
    with einsum over a dense (V,J,4,4) product, homogeneous coordinates;
  * gradient: central finite differences over pose, betas, transl and scale (98 parameters,
    2 forwards each; displacement left out — its 40k entries would take minutes).

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/body.py
Writes bench/results/body.json.
"""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

import sdk.body as sb  # noqa: E402
from sdk.body.model import rodrigues  # noqa: E402


def timeit(fn, repeat=30, warmup=3):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    ts = np.array(ts) * 1e3
    return dict(median_ms=float(np.median(ts)), p90_ms=float(np.percentile(ts, 90)),
                min_ms=float(ts.min()))


def naive_forward(body, pose, betas, transl, disp, scale):
    """Homogeneous per-vertex blending of full 4x4 transforms (dense einsum)."""
    v = body.v_template + np.einsum("vcb,b->vc", body.shapedirs, betas) + disp
    Jr = body.J_template + np.einsum("jcb,b->jc", body.J_shapedirs, betas)
    R = rodrigues(pose)
    G = np.zeros((body.J, 4, 4))
    for j in range(body.J):
        L = np.eye(4)
        L[:3, :3] = R[j]
        L[:3, 3] = Jr[j] - (Jr[body.parents[j]] if j else 0)
        G[j] = L if j == 0 else G[body.parents[j]] @ L
    A = G.copy()
    A[:, :3, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], Jr)
    Tv = np.einsum("vj,jab->vab", body.weights, A)
    vh = np.concatenate([v, np.ones((body.V, 1))], 1)
    vp = np.einsum("vab,vb->va", Tv, vh)[:, :3]
    return vp * scale + transl, G[:, :3, 3] * scale + transl


def main():
    body = sb.load_default_body()
    rng = np.random.default_rng(0)
    pose = rng.normal(scale=0.3, size=(24, 3))
    betas = rng.normal(size=body.B)
    transl = rng.normal(size=3)
    disp = rng.normal(scale=0.005, size=(body.V, 3))
    scale = np.array([1.05, 0.97, 1.1])
    gV = rng.normal(size=(body.V, 3))
    gJ = rng.normal(size=(24, 3))
    params = dict(pose=pose, betas=betas, transl=transl, displacement=disp, scale=scale)

    ref = body.forward(pose, betas, transl, disp, scale)
    nv, nj = naive_forward(body, pose, betas, transl, disp, scale)
    agree = float(np.abs(nv - ref.vertices).max())

    res = {}
    res["forward"] = timeit(lambda: body.forward(pose, betas, transl, disp, scale))
    res["forward_naive_4x4_einsum"] = timeit(lambda: naive_forward(body, pose, betas, transl, disp, scale))
    res["vjp_including_forward"] = timeit(lambda: body.vjp(params, gV, gJ))
    out = body.forward(pose, betas, transl, disp, scale, keep_cache=True)
    res["vjp_reusing_forward"] = timeit(lambda: body.vjp(params, gV, gJ, out=out))
    res["forward_plus_vjp"] = timeit(lambda: body.vjp(
        params, gV, gJ, out=body.forward(pose, betas, transl, disp, scale, keep_cache=True)))

    def fd_grad():
        eps = 1e-6
        g = []
        for key in ("pose", "betas", "transl", "scale"):
            x = params[key]
            for ii in np.ndindex(x.shape):
                old = x[ii]
                x[ii] = old + eps
                o = body.forward(pose, betas, transl, disp, scale)
                lp = np.sum(o.vertices * gV) + np.sum(o.joints * gJ)
                x[ii] = old - eps
                o = body.forward(pose, betas, transl, disp, scale)
                lm = np.sum(o.vertices * gV) + np.sum(o.joints * gJ)
                x[ii] = old
                g.append((lp - lm) / (2 * eps))
        return np.array(g)

    res["gradient_finite_differences_98_params"] = timeit(fd_grad, repeat=3, warmup=1)
    g = body.vjp(params, gV, gJ)
    an = np.concatenate([g["pose"].ravel(), g["betas"], g["transl"], g["scale"]])
    fd = fd_grad()
    fd_rel = float(np.linalg.norm(an - fd) / np.linalg.norm(fd))

    goals = {"forward": 5.0, "vjp_including_forward": 15.0}
    print(f"proxy body: V={body.V}, J={body.J}, B={body.B}; OMP/OPENBLAS threads = "
          f"{os.environ.get('OMP_NUM_THREADS')}/{os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"{'case':42s} {'median ms':>10s} {'p90 ms':>8s} {'goal':>6s}")
    for k, v in res.items():
        goal = goals.get(k)
        print(f"{k:42s} {v['median_ms']:10.2f} {v['p90_ms']:8.2f} {('<=%g' % goal) if goal else '':>6s}")
    print(f"naive forward agrees to {agree:.1e} m; vjp vs finite differences rel. error {fd_rel:.1e}")
    print(f"speed-up vjp vs FD gradient: "
          f"{res['gradient_finite_differences_98_params']['median_ms'] / res['vjp_including_forward']['median_ms']:.0f}x")

    outp = ROOT / "bench/results/body.json"
    outp.parent.mkdir(parents=True, exist_ok=True)
    outp.write_text(json.dumps(dict(
        V=body.V, J=body.J, B=body.B, timings=res, goals_ms=goals,
        goals_met={k: res[k]["median_ms"] <= g for k, g in goals.items()},
        naive_forward_max_abs_diff_m=agree, vjp_vs_fd_rel_error=fd_rel,
        machine=dict(python=platform.python_version(), numpy=np.__version__,
                     cpu_count=os.cpu_count(), threads=os.environ.get("OPENBLAS_NUM_THREADS"))),
        indent=1))
    print(f"wrote {outp}")


if __name__ == "__main__":
    main()
