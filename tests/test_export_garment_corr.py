"""Torch -> ONNX export of the garment DiffusionNet: parity and dynamic N (needs the training env).

Skipped without torch; also runnable as a script: PYTHONPATH=. python tests/test_export_garment_corr.py
"""
import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")
pytest.importorskip("onnxscript")


def _mesh(n_side):
    import trimesh

    m = trimesh.creation.icosphere(n_side)
    v = np.asarray(m.vertices) * np.array([0.2, 0.5, 0.15])
    return v, np.asarray(m.faces)


def test_export_parity_dynamic_n(tmp_path):
    import onnxruntime as ort
    from tools.train_torch.diffusion_net import GarmentDiffusionNet, sparse_gradients
    from export.export_garment_corr import INPUT_NAMES, OUTPUT_NAMES, export

    from sdk.correspond.features import input_features, normalize_positions
    from sdk.correspond.operators import OperatorOptions, compute_operators

    torch.manual_seed(0)
    net = GarmentDiffusionNet(width=32, n_blocks=2).eval()
    path = str(tmp_path / "gc.onnx")
    export(net, path, k=32, K=8, meta={"k_eig": 32, "n_neighbors": 8})
    assert not os.path.exists(path + ".data")  # single file
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    for n_side in (2, 3):  # two vertex counts through the same graph
        v, f = _mesh(n_side)
        xn, _, _ = normalize_positions(v)
        ops = compute_operators(xn, f, OperatorOptions(k_eig=32))
        feeds = dict(features=input_features(xn, ops.normals), mass=ops.mass.astype(np.float32),
                     evals=ops.evals.astype(np.float32), evecs=ops.evecs.astype(np.float32),
                     grad_idx=ops.grad_idx, grad_wx=ops.grad_wx.astype(np.float32),
                     grad_wy=ops.grad_wy.astype(np.float32))
        t = {k: torch.from_numpy(feeds[k]) for k in INPUT_NAMES}
        with torch.no_grad():
            c_t, l_t, f_t = net(*[t[k] for k in INPUT_NAMES])
            Gx, Gy = sparse_gradients(t["grad_idx"], t["grad_wx"], t["grad_wy"])
            c_s, _, _ = net.forward_sparse(t["features"], t["mass"], t["evals"], t["evecs"], Gx, Gy)
        c_o, l_o, f_o = sess.run(list(OUTPUT_NAMES), feeds)
        assert c_o.shape == (len(v), 3)
        assert np.abs(c_o - c_t.numpy()).max() <= 1e-4
        assert np.abs(l_o - l_t.numpy()).max() <= 1e-4
        assert f_o.shape == (1,) and abs(float(f_o[0]) - float(f_t[0])) <= 1e-4
        # the sparse training path computes the same function as the exported gather path
        assert np.abs(c_s.numpy() - c_t.numpy()).max() <= 1e-4


if __name__ == "__main__":
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        test_export_parity_dynamic_n(Path(d))
    print("export parity OK")
