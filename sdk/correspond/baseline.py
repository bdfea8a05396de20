"""Nearest-point correspondences to the proxy: the simplest method a user would try.

Used as the benchmark baseline for both correspondence networks, and as the pipeline's
*named fallback* when a network file is missing (the result then says so). No learning: the
rest proxy is placed in the mesh's frame and every vertex takes its closest proxy point.
"""
from __future__ import annotations

import numpy as np

from ..geometry import SurfaceIndex


def place_rest_proxy_on_floor(body, floor_y: float = 0.0, centre_xz=(0.0, 0.0)) -> np.ndarray:
    """(V,3) rest proxy translated so its soles are at ``floor_y`` and its pelvis at centre_xz."""
    v = body.v_template.copy()
    v[:, 1] += floor_y - float(body.floor_y)
    v[:, 0] += centre_xz[0]
    v[:, 2] += centre_xz[1]
    return v


def garment_nearest_proxy(garment_vertices: np.ndarray, body):
    """Garment vertices (N,3) → closest points on the rest proxy standing on y=0, centred on the
    garment in x and z (garments are commonly authored around a wearer standing on the floor).

    Returns (face (N,), bary (N,3)).
    """
    g = np.asarray(garment_vertices, np.float64)
    c = 0.5 * (g.min(0) + g.max(0))
    v = place_rest_proxy_on_floor(body, 0.0, (c[0], c[2]))
    _, _, f, b = SurfaceIndex.build(v, body.faces).query(g)
    return f, b


def character_nearest_proxy(char_vertices: np.ndarray, body):
    """Character vertices (N,3) → closest points on the rest proxy scaled to the character's
    height and centred on its bounding box. Returns (face (N,), bary (N,3))."""
    c = np.asarray(char_vertices, np.float64)
    lo, hi = c.min(0), c.max(0)
    v = body.v_template
    vlo, vhi = v.min(0), v.max(0)
    s = (hi[1] - lo[1]) / (vhi[1] - vlo[1])
    v = (v - 0.5 * (vlo + vhi)) * s + 0.5 * (lo + hi)
    _, _, f, b = SurfaceIndex.build(v, body.faces).query(c)
    return f, b
