"""Benchmarks that cannot silently pass: missing data and empty or NaN summaries are errors.

``require`` stops a bench before it measures nothing; ``write_result`` refuses to write a result
whose summary is not finite. Per-item rows may hold NaN for "not applicable" (a link without a
side), so only values reachable through dicts are checked, not those inside lists; a dict whose
``n`` is 0 is an empty summary.
"""
from __future__ import annotations

import json
import math
import os
import sys


def fail(bench: str, message: str, code: int = 2) -> None:
    print(f"{bench}: error: {message}", file=sys.stderr)
    sys.exit(code)


def require(ok, bench: str, message: str) -> None:
    """Exit non-zero with ``message`` unless ``ok`` (e.g. a non-empty list of data files)."""
    if not ok:
        fail(bench, message)


def bad_summary_fields(obj, path: str = "") -> list:
    """Paths of non-finite numbers and of empty (``n == 0``) summaries, through dicts only."""
    bad = []
    if isinstance(obj, dict):
        if obj.get("n") == 0:
            bad.append(f"{path or '.'} (n = 0)")
        for k, v in obj.items():
            bad += bad_summary_fields(v, f"{path}.{k}")
    elif isinstance(obj, float) and not math.isfinite(obj):
        bad.append(path)
    return bad


def write_result(path, result: dict, bench: str, **json_kw) -> None:
    """Write ``result`` as JSON to ``path``, or exit 1 naming its NaN / empty summary fields
    (nothing is written then: a stale good result is not replaced by a broken one)."""
    bad = bad_summary_fields(result)
    if bad:
        fail(bench, f"summary is not finite or empty at {', '.join(bad[:10])}; not writing {path}", code=1)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(result, f, **({"indent": 1, "default": float} | json_kw))
