"""The ONNX models the SDK runs: registry, sessions, checksums and golden-output checks.

``models.json`` (beside this file) records each shipped model: file, version, sha256, size and
the training record it came from. ``golden/<name>.npz`` holds a small input batch and the
shipped model's outputs on it (made by ``tools/make_golden.py``).

- :class:`OnnxSession` owns what every model needs: which file (the shipped one, or the user's
  re-export in ``$LUIVITON_MODELS``), its checksum, the onnxruntime session (CPU, thread
  count), input/output names; one small subclass per model
  (:class:`sdk.correspond.garment_to_proxy.GarmentCorrModel`,
  :class:`sdk.correspond.body_to_proxy.BodyCorrModel`) adds its own pre/post-processing.
- :func:`check_models` is run before any stage: a shipped file whose sha256 differs from the
  record, or a user file that does not load or has other inputs/outputs, raises
  :class:`ModelFileError` naming the file.
- :func:`verify_models` (``luiviton models verify``): checksums, then every model on its golden
  inputs against the golden outputs within ``|a - b| <= ATOL + RTOL * |b|``; with
  ``against_shipped`` the user's models are run beside the shipped ones, output by output.
"""
from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from ..errors import ModelFileError

MODELS_DIR = os.path.dirname(os.path.abspath(__file__))
MANIFEST = os.path.join(MODELS_DIR, "models.json")
GOLDEN_DIR = os.path.join(MODELS_DIR, "golden")
ENV = "LUIVITON_MODELS"
# golden-output tolerance: onnxruntime on another CPU (other SIMD kernels, thread count)
# differs by ~1e-6 here; the export parity checks allow 1e-4
ATOL = 1e-4
RTOL = 1e-4


def manifest() -> dict:
    """{name: record} of the shipped models (``models.json``)."""
    with open(MANIFEST, encoding="utf-8") as f:
        return json.load(f)["models"]


def user_dir() -> str | None:
    d = os.environ.get(ENV)
    return d or None


def shipped_path(name: str) -> str:
    return os.path.join(MODELS_DIR, manifest()[name]["file"])


def model_path(name: str) -> str:
    """The file used for model ``name``: ``$LUIVITON_MODELS/<file>`` when that folder is set and
    holds it, else the shipped file."""
    rec = manifest()[name]
    d = user_dir()
    if d:
        p = os.path.join(d, rec["file"])
        if os.path.isfile(p):
            return p
    return os.path.join(MODELS_DIR, rec["file"])


_SHA: dict = {}


def file_sha256(path: str) -> str:
    """sha256 of a file, memoised by (real path, size, mtime): ~30 ms for the 10 MB body model."""
    st = os.stat(path)
    key = (os.path.realpath(path), st.st_size, st.st_mtime_ns)
    if key not in _SHA:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _SHA[key] = h.hexdigest()
    return _SHA[key]


def is_shipped(path: str) -> bool:
    return os.path.dirname(os.path.realpath(path)) == os.path.realpath(MODELS_DIR)


# ----------------------------------------------------------------------------- ONNX header

def _varint(b: bytes, i: int) -> tuple[int, int]:
    v = shift = 0
    while True:
        c = b[i]
        i += 1
        v |= (c & 0x7F) << shift
        shift += 7
        if not c & 0x80:
            return v, i


def _fields(b: bytes):
    """(field number, wire type, value) of a protobuf message; length-delimited values as bytes."""
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            v, i = _varint(b, i)
        elif wt == 2:
            n, i = _varint(b, i)
            v, i = b[i:i + n], i + n
        elif wt == 1:
            v, i = b[i:i + 8], i + 8
        elif wt == 5:
            v, i = b[i:i + 4], i + 4
        else:
            raise ValueError(f"unsupported protobuf wire type {wt}")
        yield num, wt, v


def onnx_header(path: str) -> dict:
    """IR version and operator sets of an ONNX file, read from its ModelProto (fields 1 and 8)
    without the onnx package (not a runtime dependency)."""
    with open(path, "rb") as f:
        b = f.read()
    ir, opsets = None, {}
    try:
        for num, _, v in _fields(b):
            if num == 1:
                ir = v
            elif num == 8:
                sub = {n: x for n, _, x in _fields(v)}
                opsets[sub.get(1, b"").decode() or "ai.onnx"] = sub.get(2)
    except (ValueError, IndexError, UnicodeError):
        raise ModelFileError(f"{path}: not a loadable ONNX model file (unreadable protobuf)") from None
    if ir is None or not opsets:
        raise ModelFileError(f"{path}: not a loadable ONNX model file (no IR version or opset)")
    return {"ir_version": ir, "opset": opsets}


# ----------------------------------------------------------------------------- sessions

class OnnxSession:
    """An onnxruntime session of one registered model (subclasses set ``name``).

    path: the ONNX file (default :func:`model_path`); threads: intra-op threads (None = ORT's
    default). Raises ModelFileError naming the file when it is missing, corrupted (shipped file
    with another sha256), not loadable, or has other inputs/outputs than the record.
    """

    name: str = ""

    def __init__(self, path: str | os.PathLike | None = None, threads: int | None = None):
        import onnxruntime as ort

        self.path = os.fspath(path) if path is not None else model_path(self.name)
        rec = manifest()[self.name]
        check_model_file(self.name, self.path, load=False)
        so = ort.SessionOptions()
        if threads:
            so.intra_op_num_threads = int(threads)
            so.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(self.path, so, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise ModelFileError(f"{self.path}: not a loadable ONNX model ({type(e).__name__}: {e})") from None
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.output_names = [o.name for o in self.session.get_outputs()]
        want_in, want_out = rec["inputs"], rec["outputs"]
        if self.input_names != want_in or not set(rec.get("required_outputs", want_out)) <= set(self.output_names):
            raise ModelFileError(f"{self.path}: inputs {self.input_names} / outputs {self.output_names} do not match "
                                 f"the {self.name} model's {want_in} / {want_out}")
        self.sha256 = file_sha256(self.path)
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)

    def run_feeds(self, feeds: dict, outputs: list | None = None) -> dict:
        """Run on ``feeds`` ({input name: array}); returns {output name: array}."""
        names = outputs or self.output_names
        return dict(zip(names, self.session.run(names, feeds)))


def check_model_file(name: str, path: str, load: bool = True) -> None:
    """Raise ModelFileError when ``path`` cannot serve as model ``name`` (see OnnxSession)."""
    rec = manifest()[name]
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: {name} model file not found")
    if is_shipped(path):
        sha = file_sha256(path)
        if sha != rec["sha256"]:
            raise ModelFileError(f"{path}: checksum mismatch (sha256 {sha[:16]}..., shipped {rec['sha256'][:16]}...): "
                                 "the file is corrupted or was replaced; reinstall the SDK, or put a re-exported "
                                 f"model in a folder named by {ENV}")
    else:
        key = (name, os.path.realpath(path), os.path.getsize(path), os.stat(path).st_mtime_ns)
        if key in _CHECKED:
            return
        onnx_header(path)
        if load:
            session_class(name)(path, threads=1)
            _CHECKED.add(key)


_CHECKED: set = set()   # user model files that loaded with the right inputs/outputs (by size, mtime)


def session_class(name: str):
    if name == "garment_corr":
        from ..correspond.garment_to_proxy import GarmentCorrModel

        return GarmentCorrModel
    if name == "body_corr":
        from ..correspond.body_to_proxy import BodyCorrModel

        return BodyCorrModel
    raise ModelFileError(f"unknown model {name!r}; known: {', '.join(manifest())}")


def check_models(names=None) -> None:
    """Check every model file the pipeline would use (shipped: sha256; user's: loads with the
    right inputs/outputs); a missing file is left to the stages' nearest-point fallback."""
    for name in names or manifest():
        p = model_path(name)
        if os.path.isfile(p):
            check_model_file(name, p)


# ----------------------------------------------------------------------------- list / verify

def describe(name: str, path: str | None = None) -> dict:
    rec = manifest()[name]
    path = path or model_path(name)
    out = {"name": name, "file": path, "source": "shipped" if is_shipped(path) else ENV,
           "version": rec["version"], "training_record": rec["training_record"]}
    if not os.path.isfile(path):
        return dict(out, present=False)
    sess = session_class(name)(path, threads=1).session
    return dict(out, present=True, sha256=file_sha256(path), size_bytes=os.path.getsize(path),
                **onnx_header(path),
                inputs={i.name: [d if isinstance(d, int) else str(d) for d in i.shape] for i in sess.get_inputs()},
                outputs={o.name: [d if isinstance(d, int) else str(d) for d in o.shape] for o in sess.get_outputs()})


def list_models() -> dict:
    """What ``luiviton models`` prints: every registered model as used now."""
    return {"ok": True, "models_dir": user_dir(), "models": [describe(n) for n in manifest()]}


def load_golden(name: str) -> tuple[dict, dict]:
    """(inputs, outputs) of a model's golden file."""
    p = os.path.join(GOLDEN_DIR, f"{name}.npz")
    if not os.path.isfile(p):
        raise ModelFileError(f"{p}: golden file of {name} not found (make it with tools/make_golden.py)")
    with np.load(p, allow_pickle=False) as d:
        ins = {k[3:]: d[k] for k in d.files if k.startswith("in.")}
        outs = {k[4:]: d[k] for k in d.files if k.startswith("out.")}
    return ins, outs


def compare(a: dict, b: dict) -> dict:
    """Per output: max |a - b|, the tolerance used and whether it holds (b is the reference)."""
    res = {}
    for k, ref in b.items():
        if k not in a:
            res[k] = {"ok": False, "max_abs_diff": None, "why": "missing output"}
            continue
        x, ref = np.asarray(a[k], np.float64), np.asarray(ref, np.float64)
        if x.shape != ref.shape:
            res[k] = {"ok": False, "max_abs_diff": None, "why": f"shape {x.shape} vs {ref.shape}"}
            continue
        if not np.isfinite(x).all():
            res[k] = {"ok": False, "max_abs_diff": None, "why": "non-finite outputs"}
            continue
        d = np.abs(x - ref)
        res[k] = {"ok": bool(np.all(d <= ATOL + RTOL * np.abs(ref))), "max_abs_diff": float(d.max(initial=0.0))}
    return res


def verify_models(against_shipped: bool = False) -> dict:
    """Checksums and golden outputs of every model in use (``luiviton models verify``)."""
    rows = []
    for name in manifest():
        path = model_path(name)
        row = {"name": name, "file": path, "source": "shipped" if is_shipped(path) else ENV}
        try:
            check_model_file(name, path, load=False)
            row["checksum"] = "ok" if is_shipped(path) else "user file (no shipped checksum)"
            sess = session_class(name)(path, threads=1)
            ins, gold = load_golden(name)
            got = sess.run_feeds(ins, list(gold))
            row["golden"] = compare(got, gold)
            if against_shipped and not is_shipped(path):
                ref = session_class(name)(shipped_path(name), threads=1).run_feeds(ins, list(gold))
                row["against_shipped"] = compare(got, ref)
            row["ok"] = all(r["ok"] for key in ("golden", "against_shipped") for r in row.get(key, {}).values())
        except ModelFileError as e:
            row.update(ok=False, error=str(e))
        rows.append(row)
    return {"ok": all(r["ok"] for r in rows), "models_dir": user_dir(), "tolerance": {"atol": ATOL, "rtol": RTOL},
            "models": rows}


def format_report(rep: dict) -> str:
    """``luiviton models`` / ``models verify`` as aligned text."""
    lines = [f"models folder: {rep['models_dir'] or '(shipped models only; set ' + ENV + ' to use your own)'}"]
    for m in rep["models"]:
        if "golden" in m or "error" in m:          # a verify row
            lines.append(f"{m['name']}: {'OK' if m['ok'] else 'FAILED'}  ({m['source']}: {m['file']})")
            if "error" in m:
                lines.append(f"  error: {m['error']}")
                continue
            lines.append(f"  checksum: {m['checksum']}")
            for key in ("golden", "against_shipped"):
                for out, r in m.get(key, {}).items():
                    d = r.get("why", "n/a") if r["max_abs_diff"] is None else f"{r['max_abs_diff']:.2e}"
                    lines.append(f"  {key.replace('_', ' ')} {out:<14s} max |diff| {d}  {'ok' if r['ok'] else 'FAIL'}")
            continue
        rows = [("file", f"{m['file']} ({m['source']})"), ("version", m["version"])]
        if m.get("present"):
            rows += [("sha256", m["sha256"]), ("size", f"{m['size_bytes'] / 2**20:.2f} MiB"),
                     ("opset", ", ".join(f"{k} {v}" for k, v in m["opset"].items()) + f" (IR {m['ir_version']})"),
                     ("inputs", ", ".join(f"{k} {v}" for k, v in m["inputs"].items())),
                     ("outputs", ", ".join(f"{k} {v}" for k, v in m["outputs"].items()))]
        else:
            rows.append(("present", "no (the pipeline falls back to nearest-point correspondences)"))
        rows.append(("training", m["training_record"]))
        w = max(len(k) for k, _ in rows)
        lines.append(m["name"])
        lines += [f"  {k:<{w}}  {v}" for k, v in rows]
    if "tolerance" in rep:
        lines.append(f"tolerance: |ours - reference| <= {rep['tolerance']['atol']:g} + "
                     f"{rep['tolerance']['rtol']:g} * |reference| per value")
        lines.append("verify: " + ("all models OK" if rep["ok"] else "FAILED"))
    return "\n".join(lines)
