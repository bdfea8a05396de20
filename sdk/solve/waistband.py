"""Waistband of a bottom garment: the open-edge vertices the cloth solver holds at the waist.

Bottoms (trousers, shorts, skirts) are held at the waist as a waistband or belt would hold
them: without it a loose waist on a slim character slides down the legs. Tops and dresses are
held where their neckline and shoulders rest on the body (within SHOULDER_REACH of it when the
cloth starts moving, at most SHOULDER_BIND off it): the solver's friction alone let loose tops
slide down the arms when the arms came down from the pose the garment was made in. Units:
metres, y-up.
"""
from __future__ import annotations

import numpy as np

from ..body.parts import UPPER_PARTS

WAIST_BAND = 0.03        # m below the garment's highest open edge that counts as its waistband
WAIST_COMPLIANCE = 1e-6  # soft hold (m/N): the band follows the body, the cloth can still slide
#: a garment with less than this share of its vertices on the upper body is a bottom
BOTTOM_MAX_UPPER_SHARE = 0.05
TOP_BAND = 0.05  # m below a top's or dress's highest rest vertex: its neckline and shoulders
#: m: a top's band vertices at most this far from the body when pins bind are held there
#: (0.02 before: the corpus t-shirt bound 34 of its 244 band vertices and slipped off one
#: shoulder, slid 0.075 on its worse side; at 0.035 it binds 151, slid 0.009; the demo binds
#: all 152 either way, identical drape)
SHOULDER_BIND = 0.035
#: m: band vertices farther than SHOULDER_BIND but within this of the body also bind, held
#: SHOULDER_BIND off it (along their offset): a loose garment's band hangs above a proxy fitted
#: low inside it. The corpus long robes bound 0 of their ~175 band vertices at SHOULDER_BIND
#: and slipped off the shoulders (SDK slid 0.064 / 0.090); at 0.12 m every one binds and they
#: stay on (0.040 / 0.035; the corpus judge 0.131 -> 0.117 and 0.181 -> 0.133: their wide necks
#: drop with the arms). The open hoodie on heavy_A, whose band is its hood: SDK 0.224 -> 0.031,
#: judge 0.206 -> 0.021.
SHOULDER_REACH = 0.12
#: m/N: a shoulder band is held softly, a guide against sliding rather than a seam to the body,
#: and only upwards (SHOULDER_LIFT_ONLY: it stops the garment sliding down, never pulls it
#: sideways). Demo t-shirt mean strain / slid / clipped faces: no hold 2.96 % / 0.017 / 0.99 %;
#: full hold at 1e-4 4.38 % / 0.000 / 0.66 %, at 1.0 3.57 % / 0.002 / 0.87 %; lift-only at 1.0
#: 3.18 % / -0.001 / 0.85 %. Corpus t-shirt on plain_A, slid: 0.124 without, 0.049 lift-only.
SHOULDER_COMPLIANCE = 1.0
SHOULDER_LIFT_ONLY = True


def corr_parts(corr, body) -> np.ndarray:
    """(N,) SMPL part of each garment vertex's proxy point (its face's dominant corner)."""
    return np.asarray(body.vertex_part24)[np.asarray(body.faces)[corr.face_id, np.argmax(corr.bary, 1)]]


def waistband(vertices, faces, corr, body) -> np.ndarray:
    """Vertex ids of a bottom's waistband (trousers, shorts, skirts: < 5 % of the garment on the
    upper body): its open-edge vertices within WAIST_BAND of the highest one. Empty for other
    garments (shoulders hold tops and dresses up). ``corr``: its GarmentCorrespondence."""
    from .register.geom import boundary_vertices

    if np.isin(corr_parts(corr, body), UPPER_PARTS).mean() >= BOTTOM_MAX_UPPER_SHARE:
        return np.zeros(0, dtype=np.int64)
    bnd = np.nonzero(boundary_vertices(np.asarray(faces), len(vertices)))[0]
    if len(bnd) == 0:
        return bnd
    y = np.asarray(vertices)[bnd, 1]
    return np.sort(bnd[y >= y.max() - WAIST_BAND])


def outfit_waistbands(offsets, garments: list, corr, body) -> np.ndarray:
    """Waistband vertex ids (outfit numbering) of every bottom in an outfit whose garment i owns
    vertices offsets[i]..offsets[i+1] (see :func:`waistband`); empty without a correspondence."""
    if corr is None:
        return np.zeros(0, np.int64)
    out = [np.zeros(0, np.int64)]
    for g, a, b in zip(garments, offsets[:-1], offsets[1:]):
        out.append(a + waistband(g.vertices, g.faces, corr.subset(a, b), body))
    return np.concatenate(out)


def outfit_shoulders(offsets, garments: list, corr, body) -> np.ndarray:
    """The top band (:func:`anchor_vertices`) of every garment that is not a bottom, outfit
    numbering; empty without a correspondence."""
    if corr is None:
        return np.zeros(0, np.int64)
    out = [np.zeros(0, np.int64)]
    for g, a, b in zip(garments, offsets[:-1], offsets[1:]):
        c = corr.subset(a, b)
        if not len(waistband(g.vertices, g.faces, c, body)):
            out.append(a + anchor_vertices(g, c, body))
    return np.concatenate(out)


def anchor_vertices(garment, corr, body) -> np.ndarray:
    """Vertex ids that hold the garment up: a bottom's waistband (:func:`waistband`), else the
    rest vertices within TOP_BAND of the highest one (neckline and shoulders)."""
    V = np.asarray(garment.vertices)
    if corr is not None:
        w = waistband(V, garment.faces, corr, body)
        if len(w):
            return w
    return np.nonzero(V[:, 1] >= V[:, 1].max() - TOP_BAND)[0]
