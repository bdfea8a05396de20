"""Wavefront MTL: the materials an OBJ names, as glTF metallic-roughness terms, and the files
(material libraries, textures) that travel with the OBJ.

Mapping (the one Blender's OBJ importer uses): ``Kd`` -> base colour, ``map_Kd`` -> base colour
texture (the factor is then white, as the texture replaces Kd), ``d`` / ``Tr`` (= 1 - d) ->
alpha, ``map_Bump`` / ``bump`` / ``norm`` -> normal texture (``-bm`` -> its scale), ``Ns`` ->
roughness ``1 - sqrt(Ns / 1000)``, ``Pr`` / ``Pm`` (PBR extension) -> roughness / metallic.
Referenced files are only read when they lie inside the OBJ's folder (a file never pulls in
files from elsewhere); the others are reported.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

from .paths import confined_path

# MTL texture options and how many arguments each takes (-o/-s/-t take 1 to 3 numbers)
_TEX_OPTS = {"-bm": 1, "-boost": 1, "-mm": 2, "-texres": 1, "-clamp": 1, "-blendu": 1, "-blendv": 1,
             "-imfchan": 1, "-type": 1, "-cc": 1, "-o": 3, "-s": 3, "-t": 3}


@dataclass
class MaterialSpec:
    """One surface material: base colour RGBA (0-1), texture paths (absolute, readable), PBR terms."""

    name: str
    base_color: tuple = (0.8, 0.8, 0.8, 1.0)
    base_color_texture: str | None = None
    normal_texture: str | None = None
    normal_scale: float = 1.0
    roughness: float = 0.9
    metallic: float = 0.0


@dataclass
class MaterialLibrary:
    """The materials of an OBJ and the files behind them.

    files: (path relative to the OBJ's folder, absolute path) of each .mtl and texture read;
    warnings: references that could not be followed (missing, or outside the OBJ's folder).
    """

    materials: dict = field(default_factory=dict)
    files: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


def _texture_path(args: list) -> tuple[str, float]:
    """(file name, -bm value) of a ``map_*`` statement's arguments (options skipped)."""
    i, bm = 0, 1.0
    while i < len(args) and args[i].lower() in _TEX_OPTS:
        opt, n = args[i].lower(), _TEX_OPTS[args[i].lower()]
        j = i + 1
        while j < len(args) and j <= i + n and (n != 3 or _is_number(args[j])):
            j += 1
        if opt == "-bm" and j > i + 1 and _is_number(args[i + 1]):
            bm = float(args[i + 1])
        i = j
    return " ".join(args[i:]), bm


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _floats(args: list, n: int, default):
    try:
        return [float(x) for x in args[:n]] if len(args) >= n else default
    except ValueError:
        return default


def parse_mtl(text: str, resolve) -> tuple[dict, list]:
    """Materials of MTL ``text``; ``resolve(name) -> absolute path | None`` locates textures.

    Returns ({name: MaterialSpec}, [texture names that did not resolve]).
    """
    mats, missing, cur, alpha = {}, [], None, {}
    for raw in text.splitlines():
        parts = raw.strip().split()
        if not parts or parts[0].startswith("#"):
            continue
        tag, args = parts[0].lower(), parts[1:]
        if tag == "newmtl":
            cur = MaterialSpec(name=" ".join(args) or "default")
            mats[cur.name] = cur
            continue
        if cur is None:
            continue
        if tag == "kd":
            rgb = _floats(args, 3, None) or _floats(args, 1, [0.8]) * 3
            cur.base_color = (*[min(max(c, 0.0), 1.0) for c in rgb[:3]], cur.base_color[3])
        elif tag == "d" and args:
            alpha[cur.name] = _floats(args[-1:], 1, [1.0])[0]
        elif tag == "tr" and args and cur.name not in alpha:
            alpha[cur.name] = 1.0 - _floats(args[-1:], 1, [0.0])[0]
        elif tag == "ns" and args:
            ns = min(max(_floats(args, 1, [0.0])[0], 0.0), 1000.0)
            cur.roughness = 1.0 - (ns / 1000.0) ** 0.5
        elif tag == "pr" and args:
            cur.roughness = min(max(_floats(args, 1, [0.9])[0], 0.0), 1.0)
        elif tag == "pm" and args:
            cur.metallic = min(max(_floats(args, 1, [0.0])[0], 0.0), 1.0)
        elif tag in ("map_kd", "map_bump", "bump", "norm"):
            name, bm = _texture_path(args)
            p = resolve(name) if name else None
            if p is None:
                missing.append(name)
            elif tag == "map_kd":
                cur.base_color_texture = p
            else:
                cur.normal_texture, cur.normal_scale = p, bm
    for name, a in alpha.items():
        m = mats[name]
        m.base_color = (*m.base_color[:3], min(max(a, 0.0), 1.0))
    for m in mats.values():
        if m.base_color_texture:  # the texture replaces Kd (Blender, most viewers)
            m.base_color = (1.0, 1.0, 1.0, m.base_color[3])
    return mats, missing


def obj_material_library(mesh) -> MaterialLibrary:
    """The materials behind an OBJ mesh's ``mtllib`` lines (empty for other sources)."""
    lib = MaterialLibrary()
    lines = getattr(mesh.source_layout, "lines", None)
    if not mesh.source or lines is None:
        return lib
    root = os.path.dirname(os.path.abspath(mesh.source))
    real_root = os.path.realpath(root)
    names = [ln.strip()[len("mtllib"):].strip() for ln in lines if ln.strip().startswith("mtllib")]
    for name in names:
        p = confined_path(root, name)
        if p is None or not os.path.isfile(p):
            lib.warnings.append(f"{mesh.source}: material library {name!r} is missing or outside the OBJ's folder")
            continue
        with open(p, "rb") as f:
            text = f.read().decode("utf-8", errors="replace")
        lib.files.append((os.path.relpath(p, real_root), p))
        mtl_dir = os.path.relpath(os.path.dirname(p), real_root)

        def resolve(tex, mtl_dir=mtl_dir):
            q = confined_path(root, os.path.normpath(os.path.join(mtl_dir, tex.replace("\\", "/"))))
            return q if q is not None and os.path.isfile(q) else None

        mats, missing = parse_mtl(text, resolve)
        for m in mats.values():
            for t in (m.base_color_texture, m.normal_texture):
                if t and (os.path.relpath(t, real_root), t) not in lib.files:
                    lib.files.append((os.path.relpath(t, real_root), t))
        lib.materials.update(mats)
        lib.warnings += [f"{p}: texture {t!r} is missing or outside the OBJ's folder" for t in missing]
    return lib
