"""Path safety helpers and the OBJ encoding fallback, end to end through load and save."""
import os

import pytest

from sdk.errors import OptionsError
from sdk.io import load_garment, save_mesh
from sdk.io.paths import check_not_input, confined_path, safe_label

OBJ = b"# Jacke f\xfcr Herren \x96 export\nv 0 1 0\nv 0.5 1 0\nv 0.5 1.5 0\nv 0 1.5 0\nf 1 2 3\nf 1 3 4\n"


def test_cp1252_obj_loads_and_writes_back_byte_for_byte(tmp_path):
    src = tmp_path / "g.obj"
    src.write_bytes(OBJ)
    g = load_garment(str(src))
    out = tmp_path / "out.obj"
    save_mesh(g.mesh, str(out))
    assert out.read_bytes() == OBJ
    V = g.vertices.copy()
    V[0, 0] += 0.01
    save_mesh(g.mesh, str(out), vertices=V)
    assert out.read_bytes().split(b"\n")[0] == OBJ.split(b"\n")[0]  # the comment keeps its byte


def test_save_refuses_an_input_reached_through_a_symlink(tmp_path):
    src = tmp_path / "g.obj"
    src.write_bytes(OBJ)
    os.symlink(src, tmp_path / "link.obj")
    g = load_garment(str(src))
    with pytest.raises(OptionsError, match="is the input file"):
        save_mesh(g.mesh, str(tmp_path / "link.obj"))
    assert src.read_bytes() == OBJ
    with pytest.raises(OptionsError, match="preview: .* is the input file"):
        check_not_input(str(tmp_path / "link.obj"), [str(src)], "preview")


@pytest.mark.parametrize("name,expected", [("hero", "hero"), ("../../../x", "_.._.._x"), ("/etc/passwd", "_etc_passwd"),
                                           ("..", "x"), ("", "x"), ("a b/c", "a_b_c"), ("Jacke_grün", "Jacke_grün"),
                                           (".hidden", "hidden"), ("x" * 300, "x" * 100)])
def test_safe_label(name, expected):
    out = safe_label(name, "x")
    assert out == expected and os.sep not in out and not out.startswith(".")


def test_confined_path(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "secret.bin").write_bytes(b"s")
    os.symlink(tmp_path / "secret.bin", tmp_path / "sub" / "link.bin")
    base = str(tmp_path / "sub")
    assert confined_path(base, "a/b.bin") == os.path.join(os.path.realpath(base), "a", "b.bin")
    for bad in ("../secret.bin", "/etc/passwd", "file:///etc/passwd", "http://x/y", "a/../../secret.bin",
                "link.bin", "", ".", "a\x00b"):
        assert confined_path(base, bad) is None, bad
