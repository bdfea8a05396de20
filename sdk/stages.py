"""Stage functions of the pipeline: thin, pure wrappers that pick the method, call the stage
module and return a cacheable result. ``sdk.pipeline`` chains and caches them."""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .correspond.baseline import character_nearest_proxy, garment_nearest_proxy
from .solve.register import ProxyDFit, ProxyFit, fit_inside_garment, fit_to_character  # noqa: F401
from .solve.cloth import ClothResult  # noqa: F401

MODELS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "models")
GARMENT_MODEL = os.path.join(MODELS, "garment_corr.onnx")
BODY_MODEL = os.path.join(MODELS, "body_corr.onnx")


def _file_id(path: str) -> str:
    if not os.path.exists(path):
        return f"{os.path.basename(path)}:missing"
    st = os.stat(path)
    return f"{os.path.basename(path)}:{st.st_size}"


def garment_model_id(method: str = "auto") -> str:
    return "nearest" if method == "nearest" else _file_id(GARMENT_MODEL)


def body_model_id(method: str = "auto") -> str:
    return "nearest" if method == "nearest" else _file_id(BODY_MODEL)


@dataclass
class GarmentCorrespondence:
    """Per garment vertex: proxy face (N,), barycentrics (N,3), confidence (N,).
    ``method``: 'network' or the name of the fallback used."""

    face_id: np.ndarray
    bary: np.ndarray
    confidence: np.ndarray
    method: str
    info: dict = field(default_factory=dict)


@dataclass
class BodyCorrespondence:
    """Pairs character vertex ``char_index`` (M,) ↔ proxy point (face_id (M,), bary (M,3)),
    weight (M,) (0 for pairs the noise filter dropped). ``method`` as above."""

    char_index: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray
    weight: np.ndarray
    method: str
    info: dict = field(default_factory=dict)


def garment_correspondence(vertices, faces, body, method: str = "auto") -> GarmentCorrespondence:
    """Network correspondences, or nearest-point projection (forced, or when the model is missing)."""
    if method == "auto" and os.path.exists(GARMENT_MODEL):
        raise NotImplementedError  # wired when garment_corr.onnx lands
    f, b = garment_nearest_proxy(vertices, body)
    why = "nearest-point baseline" if method == "nearest" else "nearest-point fallback (garment_corr.onnx missing)"
    return GarmentCorrespondence(face_id=f, bary=b, confidence=np.ones(len(f)), method=why)


def body_correspondence(vertices, faces, body, method: str = "auto") -> BodyCorrespondence:
    if method == "auto" and os.path.exists(BODY_MODEL):
        raise NotImplementedError  # wired when body_corr.onnx lands
    f, b = character_nearest_proxy(vertices, body)
    why = "nearest-point baseline" if method == "nearest" else "nearest-point fallback (body_corr.onnx missing)"
    return BodyCorrespondence(char_index=np.arange(len(f)), face_id=f, bary=b, weight=np.ones(len(f)), method=why)


def fit_garment(vertices, faces, corr: GarmentCorrespondence, body) -> ProxyFit:
    return fit_inside_garment(body, vertices, faces, corr.face_id, corr.bary, corr.confidence)


def fit_character(vertices, faces, corr: BodyCorrespondence, body) -> ProxyDFit:
    return fit_to_character(body, vertices, faces, corr.char_index, corr.face_id, corr.bary, corr.weight)


def drape(outfit: dict, garments: list, materials: list, gfit: ProxyFit, cfit: ProxyDFit, character,
          body, opts, progress) -> "ClothResult":
    from .solve.cloth import ClothOptions, simulate
    from .solve.transition import make_transition

    seq = make_transition(body, gfit, cfit, n_frames=opts.frames, n_static=opts.static_frames,
                          character_vertices=character.vertices, character_faces=character.faces,
                          character_frames=opts.character_frames)
    piece_mat = {}
    for gi, g in enumerate(garments):
        for pname in g.piece_names:
            piece_mat[f"{g.mesh.name}:{pname}"] = g.materials.get(pname, materials[gi])
    copts = ClothOptions(material=materials[0], piece_materials=piece_mat,
                         resize=None if opts.size is None else opts.size)
    return simulate(outfit["vertices"], outfit["faces"], outfit["vertices"], seq, copts,
                    vertex_piece=outfit["piece"], vertex_layer=outfit["layer"],
                    piece_names=outfit["piece_names"])


def dressing_metrics(verts: list, garments: list, character, cloth) -> dict:
    from .geometry import InsideTester
    from .metrics import strain_stats

    tester = InsideTester.build(character.vertices, character.faces)
    out = {}
    allv = np.concatenate(verts)
    out["interpenetration_ratio"] = float(tester(allv).mean())
    for g, v in zip(garments, verts):
        s = strain_stats(v, g.vertices, g.mesh.edges_unique())
        out[f"{g.mesh.name}.mean_abs_strain"] = s["mean_abs"]
        out[f"{g.mesh.name}.p95_abs_strain"] = s["p95_abs"]
    return out
