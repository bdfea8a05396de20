"""User pins: garment vertices that stay attached to the body, or stay put, while it is dressed.

A :class:`PinSpec` says *which* vertices (an OBJ group or glTF mesh name, a material name, a
vertex-index file, explicit indices, or a vertex-colour mask) and *how*:

- ``attach``: the vertices ride on the body surface point they start nearest to, keeping their
  initial offset (a strap on a shoulder, a belt, a cape's collar), like the automatic
  waistband of bottoms;
- ``fix``: the vertices stay where they are in the garment file (a cape edge held by a prop).

Pins go on a garment (``garment.pins``, job files' ``garments[i].pins``, the CLI's ``--pin`` /
``--fix``); :func:`pin_vertices` turns them into vertex ids, which the cloth stage hands to the
solver's :class:`sdk.solve.cloth.Pins` (and its cache key).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .errors import OptionsError

MODES = ("attach", "fix")
COLOR_TOLERANCE = 0.1   # max |channel difference| (0-1 scale) of a vertex colour that matches a mask
# soft but stiff: at the solver's substep (~1.7 ms) a 1e-8 m/N pin moves a 0.1 g vertex to its
# target within 1e-3 of the gap per iteration, and it combines with the soft waistband pins
PIN_COMPLIANCE = 1e-8


@dataclass(frozen=True)
class PinSpec:
    """One pin set. Give exactly one of ``group`` (group / glTF mesh or material name),
    ``file`` (vertex indices, 0-based, whitespace- or comma-separated; '#' comments; or a JSON
    list), ``indices`` or ``color`` ((r, g, b) in 0-1: OBJ vertex colours within
    COLOR_TOLERANCE). ``mode``: 'attach' (rides on the body) or 'fix' (stays in place)."""

    group: str | None = None
    file: str | None = None
    indices: tuple | None = None
    color: tuple | None = None
    mode: str = "attach"

    def validate(self, what: str = "pin") -> "PinSpec":
        given = [k for k in ("group", "file", "indices", "color") if getattr(self, k) is not None]
        if len(given) != 1:
            raise OptionsError(f"{what}: give exactly one of group, file, indices, color (got {given or 'none'})")
        if self.mode not in MODES:
            raise OptionsError(f"{what}.mode: must be 'attach' or 'fix', got {self.mode!r}")
        if self.color is not None:
            c = np.asarray(self.color, dtype=float) if _numeric(self.color) else None
            if c is None or c.shape != (3,) or not ((c >= 0) & (c <= 1)).all():
                raise OptionsError(f"{what}.color: expected three numbers in [0, 1], got {self.color!r}")
        if self.file is not None and not os.path.isfile(self.file):
            raise OptionsError(f"{what}: vertex-index file {self.file} not found")
        return self

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items() if v is not None}

    @classmethod
    def from_json(cls, d: dict, base_dir: str | None = None, what: str = "pin") -> "PinSpec":
        d = dict(d)
        if "file" in d and base_dir:
            from .io.paths import confined_path

            p = confined_path(base_dir, d["file"])
            if p is None:
                raise OptionsError(f"{what}.file: {d['file']!r} must be a relative path inside {base_dir}")
            d["file"] = p
        for k in ("indices", "color"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d).validate(what)


def _numeric(x) -> bool:
    try:
        np.asarray(x, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


def parse_pin(text: str, mode: str, option: str = "--pin") -> PinSpec:
    """A command-line pin: NAME, @FILE or color:R,G,B."""
    if text.startswith("@"):
        return PinSpec(file=text[1:], mode=mode).validate(f"{option} {text}")
    if text.startswith("color:"):
        try:
            rgb = tuple(float(x) for x in text[6:].split(","))
        except ValueError:
            raise OptionsError(f"{option} {text}: expected color:R,G,B with numbers in [0, 1]") from None
        return PinSpec(color=rgb, mode=mode).validate(f"{option} {text}")
    if not text:
        raise OptionsError(f"{option}: empty pin source")
    return PinSpec(group=text, mode=mode).validate(f"{option} {text}")


def _read_index_file(path: str, what: str) -> np.ndarray:
    import json

    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeError) as e:
        raise OptionsError(f"{what}: cannot read {path} ({e})") from None
    try:
        if text.lstrip().startswith("["):
            vals = json.loads(text)
        else:
            vals = " ".join(line.split("#", 1)[0] for line in text.splitlines()).replace(",", " ").split()
        idx = np.array([int(v) for v in vals], dtype=np.int64)
    except (ValueError, TypeError):
        raise OptionsError(f"{what}: {path} must hold integer vertex indices (0-based)") from None
    return idx


def _vertex_colors(mesh) -> np.ndarray | None:
    """(N,3) OBJ vertex colours (``v x y z r g b``) in 0-1, or None."""
    lay = getattr(mesh, "source_layout", None)
    extra = getattr(lay, "v_extra", None)
    if not extra or not all(len(e.split()) >= 3 for e in extra):
        return None
    try:
        c = np.array([[float(x) for x in e.split()[:3]] for e in extra])
    except ValueError:
        return None
    return c / 255.0 if c.max() > 1.0 else c


def spec_vertices(spec: PinSpec, mesh, what: str = "pin") -> np.ndarray:
    """Sorted vertex ids of ``mesh`` that ``spec`` selects; raises OptionsError naming the pin
    when it selects nothing or indexes outside the mesh."""
    n = mesh.n_vertices
    if spec.group is not None:
        faces = None
        if spec.group in mesh.group_names and mesh.face_group is not None:
            faces = mesh.faces[np.asarray(mesh.face_group) == mesh.group_names.index(spec.group)]
        elif spec.group in mesh.material_names and mesh.face_material is not None:
            faces = mesh.faces[np.asarray(mesh.face_material) == mesh.material_names.index(spec.group)]
        if faces is None or not len(faces):
            names = sorted(set(mesh.group_names) | set(mesh.material_names))
            raise OptionsError(f"{what}: {mesh.name} has no group or material named {spec.group!r} "
                               f"(it has: {', '.join(names) or 'none'})")
        return np.unique(faces)
    if spec.color is not None:
        col = _vertex_colors(mesh)
        if col is None:
            raise OptionsError(f"{what}: {mesh.name} has no vertex colours (OBJ 'v x y z r g b' lines)")
        idx = np.nonzero((np.abs(col - np.asarray(spec.color)) <= COLOR_TOLERANCE).all(1))[0]
        if not len(idx):
            raise OptionsError(f"{what}: no vertex of {mesh.name} has a colour near {tuple(spec.color)}")
        return idx
    idx = _read_index_file(spec.file, what) if spec.file is not None else np.asarray(spec.indices, np.int64)
    if not len(idx):
        raise OptionsError(f"{what}: selects no vertex")
    if idx.min() < 0 or idx.max() >= n:
        raise OptionsError(f"{what}: vertex index {int(idx.max() if idx.max() >= n else idx.min())} is outside "
                           f"[0, {n}) of {mesh.name}")
    return np.unique(idx)


def pin_vertices(garment) -> tuple[np.ndarray, np.ndarray]:
    """(attach ids, fix ids) of a garment's pins; a vertex named by both is fixed."""
    att, fix = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for i, spec in enumerate(getattr(garment, "pins", None) or []):
        ids = spec_vertices(spec.validate(f"{garment.mesh.name}.pins[{i}]"), garment.mesh,
                            f"{garment.mesh.name}.pins[{i}]")
        (att if spec.mode == "attach" else fix).append(ids)
    a, f = np.unique(np.concatenate(att)), np.unique(np.concatenate(fix))
    return np.setdiff1d(a, f), f


def assign_pins(specs: list, garments: list, option: str = "--pin") -> None:
    """Give every garment the command-line pins that apply to it: a group / material pin to each
    garment that has that name (an error when none has), an index file, index list or colour
    mask to the single garment (an error with several). Checks every pin resolves."""
    for g in garments:
        g.pins = list(getattr(g, "pins", None) or [])
    for s in specs:
        what = f"{'--pin' if s.mode == 'attach' else '--fix'} {s.group or ('@' + s.file if s.file else s.color)}"
        if s.group is not None:
            hits = [g for g in garments if s.group in g.mesh.group_names or s.group in g.mesh.material_names]
            if not hits:
                spec_vertices(s, garments[0].mesh, what)      # raises, listing the names there are
        else:
            if len(garments) != 1:
                raise OptionsError(f"{what}: vertex-index files and colour masks need a single garment; "
                                   "pin per garment in a job file (schemas/job.schema.json)")
            hits = garments
        for g in hits:
            spec_vertices(s, g.mesh, what)
            g.pins.append(s)
