"""DiffusionNet (Sharp et al. 2022) for garment -> proxy correspondence, written for ONNX export.

One mesh per call (no batch axis), so every tensor's first axis is the vertex count N and the
exported graph keeps N dynamic.  Spatial gradients come as fixed-K neighbour indices + weights
(see sdk/correspond/operators.py): the gradient features are a gather and two weighted sums, no
sparse tensors (which do not export).

Inputs (float32 unless noted):
    features (N, C_in)  normalised xyz + normals
    mass     (N,)       lumped vertex areas
    evals    (k,)       Laplacian eigenvalues
    evecs    (N, k)     M-orthonormal eigenvectors
    grad_idx (N, K)     int64 neighbour indices
    grad_wx  (N, K)     gradient weights (tangent e1)
    grad_wy  (N, K)     gradient weights (tangent e2)
Outputs:
    canonical (N, 3)    canonical proxy coordinate, metres
    part_logits (N, P)  logits over the proxy's body parts
    facing_logit (1,)   > 0: the garment looks turned away (faces -z); area-weighted vote of all
                        vertices, trained on garments turned by 180 degrees about y
"""
from __future__ import annotations

import math
import warnings

import torch
import torch.nn as nn


class DiffusionBlock(nn.Module):
    def __init__(self, width: int, dropout: float = 0.0, t_min: float = 1e-4, t_max: float = 0.3,
                 seed_index: int = 0):
        super().__init__()
        # learned diffusion time per channel, parametrised in log space (always positive) and
        # initialised over several orders of magnitude so some channels see far context at once
        g = torch.Generator().manual_seed(1234 + seed_index)
        self.log_t = nn.Parameter(torch.empty(width).uniform_(math.log(t_min), math.log(t_max), generator=g))
        self.A_re = nn.Linear(width, width, bias=False)
        self.A_im = nn.Linear(width, width, bias=False)
        self.mlp = nn.Sequential(
            nn.Linear(3 * width, width), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(width, width), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(width, width),
        )

    def forward(self, x, mass, evals, evecs, grad_idx, grad_wx, grad_wy):
        def grad(xd):
            # gather form (exports to ONNX): sum_j w_ij (x_j - x_i)
            diff = xd[grad_idx] - xd.unsqueeze(1)                         # (N, K, C)
            return (grad_wx.unsqueeze(2) * diff).sum(1), (grad_wy.unsqueeze(2) * diff).sum(1)
        return self._core(x, mass, evals, evecs, grad)

    def forward_sparse(self, x, mass, evals, evecs, Gx, Gy):
        """Same maths with the gradient as sparse (N,N) matrices: ~5x faster backward on CPU
        (training only; the gather form above is what gets exported)."""
        return self._core(x, mass, evals, evecs, lambda xd: (Gx @ xd, Gy @ xd))

    def _core(self, x, mass, evals, evecs, grad):
        # spectral heat diffusion: x_d = Phi exp(-lambda t) Phi^T M x
        spec = evecs.transpose(0, 1) @ (x * mass.unsqueeze(1))          # (k, C)
        coef = torch.exp(-evals.unsqueeze(1) * torch.exp(self.log_t).unsqueeze(0))  # (k, C)
        xd = evecs @ (coef * spec)                                        # (N, C)
        gx, gy = grad(xd)                                                 # tangent gradient (N, C)
        # complex-linear map (commutes with tangent-frame rotations) and its dot with the gradient:
        # invariant to the arbitrary per-vertex frame
        b_re = self.A_re(gx) - self.A_im(gy)
        b_im = self.A_re(gy) + self.A_im(gx)
        gfeat = torch.tanh(gx * b_re + gy * b_im)
        return x + self.mlp(torch.cat([x, xd, gfeat], dim=1))


class GarmentDiffusionNet(nn.Module):
    def __init__(self, c_in: int = 6, width: int = 128, n_blocks: int = 4, n_parts: int = 24,
                 dropout: float = 0.0, out_scale: float = 1.7):
        super().__init__()
        self.config = dict(c_in=c_in, width=width, n_blocks=n_blocks, n_parts=n_parts, dropout=dropout,
                           out_scale=out_scale)
        self.inp = nn.Linear(c_in, width)
        self.blocks = nn.ModuleList([DiffusionBlock(width, dropout, seed_index=i) for i in range(n_blocks)])
        self.head = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.Linear(width, 3 + n_parts))
        self.facing = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.Linear(width, 1))
        self.register_buffer("out_scale", torch.tensor(float(out_scale)))
        self.n_parts = n_parts

    def forward(self, features, mass, evals, evecs, grad_idx, grad_wx, grad_wy):
        x = self.inp(features)
        for b in self.blocks:
            x = b(x, mass, evals, evecs, grad_idx, grad_wx, grad_wy)
        return self._out(x, mass)

    def forward_sparse(self, features, mass, evals, evecs, Gx, Gy):
        x = self.inp(features)
        for b in self.blocks:
            x = b.forward_sparse(x, mass, evals, evecs, Gx, Gy)
        return self._out(x, mass)

    def _out(self, x, mass):
        y = self.head(x)
        w = (mass / mass.sum()).unsqueeze(1)
        facing = (w * self.facing(x)).sum(0)  # (1,)
        return y[:, :3] * self.out_scale, y[:, 3:], facing


def sparse_gradients(grad_idx: torch.Tensor, grad_wx: torch.Tensor, grad_wy: torch.Tensor):
    """(N,N) CSR matrices Gx, Gy equal to the gather form: G[i, idx_ij] += w_ij, G[i, i] -= sum_j w_ij."""
    N, K = grad_idx.shape
    rows = torch.arange(N).repeat_interleave(K)
    cols = grad_idx.reshape(-1).long()
    out = []
    warnings.filterwarnings("ignore", message="Sparse (CSR tensor support|invariant checks)")
    for w in (grad_wx, grad_wy):
        r = torch.cat([rows, torch.arange(N)])
        c = torch.cat([cols, torch.arange(N)])
        v = torch.cat([w.reshape(-1), -w.sum(1)])
        out.append(torch.sparse_coo_tensor(torch.stack([r, c]), v, (N, N)).coalesce().to_sparse_csr())
    return out
