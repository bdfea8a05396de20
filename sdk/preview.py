"""Before/after preview sheets: front, side and back shaded renders in one PNG."""
from __future__ import annotations

import numpy as np

from .render.cameras import fit_rig
from .render.multiview import render_shaded

BODY_RGB = (0.72, 0.72, 0.75)
GARMENT_RGB = ((0.80, 0.30, 0.25), (0.25, 0.45, 0.80), (0.30, 0.65, 0.35), (0.85, 0.70, 0.25))


def preview_sheet(panels: list, size: int = 384) -> np.ndarray:
    """Render panels side by side: each panel is a list of (vertices, faces, rgb) drawn together.

    Every panel shows front, side (the character's left) and back views, one row per panel,
    all framed on the union of all meshes so before/after rows share a scale. Returns
    (rows*size, 3*size, 3) uint8.
    """
    allv = np.concatenate([m[0] for p in panels for m in p])
    cams = fit_rig(allv, n_azimuth=4, elevations_deg=(8.0,), margin=1.02)
    pick = [0, 1, 2]  # azimuth 0 (front), 90 (left side), 180 (back)
    rows = []
    for p in panels:
        img = render_shaded(p, cams, (size, size))
        rows.append(np.concatenate([img[i] for i in pick], axis=1))
    return np.concatenate(rows, axis=0)


def save_png(img: np.ndarray, path: str) -> str:
    import io

    from PIL import Image

    from .io.atomic import write_bytes_atomic

    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, np.uint8)).save(buf, format="PNG")
    write_bytes_atomic(path, buf.getvalue())
    return path
