"""Network inputs from geometry renders: the one definition shared by training data and runtime."""
from __future__ import annotations

import numpy as np

from .cameras import Cameras
from .multiview import GeometryRender

#: channel order of the body-correspondence network input
INPUT_CHANNELS = ("mask", "depth", "nx", "ny", "nz")


def relative_depth(render: GeometryRender, cams: Cameras) -> np.ndarray:
    """(n,H,W) f32 depth relative to the rig centre in units of the rig radius, positive
    towards the camera (about [-1, 1] on the mesh), 0 on background."""
    centre_dist = np.einsum("ni,ni->n", cams.center[None] - cams.eyes, cams.forward)
    d = (centre_dist[:, None, None] - render.depth) / cams.radius
    return np.where(render.mask, d, 0.0).astype(np.float32)


def body_net_input(render: GeometryRender, cams: Cameras) -> np.ndarray:
    """(n,5,H,W) f32: foreground mask, relative depth, camera-space normal (facing the camera)."""
    m = render.mask.astype(np.float32)
    d = relative_depth(render, cams)
    nrm = np.where(render.mask[..., None], render.normals, 0.0).astype(np.float32)
    return np.concatenate([m[:, None], d[:, None], nrm.transpose(0, 3, 1, 2)], axis=1)
