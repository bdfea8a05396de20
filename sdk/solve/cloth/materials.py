"""Fabric presets: ``schemas/materials.json`` (validated by ``schemas/materials.schema.json``).

A :class:`Material` is a name plus physical-style parameters; the solver turns them into
per-constraint XPBD compliances using the rest mesh, so a preset behaves the same at any
mesh resolution.  Unknown names and bad values raise :class:`sdk.errors.OptionsError`
naming the field.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from functools import lru_cache
from pathlib import Path

from ...errors import OptionsError

from ...schemas import SCHEMA_DIR as _DIR

SCHEMA_DIR = Path(_DIR)
MATERIALS_PATH = SCHEMA_DIR / "materials.json"
MATERIALS_SCHEMA_PATH = SCHEMA_DIR / "materials.schema.json"


@dataclass(frozen=True)
class Material:
    """Fabric parameters (units in schemas/materials.schema.json)."""
    name: str
    stretch_compliance: float        # m/N
    compression_compliance: float    # m/N
    bend_compliance: float           # 1/(N m)
    density: float                   # kg/m^2
    friction_static: float
    friction_dynamic: float
    damping: float                   # 1/s
    description: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


_PARAMS = [f.name for f in fields(Material) if f.name not in ("name", "description")]


def _validate(doc: dict, where: str) -> None:
    """Raise OptionsError naming the first field of a materials document off the schema."""
    import jsonschema

    schema = json.loads(MATERIALS_SCHEMA_PATH.read_text())
    errs = sorted(jsonschema.Draft202012Validator(schema).iter_errors(doc), key=lambda e: e.path)
    if errs:
        e = errs[0]
        field = ".".join(str(p) for p in e.absolute_path) or "(root)"
        raise OptionsError(f"{where}: field '{field}': {e.message}")


@lru_cache(maxsize=8)
def _load_cached(path: str) -> dict:
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise OptionsError(f"materials file not found: {p}") from None
    except json.JSONDecodeError as e:
        raise OptionsError(f"materials file {p} is not valid JSON: {e}") from None
    if p.resolve() != Path(MATERIALS_PATH).resolve():
        # user files are checked against the schema; the shipped presets are checked by a test
        # (importing jsonschema costs every dress / resize process a few tenths of a second)
        _validate(doc, str(p))
    return {name: Material(name=name, **vals) for name, vals in doc["materials"].items()}


def load_materials(path: str | Path | None = None) -> dict[str, Material]:
    """All presets of a materials file (default: the shipped ``schemas/materials.json``)."""
    return dict(_load_cached(str(path or MATERIALS_PATH)))


def resolve_material(spec, field: str = "material", path=None) -> Material:
    """A Material from a preset name, a Material, or a dict ``{"preset": name, **overrides}``
    (or a full parameter dict).  ``field`` names the option in error messages."""
    if isinstance(spec, Material):
        return spec
    presets = load_materials(path)
    if isinstance(spec, str):
        if spec not in presets:
            raise OptionsError(
                f"{field}: unknown material '{spec}'; known presets: {', '.join(sorted(presets))}")
        return presets[spec]
    if isinstance(spec, dict):
        spec = dict(spec)
        base_name = spec.pop("preset", None)
        unknown = set(spec) - set(_PARAMS) - {"name", "description"}
        if unknown:
            raise OptionsError(f"{field}: unknown material parameter(s) {sorted(unknown)}; "
                               f"allowed: {_PARAMS}")
        if base_name is not None:
            base = resolve_material(base_name, f"{field}.preset", path)
        else:
            missing = set(_PARAMS) - set(spec)
            if missing:
                raise OptionsError(f"{field}: material without 'preset' must give all of "
                                   f"{_PARAMS}; missing {sorted(missing)}")
            base = Material(name=spec.get("name", "custom"), **{k: spec[k] for k in _PARAMS})
        for k, v in spec.items():
            if k in _PARAMS:
                try:
                    v = float(v)
                except (TypeError, ValueError):
                    raise OptionsError(f"{field}.{k}: must be a number, got {v!r}") from None
                if not v >= 0 or v != v or v == float("inf"):
                    raise OptionsError(f"{field}.{k}: must be a finite number >= 0, got {v}")
                if k == "density" and v == 0:
                    raise OptionsError(f"{field}.density: must be > 0")
        return replace(base, **{k: (float(v) if k in _PARAMS else v) for k, v in spec.items()})
    raise OptionsError(f"{field}: expected a preset name, a dict or a Material, got "
                       f"{type(spec).__name__}")
