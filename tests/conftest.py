import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from manway.twin.twin import Twin  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture
def twin():
    t = Twin()
    yield t
    t.close()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
