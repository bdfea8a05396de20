"""Export CorrPredNet to a single-file ONNX model and check it against torch.

    OMP_NUM_THREADS=1 PYTHONPATH=. /work/main/.venv-train/bin/python export/export_body_corr.py \
        --ckpt runs/body_corr/best.pt --out sdk/models/body_corr.onnx

The model takes ``input`` (B,8,H,W) float32 (sdk.render.netinput.body_net_input; B any, H and W
multiples of 16) and returns ``coord`` (B,3,H,W), ``side`` (B,1,H,W), ``part`` (B,25,H,W).
EMA weights are exported. Parity: max |onnxruntime - torch| over all outputs must be <= 1e-4.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
from tools.train_torch.body_corr_net import BodyCorrNet  # noqa: E402

OUTPUTS = ("coord", "side", "part")
PARITY_TOL = 1e-4


def load_net(ckpt: str | None, widths=(16, 32, 64, 128, 192)):
    """EMA weights from a training checkpoint (or a seeded random init when ckpt is None)."""
    meta = {}
    if ckpt is not None:
        st = torch.load(ckpt, weights_only=False, map_location="cpu")
        widths = tuple(st["widths"])
        net = BodyCorrNet(widths)
        net.load_state_dict(st["ema"])
        meta = {"step": int(st["step"]), "val": st.get("val")}
    else:
        torch.manual_seed(0)
        net = BodyCorrNet(widths)
    return net.eval(), widths, meta


def export(net, out: Path, metadata: dict | None = None):
    import onnx

    # The legacy TorchScript exporter: same graph and parity as dynamo=True here, but ~40x faster
    # to export on this CPU (1 s vs 40 s), which keeps the parity test cheap. It writes one file.
    x = torch.zeros(2, 8, 128, 128)
    axes = {"input": {0: "batch", 2: "height", 3: "width"}}
    axes.update({o: {0: "batch", 2: "height", 3: "width"} for o in OUTPUTS})
    torch.onnx.export(net, (x,), str(out), dynamo=False, input_names=["input"], output_names=list(OUTPUTS),
                      dynamic_axes=axes, opset_version=17)
    model = onnx.load(str(out))
    for k, v in (metadata or {}).items():
        p = model.metadata_props.add()
        p.key, p.value = k, v if isinstance(v, str) else json.dumps(v)
    onnx.save(model, str(out))
    onnx.checker.check_model(str(out))
    return out


def parity(net, onnx_path: Path, inputs: np.ndarray) -> float:
    """max |ORT - torch| over all outputs for inputs (B,8,H,W) float32."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = sess.run(list(OUTPUTS), {"input": inputs.astype(np.float32)})
    with torch.no_grad():
        ref = [t.numpy() for t in net(torch.from_numpy(inputs.astype(np.float32)))]
    return float(max(np.abs(g - r).max() for g, r in zip(got, ref)))


def sample_inputs(n=3, size=128, seed=0) -> np.ndarray:
    """Real renders of synthetic bodies (so the parity check sees realistic activations)."""
    from tools.synth import bodies as synth
    from sdk.body import load_default_body
    from sdk.render import Renderer
    from sdk.render.netinput import body_net_input

    body = load_default_body()
    with Renderer() as r:
        sb = synth.make_body(body, seed, "plain")
        cams = synth.random_cameras(sb.vertices, np.random.default_rng(seed), n)
        g = r.render(sb.vertices, sb.faces, cams, size)
        return body_net_input(g, cams)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default=None, help="training checkpoint (best.pt / ckpt.pt); random init if omitted")
    ap.add_argument("--out", default=str(ROOT / "sdk" / "models" / "body_corr.onnx"))
    ap.add_argument("--metrics", default=None, help="JSON file of metrics to embed as metadata")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    net, widths, meta = load_net(a.ckpt)
    md = {"producer": "export/export_body_corr.py", "widths": list(widths), "input_channels": "mask,depth,nx,ny,nz,left_x,left_y,left_z",
          "outputs": "coord(|x|,y,z)/height, side logit (x>0), part logits (24 sided SMPL parts + bg)",
          "train_step": meta.get("step", 0), "train_resolution": 128}
    if a.metrics:
        md["metrics"] = json.loads(Path(a.metrics).read_text())
    out = export(net, Path(a.out), md)
    x = sample_inputs(3, 128)
    d1 = parity(net, out, x)
    d2 = parity(net, out, sample_inputs(1, 96, seed=1))  # other batch and size: dynamic axes work
    print(json.dumps({"onnx": str(out), "bytes": out.stat().st_size, "parity_max_abs_128": d1,
                      "parity_max_abs_96": d2, "tol": PARITY_TOL}))
    if max(d1, d2) > PARITY_TOL:
        raise SystemExit(f"parity check failed: {max(d1, d2)} > {PARITY_TOL}")


if __name__ == "__main__":
    main()
