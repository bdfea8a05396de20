"""On-disk stage cache that verifies what it reads, and per-stage bookkeeping (timings, hits;
progress events go through :mod:`sdk.progress`).

A stage result is stored under ``<cache_dir>/<stage>/<key>.npz`` where the key hashes the
stage's inputs and options (:func:`sdk.results.hash_arrays`), so a garment's correspondence and
fit are computed once for every character, and a character's once for every garment.

Each entry is the stage's own ``.npz`` sealed with a verification header in the zip archive
comment (NumPy ignores it): the stage, the key, the SDK version and the SHA-256 of the payload.
On load, an entry that is unreadable, truncated, bit-flipped, of another SDK version or filed
under the wrong key is never used: the stage is recomputed, the entry replaced, and the repair
named in the result (``cache[stage] == "repaired"`` and a warning). Writes are atomic (rename),
so concurrent runs on one cache see whole entries only; ``.tmp-*`` files left by killed writes
are swept after an hour.
"""
from __future__ import annotations

import glob
import hashlib
import io
import json
import os
import re
import tempfile
import time
import zipfile
from dataclasses import dataclass, field

import numpy as np

from . import __version__
from .progress import Progress
from .results import load_result, result_path, save_result

CACHE_FORMAT = 1
_SEAL = b"LUIVITON-CACHE "
_EOCD = b"PK\x05\x06"  # zip end-of-central-directory record: 22 bytes + comment
_STALE_TMP_S = 3600
_ENTRY = re.compile(r"^[^.].*\.npz$")


def default_cache_dir() -> str:
    return os.environ.get("LUIVITON_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "luiviton"))


def seal(npz: bytes, stage: str, key: str) -> bytes:
    """``npz`` with a verification header as its zip comment (it must have no comment yet)."""
    if len(npz) < 22 or npz[-22:-18] != _EOCD or npz[-2:] != b"\x00\x00":
        raise ValueError("not a comment-free zip archive")
    header = json.dumps({"format": CACHE_FORMAT, "stage": stage, "key": key, "sdk_version": __version__,
                         "sha256": hashlib.sha256(npz).hexdigest()}, sort_keys=True).encode()
    comment = _SEAL + header
    return npz[:-2] + len(comment).to_bytes(2, "little") + comment


# wall-clock measurements inside stage results: zeroed in cache entries (see canonical_zip)
_VOLATILE = frozenset({"timings", "seconds", "projections_per_s"})


def _zero_volatile(o, volatile: bool = False):
    if isinstance(o, dict):
        return {k: _zero_volatile(v, volatile or k in _VOLATILE) for k, v in o.items()}
    if isinstance(o, list):
        return [_zero_volatile(v, volatile) for v in o]
    if volatile and isinstance(o, (int, float)) and not isinstance(o, bool):
        return 0.0
    return o


def _canonical_header(npy: bytes) -> bytes:
    arr = np.load(io.BytesIO(npy), allow_pickle=False)
    header = _zero_volatile(json.loads(bytes(arr).decode("utf-8")))
    out = io.BytesIO()
    np.save(out, np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8), allow_pickle=False)
    return out.getvalue()


def canonical_zip(path: str) -> bytes:
    """The npz at ``path`` re-packed so the same result gives the same bytes in every run: fixed
    member order and timestamps (zip members otherwise carry the time of writing), and the
    wall-clock measurements in a result header (``timings``, ``seconds``) zeroed: a cached
    stage reports no time of its own."""
    out = io.BytesIO()
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in sorted(zin.namelist()):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            data = zin.read(name)
            zout.writestr(info, _canonical_header(data) if name == "__header__.npy" else data)
    return out.getvalue()


def verify(data: bytes, stage: str, key: str) -> str | None:
    """None when ``data`` is a sealed entry for (stage, key) of this SDK version whose payload
    checksum matches; else the reason it cannot be used."""
    lo = max(0, len(data) - 22 - 65535)
    at = data.rfind(_EOCD, lo)
    while at >= 0 and at + 22 + int.from_bytes(data[at + 20:at + 22], "little") != len(data):
        at = data.rfind(_EOCD, lo, at)
    if at < 0 or data[at + 22:at + 22 + len(_SEAL)] != _SEAL:
        return "not a verified entry (truncated, damaged or of an older format)"
    try:
        h = json.loads(data[at + 22 + len(_SEAL):].decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return "its header is damaged"
    if not isinstance(h, dict) or h.get("format") != CACHE_FORMAT:
        return "of another cache format"
    if h.get("sdk_version") != __version__:
        return f"written by SDK {h.get('sdk_version')}, this is {__version__}"
    if h.get("stage") != stage or h.get("key") != key:
        return "filed under the wrong stage or key"
    payload = data[:at + 20] + b"\x00\x00"
    if hashlib.sha256(payload).hexdigest() != h.get("sha256"):
        return "its checksum does not match (damaged)"
    return None


def sweep_tmp(cache_dir: str, older_than_s: float = _STALE_TMP_S) -> int:
    """Remove ``.tmp-*`` files of killed writes older than ``older_than_s``; returns how many."""
    n, now = 0, time.time()
    for p in glob.glob(os.path.join(cache_dir, "*", ".tmp-*")):
        try:
            if now - os.path.getmtime(p) > older_than_s:
                os.unlink(p)
                n += 1
        except OSError:
            pass  # another process swept or is replacing it
    return n


def cache_entries(cache_dir: str) -> list:
    """Paths of the cache's entry files (``<stage>/<hex key>.npz``) and temporaries."""
    out = []
    for d in sorted(glob.glob(os.path.join(cache_dir, "*"))):
        if os.path.isdir(d) and not os.path.islink(d):
            out += [os.path.join(d, f) for f in sorted(os.listdir(d)) if _ENTRY.match(f) or f.startswith(".tmp-")]
    return out


def cache_usage(cache_dir: str) -> dict:
    """Entries and bytes per stage."""
    stages: dict = {}
    for p in cache_entries(cache_dir):
        s = stages.setdefault(os.path.basename(os.path.dirname(p)), {"entries": 0, "bytes": 0})
        s["entries"] += 1
        s["bytes"] += os.path.getsize(p)
    return {"cache_dir": cache_dir, "entries": sum(s["entries"] for s in stages.values()),
            "bytes": sum(s["bytes"] for s in stages.values()), "stages": stages}


def clear_cache(cache_dir: str) -> int:
    """Delete the cache's entries (only files the cache wrote: a mistyped folder loses nothing
    else) and the stage folders left empty; returns the number of files removed."""
    n = 0
    for p in cache_entries(cache_dir):
        try:
            os.unlink(p)
            n += 1
        except FileNotFoundError:
            pass
    for d in glob.glob(os.path.join(cache_dir, "*")):
        if os.path.isdir(d) and not os.path.islink(d) and not os.listdir(d):
            os.rmdir(d)
    return n


@dataclass
class StageLog:
    """What happened per stage in one run: seconds spent and whether the cache answered."""

    timings_s: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    keys: dict = field(default_factory=dict)
    fallbacks: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


class StageCache:
    """Run-or-load for pure stages. ``cache_dir=None`` disables the disk cache.

    A cache folder that is a file or not writable is an :class:`OptionsError` here, before any
    stage runs.
    """

    def __init__(self, cache_dir: str | None, log: StageLog, progress: Progress, memory: dict | None = None):
        self.dir = cache_dir
        self.log = log
        self.progress = progress
        # results of an earlier run in this process ((stage, key) -> result): resize without a disk cache
        self.memory = {} if memory is None else memory
        if self.dir:
            from .io.paths import check_writable_dir

            check_writable_dir(self.dir, "cache_dir")
            sweep_tmp(self.dir)

    def run(self, stage: str, key: str, cls, fn):
        """Return the cached ``cls`` result for (stage, key), or compute ``fn()`` and store it."""
        self.log.keys[stage] = key
        t0 = time.perf_counter()
        if (stage, key) in self.memory:
            self.log.cache[stage] = "hit"
            self.log.timings_s[stage] = time.perf_counter() - t0
            self.progress.stage(stage, "reused")
            return self.memory[(stage, key)]
        res, repair = self._from_disk(stage, key, cls)
        if res is not None:
            self.log.cache[stage] = "hit"
            self.log.timings_s[stage] = time.perf_counter() - t0
            self.progress.stage(stage, "cached")
            return res
        self.progress.stage(stage, "running")
        res = fn()
        self.memory[(stage, key)] = res
        self.log.timings_s[stage] = time.perf_counter() - t0
        self.log.cache[stage] = "repaired" if repair else "miss" if self.dir else "computed"
        if repair:
            self.log.warnings.append(f"cache repair: the {stage} entry {key} was {repair}; recomputed and replaced")
        if self.dir:
            self._store(res, stage, key)
        self.progress.stage(stage, "done", self.log.timings_s[stage])
        return res

    def derived(self, name: str, key: str, cls, fn):
        """A value derived from stage results (the drape's metrics), stored and verified like a
        stage's result but not a stage: it is not logged, reported or counted.  ``key`` must be
        derived from the keys of the stages it reads."""
        if (name, key) in self.memory:
            return self.memory[(name, key)]
        res, _ = self._from_disk(name, key, cls)
        if res is None:
            res = fn()
            self.memory[(name, key)] = res
            if self.dir:
                self._store(res, name, key)
        return res

    def _from_disk(self, stage: str, key: str, cls):
        """(result, None) for a verified disk entry (kept in memory too); (None, why it was not
        used) for a bad one; (None, None) when there is none."""
        p = result_path(self.dir, stage, key) if self.dir else None
        if p is None or not os.path.exists(p):
            return None, None
        res, why = self._load(p, stage, key, cls)
        if res is not None:
            self.memory[(stage, key)] = res
        return res, why

    @staticmethod
    def _load(p: str, stage: str, key: str, cls):
        """(result, None) for a verified entry, else (None, why it was not used)."""
        try:
            with open(p, "rb") as f:
                data = f.read()
        except OSError as e:
            return None, f"unreadable ({e.strerror or type(e).__name__})"
        why = verify(data, stage, key)
        if why:
            return None, why
        try:
            return (cls.load(p) if hasattr(cls, "load") else load_result(cls, p)), None
        except Exception as e:  # verified bytes that still do not load: a stale field layout
            return None, f"not loadable as {cls.__name__} ({type(e).__name__})"

    def _store(self, res, stage: str, key: str) -> None:
        """Write the stage's own npz, sealed, atomically (whole entries only, for concurrent runs)."""
        from .io.atomic import write_bytes_atomic

        p = result_path(self.dir, stage, key)
        d = os.path.dirname(p)
        os.makedirs(d, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=d)
        os.close(fd)
        try:
            if hasattr(res, "save"):
                res.save(tmp)
            else:
                save_result(res, tmp, key=key)
            write_bytes_atomic(p, seal(canonical_zip(tmp), stage, key))
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
