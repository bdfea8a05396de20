"""Sewing box-mesh garments (flat panels joined by seam slivers) on the fitted proxy.

Box meshes get SEW_FRAMES static frames on the proxy fitted inside them before the transition,
so their seams close around the body before it starts to move; garments that cover no arm are
sewn with the arms raised (:func:`sewing_pose`). Units: metres, radians.
"""
from __future__ import annotations

import numpy as np

from ..body.parts import ARM_PARTS, part_ids
from .waistband import corr_parts

SEW_FRAMES = 10  # static frames on the proxy inside the garment while box-mesh seams close (20 before:
#                  GarmentCode shorts on GR3 1.2x slower, strain 3.3 % vs 3.2 %, interpenetration 0.77 % vs 0.75 %)
#: a box mesh with less than this share of its vertices on the arms is sewn with the arms raised
RAISE_ARMS_MAX_ARM_SHARE = 0.02


def arm_coverage(corr, body) -> float:
    """Share of garment vertices whose proxy point lies on an arm (shoulder joint and below)."""
    return float(np.isin(corr_parts(corr, body), ARM_PARTS).mean())


def sewing_pose(body, params: dict) -> dict:
    """The fitted inside-garment pose with both upper arms raised to horizontal.

    Used only to sew box-mesh garments that cover no arm (shorts, skirts, sleeveless dresses):
    their flat panels are as wide as the pattern, so A-posed arms start inside them and the
    sewn waistband would close around the hands.
    """
    from scipy.spatial.transform import Rotation

    pose = np.array(params["pose"], dtype=np.float64)
    out = body.forward(pose, params["betas"], params["transl"])
    J, T = out.joints, out.transforms
    left = Rotation.from_rotvec(pose[0]).apply([1.0, 0.0, 0.0])
    left[1] = 0.0
    left /= max(np.linalg.norm(left), 1e-9)
    (lsh, rsh), (lel, rel) = part_ids("left_shoulder", "right_shoulder"), part_ids("left_elbow", "right_elbow")
    for sh, el, side in ((lsh, lel, 1.0), (rsh, rel, -1.0)):
        u = J[el] - J[sh]
        u /= max(np.linalg.norm(u), 1e-9)
        t = side * left
        axis = np.cross(u, t)
        ang = np.arctan2(np.linalg.norm(axis), float(u @ t))
        dR = Rotation.from_rotvec(axis / max(np.linalg.norm(axis), 1e-12) * ang).as_matrix()
        Gp = T[body.parents[sh]][:3, :3]
        R = Gp.T @ dR @ Gp @ Rotation.from_rotvec(pose[sh]).as_matrix()
        pose[sh] = Rotation.from_matrix(R).as_rotvec()
    return dict(params, pose=pose)
