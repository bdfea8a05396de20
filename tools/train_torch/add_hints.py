"""Add the facing hint ('left', (n,3) f32) to shards written before gen_data stored it.

Re-creates each view's body root rotation and cameras from its seed (make_body and
random_cameras are deterministic) and writes shard_XXXX.left.npy beside the shard.

    OMP_NUM_THREADS=1 PYTHONPATH=. python tools/train_torch/add_hints.py data_gen/body_corr/train
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from tools.synth import bodies as synth  # noqa: E402

from sdk.body import load_default_body  # noqa: E402
from sdk.render.netinput import left_in_cameras  # noqa: E402


def main(d):
    import json

    from sdk.render import Renderer
    split = json.loads((Path(d) / "meta.json").read_text())["split"]
    body = load_default_body()
    renderer = Renderer()
    for p in sorted(Path(d).glob("shard_*.npz")):
        side = p.with_suffix(".left.npy")
        with np.load(p) as z:
            if "left" in z.files or side.exists():
                continue
            seeds, fam, part = z["body_seed"], z["family"], z["part"]
        out = np.zeros((len(seeds), 3), np.float32)
        for k, s in enumerate(np.unique(seeds)):
            idx = np.nonzero(seeds == s)[0]
            # train shards drew the family inside make_body: pass it only for val shards
            sb = synth.make_body(body, int(s), None if split == "train" else synth.FAMILIES[int(fam[idx[0]])])
            assert synth.FAMILIES.index(sb.family) == fam[idx[0]], f"{p.name}: seed {s} does not reproduce"
            rng = np.random.default_rng(int(s) + 7919)
            if k == 0:  # determinism check: the re-rendered labels equal the stored ones
                d2 = synth.render_training_views(renderer, sb, np.random.default_rng(int(s) + 7919), len(idx),
                                                 part.shape[-1], body.height)
                same = (d2["part"] == part[idx]).mean()
                assert same > 0.99, f"{p.name}: seed {s} re-renders differently ({same:.3f})"
            cams = synth.random_cameras(sb.vertices, rng, len(idx))
            out[idx] = left_in_cameras(cams, Rotation.from_rotvec(sb.info["root"]).apply([1.0, 0.0, 0.0]))
        np.save(side, out)
        print(p.name, len(seeds), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
