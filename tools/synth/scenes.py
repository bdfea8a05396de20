"""Small analytic cloth scenes (sheets, tubes, cylinders) for tests and benchmarks.

Deterministic, NumPy only; units metres, y up.  Never shipped data, just geometry.
"""
from __future__ import annotations

import numpy as np


def grid_sheet(n: int, size: float, y: float = 0.0, center=(0.0, 0.0)):
    """Horizontal n x n vertex sheet of side ``size`` at height y: (verts (n*n,3), faces)."""
    u = np.linspace(-size / 2, size / 2, n)
    X, Z = np.meshgrid(u, u, indexing="ij")
    v = np.stack([X.ravel() + center[0], np.full(n * n, float(y)), Z.ravel() + center[1]], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    b, c = a + 1, a + n
    d = c + 1
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return v, f.astype(np.int64)


def tube(n_around: int, n_along: int, radius: float, x0: float, x1: float, axis: int = 0,
         center=(0.0, 0.0)):
    """Open cylindrical tube along ``axis`` (0 = x, 1 = y) from x0 to x1: (verts, faces),
    faces wound with normals pointing outward."""
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    t = np.linspace(x0, x1, n_along)
    TH, L = np.meshgrid(th, t, indexing="ij")
    c, s = radius * np.cos(TH).ravel(), radius * np.sin(TH).ravel()
    if axis == 0:
        v = np.stack([L.ravel(), c + center[0], s + center[1]], 1)
    else:
        v = np.stack([c + center[0], L.ravel(), s + center[1]], 1)
    i, j = np.meshgrid(np.arange(n_around), np.arange(n_along - 1), indexing="ij")
    a = (i * n_along + j).ravel()
    b = a + 1
    cc = (((i + 1) % n_around) * n_along + j).ravel()
    d = cc + 1
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, cc], 1)])
    return v, _orient(v, f, radial_axis=axis, center=center).astype(np.int64)


def _orient(v, f, radial_axis=None, center=(0.0, 0.0), outward=None):
    """Flip all faces if the first one points against the wanted direction (radially
    outward from the axis, or along ``outward``)."""
    n = np.cross(v[f[0, 1]] - v[f[0, 0]], v[f[0, 2]] - v[f[0, 0]])
    if outward is None:
        c = v[f[0]].mean(0)
        o = c.copy()
        o[radial_axis] = 0.0
        o[[i for i in range(3) if i != radial_axis]] -= center
        outward = o
    return f[:, ::-1] if np.dot(n, outward) < 0 else f


def capped_cylinder(radius: float, x0: float, x1: float, n_around: int = 32, n_along: int = 16,
                    axis: int = 0, center=(0.0, 0.0)):
    """Closed cylinder (tube + fan caps) along ``axis``, outward normals: (verts, faces)."""
    v, f = tube(n_around, n_along, radius, x0, x1, axis, center)
    n = len(v)
    ends = []
    for k, (xe, j) in enumerate(((x0, 0), (x1, n_along - 1))):
        c = np.zeros(3)
        c[axis] = xe
        c[[i for i in range(3) if i != axis]] = center
        ends.append(c)
    v = np.concatenate([v, np.array(ends)])
    ring0 = np.arange(n_around) * n_along
    ring1 = ring0 + n_along - 1
    nxt0, nxt1 = np.roll(ring0, -1), np.roll(ring1, -1)
    out0, out1 = np.zeros(3), np.zeros(3)
    out0[axis], out1[axis] = -1.0, 1.0
    cap0 = _orient(v, np.stack([np.full(n_around, n), nxt0, ring0], 1), outward=out0)
    cap1 = _orient(v, np.stack([np.full(n_around, n + 1), ring1, nxt1], 1), outward=out1)
    return v, np.concatenate([f, cap0, cap1]).astype(np.int64)


def icosphere(subdiv: int, radius: float, center=(0.0, 0.0, 0.0)):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=subdiv, radius=radius)
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces, np.int64)
