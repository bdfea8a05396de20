from dataclasses import dataclass, field

import numpy as np
import pytest

from sdk.errors import ModelFileError
from sdk.results import hash_arrays, load_result, read_header, save_result


@dataclass
class Toy:
    x: np.ndarray
    name: str
    stats: dict = field(default_factory=dict)


@dataclass
class Other:
    y: np.ndarray


def test_save_load_round_trip(tmp_path):
    t = Toy(x=np.arange(6.0).reshape(2, 3), name="a", stats={"n": 3, "ok": True})
    p = save_result(t, str(tmp_path / "t.npz"), key="abc")
    back = load_result(Toy, p)
    np.testing.assert_array_equal(back.x, t.x)
    assert back.name == "a" and back.stats == {"n": 3, "ok": True}
    h = read_header(p)
    assert h["key"] == "abc" and h["type"] == "Toy" and h["schema_version"] == 1
    with pytest.raises(ModelFileError, match="holds a Toy"):
        load_result(Other, p)


def test_hash_is_content_based():
    a = np.arange(5.0)
    assert hash_arrays(a, {"k": 1}) == hash_arrays(a.copy(), {"k": 1})
    assert hash_arrays(a, {"k": 1}) != hash_arrays(a, {"k": 2})
    assert hash_arrays(a) != hash_arrays(a.astype(np.float32))


def test_model_id_follows_content_not_size(tmp_path):
    """Stage cache keys carry the model's content id: a retrained model of the same size must
    not reuse results of the old one."""
    from sdk.results import file_id as _file_id

    a, b = tmp_path / "m.onnx", tmp_path / "n" / "m.onnx"
    b.parent.mkdir()
    a.write_bytes(b"\x00" * 64)
    b.write_bytes(b"\x00" * 63 + b"\x01")
    assert _file_id(str(a)) != _file_id(str(b))
    assert _file_id(str(a)) == _file_id(str(a))
    assert _file_id(str(tmp_path / "gone.onnx")).endswith(":missing")
