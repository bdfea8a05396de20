"""Generate shards of synthetic training / validation views for the body->proxy network.

Each shard is one compressed .npz (written to a temporary name, then renamed, so a trainer can
pick shards up while this runs) with, for n views of size H x W:

    depth   (n,H,W) f16   relative depth (sdk.render.netinput.relative_depth), 0 on background
    normal  (n,H,W,3) i8  camera-space normal x 127, 0 on background
    canon   (n,H,W,3) f16 canonical proxy coordinate / proxy height
    part    (n,H,W) u8    sided SMPL-24 part, 255 on background
    left    (n,3) f32     the character's true left direction in camera space (facing hint)
    family  (n,) u8       index into synth.FAMILIES
    body_seed (n,) i64    the seed make_body() got

Body i of shard s gets seed ``seed * 1_000_000 + s * shard_bodies + i``: deterministic and
disjoint between seeds. ``--split train`` draws families from synth.TRAIN_FAMILY_P only (never the
held-out ones); ``--split val`` cycles through all families, the held-out ones included.

    OMP_NUM_THREADS=1 PYTHONPATH=. python tools/train_torch/gen_data.py \
        --out data_gen/body_corr/train --seed 1 --shards 24 --shard-bodies 500 --views 4 --size 128
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from tools.synth import bodies as synth  # noqa: E402

from sdk.body import load_default_body  # noqa: E402
from sdk.render import Renderer  # noqa: E402


def make_shard(renderer, body, seed: int, shard: int, n_bodies: int, views: int, size: int, split: str):
    out = {k: [] for k in ("depth", "normal", "canon", "part", "left", "family", "body_seed")}
    for i in range(n_bodies):
        bseed = seed * 1_000_000 + shard * n_bodies + i
        fam = None if split == "train" else synth.FAMILIES[(shard * n_bodies + i) % len(synth.FAMILIES)]
        sb = synth.make_body(body, bseed, fam)
        rng = np.random.default_rng(bseed + 7919)
        d = synth.render_training_views(renderer, sb, rng, views, size, body.height)
        for k in ("depth", "normal", "canon", "part", "left"):
            out[k].append(d[k])
        out["family"].append(np.full(views, synth.FAMILIES.index(sb.family), np.uint8))
        out["body_seed"].append(np.full(views, bseed, np.int64))
    return {k: np.concatenate(v) for k, v in out.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--shards", type=int, default=8)
    ap.add_argument("--first-shard", type=int, default=0)
    ap.add_argument("--shard-bodies", type=int, default=500)
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--split", choices=("train", "val"), default="train")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    body = load_default_body()
    renderer = Renderer()
    log = []
    for s in range(a.first_shard, a.first_shard + a.shards):
        path = out / f"shard_{s:04d}.npz"
        if path.exists():
            continue
        t = time.time()
        d = make_shard(renderer, body, a.seed, s, a.shard_bodies, a.views, a.size, a.split)
        tmp = out / f".shard_{s:04d}.tmp.npz"
        np.savez_compressed(tmp, **d)
        os.replace(tmp, path)
        dt = time.time() - t
        rec = {"shard": s, "views": int(len(d["part"])), "seconds": round(dt, 1),
               "bytes": path.stat().st_size, "fg_fraction": float((d["part"] != 255).mean()),
               "families": np.bincount(d["family"], minlength=len(synth.FAMILIES)).tolist()}
        log.append(rec)
        print(json.dumps(rec), flush=True)
    meta = {"seed": a.seed, "split": a.split, "views_per_body": a.views, "size": a.size,
            "shard_bodies": a.shard_bodies, "families": list(synth.FAMILIES),
            "held_out": list(synth.HELD_OUT_FAMILIES), "train_family_p": synth.TRAIN_FAMILY_P}
    mp = out / "meta.json"
    old = json.loads(mp.read_text()) if mp.exists() else {}
    meta["log"] = old.get("log", []) + log
    mp.write_text(json.dumps(meta, indent=1))


if __name__ == "__main__":
    main()
