"""Per-joint angle limits: the pose prior of the registration (we have no learned pose prior).

Limits are boxes on the axis-angle components (radians) of each joint's local rotation, in the
world-aligned rest frames of the SMPL-form body (x = character's left, y = up, z = forward), from
the proxy's A-pose rest. For a single-axis rotation the component is the joint angle; for
combined rotations the box is an approximation, which is all a soft prior needs. Left-side limits
are given; right-side ones are their mirror images (x -> -x flips the y and z components of an
axial vector). Generous on purpose: they only keep the fit out of impossible poses.

Sign reminders (left limbs): hip flexion (thigh forward) is -x, knee flexion +x; shoulder
abduction (arm up) is +z, the A-pose rest sits 48 deg below horizontal, so a T-pose is about
+0.84 rad; elbow flexion (forearm forward) is -y.
"""
from __future__ import annotations

import numpy as np

INF = np.inf
# name: ((lo_x, lo_y, lo_z), (hi_x, hi_y, hi_z)); left side and centre joints.
_LIMITS = {
    "pelvis": ((-INF, -INF, -INF), (INF, INF, INF)),
    "spine1": ((-0.6, -0.6, -0.5), (0.9, 0.6, 0.5)),
    "spine2": ((-0.5, -0.5, -0.4), (0.7, 0.5, 0.4)),
    "spine3": ((-0.5, -0.5, -0.4), (0.7, 0.5, 0.4)),
    "neck": ((-0.7, -0.9, -0.6), (0.9, 0.9, 0.6)),
    "head": ((-0.6, -0.8, -0.5), (0.7, 0.8, 0.5)),
    "left_hip": ((-2.4, -0.9, -0.6), (0.7, 0.9, 1.4)),
    "left_knee": ((-0.1, -0.3, -0.2), (2.7, 0.3, 0.2)),
    "left_ankle": ((-0.9, -0.5, -0.5), (0.9, 0.5, 0.5)),
    "left_foot": ((-0.7, -0.3, -0.3), (0.7, 0.3, 0.3)),
    "left_collar": ((-0.5, -0.6, -0.4), (0.5, 0.6, 0.7)),
    "left_shoulder": ((-1.8, -1.8, -1.3), (1.8, 1.8, 2.6)),
    "left_elbow": ((-1.6, -2.7, -0.6), (1.6, 0.9, 0.6)),
    "left_wrist": ((-1.5, -1.2, -1.2), (1.5, 1.2, 1.2)),
    "left_hand": ((-0.8, -0.8, -0.8), (0.8, 0.8, 0.8)),
}


def joint_limits(joint_names) -> tuple[np.ndarray, np.ndarray]:
    """(lo (J,3), hi (J,3)) radians for the named joints; unknown names are unlimited."""
    J = len(joint_names)
    lo, hi = np.full((J, 3), -INF), np.full((J, 3), INF)
    for j, name in enumerate(joint_names):
        if name in _LIMITS:
            lo[j], hi[j] = _LIMITS[name]
        elif name.startswith("right_") and "left_" + name[6:] in _LIMITS:
            l, h = (np.array(x, dtype=np.float64) for x in _LIMITS["left_" + name[6:]])
            flip = np.array([1.0, -1.0, -1.0])
            a, b = l * flip, h * flip
            lo[j], hi[j] = np.minimum(a, b), np.maximum(a, b)
    return lo, hi


def limit_penalty(pose: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Sum of squared violations (rad^2) and its gradient (J,3)."""
    over = np.maximum(pose - hi, 0.0)
    under = np.maximum(lo - pose, 0.0)
    return float(np.sum(over ** 2) + np.sum(under ** 2)), 2.0 * (over - under)
