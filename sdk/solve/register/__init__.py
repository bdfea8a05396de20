"""Registration of the proxy body (NLopt LD_LBFGS, analytic gradients): inside a garment
(theta_c, beta_c; inside.py) and to a character (theta_b, beta_b, d, s; character.py)."""
from __future__ import annotations

from .character import CharacterFit, CharacterFitOptions, fit_to_character  # noqa: F401
from .common import Plausibility, plausibility  # noqa: F401
from .inside import GarmentFitOptions, InsideFit, fit_inside_garment, proxy_outside_garment  # noqa: F401
from .results import ProxyDFit, ProxyFit  # noqa: F401
