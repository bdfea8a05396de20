"""Loading and saving garments and characters.

On load every mesh is brought to the internal frame (metres, y-up, facing +z) and the change is
recorded in ``mesh.frame``; on save the inverse is applied, so results land in the user's frame
and units. Input files are never modified; outputs are written atomically.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidMeshError, OptionsError
from ..mesh import Frame, Mesh, vertex_normals
from .atomic import write_bytes_atomic, write_text_atomic
from .gltf import read_gltf
from .gltf_write import split_seams, uv_to_gltf, write_glb
from .obj import decode_obj, format_obj, parse_obj
from .paths import check_not_input
from .ply import read_ply
from .validate import validate_mesh

__all__ = ["load_mesh", "save_mesh", "load_garment", "load_character", "Garment", "Character",
           "detect_units", "write_bytes_atomic", "write_text_atomic", "split_seams", "write_glb"]

_UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_ZUP = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))  # (x, y, z)_z-up -> (x, z, -y): -90° about x
_YUP = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def detect_units(extent: float) -> str:
    """Guess a file's unit from its largest extent (a garment or a character is 0.05-5 m)."""
    if extent <= 5.0:
        return "m"
    if extent <= 500.0:
        return "cm"
    return "mm"


def _read_any(path: str) -> Mesh:
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        with open(path, "rb") as f:
            text, encoding = decode_obj(f.read(), path)
        return parse_obj(text, path, encoding)
    if ext in (".glb", ".gltf"):
        return read_gltf(path)
    if ext == ".ply":
        with open(path, "rb") as f:
            return read_ply(f.read(), path)
    try:
        import trimesh

        tm = trimesh.load(path, process=False, maintain_order=True, force="mesh")
    except Exception as e:  # trimesh raises many types; the user needs the file and the reason
        raise InvalidMeshError(f"{path}: could not be read as a mesh ({type(e).__name__}: {e})") from None
    if not hasattr(tm, "faces"):
        raise InvalidMeshError(f"{path}: holds no triangle mesh")
    uv = getattr(getattr(tm, "visual", None), "uv", None)
    faces = np.asarray(tm.faces, dtype=np.int64).reshape(-1, 3)
    return Mesh(vertices=np.asarray(tm.vertices, dtype=np.float64).reshape(-1, 3), faces=faces,
                uvs=np.asarray(uv, np.float64) if uv is not None and len(uv) == len(tm.vertices) else None,
                face_uvs=faces.copy() if uv is not None and len(uv) == len(tm.vertices) else None)


# Largest coordinate magnitude read, in file units: 10 m in mm is 1e4; 1e9 leaves room for any
# offset scene while keeping squares and cross products far from float64 overflow.
MAX_COORD = 1e9


def _check_magnitude(V: np.ndarray, path: str, what: str) -> None:
    big = np.isfinite(V) & (np.abs(V) > MAX_COORD)
    if big.any():
        i = int(np.argmax(big.any(axis=1)))
        raise InvalidMeshError(f"{path}: the {what} has coordinates beyond ±{MAX_COORD:.0e} file units "
                               f"(first at vertex {i}); not a plausible mesh in m, cm or mm")


def load_mesh(path, units: str = "auto", up: str = "y", what: str = "mesh") -> Mesh:
    """Read any supported mesh file into the internal frame and validate it.

    units: 'auto' | 'm' | 'cm' | 'mm'. up: 'y' | 'z' | 'auto' (auto picks z when the z extent
    clearly exceeds the y extent, which only makes sense for standing characters).
    """
    path = os.fspath(path)
    if units not in ("auto", *_UNIT_SCALE):
        raise OptionsError(f"units: {units!r} is not one of auto, m, cm, mm")
    if up not in ("auto", "y", "z"):
        raise OptionsError(f"up: {up!r} is not one of auto, y, z")
    if not os.path.isfile(path):
        raise InvalidMeshError(f"{path}: file not found")
    try:
        mesh = _read_any(path)
    except InvalidMeshError:
        raise
    except (OSError, ValueError, KeyError, IndexError, TypeError, UnicodeError, RecursionError) as e:
        raise InvalidMeshError(f"{path}: unreadable {what} file ({type(e).__name__}: {e})") from None
    mesh.source = path
    mesh.name = os.path.splitext(os.path.basename(path))[0]
    _check_magnitude(mesh.vertices, path, what)
    if len(mesh.vertices) and np.isfinite(mesh.vertices).all():
        ptp = np.ptp(mesh.vertices, axis=0)
        if up == "auto":
            up = "z" if ptp[2] > 1.3 * ptp[1] else "y"
        u = detect_units(float(ptp.max())) if units == "auto" else units
    else:
        u = "m" if units == "auto" else units
        up = "y" if up == "auto" else up
    frame = Frame(scale=_UNIT_SCALE[u], rotation=_ZUP if up == "z" else _YUP, unit=u, up=up)
    mesh.frame = frame
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/inf are reported by validate_mesh
        mesh.vertices = frame.to_internal(mesh.vertices)
        if mesh.normals is not None:
            mesh.normals = np.asarray(mesh.normals) @ frame.R.T
    # skin matrices stay in the file's frame: rigged output is written back in that frame
    validate_mesh(mesh, what)
    return mesh


def _corner_normals(mesh: Mesh, vertices: np.ndarray) -> np.ndarray | None:
    """New values for the mesh's own normal list, or NaN rows for normals that did not change.

    Each normal index gets the area-weighted sum of the new face normals of the corners that
    use it: a normal shared around a vertex becomes its smooth vertex normal, a per-face normal
    (hard edge) stays the face normal, so the file's smoothing survives.
    """
    if mesh.normals is None or mesh.face_normals is None:
        return None
    from ..mesh import face_normals

    fn = face_normals(vertices, mesh.faces)
    idx = mesh.face_normals.ravel()
    ok = idx >= 0
    src = np.repeat(fn, 3, axis=0)[ok]
    acc = np.stack([np.bincount(idx[ok], weights=src[:, c], minlength=len(mesh.normals)) for c in range(3)], 1)
    ln = np.linalg.norm(acc, axis=1, keepdims=True)
    new = np.where(ln > 0, acc / np.maximum(ln, 1e-30), mesh.normals)
    old = mesh.normals / np.maximum(np.linalg.norm(mesh.normals, axis=1, keepdims=True), 1e-30)
    same = (new * old).sum(1) > 1 - 1e-9
    new[same] = np.nan
    return new


def save_mesh(mesh: Mesh, path, vertices: np.ndarray | None = None) -> str:
    """Write ``mesh`` (optionally with new internal-frame ``vertices``) to ``path`` atomically.

    .obj keeps the source OBJ's structure (only v/vn numbers change); .glb splits UV seams (glTF
    needs per-vertex UVs) and stores the input vertex index as the ``_SOURCE_INDEX`` attribute;
    other extensions go through trimesh.
    """
    path = os.fspath(path)
    V = mesh.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
    if V.shape != mesh.vertices.shape:
        raise InvalidMeshError(f"{path}: {V.shape[0]} vertices given for a mesh of {mesh.n_vertices}")
    check_not_input(path, [mesh.source])
    P = mesh.frame.to_file(V)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        N = _corner_normals(mesh, V)
        text = format_obj(mesh, P, None if N is None else mesh.frame.directions_to_file(N))
        write_bytes_atomic(path, text.encode(getattr(mesh.source_layout, "encoding", "utf-8")))
    elif ext == ".glb":
        src, faces, uv = split_seams(mesh)
        write_glb(path, [{"name": mesh.name, "vertices": P[src], "faces": faces, "uvs": uv_to_gltf(mesh, uv),
                          "normals": mesh.frame.directions_to_file(vertex_normals(V, mesh.faces))[src],
                          "source_index": src}])
    else:
        import trimesh

        tm = trimesh.Trimesh(P, mesh.faces, process=False)
        data = tm.export(file_type=ext.lstrip(".") or "ply")
        write_bytes_atomic(path, data if isinstance(data, bytes) else data.encode("utf-8"))
    return path


class _OnMesh:
    """Something made of a ``mesh``: its vertices (N,3) m and faces (F,3)."""

    @property
    def vertices(self) -> np.ndarray:
        return self.mesh.vertices

    @property
    def faces(self) -> np.ndarray:
        return self.mesh.faces


@dataclass
class Garment(_OnMesh):
    """A garment to dress: its mesh plus per-vertex piece and layer ids.

    piece (N,) int: face group when the file has groups, else connected component.
    layer (N,) int: 0 = innermost; set by the caller for multi-garment outfits.
    materials: piece name -> material preset name (missing pieces use ``material``).
    pins: :class:`sdk.pins.PinSpec` list (vertices attached to the body or fixed in place).
    """

    mesh: Mesh
    piece: np.ndarray
    piece_names: list
    layer: np.ndarray
    material: str = "cotton"
    materials: dict = field(default_factory=dict)
    pins: list = field(default_factory=list)


@dataclass
class Character(_OnMesh):
    """A character to dress: its mesh (with its skin when the file had one)."""

    mesh: Mesh


def garment_from_mesh(mesh: Mesh, layer: int = 0, material: str = "cotton") -> Garment:
    if mesh.face_group is not None and len(mesh.group_names) > 1:
        # a vertex shared by two groups belongs to the first group that uses it
        piece = np.full(mesh.n_vertices, -1, dtype=np.int64)
        order = np.argsort(mesh.face_group, kind="stable")
        fv = mesh.faces[order].ravel()
        fg = np.repeat(mesh.face_group[order], 3)
        first = np.unique(fv[::-1], return_index=True)
        piece[first[0]] = fg[::-1][first[1]]
        names = list(mesh.group_names)
        if (piece < 0).any():
            piece[piece < 0] = len(names)
            names.append("loose")
    else:
        piece = mesh.vertex_pieces()
        names = [f"piece_{i}" for i in range(int(piece.max()) + 1)]
    return Garment(mesh=mesh, piece=piece, piece_names=names,
                   layer=np.full(mesh.n_vertices, layer, dtype=np.int64), material=material)


def load_garment(path, units: str = "auto", up: str = "y", layer: int = 0, material: str = "cotton") -> Garment:
    """Load a rest-posed garment (A/T-pose, upright). Garments default to up='y' because a
    garment's own extents do not reveal its up axis reliably (shorts are wider than tall)."""
    return garment_from_mesh(load_mesh(path, units=units, up=up, what="garment"), layer, material)


def load_character(path, units: str = "auto", up: str = "auto") -> Character:
    """Load a posed character; up='auto' detects z-up exports of standing characters."""
    return Character(mesh=load_mesh(path, units=units, up=up, what="character"))
