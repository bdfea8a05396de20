"""Export the trained garment -> proxy DiffusionNet to ONNX and check parity with torch.

    .venv-train/bin/python export/export_garment_corr.py --ckpt runs/garment_corr/ckpt_best.pt \
        --out sdk/models/garment_corr.onnx --check data_gen/garments/val

The graph has a dynamic vertex count N (k eigenpairs and K gradient neighbours are fixed by the
model), is written as a single file (no external data), and carries its configuration in the
ONNX metadata (``luiviton_config``: k_eig, n_neighbors, nominal height, part names, training
record).  Parity: max |torch - onnxruntime| over the check meshes must be <= 1e-4 for the
canonical output (metres) and the part probabilities (softmax of the logits; raw logit
differences are reported too); the script exits non-zero otherwise.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

import numpy as np
import torch

from tools.train_torch.diffusion_net import GarmentDiffusionNet

INPUT_NAMES = ["features", "mass", "evals", "evecs", "grad_idx", "grad_wx", "grad_wy"]
OUTPUT_NAMES = ["canonical", "part_logits", "facing_logit"]


def load_model(ckpt_path: str) -> tuple[GarmentDiffusionNet, dict]:
    ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    net = GarmentDiffusionNet(**ck["config"])
    net.load_state_dict(ck["model"])
    net.eval()
    return net, ck


def dummy_inputs(n: int, k: int, K: int, c_in: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(n, c_in, generator=g), torch.rand(n, generator=g) / n,
            torch.linspace(0, 3000, k), torch.randn(n, k, generator=g) / n**0.5,
            torch.randint(0, n, (n, K), generator=g), torch.randn(n, K, generator=g),
            torch.randn(n, K, generator=g))


def export(net: GarmentDiffusionNet, out: str, k: int, K: int, meta: dict) -> None:
    import onnx

    args = dummy_inputs(500, k, K, net.config["c_in"])
    N = torch.export.Dim("N", min=4)
    dyn = {"features": {0: N}, "mass": {0: N}, "evals": None, "evecs": {0: N}, "grad_idx": {0: N},
           "grad_wx": {0: N}, "grad_wy": {0: N}}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tmp = out + ".tmp"
    torch.onnx.export(net, args, tmp, input_names=INPUT_NAMES, output_names=OUTPUT_NAMES,
                      dynamic_shapes=dyn, dynamo=True, external_data=False, opset_version=18)
    m = onnx.load(tmp)
    del m.metadata_props[:]
    p = m.metadata_props.add()
    p.key, p.value = "luiviton_config", json.dumps(meta, sort_keys=True)
    onnx.save(m, tmp)
    os.replace(tmp, out)


def parity(net: GarmentDiffusionNet, onnx_path: str, shard_files: list[str], k_eig: int) -> dict:
    import onnxruntime as ort
    from tools.train_torch import train_garment_corr as T
    from sdk.body import load_default_body

    body = load_default_body()
    swap = T.part_swap_map(body.joint_names)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
    worst_c, worst_l, worst_p, worst_f, rows = 0.0, 0.0, 0.0, 0.0, []
    for f in shard_files:
        s = T.load_shard(f)
        t, _ = T.to_tensors(s, None, swap, augment=False, k_eig=k_eig)
        with torch.no_grad():
            c_t, l_t, f_t = net(*[t[n] for n in INPUT_NAMES])
        feeds = {n: t[n].numpy() for n in INPUT_NAMES}
        t0 = time.perf_counter()
        c_o, l_o, f_o = sess.run(OUTPUT_NAMES, feeds)
        dt = time.perf_counter() - t0
        dc = float(np.abs(c_o - c_t.numpy()).max())
        dl = float(np.abs(l_o - l_t.numpy()).max())
        dp = float(np.abs(_softmax(l_o) - _softmax(l_t.numpy())).max())
        df = float(np.abs(f_o - f_t.numpy()).max())
        worst_f = max(worst_f, df)
        worst_c, worst_l, worst_p = max(worst_c, dc), max(worst_l, dl), max(worst_p, dp)
        rows.append(dict(file=os.path.basename(f), n=int(t["features"].shape[0]), max_diff_canonical=dc,
                         max_diff_logits=dl, max_diff_part_prob=dp, max_diff_facing=df,
                         max_abs_logit=float(np.abs(l_o).max()), ort_seconds=dt))
    return dict(max_diff_canonical=worst_c, max_diff_logits=worst_l, max_diff_part_prob=worst_p,
                max_diff_facing=worst_f, meshes=rows)


def _softmax(z):
    z = z - z.max(1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(1, keepdims=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default="runs/garment_corr/ckpt_best.pt")
    ap.add_argument("--out", default="sdk/models/garment_corr.onnx")
    ap.add_argument("--check", default="data_gen/garments/val", help="folder of shards for the parity check")
    ap.add_argument("--n-check", type=int, default=3)
    ap.add_argument("--k-eig", type=int, default=None, help="default: the checkpoint's k_eig")
    ap.add_argument("--n-neighbors", type=int, default=8)
    ap.add_argument("--tol", type=float, default=1e-4)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    from sdk.body import load_default_body
    from sdk.correspond.features import NOMINAL_HEIGHT

    net, ck = load_model(a.ckpt)
    a.k_eig = a.k_eig or int(ck.get("k_eig", 128))
    body = load_default_body()
    meta = dict(model="GarmentDiffusionNet", config=net.config, k_eig=a.k_eig, n_neighbors=a.n_neighbors,
                nominal_height=NOMINAL_HEIGHT, part_names=list(body.joint_names), inputs=INPUT_NAMES,
                outputs=OUTPUT_NAMES, canonical_units="m (proxy body canonical frame)",
                trained_steps=int(ck.get("step", 0)), trained_epochs=int(ck.get("epoch", 0)),
                val_mee=float(ck.get("best", float("nan"))), checkpoint=os.path.basename(a.ckpt))
    export(net, a.out, a.k_eig, a.n_neighbors, meta)
    size = os.path.getsize(a.out)
    files = sorted(glob.glob(os.path.join(a.check, "*.npz")))[: a.n_check]
    rep = parity(net, a.out, files, a.k_eig) if files else dict(max_diff_canonical=None, meshes=[])
    rep.update(onnx=a.out, bytes=size, step=meta["trained_steps"])
    print(json.dumps(rep, indent=1))
    # canonical output in metres and part probabilities: absolute tolerance; raw logits reach tens,
    # so float32 rounding alone exceeds 1e-4 there and they are reported, not gated
    if files and (rep["max_diff_canonical"] > a.tol or rep["max_diff_part_prob"] > a.tol
                  or rep["max_diff_facing"] > a.tol):
        print(f"PARITY FAILED: canonical or part probabilities differ by > {a.tol}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
