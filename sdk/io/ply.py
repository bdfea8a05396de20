"""Strict PLY reader (ASCII and binary): vertices, polygon faces, optional per-vertex UVs.

trimesh's PLY loader accepts a truncated ASCII file (it loads the faces it finds) and reports a
point cloud as an empty mesh; here every element must be complete and the body must end where
the header says, so a damaged file is an error that names what is missing. Allocation is
bounded by the file size: counts are checked against the bytes present before any array exists.
"""
from __future__ import annotations

import numpy as np

from ..errors import InvalidMeshError
from ..mesh import Mesh

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
          "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"))
_MAX_HEADER = 1 << 16


def _header(data: bytes, path: str):
    """(format, elements, body offset); elements = [(name, count, [(prop, type, list count type)])]."""
    end = data.find(b"end_header", 0, _MAX_HEADER)
    if not data.startswith(b"ply") or end < 0:
        raise InvalidMeshError(f"{path}: not a PLY file (no 'ply ... end_header' header)")
    nl = data.find(b"\n", end)
    body = len(data) if nl < 0 else nl + 1
    try:
        lines = data[:end].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise InvalidMeshError(f"{path}: the PLY header is not ASCII") from None
    fmt, elements = None, []
    for ln in lines:
        t = ln.split()
        if not t or t[0] in ("comment", "obj_info"):
            continue
        if t[0] == "format" and len(t) == 3 and t[1] in _FORMATS:
            fmt = t[1]
        elif t[0] == "element" and len(t) == 3 and t[2].isdigit():
            elements.append((t[1], int(t[2]), []))
        elif t[0] == "property" and elements and len(t) == 3 and t[1] in _TYPES:
            elements[-1][2].append((t[2], _TYPES[t[1]], None))
        elif t[0] == "property" and elements and len(t) == 5 and t[1] == "list" and t[2] in _TYPES \
                and t[3] in _TYPES and _TYPES[t[2]][0] in "iu":
            elements[-1][2].append((t[4], _TYPES[t[3]], _TYPES[t[2]]))
        else:
            raise InvalidMeshError(f"{path}: unsupported PLY header line {ln.strip()[:60]!r}")
    if fmt is None:
        raise InvalidMeshError(f"{path}: the PLY header has no valid 'format' line")
    return fmt, elements, body


def _ascii_elements(text: bytes, elements, path: str) -> dict:
    """Each element as {prop: array or list of rows}; one line per element, exact token counts."""
    lines = text.split(b"\n")
    li, out = 0, {}
    for name, count, props in elements:
        if count > len(lines) - li:
            raise InvalidMeshError(f"{path}: truncated PLY: element '{name}' needs {count} lines, "
                                   f"{max(len(lines) - li, 0)} remain")
        rows = []
        for k in range(count):
            tok = lines[li + k].split()
            vals, j = [], 0
            try:
                for _, _, lt in props:
                    if lt is None:
                        vals.append(float(tok[j]))
                        j += 1
                    else:
                        n = int(tok[j])
                        if n < 0:
                            raise ValueError
                        vals.append([float(x) for x in tok[j + 1: j + 1 + n]])
                        if len(vals[-1]) != n:
                            raise IndexError
                        j += 1 + n
            except (IndexError, ValueError):
                raise InvalidMeshError(f"{path}: PLY element '{name}' {k} (line {li + k + 1} of the body) "
                                       f"is incomplete or not numeric") from None
            if j != len(tok):
                raise InvalidMeshError(f"{path}: PLY element '{name}' {k} has {len(tok) - j} extra values")
            rows.append(vals)
        out[name] = {p: [r[i] for r in rows] for i, (p, _, _) in enumerate(props)}
        li += count
    if any(ln.strip() for ln in lines[li:]):
        raise InvalidMeshError(f"{path}: the PLY body has data after its last element")
    return out


def _binary_elements(body: bytes, elements, bo: str, path: str) -> dict:
    """Each element as {prop: array or list of arrays}; lists are read with one fixed-size
    record dtype when every list of the element has the first list's length (the common case)."""
    off, out = 0, {}
    for name, count, props in elements:
        if not props:
            raise InvalidMeshError(f"{path}: PLY element '{name}' has no properties")
        min_size = sum(np.dtype(t if lt is None else lt).itemsize for _, t, lt in props)
        if count * min_size > len(body) - off:
            raise InvalidMeshError(f"{path}: truncated PLY: element '{name}' needs at least {count * min_size} "
                                   f"bytes, {len(body) - off} remain")
        fields, p = [], off  # p: byte position inside the first record, to read its list lengths
        for pname, t, lt in props:
            if lt is None:
                fields.append((pname, bo + t))
                p += np.dtype(t).itemsize
                continue
            if p + np.dtype(lt).itemsize > len(body):
                raise InvalidMeshError(f"{path}: truncated PLY in element '{name}'")
            n = int(np.frombuffer(body, bo + lt, 1, p)[0]) if count else 0
            if n * np.dtype(t).itemsize > len(body) - p:
                raise InvalidMeshError(f"{path}: truncated PLY in element '{name}'")
            fields += [(pname + "__n", bo + lt), (pname, bo + t, (n,))]
            p += np.dtype(lt).itemsize + n * np.dtype(t).itemsize
        rec = np.dtype(fields)
        if count * rec.itemsize > len(body) - off:
            raise InvalidMeshError(f"{path}: truncated PLY: element '{name}' needs {count * rec.itemsize} bytes, "
                                   f"{len(body) - off} remain")
        arr = np.frombuffer(body, rec, count, off)
        for pname, _, lt in props:
            if lt is not None and count and (arr[pname + "__n"] != arr[pname].shape[1]).any():
                raise InvalidMeshError(f"{path}: PLY element '{name}' has lists of varying length "
                                       f"(only uniform lists are supported in binary PLY)")
        out[name] = {pname: arr[pname] for pname, _, _ in props}
        off += count * rec.itemsize
    if off != len(body):
        raise InvalidMeshError(f"{path}: the PLY body has {len(body) - off} bytes after its last element")
    return out


def read_ply(data: bytes, path: str = "<ply>") -> Mesh:
    """Parse PLY bytes into a :class:`Mesh` in the file's frame (polygons fan-triangulated)."""
    fmt, elements, body_off = _header(data, path)
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InvalidMeshError(f"{path}: the PLY has no 'vertex' element")
    if fmt == "ascii":
        el = _ascii_elements(data[body_off:], elements, path)
    else:
        el = _binary_elements(data[body_off:], elements, _FORMATS[fmt], path)
    v = el["vertex"]
    if not all(k in v for k in "xyz"):
        raise InvalidMeshError(f"{path}: the PLY vertex element lacks x, y or z")
    with np.errstate(invalid="ignore"):  # NaN / inf (even signalling NaN) are reported by validate_mesh
        V = np.stack([np.asarray(v[k], np.float64) for k in "xyz"], axis=1).reshape(-1, 3)
    F = np.zeros((0, 3), np.int64)
    face = el.get("face", {})
    rows = face.get("vertex_indices", face.get("vertex_index"))
    if rows is not None and len(rows):
        F = _triangulate(rows, len(V), path)
    uv = None
    for a, b in _UV_NAMES:
        if a in v and b in v:
            with np.errstate(invalid="ignore"):
                uv = np.stack([np.asarray(v[a], np.float64), np.asarray(v[b], np.float64)], axis=1)
            if not np.isfinite(uv).all():
                raise InvalidMeshError(f"{path}: the PLY's texture coordinates hold NaN or infinite values")
            break
    return Mesh(vertices=V, faces=F, uvs=uv, face_uvs=F.copy() if uv is not None else None)


def _triangulate(rows, n_vertices: int, path: str) -> np.ndarray:
    tris = []
    if isinstance(rows, np.ndarray):  # binary, uniform polygon size
        if rows.shape[1] < 3:
            raise InvalidMeshError(f"{path}: PLY faces have fewer than 3 vertices")
        idx = rows.astype(np.int64)
        tris = [idx[:, [0, k, k + 1]] for k in range(1, rows.shape[1] - 1)]
        F = np.stack(tris, axis=1).reshape(-1, 3)
    else:
        for r in rows:
            if len(r) < 3 or any(x != int(x) for x in r):
                raise InvalidMeshError(f"{path}: a PLY face has fewer than 3 vertices or non-integer indices")
            tris += [(r[0], r[k], r[k + 1]) for k in range(1, len(r) - 1)]
        F = np.asarray(tris, np.float64).reshape(-1, 3)
        if np.abs(F).max() > 2 ** 40:
            raise InvalidMeshError(f"{path}: a PLY face index is out of range")
        F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= n_vertices:
        raise InvalidMeshError(f"{path}: a PLY face refers to a vertex outside [0, {n_vertices - 1}]")
    return F
