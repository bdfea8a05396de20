"""Camera batches and rigs for the multi-view renderer.

Conventions (OpenGL): camera space has x right, y up and looks down -z; the depth of a point
is its distance along the viewing axis, ``-z_cam`` (metres, > 0 in front of the camera).
Image row 0 is the top row; pixel (row i, col j) has its centre at
NDC ``x = (j + 0.5) / W * 2 - 1``, ``y = 1 - (i + 0.5) / H * 2``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import OptionsError


@dataclass(frozen=True)
class Cameras:
    """A batch of n cameras sharing one projection kind.

    view:  (n,4,4) f64 world -> camera transforms (rigid).
    proj:  (n,4,4) f64 camera -> clip (OpenGL convention, NDC z in [-1,1]).
    orthographic: True for orthographic projections, False for perspective.
    near, far: (n,) f64 clip distances in metres.
    center: (3,) f64 the point the rig looks at (metres, world).
    radius: float, the radius of the sphere the rig was fitted to (metres); used to
        normalise depth for the networks.
    """

    view: np.ndarray
    proj: np.ndarray
    orthographic: bool
    near: np.ndarray
    far: np.ndarray
    center: np.ndarray
    radius: float

    def __len__(self) -> int:
        return int(self.view.shape[0])

    @property
    def eyes(self) -> np.ndarray:
        """(n,3) camera centres in world space (for orthographic cameras: a point on the axis)."""
        rot = self.view[:, :3, :3]
        t = self.view[:, :3, 3]
        return -np.einsum("nji,nj->ni", rot, t)

    @property
    def forward(self) -> np.ndarray:
        """(n,3) unit viewing directions in world space (camera -z)."""
        return -self.view[:, 2, :3]

    def subset(self, idx) -> "Cameras":
        idx = np.atleast_1d(np.asarray(idx))
        return Cameras(self.view[idx], self.proj[idx], self.orthographic, self.near[idx],
                       self.far[idx], self.center, self.radius)


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World -> camera (4,4) for a camera at ``eye`` looking at ``target`` with ``up`` roughly up."""
    eye = np.asarray(eye, np.float64)
    f = np.asarray(target, np.float64) - eye
    f /= np.linalg.norm(f)
    up = np.asarray(up, np.float64)
    if abs(np.dot(f, up)) > 0.999:  # looking straight up/down: any perpendicular up works
        up = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def orthographic(half_w: float, half_h: float, near: float, far: float) -> np.ndarray:
    """Camera -> clip (4,4) for a box [-half_w, half_w] x [-half_h, half_h] x [near, far]."""
    p = np.zeros((4, 4))
    p[0, 0] = 1.0 / half_w
    p[1, 1] = 1.0 / half_h
    p[2, 2] = -2.0 / (far - near)
    p[2, 3] = -(far + near) / (far - near)
    p[3, 3] = 1.0
    return p


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """Camera -> clip (4,4); ``aspect`` = width / height."""
    f = 1.0 / np.tan(np.radians(fov_y_deg) / 2.0)
    p = np.zeros((4, 4))
    p[0, 0] = f / aspect
    p[1, 1] = f
    p[2, 2] = (far + near) / (near - far)
    p[2, 3] = 2.0 * far * near / (near - far)
    p[3, 2] = -1.0
    return p


def fit_rig(vertices: np.ndarray, n_azimuth: int = 8, elevations_deg=(0.0,), *,
            orthographic_proj: bool = True, fov_deg: float = 35.0, margin: float = 1.05,
            azimuth_offset_deg: float = 0.0, aspect: float = 1.0, tight: bool = False) -> Cameras:
    """Cameras on azimuth rings around a mesh, fitted to its bounding box.

    vertices: (N,3) metres, y-up. One ring of ``n_azimuth`` cameras per elevation (degrees,
    positive looks down from above). Azimuth 0 looks at the character's front (camera on +z).
    The rig looks at the bounding-box centre; the fitted sphere is the box's circumscribed
    sphere, so every view sees the whole mesh at the same scale. ``tight`` (orthographic only)
    instead frames each view around the mesh's projected extent (more pixels on the mesh; the
    scale then differs between views; depth stays relative to the box's sphere).
    """
    v = np.asarray(vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0 or not np.isfinite(v).all():
        raise OptionsError("fit_rig: vertices must be a non-empty finite (N,3) array")
    if n_azimuth < 1 or len(elevations_deg) < 1:
        raise OptionsError("fit_rig: need at least one azimuth and one elevation")
    lo, hi = v.min(0), v.max(0)
    center = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6) * margin
    az = np.radians(azimuth_offset_deg + 360.0 * np.arange(n_azimuth) / n_azimuth)
    views, projs, nears, fars = [], [], [], []
    if orthographic_proj:
        dist = 3.0 * radius
    else:
        dist = radius / np.sin(np.radians(fov_deg) / 2.0)
    for el in np.radians(np.asarray(elevations_deg, np.float64)):
        for a in az:
            d = np.array([np.sin(a) * np.cos(el), np.sin(el), np.cos(a) * np.cos(el)])
            view = look_at(center + dist * d, center)
            half = radius
            if tight and orthographic_proj:
                cam = v @ view[:3, :3].T + view[:3, 3]
                clo, chi = cam[:, :2].min(0), cam[:, :2].max(0)
                mid = 0.5 * (clo + chi)
                half = max(0.5 * (chi[0] - clo[0]) / aspect, 0.5 * (chi[1] - clo[1]), 1e-6) * margin
                shift = view[0, :3] * mid[0] + view[1, :3] * mid[1]
                view = look_at(center + dist * d + shift, center + shift)
            views.append(view)
            near, far = dist - radius * 1.01, dist + radius * 1.01
            near = max(near, 1e-3 * radius)
            if orthographic_proj:
                projs.append(orthographic(half * aspect, half, near, far))
            else:
                projs.append(perspective(fov_deg, aspect, near, far))
            nears.append(near)
            fars.append(far)
    return Cameras(np.stack(views), np.stack(projs), bool(orthographic_proj),
                   np.asarray(nears), np.asarray(fars), center, float(radius))


def project(cams: Cameras, points: np.ndarray, height: int, width: int):
    """Project world points into every view.

    points: (N,3). Returns (pix (n,N,2) f64 [col, row] continuous pixel coordinates with
    pixel centres at +0.5, depth (n,N) f64 metres along the viewing axis, cam (n,N,3) camera-
    space positions).
    """
    p = np.asarray(points, np.float64)
    cam = np.einsum("nij,kj->nki", cams.view[:, :3, :3], p) + cams.view[:, None, :3, 3]
    hom = np.concatenate([cam, np.ones(cam.shape[:2] + (1,))], axis=-1)
    clip = np.einsum("nij,nkj->nki", cams.proj, hom)
    ndc = clip[..., :2] / clip[..., 3:4]
    col = (ndc[..., 0] + 1.0) * 0.5 * width
    row = (1.0 - ndc[..., 1]) * 0.5 * height
    return np.stack([col, row], axis=-1), -cam[..., 2], cam
