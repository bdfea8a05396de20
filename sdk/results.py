"""Stage results that save to one ``.npz`` plus a small JSON header, and content hashes.

Every stage result is a flat dataclass whose fields are NumPy arrays, plain scalars/strings,
or JSON-able dicts/lists. :func:`save_result` writes arrays into the npz and everything else into
the header (with schema and SDK versions and the cache key); :func:`load_result` rebuilds the
dataclass. Hashes of inputs and options make the pipeline's cache keys.
"""
from __future__ import annotations

import dataclasses
import hashlib
import io as _io
import json
import os

import numpy as np

from . import __version__
from .errors import ModelFileError

RESULT_SCHEMA_VERSION = 1


def hash_arrays(*items) -> str:
    """Stable short hash of arrays / JSON-able objects (order-sensitive)."""
    h = hashlib.sha256()
    for it in items:
        if isinstance(it, np.ndarray):
            a = np.ascontiguousarray(it)
            h.update(str(a.dtype).encode() + str(a.shape).encode())
            h.update(a.tobytes())
        else:
            h.update(json.dumps(it, sort_keys=True, default=str).encode())
    return h.hexdigest()[:20]


def file_id(path) -> str:
    """Content id of a file a stage reads, for cache keys: its name and a hash of its bytes (a
    retrained model of the same size must not hit results of the old one; ~30 ms for the 10 MB
    body model). A missing file has its own id, so creating it later misses."""
    path = os.fspath(path)
    if not os.path.exists(path):
        return f"{os.path.basename(path)}:missing"
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return f"{os.path.basename(path)}:{h.hexdigest()[:16]}"


def content_id(obj, skip: tuple = ("source",)) -> str:
    """Content hash of a dataclass of arrays (e.g. a body model), field by field; ``skip`` names
    fields that say where it came from rather than what it is. Sparse matrices hash their
    dense-free parts (format, shape, data, indices)."""
    items = []
    for f in dataclasses.fields(obj):
        if f.name in skip:
            continue
        v = getattr(obj, f.name)
        if hasattr(v, "tocsr"):
            c = v.tocsr()
            v = [c.shape, hash_arrays(c.data, c.indices, c.indptr)]
        elif isinstance(v, dict):
            v = {k: (hash_arrays(x) if isinstance(x, np.ndarray) else x) for k, x in v.items()}
        items += [f.name, v]
    return hash_arrays(*items)


def save_result(result, path: str, key: str | None = None) -> str:
    """Write a result dataclass to ``path`` (.npz) atomically; returns the path."""
    from .io.atomic import write_bytes_atomic

    arrays, meta = {}, {}
    for f in dataclasses.fields(result):
        v = getattr(result, f.name)
        if isinstance(v, np.ndarray):
            arrays[f.name] = v
        else:
            meta[f.name] = v
    header = {"schema_version": RESULT_SCHEMA_VERSION, "sdk_version": __version__,
              "type": type(result).__name__, "key": key, "fields": meta}
    arrays["__header__"] = np.frombuffer(json.dumps(header, default=_json_default).encode("utf-8"), dtype=np.uint8)
    buf = _io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())
    return path


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def read_header(path: str) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(bytes(z["__header__"]).decode("utf-8"))
    except (OSError, KeyError, ValueError) as e:
        raise ModelFileError(f"{path}: not a LUIVITON result file ({e})") from None


def load_result(cls, path: str):
    """Load a result of dataclass type ``cls`` saved by :func:`save_result`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["__header__"]).decode("utf-8"))
            arrays = {k: z[k] for k in z.files if k != "__header__"}
    except (OSError, KeyError, ValueError) as e:
        raise ModelFileError(f"{path}: not a LUIVITON result file ({e})") from None
    if header.get("type") != cls.__name__:
        raise ModelFileError(f"{path}: holds a {header.get('type')}, not a {cls.__name__}")
    return cls(**arrays, **header["fields"])


def result_path(cache_dir: str, stage: str, key: str) -> str:
    return os.path.join(cache_dir, stage, f"{key}.npz")
