"""Phenotype sliders of the baked default body (gender, age, muscle, weight, height, proportions).

Anny maps each phenotype value in [0,1] to piecewise-linear "hat" weights over its anchors and
weights 624 MakeHuman targets by products of those hats. The product map is nonlinear, but the
betas are linear in the products, so the bake stores ``pheno_to_beta`` (P,B) and the sliders are
exact (up to the PCA truncation): beta = products(phenotype) @ pheno_to_beta + pheno_beta_offset.
"""
from __future__ import annotations

import numpy as np

from ..errors import ModelFileError, OptionsError


def hat_weights(values: dict, features: np.ndarray, hats: np.ndarray) -> np.ndarray:
    """Weights (N,Q) of each variation for N phenotypes. ``values``: label -> (N,) in [0,1]
    (missing labels are 0.5); features (Q,) label per variation; hats (Q,3) left/centre/right."""
    n = len(next(iter(values.values()))) if values else 1
    out = np.empty((n, len(features)))
    for q, (feat, (lo, mid, hi)) in enumerate(zip(features, hats)):   # 26 variations
        if np.isnan(mid):
            out[:, q] = 1.0 / 3.0
            continue
        x = np.asarray(values.get(str(feat), np.full(n, 0.5)), dtype=np.float64)
        left = np.ones(n) if np.isnan(lo) else np.clip((x - lo) / (mid - lo), 0.0, 1.0)
        right = np.ones(n) if np.isnan(hi) else np.clip((hi - x) / (hi - mid), 0.0, 1.0)
        out[:, q] = np.where(x <= mid, left, right)
    return out


def phenotype_products(values: dict, extras: dict) -> np.ndarray:
    """(N,P) products of hat weights (Anny's phenotype blendshape weights)."""
    w = hat_weights(values, extras["pheno_variation_feature"], extras["pheno_variation_hat"])
    mask = extras["pheno_mask"].astype(np.float64)                        # (P,Q)
    return np.prod(w[:, None, :] * mask[None] + (1.0 - mask[None]), axis=-1)


def betas_from_phenotype(body, **phenotype) -> np.ndarray:
    """Betas (B,) — or (N,B) when values are arrays of length N — for an Anny phenotype."""
    ex = body.extras
    if "pheno_to_beta" not in ex:
        raise ModelFileError(f"{body.source or 'body model'}: has no phenotype sliders "
                             "(only the baked default body does)")
    labels = [str(x) for x in ex["pheno_labels"]]
    unknown = set(phenotype) - set(labels)
    if unknown:
        raise OptionsError(f"unknown phenotype {sorted(unknown)}; available: {labels}")
    vals = {k: np.atleast_1d(np.asarray(v, dtype=np.float64)) for k, v in phenotype.items()}
    n = max([len(v) for v in vals.values()], default=1)
    vals = {k: np.broadcast_to(v, (n,)) for k, v in vals.items()}
    for k, v in vals.items():
        if not np.all(np.isfinite(v)):
            raise OptionsError(f"phenotype '{k}' is not finite")
    if not vals:
        vals = {labels[0]: np.full(1, 0.5)}
    prod = phenotype_products(vals, ex)
    betas = prod @ ex["pheno_to_beta"] + ex["pheno_beta_offset"]
    scalar = all(np.ndim(v) == 0 for v in phenotype.values())
    return betas[0] if scalar else betas
