"""Network inputs from geometry renders: the one definition shared by training data and runtime."""
from __future__ import annotations

import numpy as np

from .cameras import Cameras
from .multiview import GeometryRender

#: channel order of the body-correspondence network input
INPUT_CHANNELS = ("mask", "depth", "nx", "ny", "nz", "left_x", "left_y", "left_z")
#: the character's left in world space by the SDK convention (facing +z, +x = left)
WORLD_LEFT = (1.0, 0.0, 0.0)


def relative_depth(render: GeometryRender, cams: Cameras) -> np.ndarray:
    """(n,H,W) f32 depth relative to the rig centre in units of the rig radius, positive
    towards the camera (about [-1, 1] on the mesh), 0 on background."""
    centre_dist = np.einsum("ni,ni->n", cams.center[None] - cams.eyes, cams.forward)
    d = (centre_dist[:, None, None] - render.depth) / cams.radius
    return np.where(render.mask, d, 0.0).astype(np.float32)


def left_in_cameras(cams: Cameras, left_world=WORLD_LEFT) -> np.ndarray:
    """(n,3) the character's left direction expressed in each camera's frame."""
    l = np.asarray(left_world, np.float64)
    return np.einsum("nij,j->ni", cams.view[:, :3, :3], l / np.linalg.norm(l))


def body_net_input(render: GeometryRender, cams: Cameras, left_world=WORLD_LEFT) -> np.ndarray:
    """(n,8,H,W) f32: foreground mask, relative depth, camera-space normal (facing the camera),
    and the facing hint: the character's left direction in camera space as three constant
    planes (the SDK's convention says characters face +z, so left = world +x). ``left_world``
    None gives zero planes (no hint); the network was trained with and without it."""
    m = render.mask.astype(np.float32)
    d = relative_depth(render, cams)
    nrm = np.where(render.mask[..., None], render.normals, 0.0).astype(np.float32)
    n, h, w = m.shape
    hint = np.zeros((n, 3, h, w), np.float32)
    if left_world is not None:
        hint += left_in_cameras(cams, left_world).astype(np.float32)[:, :, None, None]
    return np.concatenate([m[:, None], d[:, None], nrm.transpose(0, 3, 1, 2), hint], axis=1)
