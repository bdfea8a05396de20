"""Position-based (XPBD) cloth fitting: see :func:`simulate`."""
from .materials import Material, load_materials, resolve_material  # noqa: F401
from .solver import ClothOptions, ClothResult, Pins, character_sdf, simulate, STAT_NAMES  # noqa: F401
