"""Input validation with messages that name the file and the problem."""
from __future__ import annotations

import numpy as np

from ..errors import InvalidMeshError, UnitsError
from ..mesh import Mesh

# Largest extent of a plausible garment or character, in metres, after unit conversion.
MIN_EXTENT_M = 0.05
MAX_EXTENT_M = 10.0


def validate_mesh(mesh: Mesh, what: str = "mesh") -> None:
    """Raise :class:`InvalidMeshError` if ``mesh`` cannot be worked on.

    Checks: has vertices and faces, finite coordinates, face indices in range, at least one
    non-degenerate face, and a size in the plausible range (after unit conversion).
    """
    src = mesh.source or mesh.name
    V, F = mesh.vertices, mesh.faces
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise InvalidMeshError(f"{src}: the {what} has no vertices")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise InvalidMeshError(f"{src}: the {what} has no faces (a point cloud cannot be dressed)")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise InvalidMeshError(f"{src}: the {what} has {int(bad.sum())} vertices with NaN or infinite "
                               f"coordinates (first at index {int(np.argmax(bad))})")
    for name, arr in (("texture coordinates", mesh.uvs), ("normals", mesh.normals)):
        if arr is not None and not np.isfinite(arr).all():
            raise InvalidMeshError(f"{src}: the {what}'s {name} hold NaN or infinite values")
    if F.min() < 0 or F.max() >= len(V):
        raise InvalidMeshError(f"{src}: the {what} has face indices outside [0, {len(V) - 1}] "
                               f"(min {int(F.min())}, max {int(F.max())})")
    v = V[F]
    area2 = np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    ext = float(np.ptp(V, axis=0).max())
    if not (area2 > 1e-12 * max(ext, 1e-9) ** 2).any():
        raise InvalidMeshError(f"{src}: every face of the {what} is degenerate (zero area)")
    if ext < MIN_EXTENT_M or ext > MAX_EXTENT_M:
        raise UnitsError(f"{src}: the {what} is {ext:.4g} m across after unit conversion "
                         f"({mesh.frame.unit}); expected {MIN_EXTENT_M}-{MAX_EXTENT_M} m. "
                         f"Pass units='m'|'cm'|'mm' explicitly if the detection is wrong.")
