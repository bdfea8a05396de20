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
