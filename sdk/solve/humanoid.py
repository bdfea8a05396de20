"""Is the character a humanoid the pipeline can dress? Early checks with named thresholds.

Each raises :class:`sdk.NotHumanoidError` naming what failed. Units: metres, y-up.
"""
from __future__ import annotations

import numpy as np

from ..errors import NotHumanoidError

#: a standing character is at least this tall relative to its larger horizontal extent
UPRIGHT_MIN_HEIGHT_RATIO = 0.5
#: reliable (positive-weight) body correspondences needed before fitting the proxy
MIN_RELIABLE_PAIRS = 50
#: height-normalised Chamfer distance of the proxy+D fit above which the character is not
#: treated as a humanoid (good fits: ~1e-4, the paper's 1.19e-4; a cube or a quadruped: >1e-2)
NOT_HUMANOID_CHAMFER = 3e-3


def check_upright(vertices) -> None:
    """Raise NotHumanoidError for a character lying down or far wider than tall."""
    ext = np.ptp(np.asarray(vertices), axis=0)
    if ext[1] < UPRIGHT_MIN_HEIGHT_RATIO * max(ext[0], ext[2]):
        raise NotHumanoidError(
            f"character is {ext[1]:.2f} m tall but {max(ext[0], ext[2]):.2f} m wide: it does not look like an "
            "upright humanoid (y-up, standing). Pass up='z' for z-up files, or rotate it upright.")


def check_pairs(weight) -> None:
    """Raise NotHumanoidError when too few body correspondences are reliable."""
    n = int((np.asarray(weight) > 0).sum())
    if n < MIN_RELIABLE_PAIRS:
        raise NotHumanoidError(f"only {n} reliable body correspondences: "
                               "the character does not look like a humanoid to the body network")


def fit_chamfer(fit_vertices, vertices) -> float:
    """Height-normalised Chamfer distance between the fitted proxy+D and the character."""
    from ..metrics import chamfer_distance

    h = float(np.ptp(np.asarray(vertices)[:, 1]))
    return float(chamfer_distance(fit_vertices, vertices) / h ** 2)


def check_fit(cd: float, method: str) -> None:
    """Raise NotHumanoidError when even the best proxy+D fit stays far from the character."""
    if not np.isfinite(cd) or cd > NOT_HUMANOID_CHAMFER:
        why = "" if method == "network" else f" (correspondences came from the {method})"
        raise NotHumanoidError(f"the proxy body cannot be fitted to this character (height-normalised Chamfer "
                               f"{cd:.2e} > {NOT_HUMANOID_CHAMFER:.0e}): it does not look like a humanoid{why}")
