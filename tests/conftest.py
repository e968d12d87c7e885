import os
import shutil
import tempfile

import numpy as np
import pytest

_STORE_DIR: str | None = None


def pytest_configure(config):
    """Every service a test starts writes its store under a temporary folder, never into
    the user's own ~/.local/share/assist; the folder goes when the run ends."""
    global _STORE_DIR
    _STORE_DIR = tempfile.mkdtemp(prefix="assist-test-")
    os.environ["ASSIST_DB"] = os.path.join(_STORE_DIR, "assist.db")


def pytest_unconfigure(config):
    if _STORE_DIR is not None:
        shutil.rmtree(_STORE_DIR, ignore_errors=True)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
