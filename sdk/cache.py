"""On-disk stage cache and per-stage bookkeeping (timings, hits; progress events via sdk.progress).

A stage result is stored under ``<cache_dir>/<stage>/<key>.npz`` where the key hashes the
stage's inputs and options (:func:`sdk.results.hash_arrays`), so a garment's correspondence and
fit are computed once for every character, and a character's once for every garment.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

from .errors import ModelFileError
from .progress import Progress
from .results import load_result, result_path, save_result


def default_cache_dir() -> str:
    return os.environ.get("LUIVITON_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "luiviton"))


@dataclass
class StageLog:
    """What happened per stage in one run: seconds spent and whether the cache answered."""

    timings_s: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    keys: dict = field(default_factory=dict)
    fallbacks: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


class StageCache:
    """Run-or-load for pure stages. ``cache_dir=None`` disables the disk cache."""

    def __init__(self, cache_dir: str | None, log: StageLog, progress: Progress, memory: dict | None = None):
        self.dir = cache_dir
        self.log = log
        self.progress = progress
        # results of an earlier run in this process ((stage, key) -> result): resize without a disk cache
        self.memory = {} if memory is None else memory

    def run(self, stage: str, key: str, cls, fn):
        """Return the cached ``cls`` result for (stage, key), or compute ``fn()`` and store it."""
        self.log.keys[stage] = key
        t0 = time.perf_counter()
        if (stage, key) in self.memory:
            self.log.cache[stage] = "hit"
            self.log.timings_s[stage] = time.perf_counter() - t0
            self.progress.stage(stage, "reused")
            return self.memory[(stage, key)]
        if self.dir:
            p = result_path(self.dir, stage, key)
            if os.path.exists(p):
                try:
                    res = cls.load(p) if hasattr(cls, "load") else load_result(cls, p)
                except (ModelFileError, TypeError, KeyError, ValueError, OSError):
                    res = None  # stale format: recompute and overwrite
                if res is not None:
                    self.memory[(stage, key)] = res
                    self.log.cache[stage] = "hit"
                    self.log.timings_s[stage] = time.perf_counter() - t0
                    self.progress.stage(stage, "cached")
                    return res
        self.progress.stage(stage, "running")
        res = fn()
        self.memory[(stage, key)] = res
        self.log.timings_s[stage] = time.perf_counter() - t0
        self.log.cache[stage] = "miss" if self.dir else "computed"
        if self.dir:
            p = result_path(self.dir, stage, key)
            os.makedirs(os.path.dirname(p), exist_ok=True)
            if hasattr(res, "save"):
                res.save(p)
            else:
                save_result(res, p, key=key)
        self.progress.stage(stage, "done", self.log.timings_s[stage])
        return res
