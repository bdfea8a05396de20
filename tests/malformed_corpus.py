"""The malformed-input corpus: bad or odd OBJ, glTF/GLB, PLY, job files and options, each with
the outcome it must have.

    python tests/malformed_corpus.py write DIR      # write the corpus files + DIR/manifest.json
    python tests/malformed_corpus.py run DIR        # run every case (2 GiB address-space cap)

A case is (name, kind, files, entry, expect): ``files`` {relative path: bytes} written under
DIR/<name>/, ``entry`` the file (or option dict) handed to the SDK, ``expect`` either ``"ok"``
(with a check of what must have been read, so acceptance is never silent) or
``(ErrorClass, regex)``: a :class:`sdk.LuivitonError` subclass whose message names the problem.
``run`` prints one JSON line per case: outcome ok / typed / untyped, the error, seconds, and the
process's peak memory. tests/test_malformed_corpus.py asserts them; crashes found by the
fuzzers (tools/fuzz) are added here as cases.
"""
from __future__ import annotations

import base64
import json
import os
import re
import struct
import sys
import time

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))

IME, UE, OE = "InvalidMeshError", "UnitsError", "OptionsError"


# ----------------------------------------------------------------------------------------------
# valid bases


def sheet(n: int = 5, size: float = 0.6):
    """A 0.6 m cloth sheet: vertices (n*n,3) m, faces, uvs."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    V = np.stack([u.ravel() * size, v.ravel() * size + 1.0, 0.01 * u.ravel() * v.ravel()], 1)
    q = np.arange(n * n).reshape(n, n)
    a, b, c, d = q[:-1, :-1].ravel(), q[:-1, 1:].ravel(), q[1:, 1:].ravel(), q[1:, :-1].ravel()
    return V, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]), np.stack([u.ravel(), v.ravel()], 1)


V0, F0, UV0 = sheet()
NV, NF = len(V0), len(F0)


def obj_text(V=V0, F=F0, head="# sheet\n", vfmt="v {:.6g} {:.6g} {:.6g}") -> str:
    return head + "".join(vfmt.format(*p) + "\n" for p in V) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)


def gltf_parts(V=V0, F=F0, weights=None, joints=None):
    """(json dict, bin bytes) of a one-mesh glTF; with weights: a two-joint skin."""
    from sdk.io.gltf import write_glb

    part = {"name": "sheet", "vertices": V, "faces": F, "uvs": UV0}
    skel = None
    if weights is not None:
        part["weights"] = weights
        part["joints"] = np.tile([0, 1, 0, 0], (len(V), 1)) if joints is None else joints
        world = np.tile(np.eye(4), (2, 1, 1))
        world[1, :3, 3] = [0.3, 1.0, 0.0]
        skel = {"names": ["root", "arm"], "parents": [-1, 0], "world": world}
    glb = write_glb(None, [part], skeleton=skel)
    jlen = struct.unpack_from("<I", glb, 12)[0]
    js = json.loads(glb[20:20 + jlen])
    blen = struct.unpack_from("<I", glb, 20 + jlen)[0]
    return js, glb[28 + jlen:28 + jlen + blen]


def W_ok():
    w = np.zeros((NV, 4))
    w[:, 0] = V0[:, 0] / V0[:, 0].max()
    w[:, 1] = 1 - w[:, 0]
    return w


def data_uri(b: bytes) -> str:
    return "data:application/octet-stream;base64," + base64.b64encode(b).decode()


def gltf_bytes(js: dict, binary: bytes | None = None) -> bytes:
    js = json.loads(json.dumps(js))
    if binary is not None:
        js["buffers"] = [{"byteLength": len(binary), "uri": data_uri(binary)}]
    return json.dumps(js).encode()


def glb_bytes(js: dict, binary: bytes, version: int = 2, length_delta: int = 0) -> bytes:
    j = json.dumps(js).encode()
    j += b" " * (-len(j) % 4)
    b = binary + b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(j) + 8 + len(b)
    return (struct.pack("<III", 0x46546C67, version, total + length_delta) + struct.pack("<II", len(j), 0x4E4F534A) + j
            + struct.pack("<II", len(b), 0x004E4942) + b)


def mutate(js: dict, fn) -> dict:
    js = json.loads(json.dumps(js))
    fn(js)
    return js


def pos_acc(js):
    return js["accessors"][js["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]


def set_weights(binary: bytes, js: dict, row: int, values) -> bytes:
    """``binary`` with WEIGHTS_0 of vertex ``row`` replaced (float32 VEC4)."""
    acc = js["accessors"][js["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]]
    bv = js["bufferViews"][acc["bufferView"]]
    off = bv.get("byteOffset", 0) + acc.get("byteOffset", 0) + 16 * row
    b = bytearray(binary)
    b[off:off + 16] = np.asarray(values, "<f4").tobytes()
    return bytes(b)


def ply_ascii(V=V0, F=F0, nf=None, nv=None, extra_header="", body_cut=None) -> bytes:
    head = (f"ply\nformat ascii 1.0\n{extra_header}element vertex {len(V) if nv is None else nv}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(F) if nf is None else nf}\n"
            f"property list uchar int vertex_indices\nend_header\n")
    body = "".join(f"{x:.6g} {y:.6g} {z:.6g}\n" for x, y, z in V) + "".join(f"3 {a} {b} {c}\n" for a, b, c in F)
    if body_cut is not None:
        body = "\n".join(body.split("\n")[:body_cut]) + "\n"
    return (head + body).encode()


def ply_binary(V=V0, F=F0, endian="<", cut=0, nf=None) -> bytes:
    fmt = "binary_little_endian" if endian == "<" else "binary_big_endian"
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(F) if nf is None else nf}\nproperty list uchar int vertex_indices\n"
            f"end_header\n").encode()
    rec = np.zeros(len(F), dtype=[("n", "u1"), ("i", endian + "i4", (3,))])
    rec["n"], rec["i"] = 3, F
    data = head + V.astype(endian + "f4").tobytes() + rec.tobytes()
    return data[:len(data) - cut] if cut else data


def job(**over) -> dict:
    j = {"output_dir": "out", "characters": [{"path": "c.glb"}], "outfits": [{"garments": [{"path": "g.obj"}]}]}
    j.update(over)
    return j


# ----------------------------------------------------------------------------------------------
# the cases


def _obj_cases():
    t = obj_text()
    quads = "".join(f"v {x} {y} 0\n" for x, y in [(0, 1), (.5, 1), (.5, 1.5), (0, 1.5)]) + "f 1 2 3 4\nf -4 -3 -2\n"
    yield "obj_ok", "garment", {"g.obj": t}, "g.obj", ("ok", NV, NF)
    yield "obj_ok_crlf", "garment", {"g.obj": t.replace("\n", "\r\n")}, "g.obj", ("ok", NV, NF)
    yield "obj_ok_cr_only", "garment", {"g.obj": t.replace("\n", "\r")}, "g.obj", ("ok", NV, NF)
    yield "obj_ok_bom", "garment", {"g.obj": b"\xef\xbb\xbf" + t.split("\n", 1)[1].encode()}, "g.obj", ("ok", NV, NF)
    yield "obj_ok_quads_negative_indices", "garment", {"g.obj": quads}, "g.obj", ("ok", 4, 3)
    yield "obj_ok_cp1252_comment", "garment", {"g.obj": b"# Jacke f\xfcr Herren \x96 export\n" + t.encode()}, "g.obj", ("ok", NV, NF)
    yield "obj_ok_continuation", "garment", {"g.obj": t.replace("v ", "v \\\n", 1)}, "g.obj", ("ok", NV, NF)
    yield "obj_ok_formfeed_in_comment", "garment", {"g.obj": "# a\x0cb\n" + t}, "g.obj", ("ok", NV, NF)
    yield "obj_ok_cm_units", "garment", {"g.obj": obj_text(V0 * 100)}, "g.obj", ("ok", NV, NF)
    yield "obj_empty", "garment", {"g.obj": ""}, "g.obj", (IME, "no vertices")
    yield "obj_only_comments", "garment", {"g.obj": "# nothing\n# here\n"}, "g.obj", (IME, "no vertices")
    yield "obj_point_cloud", "garment", {"g.obj": obj_text(F=np.zeros((0, 3), int))}, "g.obj", (IME, "point cloud")
    yield "obj_index_zero", "garment", {"g.obj": t + "f 0 1 2\n"}, "g.obj", (IME, "index 0")
    yield "obj_index_past_end", "garment", {"g.obj": t + f"f 1 2 {NV + 5}\n"}, "g.obj", (IME, "face indices outside")
    yield "obj_index_beyond_int64", "garment", {"g.obj": t + "f 1 2 99999999999999999999999999\n"}, "g.obj", (IME, "out of range")
    yield "obj_negative_before_first", "garment", {"g.obj": "f -1 -2 -3\n" + t}, "g.obj", (IME, "before the first")
    yield "obj_bad_index_token", "garment", {"g.obj": t + "f a b c\n"}, "g.obj", (IME, "bad vertex index")
    yield "obj_v_non_numeric", "garment", {"g.obj": t + "v 1 x 2\n"}, "g.obj", (IME, "non-numeric")
    yield "obj_v_two_numbers", "garment", {"g.obj": t + "v 1 2\n"}, "g.obj", (IME, "needs 3 numbers")
    yield "obj_truncated_last_line", "garment", {"g.obj": t + "v 0.1 0."}, "g.obj", (IME, "needs 3 numbers")
    yield "obj_nan", "garment", {"g.obj": t.replace("v 0 1 0", "v nan 1 0", 1)}, "g.obj", (IME, "NaN or infinite")
    yield "obj_inf", "garment", {"g.obj": t + "v inf 0 0\n"}, "g.obj", (IME, "NaN or infinite")
    yield "obj_1e308", "garment", {"g.obj": t + "v 1e308 -1e308 1e308\n"}, "g.obj", (IME, "coordinates beyond")
    yield "obj_minus_1e308", "character", {"c.obj": obj_text(V0 * -1e308)}, "c.obj", (IME, "coordinates beyond")
    yield "obj_nul_bytes", "garment", {"g.obj": t.encode().replace(b"\nv ", b"\n\x00v ", 3)}, "g.obj", (IME, "NUL byte")
    yield "obj_binary_garbage", "garment", {"g.obj": bytes(range(256)) * 4}, "g.obj", (IME, "NUL byte")
    yield "obj_face_two_vertices", "garment", {"g.obj": t + "f 1 2\n"}, "g.obj", (IME, "at least 3")
    yield "obj_vt_out_of_range", "garment", {"g.obj": t + "vt 0 0\nf 1/5 2/1 3/1\n"}, "g.obj", (IME, "'vt' that does not exist")
    yield "obj_vn_out_of_range", "garment", {"g.obj": t + "vn 0 0 1\nf 1//3 2//1 3//1\n"}, "g.obj", (IME, "'vn' that does not exist")
    yield "obj_all_degenerate", "garment", {"g.obj": obj_text(F=np.array([[0, 0, 1], [2, 2, 2]]))}, "g.obj", (IME, "degenerate")
    yield "obj_collinear", "garment", {"g.obj": "v 0 0 0\nv 0.5 0 0\nv 1 0 0\nf 1 2 3\n"}, "g.obj", (IME, "degenerate")
    yield "obj_tiny", "garment", {"g.obj": obj_text(V0 * 1e-5)}, "g.obj", (UE, "expected 0.05-10.0 m")
    yield "obj_huge_m", "garment", {"g.obj": obj_text(V0 * 1e5)}, "g.obj", (UE, "expected 0.05-10.0 m")
    yield "obj_vt_bad", "garment", {"g.obj": t + "vt 0 x\n"}, "g.obj", (IME, "non-numeric")
    yield "obj_vt_nan", "garment", {"g.obj": t + "vt nan 0\nf 1/1 2/1 3/1\n"}, "g.obj", (IME, "texture coordinates hold NaN")
    yield "obj_vn_inf", "garment", {"g.obj": t + "vn inf 0 1\nf 1//1 2//1 3//1\n"}, "g.obj", (IME, "normals hold NaN")


def _gltf_cases():
    js, b = gltf_parts()
    jsk, bsk = gltf_parts(weights=W_ok())
    g = gltf_bytes(js, b)
    gsk = gltf_bytes(jsk, bsk)
    ext = mutate(js, lambda j: j.__setitem__("buffers", [{"byteLength": len(b), "uri": "data/sheet%20bin.bin"}]))

    def with_uri(uri, n=len(b)):
        return gltf_bytes(mutate(js, lambda j: j.__setitem__("buffers", [{"byteLength": n, "uri": uri}])))

    yield "gltf_ok", "garment", {"g.gltf": g}, "g.gltf", ("ok", NV, NF)
    yield "gltf_ok_skinned", "character", {"c.gltf": gsk}, "c.gltf", ("ok", NV, NF)
    yield "glb_ok", "garment", {"g.glb": glb_bytes(js, b)}, "g.glb", ("ok", NV, NF)
    yield "gltf_ok_external_buffer", "garment", {"g.gltf": gltf_bytes(ext), "data/sheet bin.bin": b}, "g.gltf", ("ok", NV, NF)
    refused = (IME, "buffer 0 URI is refused")
    yield "gltf_uri_parent_escape_existing", "garment", {"sub/g.gltf": with_uri("../secret.bin"), "secret.bin": b}, "sub/g.gltf", refused
    yield "gltf_uri_parent_escape_missing", "garment", {"sub/g.gltf": with_uri("../nothing.bin")}, "sub/g.gltf", refused
    yield "gltf_uri_absolute_etc_passwd", "garment", {"g.gltf": with_uri("/etc/passwd")}, "g.gltf", refused
    yield "gltf_uri_file_scheme", "garment", {"g.gltf": with_uri("file:///etc/passwd")}, "g.gltf", refused
    yield "gltf_uri_http_scheme", "garment", {"g.gltf": with_uri("http://example.invalid/x.bin")}, "g.gltf", refused
    yield "gltf_uri_percent_encoded_escape", "garment", {"sub/g.gltf": with_uri("%2e%2e/secret.bin"), "secret.bin": b}, "sub/g.gltf", refused
    yield "gltf_uri_inner_dotdot_escape", "garment", {"sub/g.gltf": with_uri("x/../../secret.bin"), "secret.bin": b}, "sub/g.gltf", refused
    yield "gltf_uri_symlink_escape", "garment", {"sub/g.gltf": with_uri("link.bin"), "secret.bin": b,
                                                 "sub/link.bin": ("symlink", "../secret.bin")}, "sub/g.gltf", refused
    yield "gltf_uri_missing_file", "garment", {"g.gltf": with_uri("nothing.bin")}, "g.gltf", (IME, "cannot be read")
    yield "gltf_uri_directory", "garment", {"g.gltf": with_uri("data"), "data/x": b"1"}, "g.gltf", (IME, "cannot be read")
    yield "gltf_uri_nul", "garment", {"g.gltf": with_uri("a\x00b.bin")}, "g.gltf", refused
    yield "gltf_external_shorter_than_bytelength", "garment", {"g.gltf": with_uri("b.bin", len(b) + 100), "b.bin": b}, "g.gltf", (IME, "fewer bytes than its byteLength")
    yield "gltf_external_8gib_declared", "garment", {"g.gltf": with_uri("b.bin", 8 << 30), "b.bin": b}, "g.gltf", (IME, "more than the")
    yield "gltf_external_8gib_file_small_bytelength", "garment", {"g.gltf": with_uri("big.bin"), "big.bin": ("sparse", b, 8 << 30)}, "g.gltf", ("ok", NV, NF)
    yield "gltf_root_list", "garment", {"g.gltf": b"[1, 2, 3]"}, "g.gltf", (IME, "JSON root is a list")
    yield "gltf_root_string", "garment", {"g.gltf": b'"glTF"'}, "g.gltf", (IME, "JSON root is a str")
    yield "gltf_not_json", "garment", {"g.gltf": b"{nope"}, "g.gltf", (IME, "not a glTF file")
    yield "gltf_not_utf8", "garment", {"g.gltf": b'{"asset": "\xff"}'}, "g.gltf", (IME, "not a glTF file")
    yield "gltf_deep_nesting", "garment", {"g.gltf": b"[" * 100000 + b"]" * 100000}, "g.gltf", (IME, "not a glTF file")
    yield "gltf_buffers_dict", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j.__setitem__("buffers", {"a": 1})))}, "g.gltf", (IME, "'buffers' is not a list")
    yield "gltf_buffer_entry_number", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j.__setitem__("buffers", [7])))}, "g.gltf", (IME, r"buffers\[0\] is not an object")
    yield "gltf_buffer_no_bytelength", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j.__setitem__("buffers", [{"uri": data_uri(b)}])))}, "g.gltf", (IME, "byteLength")
    yield "gltf_data_uri_short", "garment", {"g.gltf": with_uri(data_uri(b[:100]))}, "g.gltf", (IME, "fewer than its byteLength")
    yield "gltf_data_uri_bad_base64", "garment", {"g.gltf": with_uri("data:application/octet-stream;base64,@@@@")}, "g.gltf", (IME, "not valid base64")
    yield "gltf_data_uri_not_base64", "garment", {"g.gltf": with_uri("data:text/plain,hello")}, "g.gltf", (IME, "not base64")
    yield "gltf_meshes_missing", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j.pop("meshes")), b)}, "g.gltf", (IME, r"meshes\[0\], which does not exist")
    yield "gltf_no_mesh_nodes", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j.__setitem__("nodes", [{}])), b)}, "g.gltf", (IME, "no triangle primitives")
    yield "gltf_points_only", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["meshes"][0]["primitives"][0].__setitem__("mode", 0)), b)}, "g.gltf", (IME, "no triangle primitives")

    def acc_set(**kv):
        return gltf_bytes(mutate(js, lambda j: pos_acc(j).update(kv)), b)

    def bv_of_pos(j):
        return j["bufferViews"][pos_acc(j)["bufferView"]]

    yield "gltf_count_1e12", "garment", {"g.gltf": acc_set(count=10 ** 12)}, "g.gltf", (IME, "need .* bytes")
    yield "gltf_count_3e8_no_bufferview", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: (pos_acc(j).pop("bufferView"), pos_acc(j).update(count=3 * 10 ** 8))), b)}, "g.gltf", (IME, "no bufferView")
    yield "gltf_count_zero", "garment", {"g.gltf": acc_set(count=0)}, "g.gltf", (IME, "invalid 'count'")
    yield "gltf_count_negative", "garment", {"g.gltf": acc_set(count=-5)}, "g.gltf", (IME, "invalid 'count'")
    yield "gltf_count_float", "garment", {"g.gltf": acc_set(count=25.5)}, "g.gltf", (IME, "invalid 'count'")
    yield "gltf_component_type_unknown", "garment", {"g.gltf": acc_set(componentType=9999)}, "g.gltf", (IME, "unknown componentType")
    yield "gltf_position_uint8", "garment", {"g.gltf": acc_set(componentType=5121)}, "g.gltf", (IME, "does not allow for POSITION")
    yield "gltf_position_normalized_ushort", "garment", {"g.gltf": acc_set(componentType=5123, normalized=True)}, "g.gltf", (IME, "does not allow for POSITION")
    yield "gltf_position_float_normalized", "garment", {"g.gltf": acc_set(normalized=True)}, "g.gltf", (IME, "does not allow for POSITION")
    yield "gltf_position_vec2", "garment", {"g.gltf": acc_set(type="VEC2")}, "g.gltf", (IME, "does not allow for POSITION")
    yield "gltf_type_unknown", "garment", {"g.gltf": acc_set(type="VEC7")}, "g.gltf", (IME, "unknown type")
    yield "gltf_indices_float", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["accessors"][j["meshes"][0]["primitives"][0]["indices"]].update(componentType=5126)), b)}, "g.gltf", (IME, "does not allow for indices")
    yield "gltf_bytestride_small", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: bv_of_pos(j).update(byteStride=4)), b)}, "g.gltf", (IME, "smaller than its element")
    yield "gltf_bytestride_unaligned", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: bv_of_pos(j).update(byteStride=13)), b)}, "g.gltf", (IME, "multiple of 4")
    yield "gltf_bytestride_too_big", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: bv_of_pos(j).update(byteStride=256)), b)}, "g.gltf", (IME, "multiple of 4 in 4-252")
    yield "gltf_bufferview_past_buffer", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: bv_of_pos(j).update(byteOffset=len(b))), b)}, "g.gltf", (IME, "runs past the end of buffer")
    yield "gltf_accessor_past_bufferview", "garment", {"g.gltf": acc_set(byteOffset=8)}, "g.gltf", (IME, "its bufferView")
    yield "gltf_accessor_offset_misaligned", "garment", {"g.gltf": acc_set(byteOffset=2)}, "g.gltf", (IME, "not a multiple of its component size")
    yield "gltf_bufferview_dangling", "garment", {"g.gltf": acc_set(bufferView=99)}, "g.gltf", (IME, r"bufferViews\[99\], which does not exist")
    yield "gltf_accessor_dangling", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["meshes"][0]["primitives"][0]["attributes"].update(POSITION=42)), b)}, "g.gltf", (IME, r"accessors\[42\]")
    yield "gltf_buffer_dangling", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: bv_of_pos(j).update(buffer=3)), b)}, "g.gltf", (IME, r"buffers\[3\]")
    yield "gltf_attributes_not_object", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["meshes"][0]["primitives"][0].__setitem__("attributes", [1])), b)}, "g.gltf", (IME, "no 'attributes' object")
    yield "gltf_node_cycle", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["nodes"].extend([{"children": [2]}, {"children": [1]}])), b)}, "g.gltf", (IME, "cycle")
    yield "gltf_node_self_child", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["nodes"][0].__setitem__("children", [0])), b)}, "g.gltf", (IME, "invalid child")
    yield "gltf_node_child_dangling", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["nodes"][0].__setitem__("children", [77])), b)}, "g.gltf", (IME, "invalid child")
    yield "gltf_node_two_parents", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["nodes"].extend([{"children": [0]}, {"children": [0]}])), b)}, "g.gltf", (IME, "two parents")
    yield "gltf_node_matrix_short", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["nodes"][0].__setitem__("matrix", [1, 0, 0])), b)}, "g.gltf", (IME, "'matrix' is not 16 finite numbers")
    yield "gltf_node_translation_nan", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["nodes"][0].__setitem__("translation", ["a", 0, 0])), b)}, "g.gltf", (IME, "'translation' is not 3 finite")
    yield "gltf_deep_hierarchy_ok", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["nodes"].extend([{"children": [i + 2]} for i in range(5000)] + [{}])), b)}, "g.gltf", ("ok", NV, NF)
    yield "gltf_index_count_not_3", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["accessors"][j["meshes"][0]["primitives"][0]["indices"]].update(count=NF * 3 - 1)), b)}, "g.gltf", (IME, "not divisible by 3")
    bad_idx = bytearray(b)
    ia = js["accessors"][js["meshes"][0]["primitives"][0]["indices"]]
    off = js["bufferViews"][ia["bufferView"]]["byteOffset"]
    bad_idx[off:off + 4] = struct.pack("<I", 10 ** 6)
    yield "gltf_index_out_of_range", "garment", {"g.gltf": gltf_bytes(js, bytes(bad_idx))}, "g.gltf", (IME, "out-of-range indices")
    yield "gltf_material_dangling", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["meshes"][0]["primitives"][0].__setitem__("material", 9)), b)}, "g.gltf", (IME, "material 9")
    for name, w in (("nan", [np.nan, 1, 0, 0]), ("negative", [-0.5, 1.5, 0, 0]), ("zero", [0, 0, 0, 0]), ("inf", [np.inf, 0, 0, 0])):
        yield f"gltf_skin_weights_{name}", "character", {"c.gltf": gltf_bytes(jsk, set_weights(bsk, jsk, 3, w))}, "c.gltf", (IME, "WEIGHTS_0")
    yield "gltf_skin_joint_dangling", "character", {"c.gltf": gltf_bytes(*gltf_parts(weights=W_ok(), joints=np.tile([0, 7, 0, 0], (NV, 1))))}, "c.gltf", (IME, "joint the skin does not have")
    yield "gltf_skin_no_joints", "character", {"c.gltf": gltf_bytes(mutate(jsk, lambda j: j["skins"][0].__setitem__("joints", [])), bsk)}, "c.gltf", (IME, "missing or invalid joints")
    yield "gltf_skin_ibm_too_few", "character", {"c.gltf": gltf_bytes(mutate(jsk, lambda j: j["accessors"][j["skins"][0]["inverseBindMatrices"]].update(count=1)), bsk)}, "c.gltf", (IME, "fewer .*inverseBindMatrices")
    yield "gltf_skin_weights_vec3", "character", {"c.gltf": gltf_bytes(mutate(jsk, lambda j: j["accessors"][j["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]].update(type="VEC3")), bsk)}, "c.gltf", (IME, "does not allow for WEIGHTS_0")
    yield "gltf_texcoord_count_mismatch", "garment", {"g.gltf": gltf_bytes(mutate(js, lambda j: j["accessors"][j["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"]].update(count=3)), b)}, "g.gltf", (IME, "TEXCOORD_0 count")
    sp = mutate(js, lambda j: pos_acc(j).update(sparse={"count": 2, "indices": {"bufferView": pos_acc(j)["bufferView"], "componentType": 5125},
                                                          "values": {"bufferView": pos_acc(j)["bufferView"]}}))
    yield "gltf_sparse_index_out_of_range", "garment", {"g.gltf": gltf_bytes(sp, b)}, "g.gltf", (IME, "sparse indices exceed")
    yield "gltf_sparse_malformed", "garment", {"g.gltf": acc_set(sparse={"count": 1})}, "g.gltf", (IME, "malformed 'sparse'")
    # the issue's 191-byte file that allocated 2.3 GB: a huge count on a tiny buffer
    tiny = json.dumps({"asset": {"version": "2.0"}, "buffers": [{"byteLength": 4, "uri": data_uri(b"\0\0\0\0")}],
                       "accessors": [{"componentType": 5126, "count": 200000000, "type": "VEC3"}],
                       "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}]}).encode()
    yield "gltf_tiny_file_huge_count", "garment", {"g.gltf": tiny}, "g.gltf", (IME, "no bufferView")
    yield "glb_truncated_header", "garment", {"g.glb": b"glTF\x02\x00\x00\x00"}, "g.glb", (IME, "truncated GLB header")
    yield "glb_version_1", "garment", {"g.glb": glb_bytes(js, b, version=1)}, "g.glb", (IME, "GLB version 1")
    yield "glb_length_past_file", "garment", {"g.glb": glb_bytes(js, b, length_delta=1000)}, "g.glb", (IME, "truncated GLB")
    yield "glb_truncated_body", "garment", {"g.glb": glb_bytes(js, b)[:-200]}, "g.glb", (IME, "truncated GLB")
    full = glb_bytes(js, b)
    bad_chunk = bytearray(full)
    struct.pack_into("<I", bad_chunk, 12, 10 ** 9)
    yield "glb_chunk_overrun", "garment", {"g.glb": bytes(bad_chunk)}, "g.glb", (IME, "runs past the end")
    first_bin = bytearray(full)
    struct.pack_into("<I", first_bin, 16, 0x004E4942)
    yield "glb_first_chunk_bin", "garment", {"g.glb": bytes(first_bin)}, "g.glb", (IME, "first GLB chunk is not JSON")
    jlen = struct.unpack_from("<I", full, 12)[0]
    json_only = struct.pack("<III", 0x46546C67, 2, 20 + jlen) + full[12:20 + jlen]
    yield "glb_no_bin_chunk", "garment", {"g.glb": json_only}, "g.glb", (IME, "buffer 0 has no data")
    yield "glb_bin_shorter_than_bytelength", "garment", {"g.glb": glb_bytes(mutate(js, lambda j: j.__setitem__("buffers", [{"byteLength": len(b) + 64}])), b)}, "g.glb", (IME, "fewer than buffer 0's byteLength")
    yield "glb_json_not_utf8", "garment", {"g.glb": glb_bytes({"a": 1}, b).replace(b'{"a": 1}', b'{"a":"\xff"}')}, "g.glb", (IME, "not a glTF file")


def _ply_cases():
    quad = ("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 1 0\n0.5 1 0\n0.5 1.5 0\n0 1.5 0\n4 0 1 2 3\n")
    yield "ply_ok_ascii", "garment", {"g.ply": ply_ascii()}, "g.ply", ("ok", NV, NF)
    yield "ply_ok_binary", "garment", {"g.ply": ply_binary()}, "g.ply", ("ok", NV, NF)
    yield "ply_ok_big_endian", "garment", {"g.ply": ply_binary(endian=">")}, "g.ply", ("ok", NV, NF)
    yield "ply_ok_quad", "garment", {"g.ply": quad}, "g.ply", ("ok", 4, 2)
    yield "ply_ok_comment_crlf", "garment", {"g.ply": ply_ascii(extra_header="comment made by hand\n").replace(b"\n", b"\r\n")}, "g.ply", ("ok", NV, NF)
    yield "ply_truncated_ascii", "garment", {"g.ply": ply_ascii(body_cut=NV + NF - 5)}, "g.ply", (IME, "truncated PLY")
    yield "ply_truncated_binary", "garment", {"g.ply": ply_binary(cut=7)}, "g.ply", (IME, "truncated PLY")
    yield "ply_binary_trailing_bytes", "garment", {"g.ply": ply_binary() + b"\0" * 9}, "g.ply", (IME, "after its last element")
    yield "ply_point_cloud", "garment", {"g.ply": ply_ascii(F=np.zeros((0, 3), int))}, "g.ply", (IME, "point cloud")
    yield "ply_point_cloud_no_face_element", "garment", {"g.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n"}, "g.ply", (IME, "point cloud")
    yield "ply_face_out_of_range", "garment", {"g.ply": ply_ascii(F=np.vstack([F0, [[0, 1, NV + 3]]]))}, "g.ply", (IME, "outside")
    yield "ply_non_numeric", "garment", {"g.ply": ply_ascii().replace(b"\n0 1 ", b"\nzero 1 ", 1)}, "g.ply", (IME, "not numeric")
    yield "ply_extra_values", "garment", {"g.ply": ply_ascii().replace(b"end_header\n0 1 0", b"end_header\n0 1 0 7")}, "g.ply", (IME, "extra values")
    yield "ply_data_after_end", "garment", {"g.ply": ply_ascii() + b"1 2 3\n"}, "g.ply", (IME, "after its last element")
    yield "ply_no_end_header", "garment", {"g.ply": b"ply\nformat ascii 1.0\nelement vertex 3\n"}, "g.ply", (IME, "not a PLY file")
    yield "ply_garbage", "garment", {"g.ply": b"\x00\x01\x02 not a ply file at all"}, "g.ply", (IME, "not a PLY file")
    yield "ply_huge_vertex_count", "garment", {"g.ply": ply_binary().replace(f"element vertex {NV}".encode(), b"element vertex 999999999999")}, "g.ply", (IME, "truncated PLY")
    yield "ply_huge_vertex_count_ascii", "garment", {"g.ply": ply_ascii(nv=10 ** 12)}, "g.ply", (IME, "truncated PLY")
    yield "ply_no_format", "garment", {"g.ply": ply_ascii().replace(b"format ascii 1.0\n", b"")}, "g.ply", (IME, "no valid 'format'")
    yield "ply_unknown_type", "garment", {"g.ply": ply_ascii().replace(b"property float x", b"property quaternion x")}, "g.ply", (IME, "unsupported PLY header line")
    yield "ply_missing_z", "garment", {"g.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nend_header\n0 0\n1 0\n0 1\n"}, "g.ply", (IME, "lacks x, y or z")
    yield "ply_nan", "garment", {"g.ply": ply_ascii().replace(b"end_header\n0 1 0", b"end_header\nnan 1 0")}, "g.ply", (IME, "NaN or infinite")
    yield "ply_negative_list_count", "garment", {"g.ply": ply_ascii().replace(b"\n3 0 1 6", b"\n-3 0 1 6")}, "g.ply", (IME, "incomplete or not numeric")
    yield "ply_face_float_index", "garment", {"g.ply": ply_ascii().replace(b"\n3 0 1 6", b"\n3 0 1.5 6")}, "g.ply", (IME, "non-integer indices")


def _job_cases():
    yield "job_ok", "job", {"j.json": json.dumps(job())}, "j.json", ("ok",)
    yield "job_ok_traversal_labels_kept_inside", "job", {"j.json": json.dumps(job(characters=[{"path": "c.glb", "name": "../../../x"}], outfits=[{"name": "/etc/x", "garments": [{"path": "g.obj"}]}]))}, "j.json", ("ok",)
    yield "job_not_json", "job", {"j.json": "{not json"}, "j.json", (OE, "not valid JSON")
    yield "job_empty", "job", {"j.json": ""}, "j.json", (OE, "not valid JSON")
    yield "job_not_utf8", "job", {"j.json": json.dumps(job(outfits=[{"name": "Jacke", "garments": [{"path": "g.obj"}]}])).encode().replace(b"Jacke", b"Jacke f\xfcr")}, "j.json", (OE, "must be UTF-8")
    yield "job_utf8_bom", "job", {"j.json": b"\xef\xbb\xbf" + json.dumps(job()).encode()}, "j.json", (OE, "not valid JSON")
    yield "job_root_list", "job", {"j.json": "[]"}, "j.json", (OE, "field")
    yield "job_missing_characters", "job", {"j.json": json.dumps({"output_dir": "o", "outfits": []})}, "j.json", (OE, "characters")
    yield "job_unknown_field", "job", {"j.json": json.dumps(job(extra=1))}, "j.json", (OE, "extra")
    yield "job_frames_string", "job", {"j.json": json.dumps(job(options={"frames": "10"}))}, "j.json", (OE, "frames")
    yield "job_size_out_of_range", "job", {"j.json": json.dumps(job(options={"size": 100}))}, "j.json", (OE, "size")
    yield "job_quality_bogus", "job", {"j.json": json.dumps(job(options={"quality": "ultra"}))}, "j.json", (OE, "quality")
    yield "job_path_not_string", "job", {"j.json": json.dumps(job(characters=[{"path": 5}]))}, "j.json", (OE, "path")
    yield "job_deep_nesting", "job", {"j.json": "[" * 100000 + "]" * 100000}, "j.json", (OE, "job file")
    yield "job_missing_file", "job", {}, "nothing.json", (OE, "not found")
    yield "job_is_directory", "job", {"d.json/x": "1"}, "d.json", (OE, "job file")


def _option_cases():
    for name, kw, field in (("frames_1", {"frames": 1}, "frames"), ("frames_str", {"frames": "10"}, "frames"),
                            ("static_negative", {"static_frames": -1}, "static_frames"),
                            ("quality_bogus", {"quality": "ultra"}, "quality"), ("size_zero", {"size": 0}, "size"),
                            ("size_two", {"size": [1, 2]}, "size"), ("size_word", {"size": "big"}, "size"),
                            ("size_nan", {"size": float("nan")}, "size"),
                            ("correspondence_bogus", {"correspondence": "magic"}, "correspondence"),
                            ("material_bogus", {"material": "unobtainium"}, "material")):
        yield f"options_{name}", "options", {}, kw, (OE, field)
    yield "load_units_inch", "load_kw", {"g.obj": obj_text()}, {"path": "g.obj", "units": "inch"}, (OE, "units")
    yield "load_up_x", "load_kw", {"g.obj": obj_text()}, {"path": "g.obj", "up": "x"}, (OE, "up")
    yield "load_missing_file", "load_kw", {}, {"path": "nothing.obj"}, (IME, "file not found")
    yield "load_directory", "load_kw", {"d.obj/x": "1"}, {"path": "d.obj"}, (IME, "file not found")
    yield "paths_output_is_input_symlink", "not_input", {"g.obj": obj_text(), "out.obj": ("symlink", "g.obj")}, {"out": "out.obj", "input": "g.obj"}, (OE, "is the input file")
    yield "paths_output_is_input_hardlink", "not_input", {"g.obj": obj_text(), "out.obj": ("hardlink", "g.obj")}, {"out": "out.obj", "input": "g.obj"}, (OE, "is the input file")
    yield "paths_output_distinct_ok", "not_input", {"g.obj": obj_text()}, {"out": "out.obj", "input": "g.obj"}, ("ok",)
    yield "paths_save_over_input_via_symlink", "save_over", {"g.obj": obj_text(), "link.obj": ("symlink", "g.obj")}, {"out": "link.obj", "input": "g.obj"}, (OE, "is the input file")
    yield "paths_output_dir_is_file", "writable", {"out": "x"}, {"dir": "out"}, (OE, "not a folder")
    yield "paths_output_dir_under_file", "writable", {"out": "x"}, {"dir": "out/sub"}, (OE, "cannot write")
    yield "paths_cache_dir_is_file", "cache_dir", {"cache": "x"}, {"dir": "cache"}, (OE, "cache_dir")
    yield "inspect_cp1252_same_as_load", "inspect", {"g.obj": b"# f\xfcr\ng Jacke_f\xfcr\n" + obj_text().encode()}, "g.obj", ("ok", NV, NF)


FUZZ_CRASHES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "fuzz_crashes")
# inputs the fuzzers (tools/fuzz) found crashing the loaders, with the outcome they have since
FUZZ_EXPECT = {
    "gltf_snan_texcoord.glb": (IME, r"TEXCOORD_0\) holds NaN or infinite"),  # signalling NaN: a cast warning
}


def _fuzz_cases():
    for fname, expect in sorted(FUZZ_EXPECT.items()):
        with open(os.path.join(FUZZ_CRASHES, fname), "rb") as f:
            data = f.read()
        yield f"fuzz_{os.path.splitext(fname)[0]}", "garment", {fname: data}, fname, expect


def cases():
    """Every corpus case, in a fixed order."""
    return [c for gen in (_obj_cases, _gltf_cases, _ply_cases, _job_cases, _option_cases, _fuzz_cases) for c in gen()]


# ----------------------------------------------------------------------------------------------
# writing and running


def write(root: str) -> list:
    manifest = []
    for name, kind, files, entry, expect in cases():
        d = os.path.join(root, name)
        os.makedirs(d, exist_ok=True)
        for rel, data in files.items():
            p = os.path.join(d, rel)
            os.makedirs(os.path.dirname(p), exist_ok=True)
            if isinstance(data, tuple) and data[0] == "symlink":
                os.symlink(data[1], p)
            elif isinstance(data, tuple) and data[0] == "hardlink":
                os.link(os.path.join(d, data[1]), p)
            elif isinstance(data, tuple) and data[0] == "sparse":
                with open(p, "wb") as f:
                    f.write(data[1])
                    f.truncate(data[2])
            else:
                with open(p, "wb") as f:
                    f.write(data.encode() if isinstance(data, str) else data)
        manifest.append({"name": name, "kind": kind, "entry": entry,
                         "expect": list(expect) if expect[0] == "ok" else {"error": expect[0], "match": expect[1]}})
    with open(os.path.join(root, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1)
    return manifest


def _exercise(kind: str, d: str, entry):
    """Run one case; returns what was read (for 'ok' checks)."""
    from sdk.io import load_character, load_garment, load_mesh

    if kind == "garment":
        m = load_garment(os.path.join(d, entry)).mesh
        return [m.n_vertices, m.n_faces]
    if kind == "character":
        m = load_character(os.path.join(d, entry)).mesh
        return [m.n_vertices, m.n_faces]
    if kind == "job":
        from sdk.batch import load_job
        from sdk.io.paths import safe_label

        j = load_job(os.path.join(d, entry))
        for o in j["outfits"] + j["characters"]:  # labels become one path component inside output_dir
            lab = safe_label(o.get("name", "x"), "x")
            target = os.path.realpath(os.path.join(j["output_dir"], f"{lab}__{lab}"))
            if os.path.dirname(target) != os.path.realpath(j["output_dir"]):
                raise AssertionError(f"label {o.get('name')!r} escapes output_dir")
        return []
    if kind == "options":
        from sdk.pipeline import DressOptions

        kw = dict(entry)
        if "material" in kw:
            from sdk.solve.cloth.materials import resolve_material

            resolve_material(kw.pop("material"))
        DressOptions(**kw).validate()
        return []
    if kind == "load_kw":
        kw = dict(entry)
        load_mesh(os.path.join(d, kw.pop("path")), **kw)
        return []
    if kind in ("not_input", "save_over"):
        from sdk.io.paths import check_not_input

        if kind == "not_input":
            check_not_input(os.path.join(d, entry["out"]), [os.path.join(d, entry["input"])])
        else:
            from sdk.io import save_mesh

            m = load_mesh(os.path.join(d, entry["input"]))
            save_mesh(m, os.path.join(d, entry["out"]))
        return []
    if kind == "writable":
        from sdk.io.paths import check_writable_dir

        check_writable_dir(os.path.join(d, entry["dir"]))
        return []
    if kind == "cache_dir":
        from sdk.cache import StageCache, StageLog
        from sdk.progress import Progress

        StageCache(os.path.join(d, entry["dir"]), StageLog(), Progress())
        return []
    if kind == "inspect":
        import contextlib
        import io

        from sdk.cli import main

        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            rc = main(["inspect", os.path.join(d, entry), "--json"])
        if rc != 0:
            raise AssertionError(f"inspect exit {rc}: {out.getvalue()}")
        info = json.loads(out.getvalue())
        m = load_garment(os.path.join(d, entry)).mesh
        if info["groups"] != m.group_names or info["vertices"] != m.n_vertices:
            raise AssertionError("inspect and load disagree")
        return [m.n_vertices, m.n_faces]
    raise ValueError(kind)


def run(root: str, only: str | None = None) -> None:
    import resource
    import warnings

    from sdk.errors import LuivitonError

    with open(os.path.join(root, "manifest.json")) as f:
        manifest = json.load(f)
    for c in manifest:
        if only and not re.search(only, c["name"]):
            continue
        t0 = time.perf_counter()
        rec = {"name": c["name"]}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # a NumPy warning on bad input is a finding too
                rec["read"] = _exercise(c["kind"], os.path.join(root, c["name"]), c["entry"])
            rec["outcome"] = "ok"
        except LuivitonError as e:
            rec.update(outcome="typed", error=type(e).__name__, message=str(e))
        except BaseException as e:  # noqa: BLE001 - the point is to catch everything else
            rec.update(outcome="untyped", error=type(e).__name__, message=str(e)[:300])
        rec["seconds"] = round(time.perf_counter() - t0, 3)
        rec["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        print(json.dumps(rec), flush=True)


def main() -> None:
    cmd, root = sys.argv[1], sys.argv[2]
    if cmd == "write":
        print(f"{len(write(root))} cases written to {root}")
    elif cmd == "run":
        import resource

        cap = int(os.environ.get("LUIVITON_CORPUS_MEMORY_CAP", 2 << 30))
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
        run(root, sys.argv[3] if len(sys.argv) > 3 else None)
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
