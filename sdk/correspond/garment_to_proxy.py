"""Garment -> proxy correspondence: where on the proxy body each garment vertex belongs.

    corr = garment_to_proxy(mesh.vertices, mesh.faces)          # default body and model
    corr.face_id, corr.bary      # proxy surface point per garment vertex
    corr.uv, corr.canonical      # proxy UV (seam-safe, from the surface point) / network output
    corr.confidence              # (N,) in [0, 1]
    corr.facing                  # "as_given" or "turned_180" (see below)

Pipeline: positions normalised (``features.normalize_positions``) -> spectral and gradient
operators (``operators.compute_operators``, NumPy/SciPy) -> the DiffusionNet ONNX model
(``sdk/models/garment_corr.onnx``, onnxruntime) -> per-vertex canonical xyz -> closest point on
the canonical proxy surface (face id + barycentrics) -> UV through ``body.faces_uv`` and part.

Facing: garments arrive upright but not always facing +z.  The network is run on the garment
as given and turned by 180 degrees about the vertical axis (operators are intrinsic, so only the
input features change).  Both predictions are usually equally self-consistent (the network maps
whatever faces +z to the body's front), so the decision uses the model's facing head: an
area-weighted vote "this garment looks turned away", trained on turned garments.  The turned
evaluation is kept only if its vote is lower than the as-given one by ``FACING_MARGIN`` and
itself says "facing" (below 0): a wrong turn is far worse than keeping a front/back-symmetric
garment as given, and on box meshes (flat panels, outside what the head was trained on) both
evaluations vote "turned" (box trousers of the realistic corpus: 6.6 and 3.4, so the margin
alone turned them backwards; turned training-like garments: -4 to -14).  Models without the
facing head fall back to the self-consistency score (residual to the proxy surface + part
disagreement), named as such in ``facing_scores["method"]``.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InvalidMeshError, ModelFileError
from ..geometry import SurfaceIndex
from ..models import OnnxSession, model_path
from ..results import hash_arrays
from .features import input_features, normalize_positions
from .operators import OperatorOptions, SpectralOperators, compute_operators
from .types import GarmentCorrespondence  # noqa: F401  (re-exported: the result type)

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "garment_corr.onnx"
INPUT_NAMES = ("features", "mass", "evals", "evecs", "grad_idx", "grad_wx", "grad_wy")

# weight of the part-agreement term in the fallback facing score (residuals are height-normalised)
_FACING_PART_WEIGHT = 0.05
# logit margin by which the turned evaluation's facing vote must win (chosen on validation)
FACING_MARGIN = 1.0
# residual (m) at which the confidence drops to 1/e
_CONF_RESIDUAL = 0.03


@dataclass
class GarmentCorrOptions:
    """model_path: ONNX file (default: the shipped model). detect_facing: also try the garment
    turned by 180 degrees. cache_dir: operator cache folder (None = no cache). threads: ORT
    intra-op threads (None = onnxruntime's default)."""

    model_path: str | None = None
    detect_facing: bool = True
    cache_dir: str | None = None
    threads: int | None = None


class GarmentCorrModel(OnnxSession):
    """A garment_corr.onnx session plus the configuration stored in its metadata
    (file, checksum and runtime set-up: :class:`sdk.models.OnnxSession`)."""

    name = "garment_corr"

    def __init__(self, path: str | os.PathLike | None = None, threads: int | None = None):
        super().__init__(path, threads)
        path = Path(self.path)
        try:
            self.config = json.loads(self.metadata["luiviton_config"])
        except (KeyError, ValueError):
            raise ModelFileError(f"{path}: ONNX file lacks the luiviton_config metadata") from None
        self.has_facing = "facing_logit" in self.output_names
        self.path = path
        self.k_eig = int(self.config["k_eig"])
        self.n_neighbors = int(self.config["n_neighbors"])

    @staticmethod
    def feeds(features: np.ndarray, ops: SpectralOperators) -> dict:
        """The model's input dict for per-vertex ``features`` (N,6) and a mesh's operators."""
        return dict(features=features.astype(np.float32), mass=ops.mass.astype(np.float32),
                    evals=ops.evals.astype(np.float32), evecs=ops.evecs.astype(np.float32),
                    grad_idx=ops.grad_idx.astype(np.int64), grad_wx=ops.grad_wx.astype(np.float32),
                    grad_wy=ops.grad_wy.astype(np.float32))

    def run(self, features: np.ndarray, ops: SpectralOperators):
        """features (N,6) f32 -> canonical (N,3) f64 m, part logits (N,P) f64, facing logit
        (float, > 0 = looks turned away; None if the model has no facing head)."""
        names = ["canonical", "part_logits"] + (["facing_logit"] if self.has_facing else [])
        out = self.session.run(names, self.feeds(features, ops))
        facing = float(out[2][0]) if self.has_facing else None
        return out[0].astype(np.float64), out[1].astype(np.float64), facing


_MODELS: dict[tuple, GarmentCorrModel] = {}
_INDEX: dict[str, SurfaceIndex] = {}


def load_model(path: str | os.PathLike | None = None, threads: int | None = None) -> GarmentCorrModel:
    """Cached model session (one per path and thread count)."""
    p = Path(path) if path is not None else Path(model_path("garment_corr"))
    # batch tasks run single-threaded (sdk.batch.THREAD_ENV)
    threads = threads or int(os.environ.get("LUIVITON_ORT_THREADS", "0") or 0) or None
    key = (str(p.resolve()), threads)
    if key not in _MODELS:
        _MODELS[key] = GarmentCorrModel(p, threads)
    return _MODELS[key]


def _canonical_index(body) -> SurfaceIndex:
    # keyed by content, not id(body): a new body at a reused address must not get an old index
    k = hash_arrays(np.asarray(body.canonical), np.asarray(body.faces))
    if k not in _INDEX:
        _INDEX[k] = SurfaceIndex.build(body.canonical, body.faces)
    return _INDEX[k]


def _softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(1, keepdims=True)


def keep_turned(as_given_vote: float, turned_vote: float) -> bool:
    """Whether the turned evaluation wins, from the facing head's two "looks turned" votes
    (logits): it must be lower by FACING_MARGIN and itself say "facing" (below 0)."""
    return as_given_vote - turned_vote > FACING_MARGIN and turned_vote < 0


def _evaluate(model, xn, normals, ops, index, body):
    can, logits, facing = model.run(input_features(xn, normals), ops)
    dist, pt, face, bary = index.query(can)
    corner = body.faces[face, np.argmax(bary, 1)]
    part = body.vertex_part24[corner].astype(np.int64)
    prob = _softmax(logits)
    part_pred = prob.argmax(1)
    agree = float((part_pred == part).mean())
    score = float(dist.mean() / body.height) + _FACING_PART_WEIGHT * (1.0 - agree)
    return dict(can=can, dist=dist, pt=pt, face=face, bary=bary, part=part, part_pred=part_pred,
                pmax=prob.max(1), score=score, facing=facing)


def garment_to_proxy(vertices, faces, body=None, options: GarmentCorrOptions | None = None
                     ) -> GarmentCorrespondence:
    """Correspondence of every garment vertex to the proxy body surface.

    vertices (N,3) metres, y-up (rest-posed garment; any facing about y), faces (F,3) int.
    body: the proxy body (default: ``sdk.body.load_default_body()``).
    Raises InvalidMeshError for malformed meshes, ModelFileError for a missing/bad model.
    """
    opt = options or GarmentCorrOptions()
    if body is None:
        from ..body import load_default_body

        body = load_default_body()
    timings = {}
    t0 = time.perf_counter()
    model = load_model(opt.model_path, opt.threads)
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise InvalidMeshError(f"garment_to_proxy: vertices must be (N,3) with N>0, got {v.shape}")
    xn, _, _ = normalize_positions(v)
    timings["load"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ops = compute_operators(xn, faces, OperatorOptions(k_eig=model.k_eig, n_neighbors=model.n_neighbors),
                            cache_dir=opt.cache_dir)
    timings["operators"] = time.perf_counter() - t0
    index = _canonical_index(body)
    t0 = time.perf_counter()
    cands = {"as_given": _evaluate(model, xn, ops.normals, ops, index, body)}
    if opt.detect_facing:
        # 180 degrees about y: (x, z) -> (-x, -z), a rotation (frames keep their handedness)
        flip = np.array([-1.0, 1.0, -1.0])
        cands["turned_180"] = _evaluate(model, xn * flip, ops.normals * flip, ops, index, body)
    timings["network_and_projection"] = time.perf_counter() - t0
    scores = {}
    facing = "as_given"
    if "turned_180" in cands:
        a, b = cands["as_given"], cands["turned_180"]
        if model.has_facing:
            scores = {"method": "facing head", "as_given": a["facing"], "turned_180": b["facing"],
                      "margin": FACING_MARGIN}
            if keep_turned(a["facing"], b["facing"]):
                facing = "turned_180"
        else:
            scores = {"method": "residual (fallback: model has no facing head)", "as_given": a["score"],
                      "turned_180": b["score"]}
            if b["score"] < a["score"]:
                facing = "turned_180"
    c = cands[facing]
    uv = np.einsum("nk,nkc->nc", c["bary"], body.uv[body.faces_uv[c["face"]]])
    conf = c["pmax"] * np.exp(-c["dist"] / _CONF_RESIDUAL)
    return GarmentCorrespondence(
        face_id=c["face"].astype(np.int64), bary=c["bary"], uv=uv, canonical=c["can"],
        surface_point=c["pt"], part=c["part"], part_pred=c["part_pred"].astype(np.int64),
        confidence=conf, facing=facing, facing_scores=scores,
        timings=timings, model=model.path.name)
