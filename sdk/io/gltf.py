"""Minimal glTF 2.0 / GLB reader: triangle primitives, UVs, materials, skins (writing: gltf_write.py).

trimesh reads glTF geometry but drops skins; we need the skin (joints, inverse bind matrices,
per-vertex JOINTS_0/WEIGHTS_0) to transfer the character's rig to the garment, and we need to
write a GLB whose garment is bound to that skeleton. This module does just that much.
"""
from __future__ import annotations

import base64
import binascii
import json
import os
import struct

from urllib.parse import unquote

import numpy as np

from ..errors import InvalidMeshError
from ..mesh import Mesh, Skin
from .gltf_write import split_seams, write_glb  # noqa: F401  (the writer's home is gltf_write.py)

_CTYPE = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORM_DIV = {np.uint8: 255.0, np.uint16: 65535.0, np.int8: 127.0, np.int16: 32767.0}
_F32, _U8, _U16, _U32 = 5126, 5121, 5123, 5125
# glTF 2.0 §3.7.2.1 / §3.11: accessor type and componentType (normalized or not) allowed per use.
# (type set, {componentType: required normalized flag or None for "must be false"})
_USES = {
    "POSITION": ({"VEC3"}, {_F32: False}),
    "NORMAL": ({"VEC3"}, {_F32: False}),
    "TEXCOORD": ({"VEC2"}, {_F32: False, _U8: True, _U16: True}),
    "JOINTS": ({"VEC4"}, {_U8: False, _U16: False}),
    "WEIGHTS": ({"VEC4"}, {_F32: False, _U8: True, _U16: True}),
    "indices": ({"SCALAR"}, {_U8: False, _U16: False, _U32: False}),
    "inverseBindMatrices": ({"MAT4"}, {_F32: False}),
}
_GLB_JSON, _GLB_BIN = 0x4E4F534A, 0x004E4942
# One buffer's limit: a 1M-vertex skinned mesh with UVs needs < 100 MiB; the limit keeps a
# small .gltf from making the loader read (and allocate) an arbitrary file's worth of bytes.
MAX_BUFFER_BYTES = 1 << 30


def _list(obj: dict, key: str, path: str, where: str = "the glTF") -> list:
    v = obj.get(key, [])
    if not isinstance(v, list):
        raise InvalidMeshError(f"{path}: {where}'s '{key}' is not a list")
    return v


def _int(obj: dict, key: str, path: str, where: str, default=None, lo: int = 0) -> int:
    v = obj.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise InvalidMeshError(f"{path}: {where} has a missing or invalid '{key}' ({v!r})")
    return v


def _item(js: dict, key: str, idx, path: str, what: str) -> dict:
    """``js[key][idx]`` as a dict, or a typed error naming the dangling reference."""
    items = _list(js, key, path)
    if isinstance(idx, bool) or not isinstance(idx, int) or not 0 <= idx < len(items):
        raise InvalidMeshError(f"{path}: {what} refers to {key}[{idx!r}], which does not exist")
    it = items[idx]
    if not isinstance(it, dict):
        raise InvalidMeshError(f"{path}: {key}[{idx}] is not an object")
    return it


def _parse_json(raw: bytes, path: str) -> dict:
    try:
        js = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise InvalidMeshError(f"{path}: not a glTF file (its JSON is unreadable: {type(e).__name__})") from None
    if not isinstance(js, dict):
        raise InvalidMeshError(f"{path}: not a glTF file (the JSON root is a {type(js).__name__}, not an object)")
    return js


def _split_glb(data: bytes, path: str) -> tuple[dict, bytes | None]:
    """GLB container (glTF 2.0 §4.4): 12-byte header, a JSON chunk first, an optional BIN chunk."""
    if len(data) < 20:
        raise InvalidMeshError(f"{path}: truncated GLB header")
    _, version, length = struct.unpack_from("<III", data, 0)
    if version != 2:
        raise InvalidMeshError(f"{path}: GLB version {version} is not supported (only glTF 2.0)")
    if length > len(data):
        raise InvalidMeshError(f"{path}: truncated GLB ({len(data)} of {length} bytes)")
    off, js, bin_chunk = 12, None, None
    while off + 8 <= length:
        clen, ctype = struct.unpack_from("<II", data, off)
        if off + 8 + clen > length:
            raise InvalidMeshError(f"{path}: GLB chunk at byte {off} runs past the end of the file")
        chunk = data[off + 8: off + 8 + clen]
        if js is None:
            if ctype != _GLB_JSON:
                raise InvalidMeshError(f"{path}: the first GLB chunk is not JSON")
            js = _parse_json(chunk, path)
        elif ctype == _GLB_BIN and bin_chunk is None:
            bin_chunk = chunk
        off += 8 + clen
    if js is None:
        raise InvalidMeshError(f"{path}: GLB has no JSON chunk")
    return js, bin_chunk


def _external_buffer(base: str, uri: str, length: int, path: str, i: int) -> bytes:
    """An external buffer, confined to the glTF's folder; reads only ``length`` bytes.

    Errors never say whether a refused path exists (no probing the file system through a glTF).
    """
    from .paths import confined_path

    p = confined_path(base, unquote(uri))
    if p is None:
        raise InvalidMeshError(f"{path}: buffer {i} URI is refused: only data: URIs and relative paths inside "
                               f"the glTF's folder are read")
    try:
        with open(p, "rb") as f:
            data = f.read(length)
    except OSError:
        raise InvalidMeshError(f"{path}: buffer {i} ({uri!r}) cannot be read") from None
    if len(data) < length:
        raise InvalidMeshError(f"{path}: buffer {i} ({uri!r}) holds fewer bytes than its byteLength {length}")
    return data


def _data_uri(uri: str, length: int, path: str, i: int) -> bytes:
    head, sep, payload = uri.partition(",")
    if not sep or not head.endswith(";base64"):
        raise InvalidMeshError(f"{path}: buffer {i} data: URI is not base64")
    if len(payload) > 4 * (length // 3 + 2) + 16:
        raise InvalidMeshError(f"{path}: buffer {i} data: URI is longer than its byteLength {length}")
    try:
        data = base64.b64decode(payload, validate=True)
    except (ValueError, binascii.Error):
        raise InvalidMeshError(f"{path}: buffer {i} data: URI is not valid base64") from None
    if len(data) < length:
        raise InvalidMeshError(f"{path}: buffer {i} holds {len(data)} bytes, fewer than its byteLength {length}")
    return data[:length]


def _read_container(path: str) -> tuple[dict, list]:
    with open(path, "rb") as f:
        data = f.read()
    base = os.path.dirname(os.path.abspath(path))
    if data[:4] == b"glTF":
        js, bin_chunk = _split_glb(data, path)
    else:
        js, bin_chunk = _parse_json(data, path), None
    buffers = []
    for i, b in enumerate(_list(js, "buffers", path)):
        if not isinstance(b, dict):
            raise InvalidMeshError(f"{path}: buffers[{i}] is not an object")
        length = _int(b, "byteLength", path, f"buffer {i}", lo=1)
        if length > MAX_BUFFER_BYTES:
            raise InvalidMeshError(f"{path}: buffer {i} declares {length} bytes, more than the "
                                   f"{MAX_BUFFER_BYTES >> 20} MiB a garment or character can need")
        uri = b.get("uri")
        if uri is None:
            if bin_chunk is None or i != 0:
                raise InvalidMeshError(f"{path}: buffer {i} has no data")
            if len(bin_chunk) < length:
                raise InvalidMeshError(f"{path}: the GLB BIN chunk holds {len(bin_chunk)} bytes, "
                                       f"fewer than buffer 0's byteLength {length}")
            buffers.append(bin_chunk[:length])
        elif not isinstance(uri, str):
            raise InvalidMeshError(f"{path}: buffer {i} URI is not a string")
        elif uri.startswith("data:"):
            buffers.append(_data_uri(uri, length, path, i))
        else:
            buffers.append(_external_buffer(base, uri, length, path, i))
    return js, buffers


def _check_use(acc: dict, idx: int, use: str | None, path: str) -> None:
    if use is None:
        return
    types, ctypes = _USES[use.split("_")[0] if use not in _USES else use]
    ct, norm = acc.get("componentType"), bool(acc.get("normalized", False))
    if acc.get("type") not in types or ct not in ctypes or ctypes[ct] != norm:
        raise InvalidMeshError(
            f"{path}: accessor {idx} used as {use} is {acc.get('type')}/componentType {ct}"
            f"{' normalized' if norm else ''}, which glTF 2.0 does not allow for {use}")


def _view_bytes(js: dict, buffers: list, bv_idx, path: str, what: str) -> tuple[bytes, int, int, int | None]:
    """(buffer, start, length, byteStride) of a bufferView, checked against the buffer's bytes."""
    bv = _item(js, "bufferViews", bv_idx, path, what)
    b = _int(bv, "buffer", path, f"bufferView {bv_idx}")
    if b >= len(buffers):
        raise InvalidMeshError(f"{path}: bufferView {bv_idx} refers to buffers[{b}], which does not exist")
    start = _int(bv, "byteOffset", path, f"bufferView {bv_idx}", default=0)
    length = _int(bv, "byteLength", path, f"bufferView {bv_idx}", lo=1)
    if start + length > len(buffers[b]):
        raise InvalidMeshError(f"{path}: bufferView {bv_idx} (bytes {start}-{start + length}) runs past the end "
                               f"of buffer {b} ({len(buffers[b])} bytes)")
    stride = bv.get("byteStride")
    if stride is not None:
        stride = _int(bv, "byteStride", path, f"bufferView {bv_idx}", lo=4)
        if stride > 252 or stride % 4:
            raise InvalidMeshError(f"{path}: bufferView {bv_idx} byteStride {stride} is not a multiple of 4 in 4-252")
    return buffers[b], start, length, stride


def _strided(js, buffers, bv_idx, offset: int, dt: np.dtype, count: int, nc: int, path: str, what: str,
             allow_stride: bool = True) -> np.ndarray:
    """``count`` elements of ``nc`` components from a bufferView, bounds-checked before reading."""
    buf, start, length, stride = _view_bytes(js, buffers, bv_idx, path, what)
    item = dt.itemsize * nc
    if stride is not None and not allow_stride:
        stride = None
    stride = item if stride is None else stride
    if stride < item:
        raise InvalidMeshError(f"{path}: {what}: byteStride {stride} is smaller than its element ({item} bytes)")
    if offset % dt.itemsize:
        raise InvalidMeshError(f"{path}: {what}: byteOffset {offset} is not a multiple of its component size")
    need = offset + stride * (count - 1) + item if count else 0
    if need > length:
        raise InvalidMeshError(f"{path}: {what}: {count} elements of {item} bytes (stride {stride}) need {need} "
                               f"bytes, its bufferView {bv_idx} has {length}")
    raw = np.frombuffer(buf, dtype=np.uint8, count=need, offset=start) if count else np.zeros(0, np.uint8)
    rows = np.lib.stride_tricks.as_strided(raw[offset:], shape=(count, item), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dt.newbyteorder("<")).reshape(count, nc).astype(dt)


def _accessor(js: dict, buffers: list, idx, path: str, use: str | None = None) -> np.ndarray:
    """Accessor ``idx`` as a (count, ncomp) array, every size checked against the actual bytes first."""
    acc = _item(js, "accessors", idx, path, f"{use or 'an attribute'}")
    what = f"accessor {idx}"
    dt = _CTYPE.get(acc.get("componentType"))
    if dt is None:
        raise InvalidMeshError(f"{path}: {what} has unknown componentType {acc.get('componentType')!r}")
    nc = _NCOMP.get(acc.get("type"))
    if nc is None:
        raise InvalidMeshError(f"{path}: {what} has unknown type {acc.get('type')!r}")
    _check_use(acc, idx, use, path)
    dt = np.dtype(dt)
    count = _int(acc, "count", path, what, lo=1)
    offset = _int(acc, "byteOffset", path, what, default=0)
    if "bufferView" in acc:
        out = _strided(js, buffers, acc["bufferView"], offset, dt, count, nc, path, what)
    else:
        # all zeros (or sparse only): bound the allocation by the data the file actually carries
        if count * nc * dt.itemsize > max(sum(len(b) for b in buffers), 1 << 16):
            raise InvalidMeshError(f"{path}: {what} has {count} elements but no bufferView and the file "
                                   f"does not carry data for that many")
        out = np.zeros((count, nc), dtype=dt)
    if "sparse" in acc:
        out = _apply_sparse(js, buffers, acc["sparse"], out, dt, nc, path, what)
    if dt.kind == "f" and not np.isfinite(out).all():
        # checked before any cast: a signalling NaN would raise a floating-point warning there
        raise InvalidMeshError(f"{path}: {what}{f' ({use})' if use else ''} holds NaN or infinite values")
    if acc.get("normalized") and dt.type in _NORM_DIV:
        return np.maximum(out.astype(np.float64) / _NORM_DIV[dt.type], -1.0)
    return out


def _apply_sparse(js, buffers, sp, out, dt, nc, path, what):
    if not isinstance(sp, dict) or not isinstance(sp.get("indices"), dict) or not isinstance(sp.get("values"), dict):
        raise InvalidMeshError(f"{path}: {what} has a malformed 'sparse' object")
    n = _int(sp, "count", path, f"{what} sparse", lo=1)
    if n > len(out):
        raise InvalidMeshError(f"{path}: {what} sparse count {n} exceeds the accessor count {len(out)}")
    si, sv = sp["indices"], sp["values"]
    ict = si.get("componentType")
    if ict not in (_U8, _U16, _U32):
        raise InvalidMeshError(f"{path}: {what} sparse indices have componentType {ict!r} (must be unsigned)")
    ii = _strided(js, buffers, si.get("bufferView"), _int(si, "byteOffset", path, what, default=0),
                  np.dtype(_CTYPE[ict]), n, 1, path, f"{what} sparse indices", allow_stride=False).ravel()
    vv = _strided(js, buffers, sv.get("bufferView"), _int(sv, "byteOffset", path, what, default=0),
                  dt, n, nc, path, f"{what} sparse values", allow_stride=False)
    if ii.max() >= len(out):
        raise InvalidMeshError(f"{path}: {what} sparse indices exceed the accessor count {len(out)}")
    out = out.copy()
    out[ii.astype(np.int64)] = vv
    return out


def _quat_to_mat(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _numbers(node: dict, key: str, n: int, default, path: str, i: int) -> np.ndarray:
    v = node.get(key, default)
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.size != n or not np.isfinite(a).all():
        raise InvalidMeshError(f"{path}: node {i} '{key}' is not {n} finite numbers")
    return a


def _local_matrix(node: dict, path: str = "<gltf>", i: int = 0) -> np.ndarray:
    if "matrix" in node:
        return _numbers(node, "matrix", 16, None, path, i).reshape(4, 4).T
    M = np.eye(4)
    s = _numbers(node, "scale", 3, [1, 1, 1], path, i)
    M[:3, :3] = _quat_to_mat(_numbers(node, "rotation", 4, [0, 0, 0, 1], path, i)) * s
    M[:3, 3] = _numbers(node, "translation", 3, [0, 0, 0], path, i)
    return M


def _world_matrices(js: dict, path: str = "<gltf>") -> tuple[np.ndarray, np.ndarray]:
    """World matrix and parent of every node; the hierarchy must be a forest (glTF 2.0 §3.5.3)."""
    nodes = _list(js, "nodes", path)
    n = len(nodes)
    parent = -np.ones(n, dtype=np.int64)
    for i, nd in enumerate(nodes):
        if not isinstance(nd, dict):
            raise InvalidMeshError(f"{path}: nodes[{i}] is not an object")
        for c in _list(nd, "children", path, f"node {i}"):
            if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < n or c == i:
                raise InvalidMeshError(f"{path}: node {i} has an invalid child {c!r}")
            if parent[c] >= 0:
                raise InvalidMeshError(f"{path}: node {c} has two parents")
            parent[c] = i
    world = np.zeros((n, 4, 4))
    depth = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        chain = [i]  # walk up to a solved node (or a root) iteratively: deep files cannot recurse
        while depth[chain[-1]] < 0 and parent[chain[-1]] >= 0:
            chain.append(int(parent[chain[-1]]))
            if len(chain) > n:
                raise InvalidMeshError(f"{path}: the node hierarchy has a cycle")
        for j in reversed(chain):
            if depth[j] >= 0:
                continue
            loc = _local_matrix(nodes[j], path, j)
            p = parent[j]
            world[j] = loc if p < 0 else world[p] @ loc
            depth[j] = 0 if p < 0 else depth[p] + 1
    return world, parent


def _check_weights(W: np.ndarray, path: str) -> None:
    """Skin weights must be finite, non-negative and not all zero per vertex (glTF 2.0 §3.7.3.3)."""
    bad = ~np.isfinite(W).all(1) | (W < 0).any(1)
    if bad.any():
        raise InvalidMeshError(f"{path}: {int(bad.sum())} skinned vertices have NaN, infinite or negative "
                               f"WEIGHTS_0 (first at vertex {int(np.argmax(bad))})")
    zero = W.sum(1) <= 0
    if zero.any():
        raise InvalidMeshError(f"{path}: {int(zero.sum())} skinned vertices have all-zero WEIGHTS_0 "
                               f"(first at vertex {int(np.argmax(zero))}); every vertex needs a joint")


def read_gltf(path: str) -> Mesh:
    """All triangle primitives of a glTF/GLB, in world space of the file, as one :class:`Mesh`.

    Each primitive becomes a face group (a garment piece); TEXCOORD_0 becomes per-corner UVs
    (per-vertex in glTF); the first skin found is read and the mesh is posed by it (so the
    vertices are what a viewer shows). Every reference, accessor and byte range is checked
    against the file before anything is allocated (:func:`_accessor`).
    """
    js, buffers = _read_container(path)
    world, parent = _world_matrices(js, path)
    nodes = js.get("nodes", [])
    V, F, UV, G, M = [], [], [], [], []
    materials = _list(js, "materials", path)
    group_names = []
    mat_names = [m.get("name", f"material_{i}") if isinstance(m, dict) else f"material_{i}"
                 for i, m in enumerate(materials)]
    skin_parts = []  # (vertex offset, joints, weights)
    skin_idx_used = None
    off = 0
    for ni, nd in enumerate(nodes):
        if "mesh" not in nd:
            continue
        mesh = _item(js, "meshes", nd["mesh"], path, f"node {ni}")
        prims = _list(mesh, "primitives", path, f"mesh {nd['mesh']}")
        for pi, prim in enumerate(prims):
            where = f"primitive {pi} of mesh {nd['mesh']}"
            if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
                raise InvalidMeshError(f"{path}: {where} has no 'attributes' object")
            if prim.get("mode", 4) != 4:
                continue  # points/lines are not surfaces
            attrs = prim["attributes"]
            if "POSITION" not in attrs:
                continue
            pos = _accessor(js, buffers, attrs["POSITION"], path, "POSITION").astype(np.float64)
            n = len(pos)
            if "indices" in prim:
                idx = _accessor(js, buffers, prim["indices"], path, "indices").astype(np.int64).reshape(-1)
            else:
                idx = np.arange(n, dtype=np.int64)
            if len(idx) % 3:
                raise InvalidMeshError(f"{path}: {where} has an index count not divisible by 3")
            if len(idx) and idx.max() >= n:
                raise InvalidMeshError(f"{path}: {where} has out-of-range indices")
            tri = idx.reshape(-1, 3)
            mat = prim.get("material", -1)
            if mat != -1 and (isinstance(mat, bool) or not isinstance(mat, int) or not 0 <= mat < len(materials)):
                raise InvalidMeshError(f"{path}: {where} refers to material {mat!r}, which does not exist")
            if "skin" in nd and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
                if skin_idx_used is None:
                    skin_idx_used = nd["skin"]
                if nd["skin"] == skin_idx_used:
                    J4 = _accessor(js, buffers, attrs["JOINTS_0"], path, "JOINTS_0").astype(np.int64)
                    W4 = _accessor(js, buffers, attrs["WEIGHTS_0"], path, "WEIGHTS_0").astype(np.float64)
                    if len(J4) != n or len(W4) != n:
                        raise InvalidMeshError(f"{path}: {where} has JOINTS_0/WEIGHTS_0 counts unlike POSITION's")
                    _check_weights(W4, path)
                    skin_parts.append((off, J4, W4))
                # skinned vertices are posed below, once the skin is read
            else:
                Wm = world[ni]
                pos = pos @ Wm[:3, :3].T + Wm[:3, 3]
                if np.linalg.det(Wm[:3, :3]) < 0:
                    tri = tri[:, ::-1]
            V.append(pos)
            F.append(tri + off)
            uv = None
            if "TEXCOORD_0" in attrs:
                uv = _accessor(js, buffers, attrs["TEXCOORD_0"], path, "TEXCOORD_0").astype(np.float64)
                if len(uv) != n:
                    raise InvalidMeshError(f"{path}: {where} has a TEXCOORD_0 count unlike POSITION's")
            UV.append(uv if uv is not None else np.full((n, 2), np.nan))
            G.append(np.full(len(tri), len(group_names), dtype=np.int32))
            group_names.append(str(mesh.get("name", f"mesh_{nd['mesh']}")) + (f"_{pi}" if len(prims) > 1 else ""))
            M.append(np.full(len(tri), mat, dtype=np.int32))
            off += n
    if not V:
        raise InvalidMeshError(f"{path}: no triangle primitives found")
    verts = np.concatenate(V)
    faces = np.concatenate(F)
    uvs = np.concatenate(UV)
    has_uv = not np.isnan(uvs).all()
    # NaN only marks primitives without TEXCOORD_0 here (accessors are checked finite on read):
    # they get (0, 0) so a scene mixing textured and untextured meshes still loads
    uvs = np.where(np.isnan(uvs), 0.0, uvs)
    skin = _read_skin(js, buffers, skin_idx_used, skin_parts, verts, world, parent, path) if skin_idx_used is not None else None
    if skin is not None:
        verts = skin[1]
        skin = skin[0]
    return Mesh(vertices=verts, faces=faces,
                uvs=uvs if has_uv else None, face_uvs=faces.copy() if has_uv else None,
                face_group=np.concatenate(G), group_names=group_names,
                face_material=np.concatenate(M), material_names=mat_names,
                skin=skin)


def _read_skin(js, buffers, skin_idx, skin_parts, verts, world, parent, path):
    """(Skin, posed vertices) for the first skin used by a mesh node."""
    nodes = js["nodes"]
    sk = _item(js, "skins", skin_idx, path, "a node's 'skin'")
    jn = _list(sk, "joints", path, f"skin {skin_idx}")
    if not jn or any(isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < len(nodes) for j in jn):
        raise InvalidMeshError(f"{path}: skin {skin_idx} has missing or invalid joints")
    if "inverseBindMatrices" in sk:
        ibm = _accessor(js, buffers, sk["inverseBindMatrices"], path, "inverseBindMatrices").astype(np.float64)
        if len(ibm) < len(jn) or not np.isfinite(ibm).all():
            raise InvalidMeshError(f"{path}: skin {skin_idx} has fewer (or non-finite) inverseBindMatrices than joints")
        ibm = ibm[:len(jn)].reshape(-1, 4, 4).transpose(0, 2, 1)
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
    if joints.max() >= len(jn):
        raise InvalidMeshError(f"{path}: JOINTS_0 refers to a joint the skin does not have")
    wsum = weights.sum(1, keepdims=True)
    weights = np.divide(weights, wsum, out=np.zeros_like(weights), where=wsum > 0)
    Mj = jw @ ibm  # (J,4,4) bind -> posed
    Mv = np.einsum("nk,nkab->nab", weights, Mj[joints])
    P = np.einsum("nab,nb->na", Mv[:, :3, :3], verts) + Mv[:, :3, 3]
    verts = np.where(skinned[:, None], P, verts)
    jpos = {j: k for k, j in enumerate(jn)}
    jpar = np.array([jpos.get(int(parent[j]), -1) for j in jn], dtype=np.int64)
    skin = Skin(joint_names=[str(nodes[j].get("name", f"joint_{j}")) for j in jn], joint_parents=jpar,
                joints=joints, weights=weights, inverse_bind=ibm, joint_world_rest=jw, index=int(skin_idx))
    return skin, verts
