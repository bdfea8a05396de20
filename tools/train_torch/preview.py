"""Quick PIL previews of meshes (orthographic, painter's algorithm, flat shading) for eyeballing data."""
from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

PART_COLORS = (np.random.default_rng(3).uniform(60, 255, (32, 3))).astype(int)


def render(vertices, faces, colors=None, view="front", size=512, bbox=None) -> Image.Image:
    """vertices (N,3), faces (F,3); colors (N,3) 0-255 or None (shading only). view: front/side/back/top."""
    v = np.asarray(vertices, float)
    R = {"front": np.eye(3), "back": np.diag([-1, 1, -1.0]),
         "side": np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0.0]]),
         "top": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])}[view]
    p = v @ R.T
    lo, hi = (p[:, :2].min(0), p[:, :2].max(0)) if bbox is None else bbox
    sc = (size - 20) / max(hi - lo)
    xy = (p[:, :2] - lo) * sc + 10
    xy[:, 1] = size - xy[:, 1]
    f = np.asarray(faces)
    n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    shade = 0.35 + 0.65 * np.abs(n[:, 2])
    order = np.argsort(p[f].mean(1)[:, 2])
    img = Image.new("RGB", (size, size), (255, 255, 255))
    d = ImageDraw.Draw(img)
    base = np.full((len(f), 3), 200.0) if colors is None else np.asarray(colors, float)[f].mean(1)
    col = (base * shade[:, None]).clip(0, 255).astype(int)
    for i in order:
        d.polygon([tuple(xy[j]) for j in f[i]], fill=tuple(col[i]))
    return img


def sheet(images) -> Image.Image:
    w = sum(im.width for im in images)
    h = max(im.height for im in images)
    out = Image.new("RGB", (w, h), (255, 255, 255))
    x = 0
    for im in images:
        out.paste(im, (x, 0))
        x += im.width
    return out
