"""The live 3D view: a viser server that streams the twin, on loopback only.

The viser server listens on ``127.0.0.1`` and accepts only the console's own proxy
(:mod:`server.api.viewer_proxy`), which serves the view at ``/viser/`` on the console's
origin under the console's Host, Origin and token rules: a WebSocket to the viser port
itself is closed (1008) before a scene message is sent unless it carries the proxy's
per-process key (a header browsers cannot set), and its own HTTP page is not served at all
(403, whatever the Host): the console serves the page, so a page that rebinds its DNS name
to this machine's loopback finds nothing on the viser port.

Every visible MuJoCo geom becomes a viser mesh under a frame per body, built once; a thread
copies the bodies' world poses from the simulation (under the sim lock) into the frames in
one ``server.atomic()`` batch per tick. Overlay layers (depth cloud, the ICP model cloud
before and after refinement, the IRM heat map, planned and executed TCP paths, the man-way
clearance) are set by the console as results come in and toggled from the viewer's panel.
"""

from __future__ import annotations

import contextlib
import io
import secrets
import threading
import time

import mujoco
import numpy as np
import viser

from manway.server import thirdparty
from manway.server.task.sim import SimLoop
from manway.server.view.palette import view_rgb

LAYERS = ("robot", "compartment", "dam", "depth cloud", "model before ICP", "model after ICP",
          "IRM heat map", "planned path", "executed path", "clearance", "plant model")
OVERLAYS = LAYERS[3:]  # the task's layers (the twin's own three stay as the operator sets them)
# the overlays each phase shows (the others are hidden when it starts; the operator may toggle)
PHASE_LAYERS = {
    "PERCEIVE": ("depth cloud", "model before ICP", "model after ICP", "plant model"),
    "PLAN_BASE": ("IRM heat map",), "NAVIGATE": ("IRM heat map",), "PICK": (),
    "INSERT": ("planned path", "executed path", "clearance", "plant model"),
    "ATTACH": ("planned path", "executed path", "plant model"),
    "RETRACT": ("executed path", "clearance", "plant model"), "RECOVERY": ("executed path", "clearance", "plant model"),
}
# where the camera looks in each phase: a framing of :meth:`TwinViewer.framing`
PHASE_FRAMING = {"IDLE": "cell", "PERCEIVE": "perceive", "PLAN_BASE": "cell", "NAVIGATE": "cell",
                 "PICK": "stand", "INSERT": "manway", "ATTACH": "manway", "RETRACT": "manway",
                 "RECOVERY": "manway", "DONE": "cell"}
DARK = {"background": (21, 25, 30), "grid": (52, 60, 70), "section": (80, 90, 102)}
VISIBLE_GROUPS = (0, 1, 2)
HOST = "127.0.0.1"  # never anything else: the console proxies the view (see the module's doc)
KEY_HEADER = "X-Manway-Viewer-Key"


def capsule_mesh(radius: float, half_length: float, n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) [m] and triangles (F, 3) of a capsule along z, like MuJoCo's."""
    rings = []
    for k in range(n // 2 + 1):  # upper hemisphere, from the pole down to the equator
        phi = np.pi / 2 * (1 - k / (n // 2))
        rings.append((radius * np.cos(phi), half_length + radius * np.sin(phi)))
    for k in range(n // 2 + 1):
        phi = -np.pi / 2 * k / (n // 2)
        rings.append((radius * np.cos(phi), -half_length + radius * np.sin(phi)))
    return _lathe(rings, n)


def cylinder_mesh(radius: float, half_length: float, n: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder along z."""
    rings = [(0.0, half_length), (radius, half_length), (radius, -half_length), (0.0, -half_length)]
    return _lathe(rings, n)


def _lathe(profile: list[tuple[float, float]], n: int) -> tuple[np.ndarray, np.ndarray]:
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    verts = np.array([[r * np.cos(a), r * np.sin(a), z] for r, z in profile for a in ang])
    faces = []
    for i in range(len(profile) - 1):
        for j in range(n):
            a, b = i * n + j, i * n + (j + 1) % n
            c, d = a + n, b + n
            faces += [[a, c, b], [b, c, d]]
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


def _rgb(model: mujoco.MjModel, g: int) -> tuple[tuple[int, int, int], float]:
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return tuple(int(255 * v) for v in rgba[:3]), float(rgba[3])


def _layer_of(model: mujoco.MjModel, body: int, robot_root: int, dam: int) -> str:
    if body == dam:
        return "dam"
    return "robot" if model.body_rootid[body] == robot_root else "compartment"


class TwinViewer:
    """A viser server showing the twin live, with toggleable overlay layers."""

    key_header = KEY_HEADER

    def __init__(self, sim: SimLoop, port: int = 0, rate_hz: float = 30.0):
        self.sim = sim
        self.rate_hz = rate_hz
        self.key = secrets.token_urlsafe(24)  # what the console's proxy presents
        with contextlib.redirect_stdout(io.StringIO()):  # its banner names a port browsers cannot use
            self.server = viser.ViserServer(host=HOST, port=port, verbose=False)
        self._guard_connections()
        self.port = self.server.get_port()
        self._refuse_http()  # on loopback; browsers use the console's /viser/
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frames: dict[int, viser.FrameHandle] = {}
        self._layer_nodes: dict[str, list] = {name: [] for name in LAYERS}
        self._toggles: dict[str, viser.GuiCheckboxHandle] = {}
        self.ticks = 0
        self._ghost: dict[int, viser.FrameHandle] | None = None  # the replayed robot's frames, built on first use
        self.replaying: tuple[int, float] | None = None  # (run id, t [s]) of the replay shown
        self._replay_nodes: list = []
        self._build()

    @property
    def upstream_url(self) -> str:
        return f"ws://{HOST}:{self.port}/"

    def _guard_connections(self) -> None:
        """Close every viser WebSocket that does not present :attr:`key`, before its first
        message. viser has no handshake hook: this runs as its first connection callback
        (before the client's message producers start) and reads the handshake's headers from
        viser's connection table (:mod:`manway.server.thirdparty`, which says why);
        ``tests/server/view/test_viewer.py`` checks it."""

        async def guard(conn) -> None:
            ws = thirdparty.handshake_of(self.server, conn.client_id)
            if ws is None:
                return
            given = ws.request.headers.get(KEY_HEADER) if ws.request is not None else None
            if given is None or not secrets.compare_digest(given.encode(), self.key.encode()):
                await ws.close(1008, "open the 3D view through the console at /viser/")

        thirdparty.on_connect_first(self.server, guard)  # before viser's own: nothing is queued yet

    def _refuse_http(self) -> None:
        """Answer every plain HTTP request on the viser port with 403: viser would serve its
        page to any Host (DNS rebinding), and the console serves that page itself at
        ``/viser/``. viser keeps no handle on its websockets server
        (:func:`manway.server.thirdparty.viser_http_server` finds it by its port, once)."""
        import http

        from websockets.datastructures import Headers
        from websockets.http11 import Response

        body = b"the 3D view is served by the console at /viser/\n"

        def refuse(connection, request):
            if request.headers.get("Upgrade", "").lower() == "websocket":
                return None  # the WebSocket: the connection guard checks the console's key
            return Response(http.HTTPStatus.FORBIDDEN, "Forbidden",
                            Headers({"Content-Type": "text/plain", "Content-Length": str(len(body))}), body)

        thirdparty.viser_http_server(self.port).process_request = refuse

    # --- scene ----------------------------------------------------------------------
    def _build(self) -> None:
        m = self.sim.twin.model
        ids = self.sim.twin.ids
        robot_root = m.body_rootid[m.body("base").id]
        scene = self.server.scene
        scene.set_up_direction("+z")
        # one theme with the console: dark, the panel small and collapsible, no branding
        self.server.gui.configure_theme(dark_mode=True, control_width="small", show_logo=False,
                                        show_share_button=False, brand_color=(88, 166, 255))
        panel = self.server.gui.main_panel  # docked at the right edge, minimized to a rail until opened
        panel.dock_right()
        panel.minimize()
        scene.set_background_image(np.full((4, 4, 3), DARK["background"], np.uint8))
        # plain lights, no shadow passes, no image-based lighting: several times cheaper to draw
        # (on a software renderer a frame of viser's default look holds the page's thread for seconds)
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.configure_environment_map(hdri=None)
        scene.add_light_hemisphere("/lights/sky", sky_color=(235, 240, 255), ground_color=(90, 84, 78), intensity=1.6,
                                   wxyz=(0.7071, 0.7071, 0.0, 0.0))  # the scene's up is +z
        scene.add_light_ambient("/lights/ambient", intensity=0.35)
        # framed on the work area: the base's stand-off before the man-way (~1.8 m in x) and
        # the compartment (~2.75 m), seen from behind the robot's left
        self.server.initial_camera.position = (0.4, -2.2, 2.3)
        self.server.initial_camera.look_at = (2.3, 0.1, 0.8)
        scene.add_grid("/floor", width=12, height=12, cell_size=0.5, position=(1.2, 0, 0),
                       cell_color=DARK["grid"], section_color=DARK["section"])
        with self.server.gui.add_folder("Layers", expand_by_default=False):
            for name in LAYERS:
                box = self.server.gui.add_checkbox(name, True)
                box.on_update(lambda ev, n=name: self._set_visible(n, ev.target.value))
                self._toggles[name] = box
        with self.server.gui.add_folder("View", expand_by_default=False):
            self.follow = self.server.gui.add_checkbox("camera follows the task", True)
            self.note = self.server.gui.add_markdown("")
        self.clearance_text = self.note  # the clearance's number is on the console's gauge
        for b in range(1, m.nbody):
            geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_group[g] in VISIBLE_GROUPS
                     and m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE and self._visual(m, g)]
            if not geoms:
                continue
            frame = scene.add_frame(f"/twin/{m.body(b).name}", show_axes=False)
            self._frames[b] = frame
            layer = _layer_of(m, b, robot_root, ids.dam_body)
            self._layer_nodes[layer].append(frame)
            for g in geoms:
                self._add_geom(f"/twin/{m.body(b).name}/g{g}", m, g)
        self.update()

    @staticmethod
    def _visual(m: mujoco.MjModel, g: int) -> bool:
        """Draw visual geoms; draw collision-only geoms where a body has no visual geom."""
        if m.geom_group[g] == 2 or m.geom_contype[g] == 0:
            return m.geom_rgba[g][3] > 0 or m.geom_matid[g] >= 0
        body = m.geom_bodyid[g]
        return not any(m.geom_bodyid[k] == body and m.geom_group[k] == 2 for k in range(m.ngeom))

    def _add_geom(self, name: str, m: mujoco.MjModel, g: int, color: tuple[int, int, int] | None = None,
                  opacity: float | None = None) -> None:
        scene = self.server.scene
        own, alpha = _rgb(m, g)
        color = color or own
        alpha = alpha if opacity is None else opacity
        kw = dict(position=m.geom_pos[g], wxyz=m.geom_quat[g], opacity=None if alpha >= 1 else alpha,
                  cast_shadow=False, receive_shadow=False)
        size = m.geom_size[g]
        t = mujoco.mjtGeom(int(m.geom_type[g]))  # numpy ints do not match enums with `in`
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            scene.add_box(name, color=color, dimensions=2 * size, **kw)
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            scene.add_icosphere(name, radius=float(size[0]), color=color, **kw)
        elif t in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
            make = capsule_mesh if t == mujoco.mjtGeom.mjGEOM_CAPSULE else cylinder_mesh
            v, f = make(float(size[0]), float(size[1]))
            scene.add_mesh_simple(name, v, f, color=color, **kw)

    def _set_visible(self, layer: str, visible: bool) -> None:
        for node in self._layer_nodes[layer]:
            node.visible = visible

    def update(self) -> None:
        """Copy the bodies' world poses from the twin into the scene, in one batch."""
        with self.sim.access() as twin:
            d = twin.data
            poses = {b: (d.xpos[b].copy(), d.xquat[b].copy()) for b in self._frames}
        with self.server.atomic():
            for b, (p, q) in poses.items():
                self._frames[b].position = p
                self._frames[b].wxyz = q
        self.ticks += 1

    # --- following the task -------------------------------------------------------------
    def framing(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Camera (position, look-at) [m, world] for a framing: ``cell`` (the robot and the
        compartment whole), ``perceive`` (over the robot's shoulder at the compartment),
        ``stand`` (the dam's stand, close) or ``manway`` (the man-way, close, from the side)."""
        from manway.twin import constants as c

        with self.sim.access() as twin:
            t_wc = twin.compartment_transform()
            base = twin.base_pose()
        def w(p_c):
            return t_wc[:3, :3] @ np.asarray(p_c, float) + t_wc[:3, 3]
        x_c, y_c = t_wc[:3, 0], t_wc[:3, 1]  # into the compartment, and across the wall
        manway = w(c.MANWAY_CENTER_C)
        if name == "manway":
            return manway - 1.7 * x_c - 1.5 * y_c + [0, 0, 0.8], manway - 0.25 * x_c
        if name == "stand":
            top = w([*c.STAND_CENTER_C, c.STAND_SIZE_M[2]])
            return top - 1.3 * x_c - 0.9 * y_c + [0, 0, 0.9], top
        robot = np.array([base[0], base[1], 0.8])
        if name == "perceive":
            face = manway - [0, 0, 0.35]
            return robot - 0.6 * x_c - 1.8 * y_c + [0, 0, 1.3], (robot + 2 * face) / 3
        mid = (robot + manway) / 2 - [0, 0, 0.3]
        span = max(2.0, float(np.linalg.norm(robot[:2] - manway[:2])))
        return mid - 0.75 * span * x_c - 0.9 * span * y_c + [0, 0, 0.9 * span], mid

    def frame(self, name: str) -> None:
        """Point every browser's camera (and a new browser's) at a framing, unless the
        operator switched ``camera follows the task`` off."""
        if not self.follow.value:
            return
        pos, at = self.framing(name)
        self.server.initial_camera.position = tuple(pos)
        self.server.initial_camera.look_at = tuple(at)
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.position = tuple(pos)
                client.camera.look_at = tuple(at)

    def show_phase(self, phase: str | None) -> None:
        """The overlays of ``phase`` on, the other overlays off (toggles follow)."""
        want = PHASE_LAYERS.get(phase or "")
        if want is None:
            return
        for layer in OVERLAYS:
            self._toggles[layer].value = layer in want
            self._set_visible(layer, layer in want)

    def clear_layer(self, layer: str) -> None:
        for node in self._layer_nodes[layer]:
            node.remove()
        self._layer_nodes[layer] = []

    def clear_overlays(self) -> None:
        """Remove every overlay (a new scene or a new run: nothing of the last one stays)."""
        for layer in OVERLAYS:
            self.clear_layer(layer)
        self.note.content = ""

    # --- overlay layers ---------------------------------------------------------------
    def _replace(self, layer: str, node) -> None:
        for old in self._layer_nodes[layer]:
            if old.name != node.name and not old.name.startswith(node.name + "/"):  # else viser replaced it
                old.remove()
        node.visible = self._toggles[layer].value
        self._layer_nodes[layer] = [node]

    def show_cloud(self, layer: str, points: np.ndarray, color: tuple[int, int, int], size: float = 0.01) -> None:
        """Show points (N, 3) [m, world] as one of the cloud layers."""
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        self._replace(layer, self.server.scene.add_point_cloud(
            f"/layers/{layer.replace(' ', '_')}", pts, colors=color, point_size=size))

    def show_heatmap(self, positions: np.ndarray, scores: np.ndarray, best: np.ndarray | None = None) -> None:
        """IRM feasibility on the floor: cell centres (N, 2 or 3) [m, world], scores in [0, 1]."""
        pos = np.asarray(positions, np.float32)
        if pos.shape[1] == 2:
            pos = np.concatenate([pos, np.full((len(pos), 1), 0.005, np.float32)], 1)
        s = np.clip(np.asarray(scores, np.float32), 0, 1)[:, None]
        colors = (np.concatenate([s, 1 - np.abs(2 * s - 1), 1 - s], 1) * 255).astype(np.uint8)
        node = self.server.scene.add_point_cloud("/layers/irm", pos, colors=colors, point_size=0.01,
                                                 point_shape="square")
        self._replace("IRM heat map", node)
        if best is not None:
            mark = self.server.scene.add_icosphere("/layers/irm/b_opt", radius=0.03, color=(255, 255, 255),
                                                   position=np.asarray(best, float)[:3])
            self._layer_nodes["IRM heat map"].append(mark)

    def show_path(self, layer: str, points: np.ndarray, color: tuple[int, int, int]) -> None:
        """A TCP path (K, 3) [m, world] as line segments on the planned or executed layer."""
        p = np.asarray(points, np.float32).reshape(-1, 3)
        if len(p) < 2:
            return
        segs = np.stack([p[:-1], p[1:]], 1)
        self._replace(layer, self.server.scene.add_line_segments(
            f"/layers/{layer.replace(' ', '_')}", segs, colors=color, thickness=0.006))

    def mark(self, layer: str, name: str, position: np.ndarray, color: tuple[int, int, int],
             radius: float = 0.025) -> None:
        """A sphere marker (e.g. the waypoint) added to a layer until the layer is replaced."""
        node = self.server.scene.add_icosphere(f"/layers/{layer.replace(' ', '_')}_{name}", radius=radius,
                                               color=color, position=np.asarray(position, float))
        node.visible = self._toggles[layer].value
        self._layer_nodes[layer].append(node)

    def show_clearance(self, clearance_m: float | None, where: np.ndarray | None = None) -> None:
        """The arm's and dam's minimum distance to the man-way rim, live during INSERT, as
        a label by the tool (the console's gauge shows it large)."""
        text = "n/a" if clearance_m is None else f"{clearance_m * 1000:.0f} mm"
        self.note.content = f"man-way clearance: {text}"
        if where is not None and clearance_m is not None:
            self._replace("clearance", self.server.scene.add_label("/layers/clearance", f"clearance {text}",
                                                                    position=np.asarray(where, float)))

    def show_plant(self, plant, t_world_c: np.ndarray) -> str:
        """The run's plant model over the design (:func:`server.view.overlay.plant_rings`):
        the design's man-way, the as-built estimate and the opening verified on, as grey
        outlines on the wall, labelled where they differ (the label's text is returned)."""
        from manway.server.view.overlay import plant_label, plant_rings

        rings = plant_rings(plant, t_world_c)
        nodes = []
        for name, pts, color in rings:
            p = np.asarray(pts, np.float32)
            segs = np.stack([p[:-1], p[1:]], 1)
            nodes.append(self.server.scene.add_line_segments(
                f"/layers/plant_model/{name.replace(' ', '_')}", segs, colors=color,
                thickness=0.004 if name == "as-built" else 0.002))
        text = plant_label(plant)
        top = rings[-1][1][np.argmax(rings[-1][1][:, 2])]
        nodes.append(self.server.scene.add_label("/layers/plant_model/label", text,
                                                 position=np.asarray(top, float) + [0.0, 0.0, 0.08]))
        for old in self._layer_nodes["plant model"]:
            if old.name not in {n.name for n in nodes}:
                old.remove()
        for node in nodes:
            node.visible = self._toggles["plant model"].value
        self._layer_nodes["plant model"] = nodes
        return text

    # --- a past run, replayed ---------------------------------------------------------
    def show_replay(self, run_id: int, t_s: float, qpos: dict[str, np.ndarray], tcp_w: np.ndarray,
                    path_w: np.ndarray) -> None:
        """A past run's robot at one moment beside the live one: a translucent violet copy
        of the robot's bodies (posed from that moment's base and joints, ``qpos``: ``base``
        (3,) [m, m, rad] and ``arm`` (6,) [rad]), its TCP and TCP path, and a label
        "REPLAY run N" by it, under ``/replay`` (never the live frames)."""
        m = self.sim.twin.model
        ids = self.sim.twin.ids
        if self._ghost is None:
            self._ghost_data = mujoco.MjData(m)
            self._ghost = {}
            for b in self._frames:
                if _layer_of(m, b, m.body_rootid[m.body("base").id], ids.dam_body) != "robot":
                    continue
                name = f"/replay/robot/{m.body(b).name}"
                self._ghost[b] = self.server.scene.add_frame(name, show_axes=False)
                for g in range(m.ngeom):
                    if m.geom_bodyid[g] == b and m.geom_group[g] in VISIBLE_GROUPS and self._visual(m, g) \
                            and m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE:
                        self._add_geom(f"{name}/g{g}", m, g, color=view_rgb("replay"), opacity=0.45)
        d = self._ghost_data
        d.qpos[ids.base_qpos] = np.asarray(qpos["base"], float)
        d.qpos[ids.arm_qpos] = np.asarray(qpos["arm"], float)
        mujoco.mj_kinematics(m, d)
        scene = self.server.scene
        color = view_rgb("replay")
        with self.server.atomic():
            for b, frame in self._ghost.items():
                frame.position, frame.wxyz, frame.visible = d.xpos[b].copy(), d.xquat[b].copy(), True
            nodes = [scene.add_icosphere("/replay/tcp", radius=0.03, color=color, position=np.asarray(tcp_w, float)),
                     scene.add_label("/replay/label", f"REPLAY run {run_id} · t = {t_s:.1f} s",
                                     position=np.asarray(tcp_w, float) + [0.0, 0.0, 0.25])]
            p = np.asarray(path_w, np.float32).reshape(-1, 3)
            if len(p) >= 2:
                nodes.append(scene.add_line_segments("/replay/path", np.stack([p[:-1], p[1:]], 1), colors=color,
                                                     thickness=0.004))
        self._replay_nodes = nodes  # same names: viser replaced the last moment's
        self.replaying = (run_id, t_s)

    def clear_replay(self) -> None:
        """Back to the live robot alone."""
        for node in self._replay_nodes:
            node.remove()
        self._replay_nodes = []
        for frame in (self._ghost or {}).values():
            frame.visible = False
        self.replaying = None

    # --- thread -----------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="manway-viewer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.is_set():
            t0 = time.perf_counter()
            self.update()
            self._stop.wait(max(0.0, period - (time.perf_counter() - t0)))

    def clients(self) -> int:
        return len(self.server.get_clients())

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self.server.stop()
