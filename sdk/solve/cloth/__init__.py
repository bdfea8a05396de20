"""Position-based (XPBD) cloth fitting: see :func:`simulate`."""
from .materials import Material, load_materials, resolve_material  # noqa: F401
from .solver import (CLOSED_FIELD_FACTOR, ClothModel, ClothOptions, ClothResult, Pins, build_model, character_sdf,  # noqa: F401
                     finish, needs_fine_sdf, sdf_voxel, simulate, STAT_NAMES)
from .step import ClothState, init_state, step_frame  # noqa: F401
