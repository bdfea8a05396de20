import os

import numpy as np
import pytest

EXTERNAL = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "external")


def external(*parts):
    """Path of a third-party sample asset; skip (with the reason) if the shared folder is absent."""
    p = os.path.abspath(os.path.join(EXTERNAL, *parts))
    if not os.path.exists(p):
        pytest.skip(f"third-party sample assets not found at {p}")
    return p


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture(scope="module")
def renderer():
    """One EGL renderer per test module; skipped, naming the Debian packages, where EGL is missing."""
    from sdk.errors import RendererUnavailableError
    from sdk.render import Renderer

    try:
        r = Renderer()
    except RendererUnavailableError as e:
        pytest.skip(str(e))
    yield r
    r.release()


_UNVALIDATED = {"now": False}  # inside a test marked gltf_not_validated


def pytest_configure(config):
    config.addinivalue_line("markers", "gltf_not_validated(reason): the glTF files this test writes are "
                                       "deliberately not assets (packing/fuzz data) and skip the validator")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _UNVALIDATED["now"] = item.get_closest_marker("gltf_not_validated") is not None
    yield
    _UNVALIDATED["now"] = False


@pytest.fixture(scope="session", autouse=True)
def validate_every_gltf_written():
    """Every glTF/GLB the SDK writes during the tests goes through the Khronos validator at the
    end of the session: 0 errors, 0 warnings (files changed afterwards by a test, and files of
    tests marked ``gltf_not_validated``, are skipped)."""
    import hashlib

    from sdk.io import gltf_write

    import gltf_check

    written = {}
    save = gltf_write.save_container

    def record(path, data):
        save(path, data)
        if not _UNVALIDATED["now"]:
            written[os.path.abspath(path)] = hashlib.sha256(data).hexdigest()

    mp = pytest.MonkeyPatch()
    mp.setattr(gltf_write, "save_container", record)
    yield written
    mp.undo()
    if gltf_check.unavailable():
        return
    same = []
    for p, h in written.items():
        if os.path.isfile(p):
            with open(p, "rb") as f:
                if hashlib.sha256(f.read()).hexdigest() == h:
                    same.append(p)
    bad = gltf_check.problems(gltf_check.validate(same))
    assert not bad, "glTF validator: " + "; ".join(bad[:20])
