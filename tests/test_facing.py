"""A character turned about the vertical axis is never dressed silently backwards (issue 11):
its facing is measured from the body network told each of four facings, small turns are dressed
as usual, larger ones refused by the body stage with a typed error naming the direction it
faces (the pipeline's default "auto" facing then dresses the character turned to +z: see
test_pipeline)."""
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


def test_facing_needs_a_clear_win():
    """Residuals measured on the realistic corpus (m): unturned characters whose best turned
    candidate won by 0.4 % (arms forward), 4.2 % (long limbs, walking) or by 4 % at 22 cm (child
    proportions: not recognised)
    stay as given; turned ones are still found."""
    from sdk.correspond.body_to_proxy import decide_facing

    assert decide_facing({0: 0.0533, 90: 0.0531, 180: 0.098, -90: 0.0534})[0] == 0
    assert decide_facing({0: 0.0641, 90: 0.0811, 180: 0.0800, -90: 0.0614})[0] == 0      # long limbs, walking
    yaw, scores = decide_facing({0: 0.2248, 90: 0.2176, 180: 0.2498, -90: 0.2155})
    assert yaw == 0 and scores["undetermined"]
    assert decide_facing({0: 0.0385, 90: 0.0288, 180: 0.0463, -90: 0.087})[0] == 90
    assert decide_facing({0: 0.087, 90: 0.0385, 180: 0.0288, -90: 0.0463})[0] == 180
    assert "undetermined" not in decide_facing({0: 0.0288, 90: 0.0463, 180: 0.087, -90: 0.0385})[1]


def test_garment_turn_needs_a_facing_vote():
    """Box meshes vote "looks turned" both ways (corpus box trousers: 6.6 as given, 3.4 turned):
    kept as given; a turned training-like garment (14.6 vs -14.2) is turned."""
    from sdk.correspond.garment_to_proxy import keep_turned

    assert not keep_turned(6.65, 3.37)
    assert keep_turned(14.63, -14.15)
    assert not keep_turned(-14.15, 14.63)


def test_facing_as_given_skips_the_check(body, model, renderer):
    """The way out of a wrong refusal: the caller vouches for +z (DressOptions.facing)."""
    from sdk.correspond.body_to_proxy import BodyCorrOptions
    from sdk.pipeline import DressOptions
    from sdk.errors import OptionsError

    ch = load_character(DEMO_CHARACTER)
    bc = body_to_proxy(_turned(ch.vertices, 180), ch.faces, body, BodyCorrOptions(check_facing=False), model=model,
                       renderer=renderer)
    assert bc.facing_yaw_deg is None
    with pytest.raises(OptionsError, match="facing"):
        DressOptions(facing="backwards").validate()


def test_batch_character_side_runs_a_turned_character_turned(tmp_path):
    """The batch's character side (sdk.batch.side_stages) measures the facing like the pipeline
    and runs its stages on the character turned to +z; the measured yaw travels in its memory,
    so the pair it feeds reads it instead of measuring again."""
    from dataclasses import replace

    from sdk.batch import side_stages
    from sdk.geometry import turned_y
    from sdk.pipeline import DressOptions

    ch = load_character(DEMO_CHARACTER)
    turned = replace(ch, mesh=ch.mesh.with_vertices(turned_y(ch.vertices, 180)))
    opts = DressOptions(cache_dir=str(tmp_path), quiet=True, character_frames=0)
    mem, log = side_stages("character", turned, opts)
    facing = [v for k, v in mem.items() if k[0] == "facing"]
    assert len(facing) == 1 and facing[0].yaw_deg == 180
    # its stages ran on it turned back: exactly the character as it faces +z (same keys)
    from sdk import graph

    keys = graph.keys(graph.Inputs.make(None, ch, sb.load_default_body(), opts), graph.scope_stages("character"))
    assert {("body_corr", keys["body_corr"]), ("character_fit", keys["character_fit"])} <= set(mem)
