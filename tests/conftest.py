import os
import tempfile

import numpy as np
import pytest


def pytest_configure(config):
    """Every service a test starts writes its store under a temporary folder, never into
    the user's own ~/.local/share/assist."""
    os.environ["ASSIST_DB"] = os.path.join(tempfile.mkdtemp(prefix="assist-test-"), "assist.db")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
