"""A previous version of the SDK beside this one, for benchmarks that compare versions in one run.

``old_tree(rev)`` extracts ``sdk/``, ``schemas/`` (``sdk/_schemas`` links to it) and ``bench/`` of
commit ``rev`` with ``git archive`` into a temporary folder, once per commit; run it in a
subprocess with ``PYTHONPATH`` set to that folder so its own code is imported.
"""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASE_REV = "ac0a636"   # the solver before issue 12 (cloth speed)


def old_tree(rev: str = BASE_REV) -> Path:
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True,
                         capture_output=True, text=True).stdout.strip()
    dest = Path(tempfile.gettempdir()) / f"luiviton-bench-old-{sha}"
    if not (dest / "bench").exists():
        dest.mkdir(parents=True, exist_ok=True)
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", sha, "sdk", "schemas", "bench"],
                              check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return dest
