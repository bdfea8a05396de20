"""Registration of the proxy body (NLopt LD_LBFGS, analytic gradients): inside a garment
(theta_c, beta_c) and to a character (theta_b, beta_b, d, s). See fit.py."""
from __future__ import annotations

from .fit import (CharacterFitOptions, GarmentFitOptions, fit_inside_garment,  # noqa: F401
                  fit_to_character, proxy_outside_garment)
from .results import ProxyDFit, ProxyFit  # noqa: F401
