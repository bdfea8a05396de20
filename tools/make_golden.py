"""Make the models' golden files and refresh their records (run after exporting a new model).

    PYTHONPATH=. .venv/bin/python tools/make_golden.py            # all models
    PYTHONPATH=. .venv/bin/python tools/make_golden.py body_corr  # one

For each model: a small, real input batch (a 424-vertex mesh from tests/data/body_corr_val.npz:
its garment-network features and spectral operators; two 32x32 renders for the body network),
the shipped model's outputs on it, written to sdk/models/golden/<name>.npz (``in.*`` /
``out.*`` arrays, ~0.1-0.3 MB), and the model file's sha256 and size written into
sdk/models/models.json. `luiviton models verify` then checks any copy of the SDK (or a
re-exported model in $LUIVITON_MODELS) against these outputs.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from sdk.models import GOLDEN_DIR, MANIFEST, file_sha256, manifest, session_class, shipped_path

MESH = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "body_corr_val.npz")


def _mesh():
    with np.load(MESH) as d:
        return d["b2_vertices"].astype(np.float64), d["b2_faces"].astype(np.int64)


def garment_inputs(model) -> dict:
    from sdk.correspond.features import input_features, normalize_positions
    from sdk.correspond.operators import OperatorOptions, compute_operators

    v, f = _mesh()
    xn, _, _ = normalize_positions(v)
    ops = compute_operators(xn, f, OperatorOptions(k_eig=model.k_eig, n_neighbors=model.n_neighbors))
    return model.feeds(input_features(xn, ops.normals), ops)


def body_inputs(model) -> dict:
    from sdk.render import Renderer, fit_rig
    from sdk.render.netinput import body_net_input

    v, f = _mesh()
    cams = fit_rig(v, 2, (0.0,), orthographic_proj=True, tight=True, margin=1.05)
    r = Renderer()
    try:
        g = r.render(v, f, cams, 32)
    finally:
        r.release()
    return {"input": body_net_input(g, cams).astype(np.float32)}


INPUTS = {"garment_corr": garment_inputs, "body_corr": body_inputs}


def main(names) -> None:
    doc = json.load(open(MANIFEST, encoding="utf-8"))
    os.makedirs(GOLDEN_DIR, exist_ok=True)
    for name in names:
        path = shipped_path(name)
        rec = doc["models"][name]
        rec["sha256"], rec["size_bytes"] = file_sha256(path), os.path.getsize(path)
        json.dump(doc, open(MANIFEST, "w", encoding="utf-8"), indent=1)   # the session checks it
        model = session_class(name)(path, threads=1)
        ins = INPUTS[name](model)
        outs = model.run_feeds(ins)
        out = os.path.join(GOLDEN_DIR, f"{name}.npz")
        np.savez_compressed(out, **{f"in.{k}": v for k, v in ins.items()}, **{f"out.{k}": v for k, v in outs.items()})
        print(f"{name}: {out} ({os.path.getsize(out) / 1e3:.0f} kB), sha256 {rec['sha256'][:16]}...")


if __name__ == "__main__":
    main(sys.argv[1:] or list(manifest()))
