"""JSON Schema validation for job files, result manifests and materials.

Errors become :class:`OptionsError` whose message names the offending field as a JSON path
(``outfits[0].garments[1].layer``), which is what a plugin author needs to fix a job file.
"""
from __future__ import annotations

import json
import os

from .errors import OptionsError

# a link to the repo's schemas/ in a checkout, a copy of it in a wheel
SCHEMA_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_schemas")


def load_schema(name: str) -> dict:
    path = os.path.join(SCHEMA_DIR, name)
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def _field_path(err) -> str:
    out = ""
    for p in err.absolute_path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def validate(instance, schema_name: str, what: str = "document") -> None:
    """Raise :class:`OptionsError` naming the first invalid field of ``instance``."""
    import jsonschema

    schema = load_schema(schema_name)
    v = jsonschema.Draft202012Validator(schema)
    errs = sorted(v.iter_errors(instance), key=lambda e: (len(list(e.absolute_path)), list(map(str, e.absolute_path))))
    if errs:
        e = errs[0]
        raise OptionsError(f"{what}: field {_field_path(e)}: {e.message}")
