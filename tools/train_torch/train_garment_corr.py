"""Train the garment -> proxy DiffusionNet on the synthetic shards (CPU, one mesh per step).

    OMP_NUM_THREADS=1 nohup nice -n 5 .venv-train/bin/python tools/train_torch/train_garment_corr.py \
        --data data_gen/garments --run runs/garment_corr --epochs 30 > runs/garment_corr/train.out 2>&1 &

Resumable: rerun the same command with --resume (reads <run>/ckpt_last.pt).  The training set is
re-listed at every epoch, so training can start while the dataset is still being generated.
Writes <run>/log.jsonl (train loss every 50 steps, validation every epoch), ckpt_last.pt,
ckpt_best.pt (lowest validation MEE) and config.json.
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import time

import numpy as np
import torch
import torch.nn.functional as Fn

from tools.train_torch.diffusion_net import GarmentDiffusionNet, sparse_gradients  # noqa: E402

from sdk.body import load_default_body  # noqa: E402
from sdk.correspond.features import input_features, normalize_positions  # noqa: E402


def part_swap_map(joint_names) -> np.ndarray:
    """Index map that swaps left_* and right_* parts (mirror augmentation)."""
    names = list(joint_names)
    m = np.arange(len(names))
    for i, n in enumerate(names):
        for a, b in (("left_", "right_"), ("right_", "left_")):
            if n.startswith(a) and b + n[len(a):] in names:
                m[i] = names.index(b + n[len(a):])
    return m


def load_shard(path: str) -> dict:
    with np.load(path) as d:
        out = {k: d[k] for k in d.files}
    out["meta"] = json.loads(str(out["meta"]))
    return out


def to_tensors(s: dict, rng: np.random.Generator | None, swap: np.ndarray, augment: bool, k_eig: int | None = None,
               turn: bool = False):
    """Shard -> model inputs and targets, with optional yaw / scale / mirror augmentation.

    k_eig: use only the first k eigenpairs (exactly the smaller basis of the same problem).
    turn: rotate the input by 180 degrees about y (a garment facing away; labels unchanged)."""
    xn, _, _ = normalize_positions(s["vertices"])
    nrm = s["normals"].astype(np.float64)
    can = s["canonical"].astype(np.float64)
    part = s["part"].astype(np.int64)
    mass = s["mass"].astype(np.float64)
    evals = s["evals"][:k_eig].astype(np.float64)
    evecs = s["evecs"][:, :k_eig].astype(np.float32)
    wx = s["grad_wx"].astype(np.float64)
    wy = s["grad_wy"].astype(np.float64)
    if augment:
        ang = math.radians(rng.uniform(-15, 15))
        c, si = math.cos(ang), math.sin(ang)
        R = np.array([[c, 0, si], [0, 1, 0], [-si, 0, c]])
        xn = xn @ R.T
        nrm = nrm @ R.T
        sc = rng.uniform(0.9, 1.1)
        # a garment scaled by sc: operators transform exactly like this
        xn = xn * sc
        mass = mass * sc**2
        evals = evals / sc**2
        evecs = evecs / np.float32(sc)
        wx, wy = wx / sc, wy / sc
        if rng.random() < 0.5:
            xn[:, 0] *= -1
            nrm[:, 0] *= -1
            can = can.copy()
            can[:, 0] *= -1
            part = swap[part]
            wy = -wy  # a reflection flips the handedness of the tangent frame
    if turn:
        xn = xn * np.array([-1.0, 1.0, -1.0])
        nrm = nrm * np.array([-1.0, 1.0, -1.0])
    feats = input_features(xn, nrm)
    t = dict(features=torch.from_numpy(feats), mass=torch.from_numpy(mass.astype(np.float32)),
             evals=torch.from_numpy(evals.astype(np.float32)), evecs=torch.from_numpy(evecs),
             grad_idx=torch.from_numpy(s["grad_idx"].astype(np.int64)),
             grad_wx=torch.from_numpy(wx.astype(np.float32)), grad_wy=torch.from_numpy(wy.astype(np.float32)))
    tgt = dict(canonical=torch.from_numpy(can.astype(np.float32)), part=torch.from_numpy(part))
    return t, tgt


def forward_train(net, t):
    Gx, Gy = sparse_gradients(t["grad_idx"], t["grad_wx"], t["grad_wy"])
    return net.forward_sparse(t["features"], t["mass"], t["evals"], t["evecs"], Gx, Gy)


def loss_fn(pred_can, logits, tgt, mass, height, w_part, facing=None, turned=False, w_face=0.0):
    """Canonical + part loss on a correctly facing garment; on a turned one only the facing term."""
    l_face = torch.zeros(())
    if facing is not None and w_face > 0:
        l_face = Fn.binary_cross_entropy_with_logits(facing, torch.full_like(facing, float(turned)))
    if turned:
        return w_face * l_face, torch.zeros(()), torch.zeros(()), l_face
    l, lc, lp = _loss(pred_can, logits, tgt, mass, height, w_part)
    return l + w_face * l_face, lc, lp, l_face


def _loss(pred_can, logits, tgt, mass, height, w_part):
    w = mass / mass.sum().clamp_min(1e-12)  # area weights: resolution-independent loss
    err = (pred_can - tgt["canonical"]).norm(dim=1) / height
    l_can = (w * err).sum()
    l_part = (w * Fn.cross_entropy(logits, tgt["part"], reduction="none")).sum()
    return l_can + w_part * l_part, l_can, l_part


@torch.no_grad()
def evaluate(net, files, height, swap, k_eig=None):
    net.eval()
    rows = []
    for f in files:
        s = load_shard(f)
        t, tgt = to_tensors(s, None, swap, augment=False, k_eig=k_eig)
        can, logits, face = forward_train(net, t)
        t2, _ = to_tensors(s, None, swap, augment=False, k_eig=k_eig, turn=True)
        _, _, face2 = forward_train(net, t2)
        err = (can - tgt["canonical"]).norm(dim=1) / height
        acc = (logits.argmax(1) == tgt["part"]).float().mean()
        rows.append(dict(category=s["meta"]["category"], mee=float(err.mean()), part_acc=float(acc),
                         facing_ok=float(face.item() < face2.item()), facing_margin=float(face2.item() - face.item())))
    net.train()
    by = {}
    for r in rows:
        by.setdefault(r["category"], []).append(r["mee"])
    return dict(mee=float(np.mean([r["mee"] for r in rows])) if rows else float("nan"),
                part_acc=float(np.mean([r["part_acc"] for r in rows])) if rows else float("nan"),
                facing_acc=float(np.mean([r["facing_ok"] for r in rows])) if rows else float("nan"),
                per_category={k: float(np.mean(v)) for k, v in sorted(by.items())}, n=len(rows))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data_gen/garments")
    ap.add_argument("--run", default="runs/garment_corr")
    ap.add_argument("--epochs", type=int, default=7)
    ap.add_argument("--steps-per-epoch", type=int, default=1200)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--blocks", type=int, default=4)
    ap.add_argument("--w-part", type=float, default=0.1)
    ap.add_argument("--k-eig", type=int, default=64, help="eigenpairs used (<= the shards' 128)")
    ap.add_argument("--size-power", type=float, default=0.5,
                    help="draw shards with probability ~ N^-p (p=0: uniform; p>0 favours small meshes, "
                         "cheaper steps)")
    ap.add_argument("--n-val", type=int, default=44)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--p-turn", type=float, default=0.3, help="share of steps on a garment turned by 180 deg")
    ap.add_argument("--w-face", type=float, default=0.2)
    ap.add_argument("--init", default=None,
                    help="start from this checkpoint's weights (missing parameters stay initialised), "
                         "keeping its step count for the schedule; fresh optimizer")
    ap.add_argument("--min-train-files", type=int, default=250,
                    help="wait until the (still generating) dataset has this many training shards")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    os.makedirs(a.run, exist_ok=True)
    body = load_default_body()
    height = float(body.height)
    swap = part_swap_map(body.joint_names)
    torch.manual_seed(a.seed)
    net = GarmentDiffusionNet(width=a.width, n_blocks=a.blocks, n_parts=len(body.joint_names))
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    total = a.epochs * a.steps_per_epoch
    warm = 300

    def lr_at(step):
        if step < warm:
            return a.lr * (step + 1) / warm
        return 1e-2 * a.lr + 0.5 * (a.lr - 1e-2 * a.lr) * (1 + math.cos(math.pi * min(step / total, 1.0)))

    step, epoch, best = 0, 0, float("inf")
    ck_last = os.path.join(a.run, "ckpt_last.pt")
    if a.resume and os.path.exists(ck_last):
        ck = torch.load(ck_last, map_location="cpu", weights_only=False)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        step, epoch, best = ck["step"], ck["epoch"], ck["best"]
        print(f"resumed at step {step}, epoch {epoch}, best val MEE {best:.4f}", flush=True)
    elif a.init:
        ck = torch.load(a.init, map_location="cpu", weights_only=False)
        missing, unexpected = net.load_state_dict(ck["model"], strict=False)
        step, epoch = ck["step"], ck["epoch"]
        print(f"initialised from {a.init} at step {step}; new parameters: {missing}; unused: {unexpected}",
              flush=True)
    cfg = dict(vars(a), model=net.config, height=height, started=time.strftime("%Y-%m-%d %H:%M:%S"))
    with open(os.path.join(a.run, "config.json"), "w") as fh:
        json.dump(cfg, fh, indent=1)
    log = open(os.path.join(a.run, "log.jsonl"), "a")
    val_files = sorted(glob.glob(os.path.join(a.data, "val", "*.npz")))
    # a fixed, category-balanced validation subset (val shards cycle through the categories)
    val_sub = val_files[: a.n_val]

    def save(path):
        torch.save(dict(model=net.state_dict(), opt=opt.state_dict(), step=step, epoch=epoch, best=best,
                        config=net.config, height=height, k_eig=a.k_eig), path + ".tmp")
        os.replace(path + ".tmp", path)

    t_start = time.time()
    sizes: dict[str, int] = {}
    # the schedule is in steps (epochs x steps-per-epoch); a pass ("epoch") over a still-growing
    # dataset may be shorter than steps-per-epoch
    while step < total:
        files = sorted(f for f in glob.glob(os.path.join(a.data, "train", "*.npz")) if ".tmp" not in f)
        if len(files) < a.min_train_files and len(files) < a.steps_per_epoch:
            print(f"{len(files)} training shards so far; waiting for {a.min_train_files}", flush=True)
            time.sleep(60)
            continue
        rng = np.random.default_rng(a.seed * 100003 + epoch)
        for f in files:
            if f not in sizes:
                with np.load(f) as z:
                    sizes[f] = int(z["mass"].shape[0])
        w = np.array([sizes[f] for f in files], float) ** -a.size_power
        n_this = min(a.steps_per_epoch, len(files))
        order = rng.choice(len(files), size=n_this, replace=False, p=w / w.sum())
        acc = dict(loss=0.0, can=0.0, part=0.0, face=0.0, n=0, nc=0, t=time.time())
        for j in range(n_this):
            if step >= total:
                break
            try:
                s = load_shard(files[order[j]])
            except (OSError, ValueError, KeyError) as e:  # a shard being rewritten: skip it, say so
                print(f"skipping unreadable shard {files[order[j]]}: {e}", flush=True)
                continue
            turned = bool(rng.random() < a.p_turn)
            t, tgt = to_tensors(s, rng, swap, augment=True, k_eig=a.k_eig, turn=turned)
            for g in opt.param_groups:
                g["lr"] = lr_at(step)
            can, logits, face = forward_train(net, t)
            loss, l_can, l_part, l_face = loss_fn(can, logits, tgt, t["mass"], height, a.w_part, face, turned,
                                                  a.w_face)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            step += 1
            acc["loss"] += loss.item()
            acc["can"] += l_can.item()
            acc["part"] += l_part.item()
            acc["face"] += l_face.item()
            acc["n"] += 1
            acc["nc"] += 0 if turned else 1
            if step % 50 == 0:
                n, nc = acc["n"], max(acc["nc"], 1)
                rec = dict(kind="train", step=step, epoch=epoch, loss=acc["loss"] / n, mee_w=acc["can"] / nc,
                           ce=acc["part"] / nc, face_bce=acc["face"] / n, lr=lr_at(step),
                           s_per_step=(time.time() - acc["t"]) / n,
                           n_train_files=len(files), elapsed_h=(time.time() - t_start) / 3600)
                log.write(json.dumps(rec) + "\n")
                log.flush()
                print(json.dumps(rec), flush=True)
                acc = dict(loss=0.0, can=0.0, part=0.0, face=0.0, n=0, nc=0, t=time.time())
            if step % 500 == 0:
                save(ck_last)
        epoch += 1
        val_files = sorted(glob.glob(os.path.join(a.data, "val", "*.npz")))
        val_sub = val_files[: a.n_val]
        ev = evaluate(net, val_sub, height, swap, a.k_eig)
        rec = dict(kind="val", step=step, epoch=epoch, **ev, elapsed_h=(time.time() - t_start) / 3600)
        log.write(json.dumps(rec) + "\n")
        log.flush()
        print(json.dumps(rec), flush=True)
        if ev["n"] and ev["mee"] < best:
            best = ev["mee"]
            save(os.path.join(a.run, "ckpt_best.pt"))
        save(ck_last)
    print("training finished", flush=True)


if __name__ == "__main__":
    main()
