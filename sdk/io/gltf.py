"""Minimal glTF 2.0 / GLB reader: triangle primitives, UVs, materials, skins (writing: gltf_write.py).

trimesh reads glTF geometry but drops skins; we need the skin (joints, inverse bind matrices,
per-vertex JOINTS_0/WEIGHTS_0) to transfer the character's rig to the garment, and we need to
write a GLB whose garment is bound to that skeleton. This module does just that much.
"""
from __future__ import annotations

import base64
import json
import os
import struct

import numpy as np

from ..errors import InvalidMeshError
from ..mesh import Mesh, Skin

_CTYPE = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORM_DIV = {np.uint8: 255.0, np.uint16: 65535.0, np.int8: 127.0, np.int16: 32767.0}


def _read_container(path: str) -> tuple[dict, list]:
    with open(path, "rb") as f:
        data = f.read()
    base = os.path.dirname(os.path.abspath(path))
    bin_chunk = None
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise InvalidMeshError(f"{path}: truncated GLB header")
        _, _, length = struct.unpack_from("<III", data, 0)
        off, js = 12, None
        while off + 8 <= min(length, len(data)):
            clen, ctype = struct.unpack_from("<II", data, off)
            chunk = data[off + 8: off + 8 + clen]
            if ctype == 0x4E4F534A:
                js = json.loads(chunk.decode("utf-8"))
            elif ctype == 0x004E4942:
                bin_chunk = chunk
            off += 8 + clen
        if js is None:
            raise InvalidMeshError(f"{path}: GLB has no JSON chunk")
    else:
        try:
            js = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InvalidMeshError(f"{path}: not a glTF file ({e})") from None
    buffers = []
    for i, b in enumerate(js.get("buffers", [])):
        uri = b.get("uri")
        if uri is None:
            if bin_chunk is None:
                raise InvalidMeshError(f"{path}: buffer {i} has no data")
            buffers.append(bin_chunk)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            p = os.path.join(base, uri)
            if not os.path.isfile(p):
                raise InvalidMeshError(f"{path}: external buffer {uri!r} not found")
            with open(p, "rb") as f:
                buffers.append(f.read())
    return js, buffers


def _accessor(js: dict, buffers: list, idx: int, path: str) -> np.ndarray:
    acc = js["accessors"][idx]
    dt = _CTYPE.get(acc["componentType"])
    if dt is None:
        raise InvalidMeshError(f"{path}: accessor {idx} has unknown componentType")
    nc = _NCOMP[acc["type"]]
    count = acc["count"]
    out = np.zeros((count, nc), dtype=dt)
    if "bufferView" in acc:
        bv = js["bufferViews"][acc["bufferView"]]
        buf = buffers[bv["buffer"]]
        start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
        item = np.dtype(dt).itemsize * nc
        stride = bv.get("byteStride", item)
        need = start + stride * (count - 1) + item if count else start
        if need > len(buf):
            raise InvalidMeshError(f"{path}: accessor {idx} reads past the end of its buffer")
        raw = np.frombuffer(buf, dtype=np.uint8, count=need - start, offset=start)
        if stride == item:
            out = raw[: item * count].view(dt).reshape(count, nc).copy()
        else:
            rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1))
            out = rows.copy().view(dt).reshape(count, nc)
    if "sparse" in acc:
        sp = acc["sparse"]
        ii = _view(js, buffers, sp["indices"], np.dtype(_CTYPE[sp["indices"]["componentType"]]), sp["count"], 1)
        vv = _view(js, buffers, sp["values"], np.dtype(dt), sp["count"], nc)
        out = out.copy()
        out[ii.ravel().astype(np.int64)] = vv
    if acc.get("normalized") and dt in _NORM_DIV:
        return out.astype(np.float64) / _NORM_DIV[dt]
    return out


def _view(js, buffers, ref, dt, count, nc):
    bv = js["bufferViews"][ref["bufferView"]]
    start = bv.get("byteOffset", 0) + ref.get("byteOffset", 0)
    return np.frombuffer(buffers[bv["buffer"]], dtype=dt, count=count * nc, offset=start).reshape(count, nc)


def _quat_to_mat(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _local_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    M = np.eye(4)
    s = np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    M[:3, :3] = _quat_to_mat(node.get("rotation", [0, 0, 0, 1])) * s
    M[:3, 3] = node.get("translation", [0, 0, 0])
    return M


def _world_matrices(js: dict) -> tuple[np.ndarray, np.ndarray]:
    nodes = js.get("nodes", [])
    n = len(nodes)
    parent = -np.ones(n, dtype=np.int64)
    for i, nd in enumerate(nodes):
        for c in nd.get("children", []):
            parent[c] = i
    world = np.zeros((n, 4, 4))
    done = np.zeros(n, dtype=bool)

    def solve(i):
        if done[i]:
            return world[i]
        loc = _local_matrix(nodes[i])
        world[i] = loc if parent[i] < 0 else solve(parent[i]) @ loc
        done[i] = True
        return world[i]

    for i in range(n):
        solve(i)
    return world, parent


def read_gltf(path: str) -> Mesh:
    """All triangle primitives of a glTF/GLB, in world space of the file, as one :class:`Mesh`.

    Each primitive becomes a face group (a garment piece); TEXCOORD_0 becomes per-corner UVs
    (per-vertex in glTF); the first skin found is read and the mesh is posed by it (so the
    vertices are what a viewer shows).
    """
    js, buffers = _read_container(path)
    world, parent = _world_matrices(js)
    nodes = js.get("nodes", [])
    V, F, UV, G, M = [], [], [], [], []
    group_names, mat_names = [], [m.get("name", f"material_{i}") for i, m in enumerate(js.get("materials", []))]
    skin_parts = []  # (vertex offset, joints, weights, skin index)
    skin_idx_used = None
    off = 0
    for ni, nd in enumerate(nodes):
        if "mesh" not in nd:
            continue
        mesh = js["meshes"][nd["mesh"]]
        for pi, prim in enumerate(mesh.get("primitives", [])):
            if prim.get("mode", 4) != 4:
                continue  # points/lines are not surfaces
            attrs = prim["attributes"]
            if "POSITION" not in attrs:
                continue
            pos = _accessor(js, buffers, attrs["POSITION"], path).astype(np.float64)
            n = len(pos)
            if "indices" in prim:
                idx = _accessor(js, buffers, prim["indices"], path).astype(np.int64).reshape(-1)
            else:
                idx = np.arange(n, dtype=np.int64)
            if len(idx) % 3:
                raise InvalidMeshError(f"{path}: primitive {pi} of mesh {nd['mesh']} has an index count not divisible by 3")
            if len(idx) and (idx.max() >= n or idx.min() < 0):
                raise InvalidMeshError(f"{path}: primitive {pi} of mesh {nd['mesh']} has out-of-range indices")
            tri = idx.reshape(-1, 3)
            if "skin" in nd and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
                if skin_idx_used is None:
                    skin_idx_used = nd["skin"]
                if nd["skin"] == skin_idx_used:
                    skin_parts.append((off, _accessor(js, buffers, attrs["JOINTS_0"], path).astype(np.int64),
                                       _accessor(js, buffers, attrs["WEIGHTS_0"], path).astype(np.float64)))
                # skinned vertices are posed below, once the skin is read
            else:
                Wm = world[ni]
                pos = pos @ Wm[:3, :3].T + Wm[:3, 3]
                if np.linalg.det(Wm[:3, :3]) < 0:
                    tri = tri[:, ::-1]
            V.append(pos)
            F.append(tri + off)
            uv = _accessor(js, buffers, attrs["TEXCOORD_0"], path).astype(np.float64) if "TEXCOORD_0" in attrs else None
            UV.append(uv if uv is not None else np.full((n, 2), np.nan))
            G.append(np.full(len(tri), len(group_names), dtype=np.int32))
            group_names.append(mesh.get("name", f"mesh_{nd['mesh']}") + (f"_{pi}" if len(mesh["primitives"]) > 1 else ""))
            M.append(np.full(len(tri), prim.get("material", -1), dtype=np.int32))
            off += n
    if not V:
        raise InvalidMeshError(f"{path}: no triangle primitives found")
    verts = np.concatenate(V)
    faces = np.concatenate(F)
    uvs = np.concatenate(UV)
    has_uv = not np.isnan(uvs).all()
    skin = None
    if skin_idx_used is not None:
        sk = js["skins"][skin_idx_used]
        jn = sk["joints"]
        if "inverseBindMatrices" in sk:
            ibm = _accessor(js, buffers, sk["inverseBindMatrices"], path).astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
        else:
            ibm = np.tile(np.eye(4), (len(jn), 1, 1))
        jw = world[jn]
        joints = np.zeros((len(verts), 4), dtype=np.int64)
        weights = np.zeros((len(verts), 4), dtype=np.float64)
        skinned = np.zeros(len(verts), dtype=bool)
        for o, J4, W4 in skin_parts:
            n = len(J4)
            joints[o:o + n], weights[o:o + n] = J4[:, :4], W4[:, :4]
            skinned[o:o + n] = True
        wsum = weights.sum(1, keepdims=True)
        weights = np.divide(weights, wsum, out=np.zeros_like(weights), where=wsum > 0)
        if joints.max() >= len(jn):
            raise InvalidMeshError(f"{path}: JOINTS_0 refers to a joint the skin does not have")
        Mj = jw @ ibm  # (J,4,4) bind -> posed
        Mv = np.einsum("nk,nkab->nab", weights, Mj[joints])
        P = np.einsum("nab,nb->na", Mv[:, :3, :3], verts) + Mv[:, :3, 3]
        verts = np.where(skinned[:, None], P, verts)
        jpos = {j: k for k, j in enumerate(jn)}
        jpar = np.array([jpos.get(int(parent[j]), -1) for j in jn], dtype=np.int64)
        skin = Skin(joint_names=[nodes[j].get("name", f"joint_{j}") for j in jn], joint_parents=jpar,
                    joints=joints, weights=weights, inverse_bind=ibm, joint_world_rest=jw, index=int(skin_idx_used))
    return Mesh(vertices=verts, faces=faces,
                uvs=uvs if has_uv else None, face_uvs=faces.copy() if has_uv else None,
                face_group=np.concatenate(G), group_names=group_names,
                face_material=np.concatenate(M), material_names=mat_names,
                skin=skin)
