"""glTF 2.0 writing: a document builder that can start from an existing asset.

A studio's character must come back as it was, so the dressed scene starts from the character's
own glTF: its JSON is kept whole (nodes, hierarchy, meshes, materials, textures, images,
samplers, skins, animations, extras, extensions) and only *appended to*; its buffers are packed
into the output's one binary buffer with every buffer view re-pointed, so each accessor and
each embedded image keeps its bytes. External images are read once and either embedded (GLB)
or copied beside the output (``.gltf``). New content (the garments, a skeleton, materials,
textures) is added with the ``add_*`` methods. Positions are in the file's frame and unit.
"""
from __future__ import annotations

import copy
import hashlib
import io
import json
import os
import struct
from dataclasses import dataclass
from urllib.parse import quote, unquote

import numpy as np

from ..errors import InvalidMeshError
from .atomic import write_bytes_atomic
from .paths import confined_path

GENERATOR = "LUIVITON"
_FLOAT, _UINT16, _UINT32 = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_REPEAT, _LINEAR, _LINEAR_MIPMAP_LINEAR = 10497, 9729, 9987


@dataclass
class GltfSource:
    """A glTF/GLB file as read: its JSON, the bytes of its buffers, and where it lives."""

    js: dict
    buffers: list
    path: str

    @property
    def base(self) -> str:
        return os.path.dirname(os.path.abspath(self.path))


def read_source(path: str) -> GltfSource:
    from .gltf import _read_container

    js, buffers = _read_container(path)
    return GltfSource(js=js, buffers=list(buffers), path=path)


def image_mime(data: bytes) -> str | None:
    """The glTF core image type of ``data`` from its magic bytes (PNG/JPEG), else None."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    return None


def as_gltf_image(data: bytes, name: str) -> tuple[bytes, str]:
    """(bytes, mime) of an image glTF can carry: PNG/JPEG as they are, anything PIL reads as PNG."""
    mime = image_mime(data)
    if mime:
        return data, mime
    from PIL import Image

    try:
        im = Image.open(io.BytesIO(data))
        buf = io.BytesIO()
        im.save(buf, format="PNG")
    except (OSError, ValueError) as e:
        raise InvalidMeshError(f"{name}: texture is not an image PIL can read ({e})") from None
    return buf.getvalue(), "image/png"


def _unique_name(name: str, taken: set) -> str:
    stem, ext = os.path.splitext(name)
    out, k = name, 1
    while out in taken:
        out, k = f"{stem}_{k}{ext}", k + 1
    taken.add(out)
    return out


class GltfBuilder:
    """A glTF document being written: JSON, one binary buffer, images held as bytes.

    ``GltfBuilder(source)`` starts from ``source`` kept whole; ``GltfBuilder()`` starts empty.
    Serialise with :meth:`glb_bytes` or :meth:`write` (``.glb`` or ``.gltf`` + ``.bin`` +
    image files).
    """

    def __init__(self, source: GltfSource | None = None):
        self.bin = bytearray()
        self.images: dict = {}    # image index -> (bytes, mime, file name): placed on serialising
        self._image_of: dict = {}  # sha256 of image bytes -> image index (a texture is stored once)
        self._file_names: set = set()  # image file names of .gltf output, unique
        if source is None:
            self.js = {"asset": {"version": "2.0", "generator": GENERATOR}, "scenes": [{"nodes": []}], "scene": 0}
            return
        self.js = copy.deepcopy(source.js)
        self.js.setdefault("scenes", [{"nodes": []}])
        self.js.setdefault("scene", 0)
        self._absorb_buffers(source)
        self._absorb_images(source)

    # ------------------------------------------------------------------ source content
    def _absorb_buffers(self, source: GltfSource) -> None:
        offsets = []
        for b in source.buffers:
            self._align(8)
            offsets.append(len(self.bin))
            self.bin += b
        for bv in self.js.get("bufferViews", []):
            off = offsets[bv["buffer"]]
            if off or "byteOffset" in bv:
                bv["byteOffset"] = bv.get("byteOffset", 0) + off
            bv["buffer"] = 0
        self.js.pop("buffers", None)

    def _absorb_images(self, source: GltfSource) -> None:
        for i, im in enumerate(self.js.get("images", [])):
            uri = im.get("uri")
            if uri is None or uri.startswith("data:"):
                continue
            p = confined_path(source.base, unquote(uri))
            if p is None or not os.path.isfile(p):
                raise InvalidMeshError(f"{source.path}: image {i} ({uri!r}) is missing or outside the asset's folder")
            with open(p, "rb") as f:
                data = f.read()
            rel = os.path.relpath(p, os.path.realpath(source.base)).replace(os.sep, "/")
            mime = im.get("mimeType") or image_mime(data) or "image/png"
            self.images[i] = (data, mime, _unique_name(rel, self._file_names))

    def source_accessor(self, source: GltfSource, index: int) -> np.ndarray:
        from .gltf import _accessor

        return _accessor(source.js, source.buffers, index, source.path)

    # ------------------------------------------------------------------ low level
    def _align(self, n: int = 4) -> None:
        while len(self.bin) % n:
            self.bin.append(0)

    def _list(self, key: str) -> list:
        return self.js.setdefault(key, [])

    def add_view(self, data: bytes, target: int | None = None) -> int:
        self._align(4)
        bv = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if target:
            bv["target"] = target
        self.bin += data
        self._list("bufferViews").append(bv)
        return len(self.js["bufferViews"]) - 1

    def add_accessor(self, arr: np.ndarray, gltf_type: str, ctype: int, target: int | None = None,
                     minmax: bool = False) -> int:
        a = np.ascontiguousarray(arr)
        acc = {"bufferView": self.add_view(a.tobytes(), target), "componentType": ctype,
               "count": int(a.shape[0]), "type": gltf_type}
        if minmax:
            acc["min"] = a.min(0).astype(float).tolist()
            acc["max"] = a.max(0).astype(float).tolist()
        self._list("accessors").append(acc)
        return len(self.js["accessors"]) - 1

    def add_root(self, node: dict) -> int:
        """Append ``node`` and make it a root of the default scene."""
        nodes = self._list("nodes")
        nodes.append(node)
        self.js["scenes"][self.js.get("scene", 0)].setdefault("nodes", []).append(len(nodes) - 1)
        return len(nodes) - 1

    # ------------------------------------------------------------------ geometry
    def add_attributes(self, positions, normals=None, uvs=None, source_index=None, joints=None, weights=None,
                       tangents=None) -> dict:
        """Vertex attributes of one vertex set (shared by the primitives that index it)."""
        attrs = {"POSITION": self.add_accessor(np.asarray(positions, np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER, True)}
        if normals is not None:
            attrs["NORMAL"] = self.add_accessor(np.asarray(normals, np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER)
        if tangents is not None:
            attrs["TANGENT"] = self.add_accessor(np.asarray(tangents, np.float32), "VEC4", _FLOAT, _ARRAY_BUFFER)
        if uvs is not None:
            attrs["TEXCOORD_0"] = self.add_accessor(np.asarray(uvs, np.float32), "VEC2", _FLOAT, _ARRAY_BUFFER)
        if source_index is not None:
            # custom attribute: lets engines map split vertices back to the input's vertex order
            attrs["_SOURCE_INDEX"] = self.add_accessor(np.asarray(source_index, np.float32), "SCALAR", _FLOAT, _ARRAY_BUFFER)
        if joints is not None:
            attrs["JOINTS_0"] = self.add_accessor(np.asarray(joints, np.uint16), "VEC4", _UINT16, _ARRAY_BUFFER)
            attrs["WEIGHTS_0"] = self.add_accessor(np.asarray(weights, np.float32), "VEC4", _FLOAT, _ARRAY_BUFFER)
        return attrs

    def add_indices(self, faces: np.ndarray) -> int:
        return self.add_accessor(np.asarray(faces, np.uint32).reshape(-1, 1), "SCALAR", _UINT32, _ELEMENT_ARRAY_BUFFER)

    def add_mesh(self, name: str, primitives: list, skin: int | None = None, extras: dict | None = None) -> int:
        """A mesh and the root node that shows it (skinned meshes sit at the root, untransformed,
        as the spec asks); returns the node index."""
        meshes = self._list("meshes")
        meshes.append({"name": name, "primitives": primitives})
        node = {"name": name, "mesh": len(meshes) - 1}
        if skin is not None:
            node["skin"] = skin
        if extras:
            node["extras"] = extras
        return self.add_root(node)

    # ------------------------------------------------------------------ materials
    def add_image(self, data: bytes, name: str) -> int:
        """An image (stored once per distinct content); ``name`` is its file name in .gltf output."""
        data, mime = as_gltf_image(data, name)
        key = hashlib.sha256(data).hexdigest()
        if key in self._image_of:
            return self._image_of[key]
        images = self._list("images")
        stem = os.path.splitext(os.path.basename(name))[0]
        images.append({"name": stem})
        i = len(images) - 1
        ext = ".png" if mime == "image/png" else ".jpg"
        self.images[i] = (data, mime, _unique_name(f"textures/{stem}{ext}", self._file_names))
        self._image_of[key] = i
        return i

    def add_texture(self, data: bytes, name: str) -> int:
        samplers = self._list("samplers")
        want = {"magFilter": _LINEAR, "minFilter": _LINEAR_MIPMAP_LINEAR, "wrapS": _REPEAT, "wrapT": _REPEAT}
        s = next((k for k, v in enumerate(samplers) if v == want), None)
        if s is None:
            samplers.append(want)
            s = len(samplers) - 1
        textures = self._list("textures")
        textures.append({"sampler": s, "source": self.add_image(data, name)})
        return len(textures) - 1

    def add_material(self, material: dict) -> int:
        mats = self._list("materials")
        mats.append(material)
        return len(mats) - 1

    def copy_material(self, source: GltfSource, index: int, cache: dict) -> int:
        """Material ``index`` of another asset with its textures, samplers and images
        (every ``{"index": t}`` texture reference inside it is re-pointed)."""
        if ("material", index) in cache:
            return cache[("material", index)]
        mat = copy.deepcopy(source.js["materials"][index])

        def fix(o):
            if isinstance(o, dict):
                for k, v in o.items():
                    if isinstance(v, dict) and "index" in v and k.lower().endswith("texture"):
                        v["index"] = self._copy_texture(source, v["index"], cache)
                    fix(v)
            elif isinstance(o, list):
                for v in o:
                    fix(v)

        fix(mat)
        cache[("material", index)] = self.add_material(mat)
        return cache[("material", index)]

    def _copy_texture(self, source: GltfSource, index: int, cache: dict) -> int:
        if ("texture", index) in cache:
            return cache[("texture", index)]
        tex = source.js["textures"][index]
        im = source.js["images"][tex["source"]]
        name = im.get("name") or im.get("uri") or f"image_{tex['source']}"
        new = {"source": self.add_image(source_image_bytes(source, tex["source"]), name)}
        if "sampler" in tex:
            self._list("samplers").append(copy.deepcopy(source.js["samplers"][tex["sampler"]]))
            new["sampler"] = len(self.js["samplers"]) - 1
        self._list("textures").append(new)
        cache[("texture", index)] = len(self.js["textures"]) - 1
        return cache[("texture", index)]

    # ------------------------------------------------------------------ skeletons
    def add_skeleton(self, names: list, parents, world) -> int:
        """New joint nodes (bind pose = ``world`` (J,4,4), file frame) and a skin over them."""
        parents = np.asarray(parents)
        world = np.asarray(world, np.float64)
        nodes = self._list("nodes")
        base = len(nodes)
        for j, name in enumerate(names):
            local = world[j] if parents[j] < 0 else np.linalg.inv(world[parents[j]]) @ world[j]
            nodes.append({"name": str(name), "matrix": local.T.reshape(-1).tolist()})
        for j in range(len(names)):
            if parents[j] >= 0:
                nodes[base + parents[j]].setdefault("children", []).append(base + j)
            else:
                self.js["scenes"][self.js.get("scene", 0)].setdefault("nodes", []).append(base + j)
        ibm = np.linalg.inv(world).transpose(0, 2, 1).astype(np.float32).reshape(-1, 16)
        self._list("skins").append({"joints": list(range(base, base + len(names))),
                                    "inverseBindMatrices": self.add_accessor(ibm, "MAT4", _FLOAT)})
        return len(self.js["skins"]) - 1

    def copy_skin(self, source: GltfSource, skin_index: int) -> tuple[int, dict]:
        """The skin ``skin_index`` of ``source`` with its joint nodes and their ancestors (names,
        transforms, extras, hierarchy as they were; meshes, cameras and lights left behind) and
        its inverse bind matrices (same float32 values). Returns (new skin index, node map)."""
        sk = source.js["skins"][skin_index]
        nodes = source.js.get("nodes", [])
        parent = {c: i for i, nd in enumerate(nodes) for c in nd.get("children", [])}
        need = set(sk["joints"]) | ({sk["skeleton"]} if "skeleton" in sk else set())
        for j in list(need):
            while j in parent:
                j = parent[j]
                need.add(j)
        order = sorted(need)
        remap = {old: len(self._list("nodes")) + k for k, old in enumerate(order)}
        for old in order:
            nd = nodes[old]
            new = {k: copy.deepcopy(nd[k]) for k in ("name", "matrix", "translation", "rotation", "scale", "extras")
                   if k in nd}
            kids = [remap[c] for c in nd.get("children", []) if c in need]
            if kids:
                new["children"] = kids
            if old in parent:
                self.js["nodes"].append(new)
            else:
                self.add_root(new)
        new_sk = {k: copy.deepcopy(sk[k]) for k in ("name", "extras") if k in sk}
        new_sk["joints"] = [remap[j] for j in sk["joints"]]
        if "skeleton" in sk:
            new_sk["skeleton"] = remap[sk["skeleton"]]
        if "inverseBindMatrices" in sk:
            ibm = self.source_accessor(source, sk["inverseBindMatrices"]).astype(np.float32)
            new_sk["inverseBindMatrices"] = self.add_accessor(ibm.reshape(-1, 16), "MAT4", _FLOAT)
        self._list("skins").append(new_sk)
        return len(self.js["skins"]) - 1, remap

    def copy_animations(self, source: GltfSource, remap: dict) -> None:
        """The channels of ``source``'s animations that drive nodes in ``remap`` (e.g. a copied
        skeleton), with their samplers; animations with none of those are left out."""
        for anim in source.js.get("animations", []):
            chans = [c for c in anim.get("channels", []) if c.get("target", {}).get("node") in remap]
            if not chans:
                continue
            samp_map, samplers = {}, []
            for c in chans:
                s = c["sampler"]
                if s not in samp_map:
                    src = anim["samplers"][s]
                    t = self.source_accessor(source, src["input"]).astype(np.float32)
                    v = self.source_accessor(source, src["output"]).astype(np.float32)
                    kind = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}[v.shape[1]]
                    new = {"input": self.add_accessor(t, "SCALAR", _FLOAT, minmax=True),
                           "output": self.add_accessor(v, kind, _FLOAT)}
                    if "interpolation" in src:
                        new["interpolation"] = src["interpolation"]
                    samp_map[s] = len(samplers)
                    samplers.append(new)
            out = {"channels": [{"sampler": samp_map[c["sampler"]],
                                 "target": {"node": remap[c["target"]["node"]], "path": c["target"]["path"]}}
                                for c in chans], "samplers": samplers}
            if "name" in anim:
                out["name"] = anim["name"]
            self._list("animations").append(out)

    # ------------------------------------------------------------------ serialising
    def _finish(self, embed_images: bool, folder: str = "") -> tuple[dict, bytes, dict]:
        js = copy.deepcopy(self.js)
        b = GltfBuilder.__new__(GltfBuilder)
        b.bin, b.js = bytearray(self.bin), js
        files = {}
        for i, (data, mime, fname) in sorted(self.images.items()):
            im = js["images"][i]
            im.pop("uri", None)
            if embed_images:
                im["bufferView"], im["mimeType"] = b.add_view(data), mime
            else:
                im.pop("bufferView", None)
                im["uri"] = quote(folder + fname)
                files[folder + fname] = data
        b._align(4)
        return js, bytes(b.bin), files

    def glb_bytes(self) -> bytes:
        js, binary, _ = self._finish(embed_images=True)
        if binary:
            js["buffers"] = [{"byteLength": len(binary)}]
        j = json.dumps(js, separators=(",", ":")).encode("utf-8")
        j += b" " * ((4 - len(j) % 4) % 4)
        out = struct.pack("<II", len(j), 0x4E4F534A) + j
        if binary:
            out += struct.pack("<II", len(binary), 0x004E4942) + binary
        return struct.pack("<III", 0x46546C67, 2, 12 + len(out)) + out

    def write(self, path: str) -> list:
        """Write ``.glb`` (one file) or ``.gltf`` (+ ``<stem>.bin`` + image files in
        ``<stem>.textures/``), each file atomically, the ``.gltf`` last. Returns the paths written."""
        if os.path.splitext(path)[1].lower() != ".gltf":
            save_container(path, self.glb_bytes())
            return [path]
        # every file starts with the .gltf's stem, so a result never lands on an unrelated file
        stem = os.path.splitext(os.path.basename(path))[0]
        js, binary, files = self._finish(embed_images=False, folder=f"{stem}.textures/")
        folder = os.path.dirname(os.path.abspath(path))
        written = []
        if binary:
            bin_name = stem + ".bin"
            write_bytes_atomic(os.path.join(folder, bin_name), binary)
            js["buffers"] = [{"uri": quote(bin_name), "byteLength": len(binary)}]
            written.append(os.path.join(folder, bin_name))
        for fname, data in files.items():
            p = os.path.join(folder, fname)
            os.makedirs(os.path.dirname(p), exist_ok=True)
            write_bytes_atomic(p, data)
            written.append(p)
        save_container(path, json.dumps(js, indent=1).encode("utf-8"))
        return written + [path]


def save_container(path: str, data: bytes) -> None:
    """Every glTF/GLB the SDK writes goes through here (the tests validate each one)."""
    write_bytes_atomic(path, data)


def source_image_bytes(source: GltfSource, index: int) -> bytes:
    """The bytes of image ``index`` of ``source`` (buffer view, data URI or a file beside it)."""
    import base64

    im = source.js["images"][index]
    if "bufferView" in im:
        bv = source.js["bufferViews"][im["bufferView"]]
        o = bv.get("byteOffset", 0)
        return bytes(source.buffers[bv["buffer"]][o:o + bv["byteLength"]])
    uri = im.get("uri", "")
    if uri.startswith("data:"):
        return base64.b64decode(uri.split(",", 1)[1])
    p = confined_path(source.base, unquote(uri))
    if p is None or not os.path.isfile(p):
        raise InvalidMeshError(f"{source.path}: image {index} ({uri!r}) is missing or outside the asset's folder")
    with open(p, "rb") as f:
        return f.read()


def split_seams(mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """glTF needs per-vertex UVs: split vertices at UV seams.

    Returns (source_index (M,) into mesh.vertices, faces (F,3) into the split vertices,
    uvs (M,2) | None). Without UVs nothing is split and source_index is the identity.
    """
    if mesh.uvs is None or mesh.face_uvs is None:
        return np.arange(mesh.n_vertices), mesh.faces.copy(), None
    pairs = np.stack([mesh.faces.ravel(), np.maximum(mesh.face_uvs.ravel(), -1)], axis=1)
    uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
    uv = np.where(uniq[:, 1:2] >= 0, mesh.uvs[np.maximum(uniq[:, 1], 0)], 0.0)
    return uniq[:, 0], inv.reshape(-1, 3), uv


def uv_to_gltf(mesh, uv: np.ndarray | None) -> np.ndarray | None:
    """UVs in glTF's convention (v down). ``Mesh.uvs`` are as the file had them: glTF inputs
    already are; OBJ (and what trimesh reads) has v up, so v is flipped."""
    if uv is None:
        return None
    src = (mesh.source or "").lower()
    if src.endswith((".glb", ".gltf")):
        return uv
    return np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)


def simple_material(name: str, rgba) -> dict:
    return {"name": name, "pbrMetallicRoughness": {"baseColorFactor": [float(x) for x in rgba],
                                                   "metallicFactor": 0.0, "roughnessFactor": 0.9},
            "doubleSided": True}


def write_glb(path_or_none, parts: list, skeleton: dict | None = None) -> bytes:
    """Write meshes (and optionally a skeleton they are skinned to) to GLB bytes / a file.

    parts: list of dicts with ``name``, ``vertices`` (M,3) file frame, ``faces`` (F,3),
    optional ``normals`` (M,3), ``uvs`` (M,2) (glTF convention: v down), ``source_index`` (M,),
    ``joints`` (M,4) / ``weights`` (M,4) for skinned parts, ``rgba`` base colour.
    skeleton: ``names`` (J,), ``parents`` (J,), ``world`` (J,4,4) bind-pose world matrices.
    """
    b = GltfBuilder()
    skin = None if skeleton is None else b.add_skeleton(skeleton["names"], skeleton["parents"], skeleton["world"])
    for part in parts:
        skinned = part.get("joints") is not None and skin is not None
        attrs = b.add_attributes(part["vertices"], part.get("normals"), part.get("uvs"), part.get("source_index"),
                                 part.get("joints") if skinned else None, part.get("weights") if skinned else None)
        name = part.get("name", "mesh")
        mat = b.add_material(simple_material(name, part.get("rgba", (0.8, 0.8, 0.8, 1.0))))
        b.add_mesh(name, [{"attributes": attrs, "indices": b.add_indices(part["faces"]), "material": mat, "mode": 4}],
                   skin=skin if skinned else None)
    data = b.glb_bytes()
    if path_or_none is not None:
        save_container(path_or_none, data)
    return data
