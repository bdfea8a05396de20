"""The two registration problems of the paper, solved with NLopt LD_LBFGS:

* :func:`fit_to_character` (character.py) — proxy+D (theta_b, beta_b, d, s) to a character mesh;
* :func:`fit_inside_garment` (inside.py) — proxy (theta_c, beta_c) inside a rest-posed garment.

This module only gathers their public names."""
from __future__ import annotations

from .character import CharacterFit, CharacterFitOptions, fit_to_character  # noqa: F401
from .common import initial_alignment, plausibility  # noqa: F401
from .inside import (GarmentFitOptions, InsideFit, _orient_normals, fit_inside_garment,  # noqa: F401
                     proxy_outside_garment, sliver_faces)
