"""Train CorrPredNet (body_corr_net.py) on shards from gen_data.py. Resumable, CPU, one thread.

    nohup env OMP_NUM_THREADS=1 PYTHONPATH=. /work/main/.venv-train/bin/python \
        tools/train_torch/train_body_corr.py --data data_gen/body_corr --run runs/body_corr \
        --steps 60000 > runs/body_corr/stdout.log 2>&1 &

Re-running the same command resumes from ``<run>/ckpt.pt`` (written every --ckpt-minutes).
Training shards are streamed through a pool of ``--pool`` shards; one shard is swapped every
``--rotate`` steps (in a background thread), so RAM stays bounded and shards written later by a
still-running generator are picked up.

Losses (foreground pixels): smooth-L1 on the mirror-invariant coordinate (|x|, y, z); binary
cross-entropy on the side (canonical x > 0) away from the mid-plane; class-weighted cross-entropy
on the 24 sided parts + background. Horizontal-flip augmentation mirrors the labels (x -> -x,
left <-> right parts). Validation (EMA weights) reports per family: pixel error of the final
coordinate (side applied), side accuracy and part swap rate.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import os
import threading
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from tools.train_torch.body_corr_net import BG, N_PARTS, BodyCorrNet  # noqa: E402
from tools.synth.bodies import FAMILIES, HELD_OUT_FAMILIES, MIRROR_PART  # noqa: E402

SIDE_MARGIN = 0.015     # |x| / height below which the side is not supervised (mid-plane)
HINT_ERR_DEG = 35.0     # facing-hint error range in training (characters face +z only roughly)
_MIRROR25 = np.r_[MIRROR_PART, BG]


def load_shard(path):
    path = Path(path)
    with np.load(path) as z:
        d = {k: z[k] for k in ("depth", "normal", "canon", "part", "family")}
        d["left"] = z["left"] if "left" in z.files else np.load(path.with_suffix(".left.npy"))
    d["part"] = np.where(d["part"] == 255, BG, d["part"]).astype(np.uint8)
    return d


def _rot_y(v: np.ndarray, ang: np.ndarray) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * v[:, 0] + s * v[:, 2], v[:, 1], -s * v[:, 0] + c * v[:, 2]], 1)


def hint_error(n: int, rng: np.random.Generator, max_deg: float = HINT_ERR_DEG):
    """Facing errors (radians) for n views: characters face +z only roughly."""
    return np.radians(rng.uniform(-max_deg, max_deg, n))


def to_batch(views: dict, idx: np.ndarray, rng: np.random.Generator | None, hint_ang=None,
             hint_drop: float = 0.0):
    """Network input (B,8,H,W) and targets from shard arrays; rng enables augmentation.

    The facing hint is the true left axis turned about the camera's y axis by the facing error
    ``hint_ang`` (B,) (random within +-HINT_ERR_DEG when augmenting), and zeroed with
    probability ``hint_drop`` (the no-hint case)."""
    depth = views["depth"][idx].astype(np.float32)
    nrm = views["normal"][idx].astype(np.float32) / 127.0
    canon = views["canon"][idx].astype(np.float32)
    part = views["part"][idx].astype(np.int64)
    left = views["left"][idx].astype(np.float64)
    if rng is not None:
        flip = rng.random(len(idx)) < 0.5
        depth[flip] = depth[flip, :, ::-1]
        nrm[flip] = nrm[flip, :, ::-1] * np.array([-1.0, 1.0, 1.0], np.float32)
        canon[flip] = canon[flip, :, ::-1] * np.array([-1.0, 1.0, 1.0], np.float32)
        part[flip] = _MIRROR25[part[flip, :, ::-1]]
        # mirrored scene, mirrored labels: the new left is -S(l) = (lx, -ly, -lz)
        left[flip] = left[flip] * np.array([1.0, -1.0, -1.0])
        if hint_ang is None:
            hint_ang = hint_error(len(idx), rng)
    if hint_ang is not None:
        left = _rot_y(left, np.asarray(hint_ang))
    if hint_drop > 0 and rng is not None:
        left[rng.random(len(idx)) < hint_drop] = 0.0
    fg = part != BG
    if rng is not None:
        nrm = nrm + rng.normal(0, 0.02, nrm.shape).astype(np.float32) * fg[..., None]
        depth = depth + rng.normal(0, 0.005, depth.shape).astype(np.float32) * fg
    b, h, w = depth.shape
    hint = np.broadcast_to(left.astype(np.float32)[:, :, None, None], (b, 3, h, w))
    x = np.concatenate([fg[:, None].astype(np.float32), depth[:, None], nrm.transpose(0, 3, 1, 2), hint], 1)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))  # noqa: E731
    return (t(x).to(memory_format=torch.channels_last), t(canon.transpose(0, 3, 1, 2)), t(part), t(fg))


def losses(out, canon, part, fg, class_w):
    coord, side, logits = out
    fgf = fg.float()[:, None]
    n = fgf.sum().clamp(min=1.0)
    tgt = torch.cat([canon[:, :1].abs(), canon[:, 1:]], 1)
    l_coord = (F.smooth_l1_loss(coord, tgt, reduction="none", beta=0.01) * fgf).sum() / (3 * n)
    sm = (fg & (canon[:, 0].abs() > SIDE_MARGIN)).float()
    l_side = (F.binary_cross_entropy_with_logits(side[:, 0], (canon[:, 0] > 0).float(), reduction="none")
              * sm).sum() / sm.sum().clamp(min=1.0)
    l_part = F.cross_entropy(logits, part, weight=class_w)
    return l_coord, l_side, l_part


def final_coord(coord, side):
    """Canonical coordinate with the side applied: (sign * |x|, y, z)."""
    sgn = torch.where(side > 0, 1.0, -1.0)
    return torch.cat([coord[:, :1].abs() * sgn, coord[:, 1:]], 1)


@torch.no_grad()
def evaluate(net, val: dict, batch=32, hint=True):
    """Per-family pixel metrics; the hint gets a fixed facing error within +-30 degrees
    (seeded), or is zeroed when ``hint`` is False."""
    net.eval()
    fam_all = val["family"]
    ang = hint_error(len(fam_all), np.random.default_rng(123), 30.0)
    acc = {f: np.zeros(6) for f in range(len(FAMILIES))}
    for a in range(0, len(fam_all), batch):
        idx = np.arange(a, min(a + batch, len(fam_all)))
        x, canon, part, fg = to_batch(val, idx, None, hint_ang=ang[idx])
        if not hint:
            x[:, 5:] = 0.0
        coord, side, logits = net(x)
        pred = final_coord(coord, side)
        err = (pred - canon).norm(dim=1)
        mi = torch.cat([coord[:, :1].abs() - canon[:, :1].abs(), coord[:, 1:] - canon[:, 1:]], 1).norm(dim=1)
        sided = fg & (canon[:, 0].abs() > 0.04)
        side_ok = ((side[:, 0] > 0) == (canon[:, 0] > 0)) & sided
        pp = logits.argmax(1)
        mirror = torch.from_numpy(_MIRROR25)[part]
        is_sided = torch.from_numpy(np.isin(np.arange(25), np.r_[1, 2, 4, 5, 7, 8, 10, 11, 13, 14,
                                                                   16, 17, 18, 19, 20, 21, 22, 23]))[part]
        for i, bi in enumerate(idx):
            f = int(fam_all[bi])
            m, s, sp = fg[i], sided[i], is_sided[i] & fg[i]
            acc[f] += np.array([err[i][m].sum().item(), mi[i][m].sum().item(), m.sum().item(),
                                side_ok[i].sum().item(), s.sum().item(),
                                ((pp[i] == mirror[i]) & sp).sum().item() / max(sp.sum().item(), 1)])
    net.train()
    res = {}
    n_views = np.bincount(fam_all, minlength=len(FAMILIES))
    for f, a in acc.items():
        if a[2] == 0:
            continue
        res[FAMILIES[f]] = {"px_err": a[0] / a[2], "px_err_mirror_inv": a[1] / a[2],
                            "side_acc": a[3] / max(a[4], 1), "part_swap": a[5] / max(n_views[f], 1)}
    tr = [v for k, v in res.items() if k not in HELD_OUT_FAMILIES]
    res["train_families_mean"] = {k: float(np.mean([v[k] for v in tr])) for k in tr[0]}
    return res


class ShardPool:
    """Holds ``size`` shards in memory; ``rotate()`` swaps the oldest for the next file."""

    def __init__(self, train_dir: Path, size: int, cursor: int = 0):
        self.dir, self.size, self.cursor = train_dir, size, cursor
        self.shards, self._next, self._thread = [], None, None
        while len(self.shards) < size:
            files = self.files()
            if not files:
                print("waiting for training shards ...", flush=True)
                time.sleep(30)
                continue
            self.shards.append(load_shard(files[self.cursor % len(files)]))
            self.cursor += 1
            if len(self.shards) >= len(files):  # fewer files than the pool: don't load duplicates
                break
        self._prefetch()

    def files(self):
        return sorted(self.dir.glob("shard_*.npz"))

    def _prefetch(self):
        files = self.files()
        path = files[self.cursor % len(files)]
        self.cursor += 1

        def work():
            self._next = load_shard(path)
        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()

    def rotate(self):
        self._thread.join()
        if len(self.shards) >= self.size:
            self.shards.pop(0)
        self.shards.append(self._next)
        self._next = None
        self._prefetch()

    def sample(self, rng, batch):
        sizes = np.array([len(s["part"]) for s in self.shards])
        k = rng.choice(len(sizes), p=sizes / sizes.sum())
        idx = np.sort(rng.choice(sizes[k], batch, replace=False))
        return self.shards[k], idx


def class_weights(shards):
    cnt = np.zeros(25)
    for s in shards:
        cnt += np.bincount(s["part"][::8].ravel(), minlength=25)
    f = cnt / cnt.sum()
    w = 1.0 / np.sqrt(np.maximum(f, 1e-6))
    w[:N_PARTS] /= w[:N_PARTS].mean()
    w[BG] = 0.5
    return torch.tensor(w, dtype=torch.float32)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data_gen/body_corr")
    ap.add_argument("--run", default="runs/body_corr")
    ap.add_argument("--steps", type=int, default=60000)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--widths", default="16,32,64,128,192")
    ap.add_argument("--pool", type=int, default=4)
    ap.add_argument("--rotate", type=int, default=120)
    ap.add_argument("--val-every", type=int, default=1000)
    ap.add_argument("--ckpt-minutes", type=float, default=10.0)
    ap.add_argument("--max-hours", type=float, default=1e9, help="stop (with a checkpoint) after this long")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--w-side", type=float, default=1.0)
    ap.add_argument("--w-part", type=float, default=0.5)
    ap.add_argument("--w-coord", type=float, default=5.0)
    ap.add_argument("--hint-drop", type=float, default=0.15, help="probability of training without the facing hint")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    run = Path(a.run)
    run.mkdir(parents=True, exist_ok=True)
    widths = tuple(int(w) for w in a.widths.split(","))
    torch.manual_seed(a.seed)
    net = BodyCorrNet(widths, in_ch=8).to(memory_format=torch.channels_last)
    ema = copy.deepcopy(net)
    opt = torch.optim.AdamW(net.parameters(), lr=a.lr, weight_decay=1e-4)
    warm = 300

    def lr_at(step):
        if step < warm:
            return a.lr * (step + 1) / warm
        t = min((step - warm) / max(a.steps - warm, 1), 1.0)
        return a.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * t)))

    step, cursor, best = 0, 0, float("inf")
    rng = np.random.default_rng(a.seed)
    ck = run / "ckpt.pt"
    class_w = None
    if ck.exists():
        st = torch.load(ck, weights_only=False)
        net.load_state_dict(st["net"])
        ema.load_state_dict(st["ema"])
        opt.load_state_dict(st["opt"])
        step, cursor, best = st["step"], st["cursor"], st.get("best", best)
        rng.bit_generator.state = st["rng"]
        class_w = st["class_w"]
        print(f"resumed from {ck} at step {step}", flush=True)
    val = None
    vfiles = sorted((Path(a.data) / "val").glob("shard_*.npz"))
    if vfiles:
        vs = [load_shard(f) for f in vfiles]
        val = {k: np.concatenate([v[k][::2] for v in vs]) for k in vs[0]}
    pool = ShardPool(Path(a.data) / "train", a.pool, cursor)
    if class_w is None:
        class_w = class_weights(pool.shards)
    cfg = vars(a) | {"widths": widths, "params": sum(p.numel() for p in net.parameters())}
    (run / "config.json").write_text(json.dumps(cfg, indent=1))
    logf = open(run / "log.jsonl", "a")
    t_start = t_ck = time.time()
    t_log, n_img = time.time(), 0
    run_loss = np.zeros(3)
    while step < a.steps:
        views, idx = pool.sample(rng, a.batch)
        x, canon, part, fg = to_batch(views, idx, rng, hint_drop=a.hint_drop)
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        out = net(x)
        lc, ls, lp = losses(out, canon, part, fg, class_w)
        loss = a.w_coord * lc + a.w_side * ls + a.w_part * lp
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        with torch.no_grad():
            d = min(0.999, (1 + step) / (10 + step))
            for pe, pn in zip(ema.parameters(), net.parameters()):
                pe.mul_(d).add_(pn.detach(), alpha=1 - d)
            for be, bn in zip(ema.buffers(), net.buffers()):
                be.copy_(bn)
        step += 1
        n_img += a.batch
        run_loss += [lc.item(), ls.item(), lp.item()]
        if step % a.rotate == 0:
            pool.rotate()
        if step % 50 == 0:
            dt = time.time() - t_log
            rec = {"step": step, "lr": lr_at(step), "coord": run_loss[0] / 50, "side": run_loss[1] / 50,
                   "part": run_loss[2] / 50, "img_s": n_img / dt, "hours": (time.time() - t_start) / 3600}
            print(json.dumps(rec), flush=True)
            logf.write(json.dumps(rec) + "\n")
            logf.flush()
            run_loss[:] = 0
            t_log, n_img = time.time(), 0
        want_val = val is not None and (step % a.val_every == 0 or step == a.steps)
        if want_val:
            t0 = time.time()
            res = evaluate(ema, val)
            res_nohint = evaluate(ema, {k: v[::4] for k, v in val.items()}, hint=False)
            res["no_hint_train_families_mean"] = res_nohint["train_families_mean"]
            score = res["train_families_mean"]["px_err"]
            rec = {"step": step, "val": res, "val_seconds": time.time() - t0}
            print(json.dumps(rec), flush=True)
            logf.write(json.dumps(rec) + "\n")
            logf.flush()
            if score < best:
                best = score
                torch.save({"ema": ema.state_dict(), "widths": widths, "step": step, "val": res},
                           run / "best.pt")
        stop = (time.time() - t_start) / 3600 > a.max_hours
        if time.time() - t_ck > a.ckpt_minutes * 60 or step == a.steps or stop or want_val:
            tmp = run / "ckpt.tmp"
            torch.save({"net": net.state_dict(), "ema": ema.state_dict(), "opt": opt.state_dict(),
                        "step": step, "cursor": pool.cursor - 1 - len(pool.shards), "best": best,
                        "rng": rng.bit_generator.state, "class_w": class_w, "widths": widths}, tmp)
            os.replace(tmp, ck)
            t_ck = time.time()
        if stop:
            print("max hours reached; checkpoint written", flush=True)
            break


if __name__ == "__main__":
    main()
