"""CorrPredNet: per-pixel canonical proxy coordinate, side and sided part from depth + normals.

Input  (B,8,H,W): mask, relative depth, camera-space normal, facing hint (the character's left
direction in camera space, constant planes; zero = no hint) -- sdk.render.netinput.body_net_input;
H and W multiples of 16.
Outputs:
  coord (B,3,H,W): mirror-invariant canonical coordinate (|x|, y, z) / proxy height. Left and
      right limbs look the same locally; regressing |x| keeps the regression from averaging the
      two sides, and the side is decided by a classifier instead.
  side  (B,1,H,W): logit of "on the character's left" (canonical x > 0).
  part  (B,25,H,W): logits of the 24 sided SMPL parts + background (index 24).

The side needs context from the whole figure (which way the torso faces), so the 8x8 bottleneck
has self-attention over all positions with coordinate channels, plus a global pooling branch.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

N_PARTS = 24
BG = 24


def _cbr(cin, cout, stride=1):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout),
                         nn.ReLU(inplace=True))


class Block(nn.Module):
    """Two 3x3 conv-BN-ReLU with a residual (1x1 projection when widths differ)."""

    def __init__(self, cin, cout):
        super().__init__()
        self.c1 = _cbr(cin, cout)
        self.c2 = nn.Sequential(nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout))
        self.skip = nn.Identity() if cin == cout else nn.Sequential(
            nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        return F.relu(self.c2(self.c1(x)) + self.skip(x))


def coord_channels(x: torch.Tensor) -> torch.Tensor:
    """(B,2,h,w) normalised pixel coordinates in [-1, 1] (x right, y down)."""
    b, _, h, w = x.shape
    ys = (torch.arange(h, dtype=x.dtype, device=x.device) + 0.5) * (2.0 / h) - 1.0
    xs = (torch.arange(w, dtype=x.dtype, device=x.device) + 0.5) * (2.0 / w) - 1.0
    gy = ys.view(1, 1, h, 1).expand(b, 1, h, w)
    gx = xs.view(1, 1, 1, w).expand(b, 1, h, w)
    return torch.cat([gx, gy], 1)


class GlobalContext(nn.Module):
    """Transformer block over the bottleneck positions + a pooled global vector."""

    def __init__(self, c, heads=4):
        super().__init__()
        self.heads = heads
        self.inp = nn.Conv2d(c + 2, c, 1)
        self.norm1 = nn.GroupNorm(1, c)
        self.qkv = nn.Conv2d(c, 3 * c, 1)
        self.proj = nn.Conv2d(c, c, 1)
        self.norm2 = nn.GroupNorm(1, c)
        self.mlp = nn.Sequential(nn.Conv2d(c, 2 * c, 1), nn.GELU(), nn.Conv2d(2 * c, c, 1))
        self.pool = nn.Sequential(nn.Linear(c, c), nn.ReLU(inplace=True), nn.Linear(c, c))

    def forward(self, x):
        b, c, h, w = x.shape
        x = self.inp(torch.cat([x, coord_channels(x)], 1))
        q, k, v = self.qkv(self.norm1(x)).reshape(b, 3, self.heads, c // self.heads, h * w).unbind(1)
        att = torch.softmax(torch.einsum("bhdn,bhdm->bhnm", q, k) * (c // self.heads) ** -0.5, dim=-1)
        y = torch.einsum("bhnm,bhdm->bhdn", att, v).reshape(b, c, h, w)
        x = x + self.proj(y)
        x = x + self.mlp(self.norm2(x))
        g = self.pool(x.mean(dim=(2, 3)))
        return x + g[:, :, None, None]


class BodyCorrNet(nn.Module):
    def __init__(self, widths=(16, 32, 64, 128, 192), in_ch=8):
        super().__init__()
        w = widths
        # full resolution is the expensive part on CPU: one conv in, one conv out
        self.stem = _cbr(in_ch, w[0])
        self.down = nn.ModuleList([nn.Sequential(_cbr(w[i], w[i + 1], stride=2), Block(w[i + 1], w[i + 1]))
                                   for i in range(len(w) - 1)])
        self.ctx = GlobalContext(w[-1])
        self.up = nn.ModuleList([Block(w[i + 1] + w[i], w[i]) if i > 0 else _cbr(w[1] + w[0], w[0])
                                 for i in reversed(range(len(w) - 1))])
        self.head = nn.Conv2d(w[0], 3 + 1 + N_PARTS + 1, 1)

    def forward(self, x):
        skips = []
        h = self.stem(x)
        for d in self.down:
            skips.append(h)
            h = d(h)
        h = self.ctx(h)
        for u in self.up:
            s = skips.pop()
            h = F.interpolate(h, size=s.shape[-2:], mode="bilinear", align_corners=False)
            h = u(torch.cat([h, s], 1))
        out = self.head(h)
        return out[:, :3], out[:, 3:4], out[:, 4:]
