"""Loaders: the baked default proxy body, SMPL-format ``.npz`` files, and SMPL ``.pkl`` files through
a restricted unpickler (no arbitrary code: only numpy / scipy.sparse arrays and chumpy ``Ch``
arrays, which become plain arrays).

SMPL files map onto the baked keys: ``J_template = J_regressor @ v_template``,
``J_shapedirs = einsum('jv,vcb->jcb', J_regressor, shapedirs)``, ``parents = kintree_table[0]``,
``faces = f``, ``posedirs`` kept when present. SMPL files are used as they are (their own frame
and rest T-pose); nothing of them is shipped.
"""
from __future__ import annotations

import io
import json
import pickle
from pathlib import Path

import numpy as np

from ..errors import ModelFileError, UnsafeModelFileError
from .model import BodyModel
from .schema import BODY_SCHEMA, check_body_arrays
from .parts import SMPL_JOINT_NAMES

DEFAULT_BODY_PATH = Path(__file__).resolve().parent.parent / "models" / "proxy_body.npz"

_DEFAULT_CACHE: dict[str, BodyModel] = {}


def load_default_body() -> BodyModel:
    """The shipped open proxy body (derived from Anny; see sdk/models/MODELS.md).

    Loaded once per process and shared: treat its arrays as read-only."""
    key = str(DEFAULT_BODY_PATH)
    if key not in _DEFAULT_CACHE:
        if not DEFAULT_BODY_PATH.exists():
            raise ModelFileError(f"{DEFAULT_BODY_PATH}: the shipped proxy body is missing; "
                                 "re-install the package or run tools/train_torch/bake_proxy_body.py")
        _DEFAULT_CACHE[key] = load_body(DEFAULT_BODY_PATH)
    return _DEFAULT_CACHE[key]


def load_body(path) -> BodyModel:
    """Load a body model from a baked ``.npz``, an SMPL ``.npz`` or an SMPL ``.pkl``."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: body model file not found")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except ValueError as e:
            if "allow_pickle" in str(e):
                raise UnsafeModelFileError(
                    f"{path}: the .npz holds pickled Python objects; refusing to load them "
                    "(re-save the arrays as plain numeric arrays)") from None
            raise ModelFileError(f"{path}: not a readable .npz ({e})") from None
        except Exception as e:  # zipfile / OSError variants
            raise ModelFileError(f"{path}: not a readable .npz ({type(e).__name__}: {e})") from None
        if "shapedirs" in arrays and "J_shapedirs" in arrays and "meta_json" in arrays:
            return _from_baked(arrays, str(path))
        return _from_smpl(arrays, str(path))
    if suffix == ".pkl":
        try:
            data = safe_load_pickle(path.read_bytes(), str(path))
        except UnsafeModelFileError:
            raise
        except Exception as e:
            raise ModelFileError(f"{path}: not a readable SMPL pickle ({type(e).__name__}: {e})") \
                from None
        if not isinstance(data, dict):
            raise ModelFileError(f"{path}: an SMPL pickle must hold a dict, got {type(data).__name__}")
        return _from_smpl(data, str(path))
    raise ModelFileError(f"{path}: unsupported body model format '{suffix}' (use .npz or .pkl)")


# ---- baked default ------------------------------------------------------------------------

def _from_baked(arrays: dict, src: str) -> BodyModel:
    try:
        check_body_arrays(arrays, src)
    except ValueError as e:
        raise ModelFileError(str(e)) from None
    import scipy.sparse as sp
    V = arrays["v_template"].shape[0]
    K = arrays["keypoint_names"].shape[0]
    kreg = sp.csr_matrix((arrays["keypoint_weights"].astype(np.float64),
                          arrays["keypoint_indices"], arrays["keypoint_indptr"]), shape=(K, V))
    known = {"v_template", "shapedirs", "J_template", "J_shapedirs", "weights", "parents",
             "faces", "joint_names", "uv", "faces_uv", "vertex_part24", "mirror", "face_region",
             "region_names", "canonical", "floor_y", "waist_loop", "keypoint_names",
             "keypoint_indptr", "keypoint_indices", "keypoint_weights", "meta_json"}
    extras = {k: arrays[k] for k in BODY_SCHEMA if k not in known}
    # float32 storage leaves row sums ~1e-8 off 1, which would shrink the rest pose by that much
    W = arrays["weights"].astype(np.float64)
    W /= W.sum(1, keepdims=True)
    return BodyModel(
        v_template=arrays["v_template"], shapedirs=arrays["shapedirs"],
        J_template=arrays["J_template"], J_shapedirs=arrays["J_shapedirs"],
        weights=W, parents=arrays["parents"], faces=arrays["faces"],
        joint_names=[str(x) for x in arrays["joint_names"]],
        uv=arrays["uv"].astype(np.float64), faces_uv=arrays["faces_uv"].astype(np.int64),
        vertex_part24=arrays["vertex_part24"], mirror=arrays["mirror"].astype(np.int64),
        face_region=arrays["face_region"], region_names=[str(x) for x in arrays["region_names"]],
        canonical=arrays["canonical"], floor_y=float(arrays["floor_y"]),
        waist_loop=arrays["waist_loop"].astype(np.int64), keypoint_regressor=kreg,
        keypoint_names=[str(x) for x in arrays["keypoint_names"]], extras=extras,
        meta=json.loads(str(arrays["meta_json"])), source=src)


# ---- SMPL ---------------------------------------------------------------------------------

def _dense(x, name: str, src: str) -> np.ndarray:
    if hasattr(x, "toarray"):
        x = x.toarray()
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelFileError(f"{src}: '{name}' is not a numeric array") from None
    if not np.all(np.isfinite(a)):
        raise ModelFileError(f"{src}: '{name}' contains NaN or inf")
    return a


def _from_smpl(d: dict, src: str) -> BodyModel:
    need = ["v_template", "shapedirs", "J_regressor", "weights", "kintree_table", "f"]
    missing = [k for k in need if k not in d]
    if missing:
        raise ModelFileError(f"{src}: not a baked proxy body nor an SMPL file (missing {missing})")
    v = _dense(d["v_template"], "v_template", src)
    sd = _dense(d["shapedirs"], "shapedirs", src)
    if sd.ndim == 2:
        sd = sd[:, :, None]
    Jreg = _dense(d["J_regressor"], "J_regressor", src)
    W = _dense(d["weights"], "weights", src)
    kt = np.asarray(_dense(d["kintree_table"], "kintree_table", src)).astype(np.int64)
    faces = np.asarray(_dense(d["f"], "f", src)).astype(np.int64)
    V = v.shape[0]
    if v.ndim != 2 or v.shape[1] != 3 or sd.shape[:2] != (V, 3):
        raise ModelFileError(f"{src}: v_template {v.shape} and shapedirs {sd.shape} disagree")
    if Jreg.ndim != 2 or Jreg.shape[1] != V:
        raise ModelFileError(f"{src}: J_regressor {Jreg.shape} must be (J,{V})")
    J = Jreg.shape[0]
    if kt.ndim != 2 or kt.shape[1] != J:
        raise ModelFileError(f"{src}: kintree_table {kt.shape} must be (2,{J})")
    parents = kt[0].copy()
    parents[0] = -1                 # SMPL stores 2**32-1 (or -1) for the root
    posedirs = None
    if "posedirs" in d and d["posedirs"] is not None:
        posedirs = _dense(d["posedirs"], "posedirs", src)
    Jt = Jreg @ v
    Jsd = np.einsum("jv,vcb->jcb", Jreg, sd)
    names = list(SMPL_JOINT_NAMES[:J]) if J <= len(SMPL_JOINT_NAMES) else [f"joint{i}" for i in range(J)]
    part = np.argmax(W, axis=1).astype(np.uint8) if J <= 255 else None
    return BodyModel(v_template=v, shapedirs=sd, J_template=Jt, J_shapedirs=Jsd, weights=W,
                     parents=parents, faces=faces, joint_names=names, posedirs=posedirs,
                     vertex_part24=part, meta={"format": "smpl"}, source=src)


# ---- restricted unpickler -----------------------------------------------------------------

class _ChumpyArray:
    """Stand-in for chumpy.Ch during unpickling: keeps the state so ``x`` can become an array."""

    def __setstate__(self, state):
        self.state = state


def _ch_to_array(obj):
    st = getattr(obj, "state", None)
    if isinstance(st, dict) and "x" in st:
        return np.asarray(st["x"])
    if isinstance(st, dict) and "a" in st and isinstance(st["a"], _ChumpyArray):
        return _ch_to_array(st["a"])
    raise UnsafeModelFileError("a chumpy object without array data ('x') cannot be read safely")


def _latin1_encode(text, encoding="latin1"):
    if encoding not in ("latin1", "latin-1"):
        raise UnsafeModelFileError(f"refusing _codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")


def _allowed_class(module: str, name: str):
    import numpy as _np
    import scipy.sparse as _sp
    if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name in (
            "_reconstruct", "scalar"):
        return getattr(_np._core.multiarray, name) if hasattr(_np, "_core") else \
            getattr(_np.core.multiarray, name)
    if module == "numpy" and name in ("ndarray", "dtype"):
        return getattr(_np, name)
    if module in ("numpy.dtypes",) and name.endswith("DType"):
        return getattr(_np.dtypes, name)
    if module.startswith("scipy.sparse") and name in ("csc_matrix", "csr_matrix", "coo_matrix"):
        return getattr(_sp, name)
    if module.startswith("chumpy") and name == "Ch":
        return _ChumpyArray
    if module == "_codecs" and name == "encode":
        return _latin1_encode         # protocol-2 pickles of bytes (numpy buffers) use it
    if module in ("copy_reg", "copyreg") and name == "_reconstructor":
        import copyreg
        return copyreg._reconstructor
    if module in ("__builtin__", "builtins") and name in ("object", "set", "frozenset", "slice"):
        return {"object": object, "set": set, "frozenset": frozenset, "slice": slice}[name]
    return None


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, data: bytes, src: str):
        super().__init__(io.BytesIO(data), encoding="latin1")
        self._src = src

    def find_class(self, module, name):
        cls = _allowed_class(module, name)
        if cls is None:
            raise UnsafeModelFileError(
                f"{self._src}: refusing to unpickle '{module}.{name}' — a body model pickle may "
                "only contain numpy / scipy.sparse / chumpy arrays")
        return cls


def safe_load_pickle(data: bytes, src: str = "pickle"):
    """Unpickle ``data`` allowing only numeric arrays; chumpy ``Ch`` become np.ndarray."""
    obj = _RestrictedUnpickler(data, src).load()
    if isinstance(obj, dict):
        return {k: (_ch_to_array(v) if isinstance(v, _ChumpyArray) else v) for k, v in obj.items()}
    return obj
