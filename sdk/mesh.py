"""Plain mesh containers shared by every stage.

A :class:`Mesh` is arrays plus a little metadata; it knows nothing about files (``sdk.io`` does)
and nothing about garments or bodies (the stages do). Units are metres, y is up.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class Frame:
    """The change of frame applied on load, so saving can put results back in the user's frame.

    ``internal = scale * (rotation @ file_xyz)``; ``file_xyz = rotation.T @ internal / scale``.
    ``scale`` converts the file's unit to metres (1, 0.01 or 0.001); ``rotation`` (3,3) maps the
    file's up axis to +y (identity for y-up files).
    """

    scale: float = 1.0
    rotation: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    unit: str = "m"
    up: str = "y"

    @property
    def R(self) -> np.ndarray:
        return np.asarray(self.rotation, dtype=np.float64)

    def to_internal(self, xyz: np.ndarray) -> np.ndarray:
        return (np.asarray(xyz, np.float64) @ self.R.T) * self.scale

    def to_file(self, xyz: np.ndarray) -> np.ndarray:
        return (np.asarray(xyz, np.float64) / self.scale) @ self.R

    def directions_to_file(self, d: np.ndarray) -> np.ndarray:
        return np.asarray(d, np.float64) @ self.R

    def to_json(self) -> dict:
        return {"scale": self.scale, "rotation": [list(r) for r in self.rotation],
                "unit": self.unit, "up": self.up}


@dataclass
class Skin:
    """A glTF-style skin: per-vertex joint indices/weights into ``joint_names``.

    joints (N,4) int, weights (N,4) float, inverse_bind (J,4,4), joint_parents (J,) (-1 root),
    joint_world_rest (J,4,4) world matrices of the joints as the file poses them (its scene
    pose; the bind pose is ``inv(inverse_bind)``), in the file's frame; index: the skin's index
    in its glTF file.
    """

    joint_names: list
    joint_parents: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    inverse_bind: np.ndarray
    joint_world_rest: np.ndarray
    index: int = 0


@dataclass
class Mesh:
    """Triangle mesh with optional per-corner UVs/normals and face groups.

    vertices (N,3) float64 metres; faces (F,3) int64; uvs (T,2) + face_uvs (F,3) index per corner
    (so UV seams survive); normals (K,3) + face_normals (F,3); face_group (F,) int32 into
    ``group_names`` (OBJ g/o, glTF primitives: garment pieces); face_material (F,) into
    ``material_names``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray | None = None
    face_uvs: np.ndarray | None = None
    normals: np.ndarray | None = None
    face_normals: np.ndarray | None = None
    face_group: np.ndarray | None = None
    group_names: list = field(default_factory=list)
    face_material: np.ndarray | None = None
    material_names: list = field(default_factory=list)
    name: str = "mesh"
    source: str | None = None
    frame: Frame = field(default_factory=Frame)
    skin: Skin | None = None
    # Opaque per-format data that lets the writer reproduce the input file (e.g. OBJ lines).
    source_layout: object = None

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def with_vertices(self, vertices: np.ndarray) -> "Mesh":
        """A copy with new positions (same topology, UVs, groups, layout)."""
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != self.vertices.shape:
            raise ValueError(f"new vertices {v.shape} do not match {self.vertices.shape}")
        return replace(self, vertices=v)

    def bounds(self) -> np.ndarray:
        return np.stack([self.vertices.min(0), self.vertices.max(0)])

    def edges_unique(self) -> np.ndarray:
        """(E,2) sorted unique undirected edges."""
        e = np.sort(self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        return np.unique(e, axis=0)

    def vertex_pieces(self) -> np.ndarray:
        """(N,) connected-component id per vertex (faces sharing a vertex are connected)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        n = self.n_vertices
        e = self.faces[:, [0, 1, 1, 2]].reshape(-1, 2)
        g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        return connected_components(g, directed=False)[1]

    def area_weighted_normals(self) -> np.ndarray:
        """(N,3) unit vertex normals from area-weighted face normals (zeros stay zero)."""
        return vertex_normals(self.vertices, self.faces)


def check_arrays(vertices, faces, what: str = "mesh", min_vertices: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The one mesh-array check of the stages: vertices (N,3) finite, faces a non-empty (F,3)
    array of integer indices into them (integral floats accepted). Returns (vertices float64,
    faces int64); raises :class:`sdk.InvalidMeshError` naming ``what`` and the problem."""
    from .errors import InvalidMeshError

    try:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
    except (TypeError, ValueError) as e:
        raise InvalidMeshError(f"{what}: vertices/faces are not numeric arrays ({e})") from None
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < max(min_vertices, 1):
        raise InvalidMeshError(f"{what}: vertices must be an (N,3) array with N >= {max(min_vertices, 1)}, "
                               f"got shape {v.shape}")
    if not np.isfinite(v).all():
        raise InvalidMeshError(f"{what}: {int((~np.isfinite(v)).any(1).sum())} vertices contain NaN or inf")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InvalidMeshError(f"{what}: faces must be a non-empty (F,3) array, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer) and not (np.issubdtype(f.dtype, np.number) and np.isfinite(f).all()
                                                       and np.all(np.mod(f, 1) == 0)):
        raise InvalidMeshError(f"{what}: faces must hold integer vertex indices, got {f.dtype}")
    f = f.astype(np.int64, copy=False)
    if f.min() < 0 or f.max() >= len(v):
        raise InvalidMeshError(f"{what}: face indices out of range [0, {len(v)})")
    return v, f


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,3) unnormalised face normals (length = 2 × area)."""
    v = vertices[faces]
    return np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,3) unit area-weighted vertex normals."""
    fn = face_normals(vertices, faces)
    idx = np.asarray(faces).ravel()
    n = np.stack([np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(vertices))
                  for c in range(3)], axis=1)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
