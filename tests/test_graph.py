"""The stage graph's cache keys are complete: changing any one input misses exactly the stages
that read it (directly or through a stage they consume) and hits every other stage."""
import dataclasses
import inspect
import os
import shutil

import numpy as np
import pytest

from sdk import graph
from sdk import stages as st
from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT
from sdk.io import load_character, load_garment
from sdk.pipeline import DressOptions

ALL = {s.name for s in graph.GRAPH}
GARMENT_SIDE = {"garment_corr", "garment_fit", "cloth", "cloth_resize"}
CLOTH = {"cloth", "cloth_resize"}


@pytest.fixture(scope="module")
def base(body):
    g = load_garment(DEMO_GARMENT)
    c = load_character(DEMO_CHARACTER)
    return g, c


@pytest.fixture(scope="module")
def body():
    from sdk.body import load_default_body

    return load_default_body()


def all_keys(garment, character, body, options=None, prev="prev-cloth-key"):
    inp = graph.Inputs.make(st.Outfit.combine([garment]), character, body, options or DressOptions(cache_dir=None),
                            resize_from=(prev, None))
    return graph.keys(inp, graph.GRAPH)


def missed(a: dict, b: dict) -> set:
    assert a.keys() == b.keys() == ALL
    return {k for k in a if a[k] != b[k]}


def set_default(monkeypatch, cls, name, value):
    """Change the default of dataclass field ``name`` of ``cls`` (as an edit of its source would)."""
    params = [p for p in inspect.signature(cls.__init__).parameters.values() if p.default is not p.empty]
    i = [p.name for p in params].index(name)
    d = list(cls.__init__.__defaults__)
    d[i] = value
    monkeypatch.setattr(cls.__init__, "__defaults__", tuple(d))
    assert getattr(cls(), name) == value


def test_keys_are_stable_and_need_no_stage_to_run(base, body):
    g, c = base
    assert all_keys(g, c, body) == all_keys(g, c, body)


def test_body_change_misses_all_stages_that_read_the_body(base, body):
    g, c = base
    b2 = dataclasses.replace(body, v_template=body.v_template + np.float32(1e-4))
    assert missed(all_keys(g, c, body), all_keys(g, c, b2)) == ALL - {"character_sdf"}


def test_model_file_change_misses_its_stage_and_consumers(base, body, tmp_path, monkeypatch):
    """A re-exported model in $LUIVITON_MODELS, same size, one byte different."""
    from sdk.models import ENV

    g, c = base
    before = all_keys(g, c, body)
    for name, expect in (("garment_corr", GARMENT_SIDE), ("body_corr", {"body_corr", "character_fit"} | CLOTH)):
        d = tmp_path / name
        d.mkdir()
        shipped = getattr(st, f"{name.split('_')[0]}_model")()
        p = d / os.path.basename(shipped)
        shutil.copy(shipped, p)
        with open(p, "r+b") as f:
            f.seek(100)
            byte = f.read(1)
            f.seek(100)
            f.write(bytes([byte[0] ^ 1]))
        with monkeypatch.context() as m:
            m.setenv(ENV, str(d))
            assert missed(before, all_keys(g, c, body)) == expect, name


def test_material_preset_value_misses_only_the_cloth(base, body, tmp_path, monkeypatch):
    import json

    from sdk.solve.cloth import materials

    g, c = base
    before = all_keys(g, c, body)
    doc = json.loads(materials.MATERIALS_PATH.read_text())
    doc["materials"]["cotton"]["density"] *= 1.01
    p = tmp_path / "materials.json"
    p.write_text(json.dumps(doc))
    monkeypatch.setattr(materials, "MATERIALS_PATH", p)
    assert missed(before, all_keys(g, c, body)) == CLOTH


@pytest.mark.parametrize("where,name,value,expect", [
    ("sdk.solve.cloth.ClothOptions", "substeps", 21, CLOTH),
    ("sdk.solve.register.GarmentFitOptions", "w_shape", None, {"garment_fit", "cloth"}),
    ("sdk.solve.register.CharacterFitOptions", "w_corres", 1.5, {"character_fit"} | CLOTH),
    ("sdk.correspond.garment_to_proxy.GarmentCorrOptions", "detect_facing", False, GARMENT_SIDE),
    ("sdk.correspond.body_to_proxy.BodyCorrOptions", "filter_iters", 3, {"body_corr", "character_fit"} | CLOTH),
])
def test_option_default_misses_its_stage_and_consumers(base, body, monkeypatch, where, name, value, expect):
    import importlib

    g, c = base
    mod, cls = where.rsplit(".", 1)
    cls = getattr(importlib.import_module(mod), cls)
    if value is None:   # a float default: nudge it
        value = getattr(cls(), name) * 1.1 + 0.1
    before = all_keys(g, c, body)
    set_default(monkeypatch, cls, name, value)
    assert missed(before, all_keys(g, c, body)) == expect


def test_constants_and_dress_options(base, body, monkeypatch):
    from sdk.solve import sewing

    g, c = base
    before = all_keys(g, c, body)
    with monkeypatch.context() as m:
        m.setattr(sewing, "SEW_FRAMES", 21)
        assert missed(before, all_keys(g, c, body)) == CLOTH
    with monkeypatch.context() as m:
        m.setitem(st.QUALITY, "draft", dict(st.QUALITY["draft"], substeps=11))
        assert missed(before, all_keys(g, c, body)) == CLOTH
    for opt, expect in ((dict(size=1.05), CLOTH), (dict(material="denim"), CLOTH), (dict(frames=25), CLOTH),
                        (dict(correspondence="nearest"), ALL - {"character_sdf"})):
        assert missed(before, all_keys(g, c, body, DressOptions(cache_dir=None, **opt))) == expect, opt
    # where the cache lives or whether progress prints changes no result
    assert missed(before, all_keys(g, c, body, DressOptions(cache_dir="/elsewhere", quiet=True))) == set()
    assert missed(before, all_keys(g, c, body, prev="another-drape")) == {"cloth_resize"}


def test_mesh_change_misses_its_side_only(base, body):
    g, c = base
    before = all_keys(g, c, body)
    g2 = dataclasses.replace(g, mesh=g.mesh.with_vertices(g.vertices + np.array([0.0, 1e-4, 0.0])))
    assert missed(before, all_keys(g2, c, body)) == GARMENT_SIDE
    g3 = dataclasses.replace(g, materials={g.piece_names[0]: "silk"})
    assert missed(before, all_keys(g3, c, body)) == CLOTH
    c2 = dataclasses.replace(c, mesh=c.mesh.with_vertices(c.vertices * 1.001))
    assert missed(before, all_keys(g, c2, body)) == {"body_corr", "character_fit", "character_sdf"} | CLOTH


def test_graph_declares_a_dag_in_order():
    seen = set()
    for s in graph.GRAPH:
        assert set(s.consumes) <= seen, s.name
        assert s.scope in graph.SCOPES
        seen.add(s.name)
    assert graph.consumers("garment_corr") == ("garment_fit", "cloth", "cloth_resize")
    assert [s.name for s in graph.scope_stages("pair")] == ["cloth", "cloth_resize"]


def test_scopes_key_alone(base, body):
    """A distributed runner keys garment stages without the character and vice versa."""
    g, c = base
    full = all_keys(g, c, body)
    opts = DressOptions(cache_dir=None)
    gk = graph.keys(graph.Inputs.make(st.Outfit.combine([g]), None, body, opts), graph.scope_stages("garment"))
    ck = graph.keys(graph.Inputs.make(None, c, body, opts), graph.scope_stages("character"))
    assert gk == {k: full[k] for k in ("garment_corr", "garment_fit")}
    assert ck == {k: full[k] for k in ("body_corr", "character_fit", "character_sdf")}


def test_outfit_orders_layers_without_touching_the_garments(base):
    g, _ = base
    g2 = dataclasses.replace(g, layer=g.layer.copy())
    o = st.Outfit.combine([g, g2])
    n = len(g.vertices)
    assert (o.layer[:n] == 0).all() and (o.layer[n:] == 1).all()
    assert int(g.layer.max()) == 0 and int(g2.layer.max()) == 0      # callers' garments unchanged
    assert o.offsets == (0, n, 2 * n) and len(o.piece_names) == 2 * len(g.piece_names)
    assert [len(v) for v in o.split(o.vertices)] == [n, n]
