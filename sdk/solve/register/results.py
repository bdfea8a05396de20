"""Result dataclasses of the registration, saved as one ``.npz`` holding the arrays plus a JSON
header (schema version, SDK version, kind, input/option hashes, fit statistics)."""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import ModelFileError

RESULT_SCHEMA_VERSION = 1


def array_hash(*arrays) -> str:
    """Short SHA-1 over the bytes, shapes and dtypes of arrays (None allowed)."""
    h = hashlib.sha1()
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def options_hash(options) -> str:
    return hashlib.sha1(json.dumps(options, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _save(path, kind: str, arrays: dict, header: dict):
    from ... import __version__
    path = Path(path)
    head = dict(schema_version=RESULT_SCHEMA_VERSION, sdk_version=__version__, kind=kind, **header)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, header_json=np.array(json.dumps(head, default=float)),
                        **{k: v for k, v in arrays.items() if v is not None})
    os.replace(tmp, path)


def _load(path, kind: str):
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:
        raise ModelFileError(f"{path}: not a readable result file ({type(e).__name__}: {e})") from None
    if "header_json" not in arrays:
        raise ModelFileError(f"{path}: no header_json; not a registration result")
    head = json.loads(str(arrays.pop("header_json")))
    if head.get("kind") != kind:
        raise ModelFileError(f"{path}: holds a '{head.get('kind')}' result, expected '{kind}'")
    if head.get("schema_version") != RESULT_SCHEMA_VERSION:
        raise ModelFileError(f"{path}: result schema {head.get('schema_version')}, "
                             f"this SDK reads {RESULT_SCHEMA_VERSION}")
    return arrays, head


@dataclass
class ProxyFit:
    """The proxy fitted inside a garment. theta_c (J,3) axis-angle rad, beta_c (B,), transl (3,) m
    (scale 1, no displacement). ``stats``: loss parts, per-stage NLopt stop reasons, evaluations,
    seconds, proxy vertices left outside the garment."""
    theta_c: np.ndarray
    beta_c: np.ndarray
    transl: np.ndarray
    stats: dict = field(default_factory=dict)
    input_hash: str = ""
    options_hash: str = ""

    @property
    def stop_reason(self) -> str:
        return self.stats.get("stop_reason", "")

    # body-parameter names (sdk.body / sdk.solve.transition read these)
    pose = property(lambda self: self.theta_c)
    betas = property(lambda self: self.beta_c)
    displacement = property(lambda self: None)
    scale = property(lambda self: None)

    def params(self) -> dict:
        return dict(pose=self.theta_c, betas=self.beta_c, transl=self.transl,
                    displacement=None, scale=None)

    def vertices(self, body) -> np.ndarray:
        return body.forward(self.theta_c, self.beta_c, self.transl).vertices

    def save(self, path):
        _save(path, "ProxyFit", dict(theta_c=self.theta_c, beta_c=self.beta_c, transl=self.transl),
              dict(stats=self.stats, input_hash=self.input_hash, options_hash=self.options_hash))

    @classmethod
    def load(cls, path) -> "ProxyFit":
        a, h = _load(path, "ProxyFit")
        return cls(theta_c=a["theta_c"], beta_c=a["beta_c"], transl=a["transl"],
                   stats=h.get("stats", {}), input_hash=h.get("input_hash", ""),
                   options_hash=h.get("options_hash", ""))


@dataclass
class ProxyDFit:
    """Proxy+D fitted to a character. theta_b (J,3) rad, beta_b (B,), d (V,3) m rest-frame
    displacement, s (3,) per-axis scale about the origin after posing, transl (3,) m."""
    theta_b: np.ndarray
    beta_b: np.ndarray
    d: np.ndarray
    s: np.ndarray
    transl: np.ndarray
    stats: dict = field(default_factory=dict)
    input_hash: str = ""
    options_hash: str = ""

    @property
    def stop_reason(self) -> str:
        return self.stats.get("stop_reason", "")

    pose = property(lambda self: self.theta_b)
    betas = property(lambda self: self.beta_b)
    displacement = property(lambda self: self.d)
    scale = property(lambda self: self.s)

    def params(self) -> dict:
        return dict(pose=self.theta_b, betas=self.beta_b, transl=self.transl,
                    displacement=self.d, scale=self.s)

    def vertices(self, body) -> np.ndarray:
        return body.forward(self.theta_b, self.beta_b, self.transl, self.d, self.s).vertices

    def save(self, path):
        _save(path, "ProxyDFit", dict(theta_b=self.theta_b, beta_b=self.beta_b, d=self.d,
                                      s=self.s, transl=self.transl),
              dict(stats=self.stats, input_hash=self.input_hash, options_hash=self.options_hash))

    @classmethod
    def load(cls, path) -> "ProxyDFit":
        a, h = _load(path, "ProxyDFit")
        return cls(theta_b=a["theta_b"], beta_b=a["beta_b"], d=a["d"], s=a["s"],
                   transl=a["transl"], stats=h.get("stats", {}),
                   input_hash=h.get("input_hash", ""), options_hash=h.get("options_hash", ""))
