"""Rest-shape repair for "box meshes": garments whose panels are laid out flat around the body
and joined by long sliver triangles at the seams (GarmentCode's pre-simulation placement).

Taken literally, a box mesh's rest shape keeps its panels 0.45 m apart forever. Its sliver
edges are seam bridges, not cloth: their true rest length is about one cloth edge. We detect
them (edges far longer than the garment's typical edge) and give the faces that contain them
rest triangles built from repaired lengths; the cloth solver then sews the seams shut while
the garment settles on the proxy (``sew_frames`` of the pipeline).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SLIVER_FACTOR = 12.0  # seam bridges of box meshes are ~23x the median edge; garment slivers < 10x
BRIDGE_MIN_PIECE_SHARE = 0.01  # a panel the bridges join holds at least this share of the faces


@dataclass
class RestRepair:
    """rest_triangles (F,3,3): per-face rest triangles (2D, in the plane z=0), or None when the
    garment needs no repair; n_sliver_edges: corners (face edges) repaired; median_edge (m)."""

    rest_triangles: np.ndarray | None
    n_sliver_edges: int
    median_edge: float


def repair_box_mesh_rest(vertices: np.ndarray, faces: np.ndarray, factor: float = SLIVER_FACTOR,
                         min_share: float = 0.002) -> RestRepair:
    """Detect seam-bridge slivers and build rest triangles with their long edges shortened.

    vertices (N,3) m, faces (F,3). A face edge longer than ``factor`` × the median edge length
    gets the median of its face's other (short) edges, or the global median if none. Repair
    happens only when at least ``min_share`` of the face edges are slivers (a few long edges
    in an irregular triangulation are left alone) and they bridge panels: without the faces
    that hold them the garment falls apart into more pieces of at least
    ``BRIDGE_MIN_PIECE_SHARE`` of its faces.  (A flared skirt's coarse hem triangles reach 15x
    the median edge, 0.24 % of its edges, but removing them leaves one piece; every box mesh
    of the realistic corpus and GarmentCode's samples split into 2-3 panels.)
    """
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    # edge k of a face runs from corner k to corner k+1
    L = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
    med = float(np.median(L))
    long_ = L > factor * med
    if long_.mean() < min_share or not _bridges_panels(F, long_.any(axis=1), len(V)):
        return RestRepair(None, int(long_.sum()), med)
    short = np.where(long_, np.nan, L)
    allnan = np.isnan(short).all(axis=1)
    with np.errstate(all="ignore"):
        fill = np.where(allnan, med, np.nanmedian(np.where(allnan[:, None], med, short), axis=1))
    Lr = np.where(long_, fill[:, None], L)
    a, b, c = Lr[:, 0], Lr[:, 1], Lr[:, 2]
    # keep the triangle inequality (a repaired edge may make the old long one impossible)
    s = np.sort(Lr, axis=1)
    bad = s[:, 2] >= s[:, 0] + s[:, 1]
    if bad.any():
        eq = Lr[bad].mean(1, keepdims=True)
        Lr[bad] = eq
        a, b, c = Lr[:, 0], Lr[:, 1], Lr[:, 2]
    # corner 0 at the origin, corner 1 on +x, corner 2 from the law of cosines
    x2 = (a ** 2 + c ** 2 - b ** 2) / (2 * np.maximum(a, 1e-12))
    y2 = np.sqrt(np.maximum(c ** 2 - x2 ** 2, 0.0))
    rt = np.zeros((len(F), 3, 3))
    rt[:, 1, 0] = a
    rt[:, 2, 0] = x2
    rt[:, 2, 1] = y2
    return RestRepair(rt, int(long_.sum()), med)


def _bridges_panels(faces: np.ndarray, long_faces: np.ndarray, n_vertices: int) -> bool:
    """Whether removing ``long_faces`` (F,) bool splits the garment into more sizeable pieces."""
    from .topology import face_pieces

    def sizeable(f):
        if len(f) == 0:
            return 0
        _, count = np.unique(face_pieces(f, n_vertices), return_counts=True)
        return int(np.sum(count >= BRIDGE_MIN_PIECE_SHARE * len(faces)))

    return sizeable(faces[~long_faces]) > sizeable(faces)
