import pytest

from sdk.errors import OptionsError
from sdk.schemas import validate

GOOD = {"version": 1, "output_dir": "out", "characters": [{"path": "c.obj"}],
        "outfits": [{"garments": [{"path": "shirt.obj", "layer": 0}, {"path": "coat.obj", "layer": 1,
                                                                      "material": "wool"}]}],
        "options": {"size": [1.0, 1.05, 1.0], "frames": 30, "formats": ["obj", "glb"]}}


def test_good_job_validates():
    validate(GOOD, "job.schema.json", "job")


@pytest.mark.parametrize("mutate,field", [
    (lambda j: j["outfits"][0]["garments"][1].__setitem__("layer", -1), "outfits[0].garments[1].layer"),
    (lambda j: j["options"].__setitem__("size", 9), "options.size"),
    (lambda j: j.pop("characters"), "(top level)"),
    (lambda j: j["characters"][0].__setitem__("units", "inch"), "characters[0].units"),
    (lambda j: j["options"].__setitem__("formats", ["fbx"]), "options.formats[0]"),
])
def test_errors_name_the_field(mutate, field):
    import copy

    j = copy.deepcopy(GOOD)
    mutate(j)
    with pytest.raises(OptionsError) as e:
        validate(j, "job.schema.json", "job")
    assert field in str(e.value)
