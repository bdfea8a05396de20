"""Typed errors raised by the SDK.

Every error a user can trigger with bad input derives from :class:`LuivitonError`, so an
engine plugin can catch one class and show ``str(err)``; the message always names the
file (when there is one) and the problem in plain words.
"""
from __future__ import annotations


class LuivitonError(Exception):
    """Base class of every error the SDK raises on purpose."""


class InvalidMeshError(LuivitonError, ValueError):
    """A mesh is unreadable, empty, non-finite, has bad indices or only degenerate faces."""


class UnitsError(InvalidMeshError):
    """A mesh's size makes no sense in any supported unit (m / cm / mm)."""


class NotHumanoidError(LuivitonError, ValueError):
    """A character mesh does not look like an upright humanoid (proportions, no limbs...)."""


class CharacterFacingError(NotHumanoidError):
    """A character does not face +z (the SDK's convention): ``yaw_deg`` is the measured turn
    about the vertical axis (degrees, +z towards +x), ``facing`` the nearest axis ('+x', '-z', ...)."""

    def __init__(self, message: str, yaw_deg: float, facing: str):
        super().__init__(message)
        self.yaw_deg = yaw_deg
        self.facing = facing


class ModelFileError(LuivitonError, IOError):
    """A shipped or user-supplied model file (body .npz/.pkl, .onnx) is missing or malformed."""


class UnsafeModelFileError(ModelFileError):
    """A pickle asked to construct something other than plain numeric arrays."""


class RendererUnavailableError(LuivitonError, RuntimeError):
    """Headless OpenGL (EGL) could not be initialised."""

    APT_HINT = "apt-get install -y libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgbm1"

    def __init__(self, detail: str):
        super().__init__(
            f"headless OpenGL (EGL) is unavailable: {detail}. "
            f"On Debian/Ubuntu install the Mesa EGL stack: {self.APT_HINT}"
        )


class SpectralError(LuivitonError, RuntimeError):
    """Spectral operators (Laplacian eigenbasis) could not be computed for a mesh."""


class RegistrationError(LuivitonError, RuntimeError):
    """A registration (NLopt) fit failed or produced non-finite parameters."""


class SimulationError(LuivitonError, RuntimeError):
    """The cloth solver diverged (non-finite positions) or got inconsistent inputs."""


class OptionsError(LuivitonError, ValueError):
    """An option, job file or material name is invalid; the message names the field."""
