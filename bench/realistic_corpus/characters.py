"""Characters of the realistic corpus (NumPy + trimesh, no torch), deterministic from their spec.

Stylised synthetic bodies (the proxy re-proportioned per part: child, big head, long / short
limbs, heavy), robots built from boxes and cylinders (narrow pelvis, thin limbs), the two
public Fourier robots of ``shared/data/external``, and turned copies of them (yaw about the
vertical axis, as some exports arrive). Metres, y-up, facing +z before the turn, feet on y=0.

Every character comes with the landmarks the bench needs to judge a drape independently of
the SDK: pelvis and neck heights and the direction it faces.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from tools.synth import bodies as synth

EXTERNAL = "shared/data/external/bodies"   # relative to the folder above the repository

# Euler 'xyz' per joint (left side; the right side is mirrored), synth.LIMITS conventions:
# x flexion (legs: negative = forward), y arm swing (negative = forward), z abduction (up)
POSES = {
    "A": {},
    "T": {16: (0.0, 0.0, 0.85), 18: (0.0, 0.55, 0.0)},
    "arms_forward": {16: (0.0, -1.25, 0.2), 18: (0.0, -0.3, 0.0)},
    "knees_bent": {1: (-0.7, 0.0, 0.1), 4: (1.1, 0.0, 0.0), 7: (-0.4, 0.0, 0.0), 16: (0.0, -0.2, 0.1)},
    "walking": {1: (-0.45, 0.0, 0.05), 4: (0.25, 0.0, 0.0), 16: (0.0, 0.35, 0.0), 18: (0.0, -0.5, 0.0)},
}
# walking: the right side swings the other way
POSE_RIGHT = {"walking": {1: (0.3, 0.0, 0.05), 4: (0.6, 0.0, 0.0), 16: (0.0, -0.4, 0.0), 18: (0.0, -0.7, 0.0)}}

LIMBS = (1, 2, 4, 5, 16, 17, 18, 19)
TORSO = (0, 3, 6, 9)


@dataclass(frozen=True)
class CharacterSpec:
    """style: plain | child | big_head | long_limbs | short_limbs | heavy | robot_narrow |
    robot_thin | gr2 | gr3. pose: a key of POSES (ignored for the public robots). yaw_deg:
    turn about +y after posing. seed: shape noise (betas) of the synthetic bodies."""
    name: str
    style: str
    pose: str = "A"
    yaw_deg: float = 0.0
    seed: int = 0


@dataclass
class CorpusCharacter:
    """vertices (N,3) m, faces (F,3); pelvis_y / neck_y m (landmarks); facing (3,) unit;
    height m; spec."""
    vertices: np.ndarray
    faces: np.ndarray
    pelvis_y: float
    neck_y: float
    facing: np.ndarray
    height: float
    spec: CharacterSpec


def _pose(name: str) -> np.ndarray:
    left = POSES[name]
    right = POSE_RIGHT.get(name, left)
    euler = np.zeros((24, 3))
    for j, e in left.items():
        euler[j] = e
    for l, r in synth.LR_PAIRS:
        if l in right:
            euler[r] = synth._mirror_euler(np.asarray(right[l], float))
    return Rotation.from_euler("xyz", euler).as_rotvec()


def _scales(style: str):
    """Per-part (length, thickness) scales and head scale of a stylised body."""
    length, thick, head = np.ones(24), np.ones(24), 1.0
    if style == "child":
        length[list(LIMBS)] = 0.72
        length[list(TORSO)] = 0.85
        thick[list(LIMBS)] = 0.9
        head = 1.45
    elif style == "big_head":
        head = 1.8
        length[12] = 0.7
    elif style == "long_limbs":
        length[list(LIMBS)] = 1.25
        thick[list(LIMBS)] = 0.85
    elif style == "short_limbs":
        length[list(LIMBS)] = 0.75
        thick[list(LIMBS)] = 1.15
    elif style == "heavy":
        thick[list(TORSO)] = 1.45
        thick[list(LIMBS)] = 1.3
    elif style in ("robot_narrow", "robot_thin"):
        thick[[0, 1, 2]] = 0.6 if style == "robot_narrow" else 0.8   # narrow pelvis and thighs
        thick[[4, 5, 16, 17, 18, 19]] = 0.55 if style == "robot_thin" else 0.7
    return length, thick, head


def _synthetic(spec: CharacterSpec, body):
    rng = np.random.default_rng(7_700_000 + spec.seed)   # never a training seed (1e6+, 9e6+)
    betas = np.clip(rng.normal(0.0, 0.6, body.B), -1.5, 1.5)
    rest = body.forward(np.zeros((body.J, 3)), betas)
    rm = synth.RigMesh(rest.vertices, np.asarray(body.faces, np.int64), np.asarray(body.weights, np.float64),
                       rest.joints, np.asarray(body.canonical, np.float64), np.asarray(body.vertex_part24, np.uint8))
    rm = synth.scale_parts(rm, body.parents, *_scales(spec.style))
    if spec.style.startswith("robot"):
        rm = synth.robotize(rm, rng, "prim")
    v, joints = synth.lbs(rm, _pose(spec.pose), body.parents)
    if spec.style == "child":   # a child is small as well as differently proportioned
        v, joints = v * 0.7, joints * 0.7
    return v, np.asarray(rm.faces), float(joints[[1, 2], 1].mean()), float(joints[12, 1])


def _public(spec: CharacterSpec, shared: str):
    from sdk.io import load_character

    name = {"gr2": "fourier_gr2_arm_raised_knees_bent", "gr3": "fourier_gr3_walking"}[spec.style]
    ch = load_character(f"{shared}/{EXTERNAL}/{name}.obj")
    with open(f"{shared}/{EXTERNAL}/{name}_layout.json") as f:
        joints = {j["name"]: np.asarray(j["origin"], float) for j in json.load(f)["joints"]}
    pelvis = 0.5 * (joints["left_hip_pitch_joint"][1] + joints["right_hip_pitch_joint"][1])
    return np.asarray(ch.vertices), np.asarray(ch.faces), float(pelvis), float(joints["head_yaw_joint"][1])


def make_character(spec: CharacterSpec, body, shared: str) -> CorpusCharacter:
    """Build one character (``shared``: the folder holding ``shared/data/external``'s parent,
    i.e. the folder above the repository). Deterministic from ``spec``."""
    if spec.style in ("gr2", "gr3"):
        v, f, pelvis, neck = _public(spec, shared)
    else:
        v, f, pelvis, neck = _synthetic(spec, body)
    # feet on the floor, centred over the origin (the pelvis landmarks move with it)
    off = np.array([-0.5 * (v[:, 0].min() + v[:, 0].max()), -v[:, 1].min(), -0.5 * (v[:, 2].min() + v[:, 2].max())])
    v = v + off
    pelvis, neck = pelvis + off[1], neck + off[1]
    R = Rotation.from_euler("y", spec.yaw_deg, degrees=True).as_matrix()
    v = v @ R.T
    return CorpusCharacter(vertices=v, faces=f, pelvis_y=pelvis, neck_y=neck, facing=R @ np.array([0.0, 0.0, 1.0]),
                           height=float(np.ptp(v[:, 1])), spec=spec)
