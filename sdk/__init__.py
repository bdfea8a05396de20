"""LUIVITON: dress any rest-posed garment onto any posed humanoid character.

Units are metres, y is up, characters face +z, +x is the character's left.
"""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import (  # noqa: F401
    LuivitonError,
    InvalidMeshError,
    UnitsError,
    NotHumanoidError,
    ModelFileError,
    UnsafeModelFileError,
    RendererUnavailableError,
    RegistrationError,
    SimulationError,
    OptionsError,
)

_LAZY = {
    "dress": ("pipeline", "dress"), "resize": ("pipeline", "resize"),
    "DressOptions": ("pipeline", "DressOptions"), "DressResult": ("pipeline", "DressResult"),
    "load_garment": ("io", "load_garment"), "load_character": ("io", "load_character"),
    "write_outputs": ("outputs", "write_outputs"),
}


def __getattr__(name):
    # the public API is imported on first use so `import sdk` stays cheap for plugins
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(f".{mod}", __name__), attr)
    raise AttributeError(f"module 'sdk' has no attribute {name!r}")
