"""The on-disk format of a baked proxy body (``sdk/models/proxy_body.npz``).

One table, used by both the bake script (``tools/train_torch/bake_proxy_body.py`` checks its
output against it before writing) and the loader / tests (which check the shipped file). Shapes
are tuples of ints or symbols; a symbol must take the same value in every array of one file:

    V vertices, F triangles, T UV coordinates, B shape components, J joints (24),
    K keypoints, NNZ keypoint-regressor non-zeros, P phenotype products (624),
    Q phenotype variations (26), L phenotype labels (6), R face-region names, W waist-loop size,
    C phenotype check samples.

Floats that many vertices carry are stored float32 to keep the file small (the loader casts to
float64); small arrays stay float64. Positions are metres, y-up, facing +z, pelvis at the origin.
"""
from __future__ import annotations

import numpy as np

SCHEMA_VERSION = 1

# key: (dtype kind, shape). dtype kind is a numpy dtype string or "U" for any unicode string.
BODY_SCHEMA: dict[str, tuple[str, tuple]] = {
    # geometry and shape space
    "v_template": ("float32", ("V", 3)),          # mean-shape rest (A-pose) positions
    "canonical": ("float32", ("V", 3)),           # = v_template; what the correspondence nets predict
    "shapedirs": ("float32", ("V", 3, "B")),      # metres per unit beta; beta ~ N(0,1) over adults
    "J_template": ("float64", ("J", 3)),          # mean-shape rest joints
    "J_shapedirs": ("float64", ("J", 3, "B")),    # exact joint blendshapes (not a regressor)
    "weights": ("float32", ("V", "J")),           # LBS weights, rows sum to 1
    "parents": ("int32", ("J",)),                 # kinematic tree, -1 for the root
    "joint_names": ("U", ("J",)),
    "faces": ("int32", ("F", 3)),
    "uv": ("float32", ("T", 2)),
    "faces_uv": ("int32", ("F", 3)),              # per-corner UV indices (seams kept)
    # labels and maps
    "vertex_part24": ("uint8", ("V",)),           # argmax of weights
    "face_region": ("uint8", ("F",)),             # index into region_names
    "region_names": ("U", ("R",)),
    "mirror": ("int32", ("V",)),                  # left <-> right vertex (x -> -x)
    "waist_loop": ("int32", ("W",)),              # closed loop of vertices around the natural waist
    "base_mesh_vertex_indices": ("int32", ("V",)),  # MakeHuman hm08 index of each vertex
    # sparse (CSR) keypoint regressor: keypoint k = sum(w * vertices[idx]) over its row
    "keypoint_indptr": ("int32", ("K+1",)),
    "keypoint_indices": ("int32", ("NNZ",)),
    "keypoint_weights": ("float32", ("NNZ",)),
    "keypoint_names": ("U", ("K",)),
    # phenotype sliders: beta = hat_products(phenotype) @ pheno_to_beta + pheno_beta_offset
    "pheno_labels": ("U", ("L",)),                # gender, age, muscle, weight, height, proportions
    "pheno_variation_feature": ("U", ("Q",)),     # which phenotype each variation belongs to
    # (left, centre, right) anchors of each variation's piecewise-linear hat; NaN left/right at
    # the ends of a feature's range (weight stays 1 beyond it), NaN centre = constant 1/3 (race)
    "pheno_variation_hat": ("float64", ("Q", 3)),
    "pheno_mask": ("uint8", ("P", "Q")),          # variations whose hat weights multiply into a product
    "pheno_to_beta": ("float64", ("P", "B")),
    "pheno_beta_offset": ("float64", ("B",)),
    "pheno_check_params": ("float64", ("C", "L")),  # phenotypes sampled at bake time ...
    "pheno_check_betas": ("float64", ("C", "B")),   # ... and the betas the bake computed for them
    # statistics and frame
    "explained_variance": ("float64", ("B",)),    # share of the population's vertex variance
    "shape_std_m": ("float64", ("B",)),           # RMS vertex displacement of one unit of each beta
    "floor_y": ("float64", ()),                   # sole height (constant for every beta)
    "origin_offset": ("float64", (3,)),           # subtracted from Anny's (rotated) coordinates
    "height": ("float64", ()),                    # mean-body stature, metres
    "meta_json": ("U", ()),                       # provenance, licence notice, versions, errors
}


def check_body_arrays(arrays: dict, where: str = "body file") -> dict[str, int]:
    """Check ``arrays`` (key -> np.ndarray) against :data:`BODY_SCHEMA`.

    Returns the resolved symbol sizes (e.g. ``{"V": 13348, "B": 20, ...}``). Raises ``ValueError``
    naming the first bad key; callers wrap it in their own error type.
    """
    missing = [k for k in BODY_SCHEMA if k not in arrays]
    if missing:
        raise ValueError(f"{where}: missing keys {missing}")
    sizes: dict[str, int] = {}
    for key, (kind, shape) in BODY_SCHEMA.items():
        a = np.asarray(arrays[key])
        if kind == "U":
            if a.dtype.kind != "U":
                raise ValueError(f"{where}: '{key}' must be a unicode string array, got {a.dtype}")
        elif a.dtype != np.dtype(kind):
            raise ValueError(f"{where}: '{key}' must be {kind}, got {a.dtype}")
        if a.ndim != len(shape):
            raise ValueError(f"{where}: '{key}' must have {len(shape)} dims {shape}, got {a.shape}")
        for dim, want in zip(a.shape, shape):
            if isinstance(want, int):
                if dim != want:
                    raise ValueError(f"{where}: '{key}' has shape {a.shape}, expected {shape}")
                continue
            sym, off = (want[:-2], 1) if want.endswith("+1") else (want, 0)
            val = dim - off
            if sizes.setdefault(sym, val) != val:
                raise ValueError(
                    f"{where}: '{key}' has shape {a.shape} but {sym}={sizes[sym]} elsewhere")
    return sizes
