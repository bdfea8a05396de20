"""Generate the synthetic garment dataset: one .npz shard per garment with labels and operators.

    python tools/train_torch/make_garment_dataset.py --out data_gen/garments --n-train 1200 --n-val 165

Splits (deterministic):
  train : seeds 1_000_000 + i, categories drawn from CATEGORIES minus HELD_OUT_CATEGORIES
  val   : seeds 9_000_000 + i, categories in turn over all CATEGORIES (held-out ones included),
          so val bodies, poses and garments come from other seeds than any training garment.
Shards already present are skipped (the script is resumable).  ``--first-train`` train shards are
written before the val set so that training can start early.
Each shard: vertices f32 (m), faces i32, labels (canonical f32 m, part u8, face_id i32, bary f32,
uv f32, piece u8), operators on the normalised positions (mass f32, evals f32, evecs f16,
normals f32, grad_idx i32, grad_wx/wy f32), meta JSON (category, seed, timings...).
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from tools.synth import garments as gs  # noqa: E402

from sdk.body import load_default_body  # noqa: E402
from sdk.correspond.features import normalize_positions  # noqa: E402
from sdk.correspond.operators import OperatorOptions, compute_operators  # noqa: E402

TRAIN_SEED0 = 1_000_000
VAL_SEED0 = 9_000_000


def job_list(n_train: int, n_val: int, first_train: int):
    train_cats = [c for c in gs.CATEGORIES if c not in gs.HELD_OUT_CATEGORIES]
    train = [("train", i, TRAIN_SEED0 + i, None, train_cats) for i in range(n_train)]
    val = [("val", i, VAL_SEED0 + i, gs.CATEGORIES[i % len(gs.CATEGORIES)], None) for i in range(n_val)]
    return train[:first_train] + val + train[first_train:]


def make_shard(body, split, idx, seed, category, cats, out_dir, opt):
    path = os.path.join(out_dir, split, f"{split}_{idx:05d}.npz")
    if os.path.exists(path):
        return None
    t0 = time.perf_counter()
    g = gs.generate_garment(body, seed, category=category, categories=cats or gs.CATEGORIES)
    t1 = time.perf_counter()
    xn, _, _ = normalize_positions(g.vertices)
    ops = compute_operators(xn, g.faces, opt)
    t2 = time.perf_counter()
    meta = dict(g.meta, split=split, index=idx, n_vertices=int(len(g.vertices)), n_faces=int(len(g.faces)),
                gen_seconds=t1 - t0, op_seconds=t2 - t1, n_components=ops.n_components)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"  # not *.npz: readers glob for *.npz while shards are being written
    with open(tmp, "wb") as fh:
        np.savez(fh, vertices=g.vertices, faces=g.faces, canonical=g.canonical, part=g.part,
                 face_id=g.face_id, bary=g.bary, uv=g.uv, piece=g.piece,
                 mass=ops.mass.astype(np.float32), evals=ops.evals.astype(np.float32),
                 evecs=ops.evecs.astype(np.float16), normals=ops.normals.astype(np.float32),
                 grad_idx=ops.grad_idx.astype(np.int32), grad_wx=ops.grad_wx.astype(np.float32),
                 grad_wy=ops.grad_wy.astype(np.float32), meta=np.array(gs.meta_json(meta)))
    os.replace(tmp, path)
    return meta


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="data_gen/garments")
    ap.add_argument("--n-train", type=int, default=1200)
    ap.add_argument("--n-val", type=int, default=165)
    ap.add_argument("--first-train", type=int, default=300)
    ap.add_argument("--k-eig", type=int, default=128,
                    help="eigenpairs stored (the first 350 shards of the shipped run have 128, the rest 64)")
    a = ap.parse_args(argv)
    body = load_default_body()
    opt = OperatorOptions(k_eig=a.k_eig)
    jobs = job_list(a.n_train, a.n_val, a.first_train)
    log = open(os.path.join(a.out, "generation_log.jsonl"), "a") if os.makedirs(a.out, exist_ok=True) is None else None
    t_all = time.perf_counter()
    done = 0
    for split, idx, seed, cat, cats in jobs:
        try:
            meta = make_shard(body, split, idx, seed, cat, cats, a.out, opt)
        except Exception as e:  # a failed garment is logged and skipped, never silently
            print(f"FAILED {split} {idx} seed {seed}: {type(e).__name__}: {e}", flush=True)
            log.write(json.dumps(dict(split=split, index=idx, seed=seed, error=repr(e))) + "\n")
            log.flush()
            continue
        if meta is None:
            continue
        done += 1
        log.write(json.dumps({k: meta[k] for k in ("split", "index", "seed", "category", "n_vertices",
                                                   "gen_seconds", "op_seconds", "n_components")}) + "\n")
        log.flush()
        if done % 10 == 0:
            print(f"{done} shards, {time.perf_counter() - t_all:.0f} s, last {split} {idx} {meta['category']} "
                  f"N={meta['n_vertices']} gen {meta['gen_seconds']:.1f}s ops {meta['op_seconds']:.1f}s", flush=True)
    print(f"done: {done} new shards in {time.perf_counter() - t_all:.0f} s", flush=True)


if __name__ == "__main__":
    main()
