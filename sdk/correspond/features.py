"""Input normalisation shared by training (tools/train_torch) and runtime (garment_to_proxy).

Garments arrive upright (y-up) in metres but at any height and horizontal offset, so positions
are centred on their bounding-box centre and divided by a fixed nominal body height: the
garment's size relative to a person stays visible to the network (a 25 cm leg tube is shorts,
a 1 m one is trousers).  Operators are computed on these normalised positions too, so the
eigenvalues the network was trained with keep their meaning.
"""
from __future__ import annotations

import numpy as np

NOMINAL_HEIGHT = 1.7  # m; positions are divided by this
N_INPUT_FEATURES = 6  # xyz (normalised) + unit normal


def normalize_positions(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(N,3) metres -> (normalised (N,3) float64, centre (3,) m, scale) with x_n = (x - centre) / scale."""
    v = np.asarray(vertices, dtype=np.float64)
    centre = 0.5 * (v.min(0) + v.max(0))
    return (v - centre) / NOMINAL_HEIGHT, centre, NOMINAL_HEIGHT


def input_features(xn: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Per-vertex network input (N, 6) float32: normalised xyz and unit normal."""
    return np.concatenate([xn, normals], axis=1).astype(np.float32)
