"""The live 3D view: geometry built from the twin's own geoms, poses follow the simulation."""

import numpy as np
import pytest

from server.task.sim import SimLoop
from server.view.viewer import LAYERS, TwinViewer, capsule_mesh, cylinder_mesh
from twin.twin import Twin


@pytest.mark.parametrize("make", [capsule_mesh, cylinder_mesh])
def test_primitive_meshes_have_the_right_extent(make):
    v, f = make(0.1, 0.3)
    assert f.min() == 0 and f.max() == len(v) - 1
    radial = np.hypot(v[:, 0], v[:, 1])
    assert radial.max() == pytest.approx(0.1, abs=1e-6)
    half = 0.4 if make is capsule_mesh else 0.3
    assert v[:, 2].max() == pytest.approx(half, abs=1e-6) and v[:, 2].min() == pytest.approx(-half, abs=1e-6)
    # outward normals: every face's normal points away from the axis
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    c = tri.mean(1)
    big = np.linalg.norm(n, axis=1) > 1e-9
    assert np.all((n[big] * c[big]).sum(1) > 0)


@pytest.fixture
def viewer():
    twin = Twin()
    sim = SimLoop(twin, realtime_factor=0.0)
    v = TwinViewer(sim, port=18080)
    yield v
    v.stop()
    twin.close()


def test_every_robot_link_and_the_compartment_are_in_the_scene(viewer):
    m = viewer.sim.twin.model
    names = {m.body(b).name for b in viewer._frames}
    assert {"base", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6", "gripper",
            "compartment", "dam", "nozzle_seat"} <= names


def test_frames_follow_the_simulation(viewer):
    twin = viewer.sim.twin
    b = twin.model.body("link_6").id
    before = np.array(viewer._frames[b].position)
    twin.move_joints(twin.state().q + np.array([0.5, 0, 0, 0, 0, 0]))
    twin.step(1000)
    viewer.update()
    after = np.array(viewer._frames[b].position)
    np.testing.assert_allclose(after, twin.data.xpos[b], atol=1e-6)
    assert np.linalg.norm(after - before) > 0.1


def test_layers_can_be_shown_and_hidden(viewer):
    viewer.show_cloud("depth cloud", np.random.default_rng(0).random((100, 3)), (90, 200, 255))
    viewer.show_path("planned path", np.random.default_rng(1).random((10, 3)), (0, 255, 0))
    viewer.show_heatmap(np.random.default_rng(2).random((50, 2)), np.linspace(0, 1, 50), best=np.zeros(3))
    viewer._set_visible("depth cloud", False)
    assert not viewer._layer_nodes["depth cloud"][0].visible
    viewer._set_visible("depth cloud", True)
    assert viewer._layer_nodes["depth cloud"][0].visible
    assert set(viewer._toggles) == set(LAYERS)
    viewer.show_clearance(0.042, np.array([2.6, 0, 1.15]))
    assert "42 mm" in viewer.clearance_text.content
