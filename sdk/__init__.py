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
