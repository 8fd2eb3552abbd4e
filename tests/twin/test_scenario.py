"""The same seed gives the same scene; different seeds differ."""

import numpy as np

from manway.twin.scenario import sample


def test_same_seed_same_scenario():
    assert sample(42) == sample(42)
    assert sample(42) != sample(43)


def test_same_seed_same_rendered_scene(twin):
    twin.reset(seed=7)
    a = twin.render_rgbd()
    pose_a = twin.compartment_transform()
    twin.reset(seed=8)
    b = twin.render_rgbd()
    twin.reset(seed=7)
    c = twin.render_rgbd()
    np.testing.assert_array_equal(a.color, c.color)
    np.testing.assert_array_equal(a.depth, c.depth)  # the noise is seeded too
    np.testing.assert_array_equal(pose_a, twin.compartment_transform())
    assert not np.array_equal(a.color, b.color)
