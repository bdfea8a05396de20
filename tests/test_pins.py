"""Pin sources: groups, materials, vertex-index files, vertex-colour masks; modes; errors."""
import numpy as np
import pytest

from sdk.errors import OptionsError
from sdk.io import load_garment
from sdk.pins import PinSpec, assign_pins, parse_pin, pin_vertices

OBJ = """mtllib none.mtl
v 0 0 0 1 0 0
v 1 0 0 1 0 0
v 0 1 0 0 1 0
v 1 1 0 0 1 0
v 0 2 0 0 0 1
v 1 2 0 0 0 1
g body
usemtl red
f 1 2 4
f 1 4 3
g strap
usemtl blue
f 3 4 6
f 3 6 5
"""


@pytest.fixture
def garment(tmp_path):
    p = tmp_path / "g.obj"
    p.write_text(OBJ)
    return load_garment(str(p), units="m")


def test_sources_select_the_right_vertices(garment, tmp_path):
    (tmp_path / "idx.txt").write_text("# two\n0, 1\n")
    (tmp_path / "idx.json").write_text("[5]")
    garment.pins = [PinSpec(group="strap"), PinSpec(group="red", mode="fix")]
    att, fix = pin_vertices(garment)
    assert fix.tolist() == [0, 1, 2, 3] and att.tolist() == [4, 5]     # fix wins where both name a vertex
    garment.pins = [parse_pin("@" + str(tmp_path / "idx.txt"), "attach"), parse_pin("color:0,0,1", "fix"),
                    PinSpec(file=str(tmp_path / "idx.json"))]
    att, fix = pin_vertices(garment)
    assert att.tolist() == [0, 1] and fix.tolist() == [4, 5]


def test_bad_pins_name_the_problem(garment, tmp_path):
    (tmp_path / "big.txt").write_text("3 99")
    (tmp_path / "words.txt").write_text("a b")
    cases = [(PinSpec(group="belt"), "no group or material named 'belt'.*blue, body, red, strap"),
             (PinSpec(file=str(tmp_path / "big.txt")), "vertex index 99 is outside"),
             (PinSpec(file=str(tmp_path / "words.txt")), "integer vertex indices"),
             (PinSpec(color=(0.5, 0.5, 0.5)), "no vertex of g has a colour near")]
    for spec, msg in cases:
        garment.pins = [spec]
        with pytest.raises(OptionsError, match=msg):
            pin_vertices(garment)
    for bad, msg in ((dict(group="a", indices=(1,)), "exactly one"), (dict(group="a", mode="glue"), "mode"),
                     (dict(color=(2, 0, 0)), "color"), (dict(file=str(tmp_path / "nope")), "not found")):
        with pytest.raises(OptionsError, match=msg):
            PinSpec(**bad).validate()


def test_cli_pins_go_to_the_garments_that_have_them(garment, tmp_path):
    other = load_garment(str(tmp_path / "g.obj"), units="m")
    other.mesh.group_names = ["other", "x"]
    assign_pins([parse_pin("strap", "attach")], [garment, other])
    assert len(garment.pins) == 1 and other.pins == []
    with pytest.raises(OptionsError, match="--pin belt"):
        assign_pins([parse_pin("belt", "attach")], [garment])
    (tmp_path / "i.txt").write_text("1")
    with pytest.raises(OptionsError, match="single garment"):
        assign_pins([parse_pin("@" + str(tmp_path / "i.txt"), "fix")], [garment, other])
    assert np.array_equal(pin_vertices(garment)[0], [2, 3, 4, 5])
