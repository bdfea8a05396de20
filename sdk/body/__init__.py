"""The proxy body model (NumPy, SMPL+D form) and its loaders. See docs/contracts.md."""
from __future__ import annotations

from .model import BodyModel, BodyOutput, BodyParams, rodrigues, rodrigues_vjp  # noqa: F401
from .loaders import DEFAULT_BODY_PATH, load_body, load_default_body, safe_load_pickle  # noqa: F401
from .schema import BODY_SCHEMA, SCHEMA_VERSION, check_body_arrays  # noqa: F401
