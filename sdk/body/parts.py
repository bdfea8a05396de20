"""SMPL-24 joint names and part ids looked up by name (the one home of part ids).

The proxy body's ``vertex_part24`` labels every vertex with the joint that moves it most, in
this joint order; code that needs "the arms" or "the upper body" names the joints here instead
of writing their numbers.
"""
from __future__ import annotations

SMPL_JOINT_NAMES = ("pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
                    "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
                    "neck", "left_collar", "right_collar", "head", "left_shoulder",
                    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
                    "left_hand", "right_hand")


def part_ids(*names: str) -> tuple[int, ...]:
    """Part ids (SMPL-24 order) of the named joints; KeyError-free: a typo raises ValueError."""
    return tuple(SMPL_JOINT_NAMES.index(n) for n in names)


def sided(*stems: str) -> tuple[str, ...]:
    """("shoulder",) -> ("left_shoulder", "right_shoulder")."""
    return tuple(f"{s}_{p}" for p in stems for s in ("left", "right"))


#: shoulder joint and below, both sides
ARM_PARTS = part_ids(*sided("shoulder", "elbow", "wrist", "hand"))
#: spine2 and above (torso above the waist, neck, head, collars, arms)
UPPER_PARTS = part_ids("spine2", "spine3", "neck", "left_collar", "right_collar", "head") + ARM_PARTS
#: (left, right) part id pairs of the sided joints
LR_PAIRS = tuple(zip(part_ids(*(n for n in SMPL_JOINT_NAMES if n.startswith("left_"))),
                     part_ids(*(n.replace("left_", "right_") for n in SMPL_JOINT_NAMES if n.startswith("left_")))))
