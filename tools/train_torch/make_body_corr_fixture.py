"""Write tests/data/body_corr_val.npz: a few small held-out bodies with per-vertex ground truth.

Seeds 4_000_000+ (never used for training or bench/), facing +z within +-30 degrees, remeshed by
vertex clustering to ~2-3k vertices so the regression test stays fast and the file small.

    OMP_NUM_THREADS=1 PYTHONPATH=. python tools/train_torch/make_body_corr_fixture.py
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
from tools.synth import bodies as synth  # noqa: E402

from sdk.body import load_default_body  # noqa: E402
from sdk.geometry import SurfaceIndex  # noqa: E402

CASES = (("plain", "walk"), ("proportions", "lift"), ("robot_prim", "stand"))


def main():
    body = load_default_body()
    index = SurfaceIndex.build(body.canonical, body.faces)
    out = {}
    for i, (fam, pose) in enumerate(CASES):
        sb = synth.make_body(body, 4_000_000 + i, fam, pose, yaw_deg=30.0)
        rm = synth.RigMesh(sb.vertices, sb.faces, np.zeros((len(sb.vertices), 24)), np.zeros((24, 3)),
                           sb.canonical, sb.part)
        if len(sb.vertices) > 3000:
            rm = synth.vertex_cluster(rm, 0.025)
        _, gt, _, _ = index.query(rm.canonical)
        out[f"b{i}_vertices"] = rm.vertices.astype(np.float32)
        out[f"b{i}_faces"] = rm.faces.astype(np.int32)
        out[f"b{i}_gt"] = gt.astype(np.float32)
        out[f"b{i}_part"] = rm.part.astype(np.uint8)
        print(fam, pose, len(rm.vertices), len(rm.faces))
    out["families"] = np.array([c[0] for c in CASES])
    p = ROOT / "tests" / "data" / "body_corr_val.npz"
    np.savez_compressed(p, **out)
    print(p, p.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
