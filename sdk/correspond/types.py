"""The two correspondence results of the pipeline (one type each, whatever made them).

Both map points of an input mesh to proxy surface points ``(face_id, bary)`` on the proxy
body (docs/architecture.md). ``method`` says what produced them: "network" (the ONNX models,
:mod:`sdk.correspond.garment_to_proxy` / :mod:`sdk.correspond.body_to_proxy`) or the name of
the nearest-point baseline/fallback (:meth:`from_surface_points`). Units: metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..results import load_result, save_result

#: weight kept by body pairs that the noise filter rejected: on corrupted synthetic cases hard
#: rejection lost more good pairs than it removed bad ones (bench/register.py)
REJECTED_PAIR_WEIGHT = 0.25


def _surface(body, face_id, bary):
    """Canonical point (N,3) and dominant-corner part (N,) of proxy surface points."""
    faces = np.asarray(body.faces, np.int64)
    pt = np.einsum("nk,nkc->nc", bary, np.asarray(body.canonical, np.float64)[faces[face_id]])
    part = np.asarray(body.vertex_part24)[faces[face_id, np.argmax(bary, 1)]].astype(np.int64)
    return pt, part


@dataclass
class GarmentCorrespondence:
    """Per garment vertex (N = number of input vertices, input order kept).

    face_id (N,) int64   proxy face of the surface point
    bary (N,3) f64       barycentrics in that face
    uv (N,2) f64         proxy UV of the surface point (through faces_uv, so seams are safe)
    canonical (N,3) f64  network output: canonical proxy coordinate (m)
    surface_point (N,3)  the projection of ``canonical`` onto the canonical proxy surface (m)
    part (N,) int64      proxy part (24-joint layout) of the surface point
    part_pred (N,) int64 the part head's own argmax
    confidence (N,) f64  in [0,1]: part probability x exp(-residual / 3 cm)
    facing str           "as_given" or "turned_180" (the evaluation that was kept)
    facing_scores dict   method used and the two evaluations' facing votes / scores
    timings dict         seconds per step
    model str            model file name
    method str           "network" or the baseline/fallback that made it
    """

    face_id: np.ndarray
    bary: np.ndarray
    uv: np.ndarray
    canonical: np.ndarray
    surface_point: np.ndarray
    part: np.ndarray
    part_pred: np.ndarray
    confidence: np.ndarray
    facing: str = "as_given"
    facing_scores: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    model: str = ""
    method: str = "network"

    @classmethod
    def from_surface_points(cls, body, face_id, bary, method: str) -> "GarmentCorrespondence":
        """Given proxy surface points (e.g. nearest-point projection), all with confidence 1."""
        face_id = np.asarray(face_id, np.int64)
        bary = np.asarray(bary, np.float64)
        pt, part = _surface(body, face_id, bary)
        uv = np.einsum("nk,nkc->nc", bary, np.asarray(body.uv)[np.asarray(body.faces_uv)[face_id]])
        return cls(face_id=face_id, bary=bary, uv=uv, canonical=pt, surface_point=pt, part=part, part_pred=part,
                   confidence=np.ones(len(face_id)), method=method)

    def subset(self, a: int, b: int) -> "GarmentCorrespondence":
        """Vertices a..b (one garment of an outfit)."""
        arrays = {k: getattr(self, k)[a:b] for k in ("face_id", "bary", "uv", "canonical", "surface_point",
                                                     "part", "part_pred", "confidence")}
        return GarmentCorrespondence(**arrays, facing=self.facing, model=self.model, method=self.method)

    def save(self, path: str, key: str | None = None) -> str:
        return save_result(self, path, key=key)

    @classmethod
    def load(cls, path: str) -> "GarmentCorrespondence":
        return load_result(cls, path)


@dataclass
class BodyCorrespondence:
    """Per character vertex (N): the matched proxy surface point and how far to trust it.

    face_id (N,) i64 and bary (N,3) f64: proxy surface point;
    canonical (N,3) f64: that point in the proxy's canonical space (metres);
    predicted (N,3) f64: the network's canonical coordinate before snapping (metres);
    part (N,) u8: predicted sided SMPL-24 part; side_prob (N,) P(character's left);
    confidence (N,) in [0,1]; seen (N,) bool: visible in >= 1 view (else filled by diffusion);
    valid (N,) bool: kept by the noise filter (and seen); energy (N,): last filter energy;
    method: "network" or the baseline/fallback that made it.
    """

    face_id: np.ndarray
    bary: np.ndarray
    canonical: np.ndarray
    predicted: np.ndarray
    part: np.ndarray
    side_prob: np.ndarray
    confidence: np.ndarray
    seen: np.ndarray
    valid: np.ndarray
    energy: np.ndarray
    n_views: int = 0
    filter_kept: list = field(default_factory=list)
    facing_yaw_deg: float | None = None          # measured facing (0 = +z; see body_to_proxy.facing_yaw)
    facing_residuals: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    model: str = ""
    options: dict = field(default_factory=dict)
    method: str = "network"

    @property
    def weight(self) -> np.ndarray:
        """(N,) fit weight of each pair: confidence, times REJECTED_PAIR_WEIGHT where the noise
        filter rejected it."""
        return np.asarray(self.confidence, np.float64) * np.where(self.valid, 1.0, REJECTED_PAIR_WEIGHT)

    @classmethod
    def from_surface_points(cls, body, face_id, bary, method: str) -> "BodyCorrespondence":
        """Given proxy surface points (e.g. nearest-point projection), all seen, kept, weight 1."""
        face_id = np.asarray(face_id, np.int64)
        bary = np.asarray(bary, np.float64)
        pt, part = _surface(body, face_id, bary)
        n = len(face_id)
        return cls(face_id=face_id, bary=bary, canonical=pt, predicted=pt, part=part.astype(np.uint8),
                   side_prob=np.full(n, 0.5), confidence=np.ones(n), seen=np.ones(n, bool), valid=np.ones(n, bool),
                   energy=np.zeros(n), method=method)

    def save(self, path: str, key: str | None = None) -> str:
        return save_result(self, path, key)

    @classmethod
    def load(cls, path: str) -> "BodyCorrespondence":
        return load_result(cls, path)
