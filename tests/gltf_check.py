"""The Khronos glTF validator (tools/gltf_validator, installed by setup.sh with npm) driven by node."""
from __future__ import annotations

import json
import os
import shutil
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "tools", "gltf_validator", "validate.js")
MODULE = os.path.join(ROOT, "tools", "gltf_validator", "node_modules", "gltf-validator")


def unavailable() -> str | None:
    """Why the validator cannot run here, or None."""
    if shutil.which("node") is None:
        return "node is not installed (the Khronos glTF validator runs on node)"
    if not os.path.isdir(MODULE):
        return f"gltf-validator is not installed at {MODULE} (run setup.sh, which runs npm ci there)"
    return None


def validate(paths) -> list:
    """One report per file: {file, errors, warnings, infos, messages: [{code, severity, pointer, message}]}."""
    paths = [os.fspath(p) for p in paths]
    if not paths:
        return []
    reports = []
    for i in range(0, len(paths), 64):  # a bounded command line
        out = subprocess.run(["node", SCRIPT, *paths[i:i + 64]], capture_output=True, text=True, timeout=600,
                             check=True).stdout
        reports += [json.loads(ln) for ln in out.splitlines() if ln.strip()]
    return reports


def problems(reports) -> list:
    """'file: CODE message at pointer' for every error and warning."""
    return [f"{r['file']}: {m['code']} {m.get('message', '')} at {m.get('pointer', '')}"
            for r in reports for m in r["messages"] if m.get("severity", 0) <= 1]
