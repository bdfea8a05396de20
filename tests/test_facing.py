"""A character turned about the vertical axis is never dressed silently backwards (issue 11):
its facing is measured from a hint-free pass of the body network, small turns are dressed as
usual, larger ones refused with a typed error naming the direction it faces."""
from __future__ import annotations

import re

import numpy as np
import pytest

import sdk.body as sb
from conftest import external
from sdk.correspond.body_to_proxy import BodyCorrModel, body_to_proxy
from sdk.demo import DEMO_CHARACTER
from sdk.errors import CharacterFacingError, NotHumanoidError
from sdk.io import load_character


@pytest.fixture(scope="module")
def body():
    return sb.load_default_body()


@pytest.fixture(scope="module")
def model():
    return BodyCorrModel()


def _turned(v, deg):
    """``v`` turned ``deg`` degrees about the vertical axis through its centroid (+z towards +x)."""
    a = np.radians(deg)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    m = v.mean(0)
    return (v - m) @ R.T + m


@pytest.mark.parametrize("path", [DEMO_CHARACTER, external("bodies", "fourier_gr3_walking.obj")],
                         ids=["demo", "gr3_robot"])
def test_turned_characters_are_dressed_or_refused(path, body, model, renderer):
    ch = load_character(path)
    for deg in (0, 30, -30):
        bc = body_to_proxy(_turned(ch.vertices, deg), ch.faces, body, model=model, renderer=renderer)
        assert bc.facing_yaw_deg == 0, (deg, bc.facing_residuals)
    for deg, facing in ((90, "+x"), (180, "-z"), (270, "-x")):
        with pytest.raises(CharacterFacingError, match=re.escape(f"faces {facing}")) as e:
            body_to_proxy(_turned(ch.vertices, deg), ch.faces, body, model=model, renderer=renderer)
        assert isinstance(e.value, NotHumanoidError) and e.value.facing == facing
