"""Write the small held-out garments bundled for tests/test_garment_corr.py.

    PYTHONPATH=. .venv/bin/python tools/train_torch/make_corr_fixtures.py

Seeds 9_500_000 + i are used by no dataset split (train: 1_000_000+, val: 9_000_000+), and
two of the three categories are never trained on.  ~2k vertices each, float32, < 1 MB in all.
"""
from __future__ import annotations

import os

import numpy as np

from tools.synth import garments as gs  # noqa: E402

from sdk.body import load_default_body  # noqa: E402

FIXTURES = (("tshirt", 9_500_000), ("tank", 9_500_001), ("skirt_flared", 9_500_002))
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "data",
                   "garment_corr_fixtures.npz")


def main():
    body = load_default_body()
    arrays = {}
    for i, (cat, seed) in enumerate(FIXTURES):
        # welded seams, no pockets: the fixture tests accuracy, not robustness variants
        g = gs.generate_garment(body, seed, category=cat, n_vertices=2000,
                                overrides=dict(flatten=0.0, pockets=False, tsplit=False, flip=False))
        arrays[f"g{i}_vertices"] = g.vertices.astype(np.float32)
        arrays[f"g{i}_faces"] = g.faces.astype(np.int32)
        arrays[f"g{i}_canonical"] = g.canonical.astype(np.float32)
        arrays[f"g{i}_category"] = np.array(cat)
        arrays[f"g{i}_seed"] = np.array(seed)
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    np.savez_compressed(OUT, n=np.array(len(FIXTURES)), **arrays)
    print(OUT, os.path.getsize(OUT), "bytes")


if __name__ == "__main__":
    main()
