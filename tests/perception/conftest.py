import numpy as np
import pytest

import manway.perception  # noqa: F401  (loads libusb before open3d)
from manway.twin.twin import Twin


@pytest.fixture(scope="module")
def scene_twin():
    t = Twin()
    yield t
    t.close()


def render_scene(twin: Twin, seed: int):
    """A fresh scenario (seed well below the training seeds) seen from where the robot
    stops to perceive (:func:`perception.dataset.perception_view`)."""
    from manway.perception.dataset import perception_view

    perception_view(twin, seed)
    return twin.render_rgbd(), twin.compartment_transform()


def pose_error(t_est: np.ndarray, t_gt: np.ndarray) -> tuple[float, float]:
    from manway.twin.transforms import rotation_angle_deg

    return float(np.linalg.norm(t_est[:3, 3] - t_gt[:3, 3])), rotation_angle_deg(t_est[:3, :3], t_gt[:3, :3])
