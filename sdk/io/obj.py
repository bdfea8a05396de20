"""Wavefront OBJ reading and writing that keeps the file's structure.

trimesh either keeps the vertex order or the per-corner UVs of an OBJ, never both (a vertex on a
UV seam has several ``vt``). Garment UVs are the asset's value, so we parse OBJ ourselves:
positions in file order, the ``vt``/``vn`` lists, per-corner indices, groups/objects,
``mtllib``/``usemtl``. Writing a result back re-emits every original line unchanged except the
numbers on ``v`` lines.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidMeshError
from ..mesh import Mesh


@dataclass
class ObjLayout:
    """Everything needed to re-emit the source file: its lines and which ones are ``v`` lines."""

    lines: list            # original lines (without newline)
    v_line_index: np.ndarray  # (N,) index into ``lines`` of each vertex's ``v`` line
    v_extra: list          # per vertex: trailing text after x y z (w or vertex colour), '' if none
    vn_line_index: np.ndarray  # (K,) index into ``lines`` of each ``vn`` line
    v_file: np.ndarray      # (N,3) positions as parsed: unchanged vertices keep their text
    newline: str = "\n"
    encoding: str = "utf-8"  # the file's (see decode_obj); written back the same way


_MAX_INDEX = 1 << 40  # far beyond any mesh, far inside int64


def decode_obj(data: bytes, path: str) -> tuple[str, str]:
    """(text, encoding) of an OBJ file's bytes.

    OBJ has no declared encoding: UTF-8 is tried first, then latin-1 (every byte maps to one
    character, so a cp1252 comment from a Windows exporter loads, and writing the file back in
    latin-1 reproduces its bytes). NUL bytes mean binary data, not an OBJ: refused.
    """
    nul = data.find(b"\x00")
    if nul >= 0:
        raise InvalidMeshError(f"{path}: contains a NUL byte at offset {nul}; not an OBJ text file")
    try:
        if data.startswith(b"\xef\xbb\xbf"):  # a BOM would hide the first line's tag
            return data[3:].decode("utf-8"), "utf-8-sig"
        return data.decode("utf-8"), "utf-8"
    except UnicodeDecodeError:
        return data.decode("latin-1"), "latin-1"


def _split_lines(text: str) -> tuple[list, str]:
    """Physical lines and the newline style; only \\n, \\r\\n and a lone \\r end a line (not the
    other characters str.splitlines() splits on, which would change the text on write-back)."""
    if "\n" not in text and "\r" in text:
        return text.split("\r"), "\r"
    newline = "\r\n" if "\r\n" in text[:4096] else "\n"
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return [ln[:-1] if ln.endswith("\r") else ln for ln in lines], newline


def _index(tok: str, n: int, what: str, path: str, lineno: int) -> int:
    """OBJ index (1-based, negative = relative to the current end) -> 0-based."""
    try:
        i = int(tok)
    except ValueError:
        raise InvalidMeshError(f"{path}:{lineno}: bad {what} index {tok!r}") from None
    if abs(i) > _MAX_INDEX:
        raise InvalidMeshError(f"{path}:{lineno}: {what} index {tok[:24]} is out of range")
    if i > 0:
        return i - 1
    if i < 0:
        return n + i
    raise InvalidMeshError(f"{path}:{lineno}: {what} index 0 is not valid in OBJ (1-based)")


def _floats(parts: list, k: int, path: str, lineno: int, what: str) -> list:
    if len(parts) < k:
        raise InvalidMeshError(f"{path}:{lineno}: '{what}' line needs {k} numbers, got {len(parts)}")
    try:
        return [float(x) for x in parts[:k]]
    except ValueError:
        raise InvalidMeshError(f"{path}:{lineno}: non-numeric value on a '{what}' line") from None


def parse_obj(text: str, path: str = "<obj>", encoding: str = "utf-8") -> Mesh:
    """Parse OBJ text into a :class:`Mesh` in the file's own frame (no unit/axis change).

    Polygons are fan-triangulated (faces keep file order; an n-gon becomes n-2 consecutive
    triangles). Missing ``vt``/``vn`` on some faces are recorded as -1.
    """
    raw_lines, newline = _split_lines(text)
    lines: list = []
    # join backslash continuations so a logical line is one entry, but remember the raw text
    buf = ""
    for ln in raw_lines:
        if ln.endswith("\\"):
            buf += ln[:-1] + " "
            continue
        lines.append(buf + ln)
        buf = ""
    if buf:
        lines.append(buf)

    verts, v_idx, v_extra, uvs, norms, vn_idx = [], [], [], [], [], []
    tri_v, tri_t, tri_n, tri_g, tri_m = [], [], [], [], []
    groups: list = []
    mats: list = []
    cur_g, cur_m = -1, -1
    group_of: dict = {}
    mat_of: dict = {}
    for li, line in enumerate(lines):
        s = line.strip()
        if not s or s[0] == "#":
            continue
        parts = s.split()
        tag = parts[0]
        if tag == "v":
            xyz = _floats(parts[1:], 3, path, li + 1, "v")
            verts.append(xyz)
            v_idx.append(li)
            # keep trailing fields verbatim (w or r g b) so they survive a round trip
            rest = s.split(None, 4)
            v_extra.append(rest[4] if len(rest) > 4 else "")
        elif tag == "vt":
            uv = _floats(parts[1:], min(max(len(parts) - 1, 1), 2), path, li + 1, "vt")
            uvs.append([uv[0], uv[1] if len(uv) > 1 else 0.0])
        elif tag == "vn":
            norms.append(_floats(parts[1:], 3, path, li + 1, "vn"))
            vn_idx.append(li)
        elif tag == "f" or tag == "fo":
            if len(parts) < 4:
                raise InvalidMeshError(f"{path}:{li + 1}: a face needs at least 3 vertices")
            cv, ct, cn = [], [], []
            for tok in parts[1:]:
                sub = tok.split("/")
                cv.append(_index(sub[0], len(verts), "vertex", path, li + 1))
                ct.append(_index(sub[1], len(uvs), "texture", path, li + 1)
                          if len(sub) > 1 and sub[1] else -1)
                cn.append(_index(sub[2], len(norms), "normal", path, li + 1)
                          if len(sub) > 2 and sub[2] else -1)
            for k in range(1, len(cv) - 1):
                tri_v.append((cv[0], cv[k], cv[k + 1]))
                tri_t.append((ct[0], ct[k], ct[k + 1]))
                tri_n.append((cn[0], cn[k], cn[k + 1]))
                tri_g.append(cur_g)
                tri_m.append(cur_m)
        elif tag in ("g", "o"):
            name = " ".join(parts[1:]) or "default"
            if name not in group_of:
                group_of[name] = len(groups)
                groups.append(name)
            cur_g = group_of[name]
        elif tag == "usemtl":
            name = " ".join(parts[1:])
            if name not in mat_of:
                mat_of[name] = len(mats)
                mats.append(name)
            cur_m = mat_of[name]

    V = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(tri_v, dtype=np.int64).reshape(-1, 3)
    T = np.asarray(tri_t, dtype=np.int64).reshape(-1, 3)
    Nn = np.asarray(tri_n, dtype=np.int64).reshape(-1, 3)
    G = np.asarray(tri_g, dtype=np.int32)
    M = np.asarray(tri_m, dtype=np.int32)
    has_uv = len(uvs) > 0 and (T >= 0).any()
    has_n = len(norms) > 0 and (Nn >= 0).any()
    if len(F) and F.min() < 0:
        raise InvalidMeshError(f"{path}: a face refers to a vertex before the first 'v' line")
    if has_uv and (T.max() >= len(uvs) or T[T != -1].min() < 0):
        raise InvalidMeshError(f"{path}: a face refers to a 'vt' that does not exist")
    if has_n and (Nn.max() >= len(norms) or Nn[Nn != -1].min() < 0):
        raise InvalidMeshError(f"{path}: a face refers to a 'vn' that does not exist")
    if groups and (G < 0).any():
        # faces before the first g/o line form an unnamed group
        groups = groups + ["default"]
        G = np.where(G < 0, len(groups) - 1, G).astype(np.int32)
    layout = ObjLayout(lines=lines, v_line_index=np.asarray(v_idx, dtype=np.int64),
                       v_extra=v_extra, vn_line_index=np.asarray(vn_idx, dtype=np.int64), v_file=V.copy(),
                       newline=newline, encoding=encoding)
    return Mesh(
        vertices=V, faces=F,
        uvs=np.asarray(uvs, dtype=np.float64).reshape(-1, 2) if has_uv else None,
        face_uvs=T if has_uv else None,
        normals=np.asarray(norms, dtype=np.float64).reshape(-1, 3) if has_n else None,
        face_normals=Nn if has_n else None,
        face_group=G if groups else None, group_names=groups,
        face_material=M if mats else None, material_names=mats,
        source_layout=layout,
    )


def _fmt(x: float) -> str:
    # 9 significant digits: float32-exact, short, and stable across platforms
    s = f"{x:.9g}"
    return "0" if s == "-0" else s


def format_obj(mesh: Mesh, file_vertices: np.ndarray, file_normals: np.ndarray | None = None) -> str:
    """OBJ text for ``mesh`` with positions ``file_vertices`` (already in the file's frame).

    If the mesh came from an OBJ, every original line is kept and only the numbers of ``v``
    lines (and of ``vn`` lines when ``file_normals`` (K,3) is given; NaN rows keep the line)
    change; otherwise a fresh
    OBJ with v/vt/vn/g/usemtl/f is written.
    """
    lay = mesh.source_layout if isinstance(mesh.source_layout, ObjLayout) else None
    P = np.asarray(file_vertices, dtype=np.float64)
    if lay is not None and len(lay.v_line_index) == len(P):
        out = list(lay.lines)
        changed = np.flatnonzero((P != lay.v_file).any(axis=1))
        for i in changed:
            li = lay.v_line_index[i]
            x, y, z = P[i]
            extra = lay.v_extra[i]
            out[li] = f"v {_fmt(x)} {_fmt(y)} {_fmt(z)}" + (f" {extra}" if extra else "")
        if file_normals is not None and len(file_normals) == len(lay.vn_line_index):
            for (a, b, c), li in zip(file_normals, lay.vn_line_index):
                if np.isfinite(a):  # NaN marks a normal that did not change: keep its text
                    out[li] = f"vn {_fmt(a)} {_fmt(b)} {_fmt(c)}"
        return lay.newline.join(out) + lay.newline
    return _fresh_obj(mesh, P, file_normals)


def _fresh_obj(mesh: Mesh, P: np.ndarray, file_normals: np.ndarray | None) -> str:
    rows = [f"# written by LUIVITON ({mesh.name})"]
    rows += [f"v {_fmt(a)} {_fmt(b)} {_fmt(c)}" for a, b, c in P]
    if mesh.uvs is not None:
        rows += [f"vt {_fmt(u)} {_fmt(v)}" for u, v in mesh.uvs]
    if mesh.normals is not None:
        N = mesh.frame.directions_to_file(mesh.normals)
        if file_normals is not None:
            N = np.where(np.isfinite(file_normals), file_normals, N)
        rows += [f"vn {_fmt(a)} {_fmt(b)} {_fmt(c)}" for a, b, c in N]
    F = mesh.faces + 1
    T = mesh.face_uvs + 1 if mesh.face_uvs is not None else None
    Nn = mesh.face_normals + 1 if mesh.face_normals is not None else None
    cur_g = cur_m = None
    for fi in range(len(F)):
        if mesh.face_group is not None and mesh.face_group[fi] != cur_g:
            cur_g = mesh.face_group[fi]
            rows.append(f"g {mesh.group_names[cur_g]}")
        if mesh.face_material is not None and mesh.face_material[fi] != cur_m:
            cur_m = mesh.face_material[fi]
            if cur_m >= 0:
                rows.append(f"usemtl {mesh.material_names[cur_m]}")
        corners = []
        for k in range(3):
            t = T[fi, k] if T is not None and T[fi, k] > 0 else None
            n = Nn[fi, k] if Nn is not None and Nn[fi, k] > 0 else None
            if t is None and n is None:
                corners.append(f"{F[fi, k]}")
            elif n is None:
                corners.append(f"{F[fi, k]}/{t}")
            else:
                corners.append(f"{F[fi, k]}/{t if t is not None else ''}/{n}")
        rows.append("f " + " ".join(corners))
    return "\n".join(rows) + "\n"
