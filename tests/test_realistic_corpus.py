"""The realistic corpus's composition and the determinism of its characters (bench/realistic.py)."""
import numpy as np
import pytest

from bench.realistic_corpus.characters import make_character
from bench.realistic_corpus.corpus import C, G, PAIRS


@pytest.fixture(scope="module")
def body():
    from sdk.body import load_default_body

    return load_default_body()


def test_corpus_composition():
    assert len(PAIRS) >= 40 and len({p.name for p in PAIRS}) == len(PAIRS)
    kinds = {G[p.garment].kind for p in PAIRS if G[p.garment].source == "draped"}
    assert len(kinds) >= 10
    assert sum(G[n].source == "box" for n in {p.garment for p in PAIRS}) >= 8
    assert sum(G[n].source == "garmentcode" for n in {p.garment for p in PAIRS}) == 4
    yaws = {C[p.character].yaw_deg for p in PAIRS}
    assert {90.0, 180.0, 270.0, 30.0, -30.0} <= yaws
    styles = {C[p.character].style for p in PAIRS}
    assert {"child", "big_head", "long_limbs", "short_limbs", "heavy", "robot_narrow", "gr2", "gr3"} <= styles
    assert {p.size for p in PAIRS} >= {"XS", "S", "M", "L", "XL", "XXL"}


def test_characters_deterministic_and_turned(body):
    a = make_character(C["robot_narrow_A"], body, "/nonexistent")
    b = make_character(C["robot_narrow_A"], body, "/nonexistent")
    assert np.array_equal(a.vertices, b.vertices) and a.vertices[:, 1].min() == 0.0
    assert 0.3 * a.height < a.pelvis_y < a.neck_y < a.height
    p = make_character(C["plain_A"], body, "/nonexistent")
    t = make_character(C["plain_yaw180"], body, "/nonexistent")
    np.testing.assert_allclose(t.vertices[:, [0, 2]], -p.vertices[:, [0, 2]], atol=1e-9)
    np.testing.assert_allclose(t.facing, [0, 0, -1], atol=1e-12)


def test_a_tops_anchor_is_its_neckline_and_shoulders_not_its_sleeves():
    """A T-shaped top (1.7 m wearer): 40 cm torso, sleeves out to 75 cm either side at the
    shoulders' height.  The judge's anchor keeps the top band over the shoulders only."""
    from bench.realistic_corpus.garments import SHOULDER_HALF_WIDTH, TOP_BAND, anchor_of

    xs = np.linspace(-0.75, 0.75, 151)
    ys = np.linspace(1.0, 1.45, 46)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    keep = (np.abs(X) <= 0.2) | (Y >= 1.40)          # torso, and the sleeves along the top
    V = np.stack([X[keep], Y[keep], np.zeros(keep.sum())], 1)
    a = anchor_of(V, np.zeros((0, 3), np.int64), False, 1.7)
    assert np.all(V[a, 1] >= 1.45 - TOP_BAND) and np.abs(V[a, 0]).max() <= SHOULDER_HALF_WIDTH * 1.7
    band = V[:, 1] >= 1.45 - TOP_BAND
    assert 0 < len(a) < band.sum() / 2              # the sleeves' 1.1 m of the band's 1.5 m are out


def test_rows_measured_on_another_corpus_are_flagged_and_fingerprinted():
    from bench.realistic import corpus_fingerprint, stale_rows

    stored = {"p": {"ours": {"corpus": "aaa"}, "nearest": {"corpus": "bbb"}, "start": {}}}
    # ours is being re-run; nearest was measured on corpus bbb, start before fingerprints
    assert stale_rows(stored, "p", "aaa", ["ours"]) == ["nearest", "start"]
    assert stale_rows(stored, "p", "bbb", ["ours", "start"]) == []
    assert stale_rows(stored, "q", "aaa", []) == []
    a = corpus_fingerprint({"p": "aaa", "q": None})
    assert a == corpus_fingerprint({"q": None, "p": "aaa"}) != corpus_fingerprint({"p": "aab", "q": None})


def test_a_tank_top_generates_from_a_clean_cache_and_stays_up(body, tmp_path):
    """The corpus must regenerate from a clean checkout: the tank top (the kind whose free
    drapes all sank) is made in an empty cache folder, keeps its first seed and stays where it
    was cut; a second call reads the same garment back."""
    from bench.realistic_corpus.garments import MAX_DROP, make_garment

    g = make_garment(G["d_tank"], body, "/nonexistent", str(tmp_path))
    assert g.info["seed"] == 5_503_000 and g.info["drape"]["anchor_drop_m"] <= MAX_DROP
    assert np.all(np.isfinite(g.vertices)) and len(g.anchor) > 0
    again = make_garment(G["d_tank"], body, "/nonexistent", str(tmp_path))
    assert np.array_equal(again.vertices, g.vertices)
