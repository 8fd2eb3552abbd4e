"""The live 3D view: geometry built from the twin's own geoms, poses follow the simulation."""

import numpy as np
import pytest

from manway.server.task.sim import SimLoop
from manway.server.view.viewer import LAYERS, OVERLAYS, TwinViewer, capsule_mesh, cylinder_mesh
from manway.twin.twin import Twin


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


def test_a_phase_shows_its_layers_and_a_new_scene_clears_them(viewer):
    viewer.show_cloud("depth cloud", np.random.default_rng(0).random((100, 3)), (90, 200, 255))
    viewer.show_path("planned path", np.random.default_rng(1).random((10, 3)), (0, 255, 0))
    viewer.show_phase("INSERT")
    assert not viewer._toggles["depth cloud"].value and not viewer._layer_nodes["depth cloud"][0].visible
    assert viewer._toggles["planned path"].value and viewer._layer_nodes["planned path"][0].visible
    assert viewer._toggles["robot"].value  # the twin's own layers stay as the operator set them
    viewer.clear_overlays()
    assert all(viewer._layer_nodes[layer] == [] for layer in OVERLAYS)
    assert viewer._layer_nodes["robot"]


def test_the_camera_closes_in_on_the_man_way_as_the_robot_nears_it(viewer):
    """Every framing shows the whole robot (tests/server/view/test_framing.py), so it is
    close on the man-way once the base stands before it, and farther back while the base
    is away at home."""
    import mujoco

    from manway.server.view.framing import in_view
    from manway.twin import constants as c

    twin = viewer.sim.twin
    t = twin.compartment_transform()
    manway = t[:3, :3] @ c.MANWAY_CENTER_C + t[:3, 3]
    home = twin.base_pose()
    far = {}
    try:
        for x in (-0.7, 1.9):  # home, and the stand-off before the man-way
            twin.data.qpos[twin.ids.base_qpos] = (x, 0.0, 0.0)
            mujoco.mj_kinematics(twin.model, twin.data)
            for name in ("cell", "manway"):
                pos, at = viewer.framing(name)
                assert in_view(pos, at, manway[None]).all(), (name, x)
                far[name, x] = np.linalg.norm(pos - manway)
    finally:
        twin.data.qpos[twin.ids.base_qpos] = home
        mujoco.mj_kinematics(twin.model, twin.data)
    for name in ("cell", "manway"):
        assert far[name, 1.9] < 3.2 < far[name, -0.7], far  # close at the man-way (~2.5-3 m), not from home
    viewer.frame("stand")  # no browser connected: the next one starts there
    assert np.allclose(viewer.server.initial_camera.look_at, viewer.framing("stand")[1])


def test_the_viser_port_streams_nothing_to_a_client_without_the_console_key(viewer):
    """Its own port is on loopback and refuses every WebSocket but the console's proxy:
    a page on another origin (or another local program) gets a close, not the scene."""
    import asyncio

    import viser
    import websockets

    VISER = ["viser-v" + viser.__version__]
    assert viewer.upstream_url.startswith("ws://127.0.0.1:")

    async def connect(headers) -> tuple[int, int | None]:
        got = 0
        try:
            async with websockets.connect(viewer.upstream_url, subprotocols=VISER, origin="http://evil.example",
                                          additional_headers=headers, proxy=None, max_size=None) as ws:
                got += len(await asyncio.wait_for(ws.recv(), 10))
                return got, None
        except websockets.ConnectionClosed as e:
            return got, e.rcvd.code

    assert asyncio.run(connect({})) == (0, 1008)
    assert asyncio.run(connect({viewer.key_header: "wrong"})) == (0, 1008)
    got, code = asyncio.run(connect({viewer.key_header: viewer.key}))
    assert got > 1000 and code is None


@pytest.mark.parametrize("host", ["evil.example", "127.0.0.1"])
def test_the_viser_port_serves_no_page_to_any_host(viewer, host):
    """DNS rebinding: viser served its page to a foreign Host; the console serves the page
    itself, so the viser port answers plain HTTP with 403 (its WebSocket stays guarded)."""
    import httpx

    r = httpx.get(f"http://127.0.0.1:{viewer.port}/", headers={"Host": host}, timeout=10)
    assert r.status_code == 403 and "/viser/" in r.text


def test_the_plant_model_is_drawn_over_the_design_in_grey_and_says_where_they_differ(viewer):
    from manway.server.view.overlay import plant_rings
    from manway.twin import constants as c
    from manway.twin.plant_model import PlantModel
    from manway.twin.transforms import planar

    comp = (2.6, 0.1, 0.2)
    ab = {"model": "as_built", "manway_diameter_m": 0.398, "manway_z_m": 1.16, "seen": {"r": True, "zc": True},
          "y_spread_m": 0.002}
    plant = PlantModel.from_perception(comp, ab, 4)
    text = viewer.show_plant(plant, planar(*comp))
    assert text.startswith("as-built Ø0.398 m (design 0.45, -52 mm), verified on Ø0.3")
    names = [n.name.rsplit("/", 1)[-1] for n in viewer._layer_nodes["plant model"]]
    assert names == ["design", "as-built", "collision_model", "label"]
    rings = {name: pts for name, pts, _ in plant_rings(plant, planar(*comp))}
    for name, r, zc in (("as-built", 0.199, 1.16), ("design", 0.225, 1.15)):
        p_c = (rings[name] - planar(*comp)[:3, 3]) @ planar(*comp)[:3, :3]
        np.testing.assert_allclose(np.hypot(p_c[:, 1], p_c[:, 2] - zc), r, atol=1e-9)
        assert np.all(p_c[:, 0] < 0)  # in front of the wall
    assert all(max(col) - min(col) < 20 for _, _, col in plant_rings(plant, planar(*comp)))  # greys only
    viewer._set_visible("plant model", False)
    assert not any(n.visible for n in viewer._layer_nodes["plant model"])
    prior = viewer.show_plant(PlantModel.design_prior(comp), planar(*comp))
    assert prior.startswith(f"design Ø{c.MANWAY_DIAMETER_M:.2f} m (not measured)")
    assert len(viewer._layer_nodes["plant model"]) == 3  # the design and the collision model, the label


def test_a_replayed_robot_is_posed_from_its_sample_apart_from_the_live_one(viewer):
    twin = viewer.sim.twin
    m, b6 = twin.model, twin.model.body("link_6").id
    live = np.array(viewer._frames[b6].position)
    q = twin.state().q + np.array([0.6, -0.2, 0, 0, 0, 0])
    base = twin.base_pose() + np.array([-0.5, 0.3, 0.4])
    viewer.show_replay(3, 12.5, {"base": base, "arm": q}, np.array([1.0, 0.0, 1.0]), np.zeros((4, 3)))
    ghost = viewer._ghost
    assert set(ghost) <= set(viewer._frames) and m.body("link_6").id in ghost and m.body("dam").id not in ghost
    assert np.allclose(np.array(ghost[m.body("base").id].position)[:2], base[:2], atol=1e-6)
    moved = np.array(ghost[b6].position)
    assert np.linalg.norm(moved - live) > 0.3  # posed from the sample, not from the live robot
    np.testing.assert_allclose(np.array(viewer._frames[b6].position), live)  # the live robot untouched
    assert viewer.replaying == (3, 12.5)
    assert any(getattr(n, "text", "").startswith("REPLAY run 3") for n in viewer._replay_nodes)
    viewer.clear_replay()
    assert viewer.replaying is None and not any(f.visible for f in ghost.values()) and viewer._replay_nodes == []
