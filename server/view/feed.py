"""Feeds the 3D view from the console: phase results onto the layers, INSERT live.

- PERCEIVE: the depth cloud of a fresh frame, and the compartment model cloud at the
  network's pose (before ICP) and at the refined pose (after), as in the paper's Fig. 8;
- PLAN_BASE: the IRM feasibility heat map on the floor with b_opt (Fig. 5a);
- INSERT: the planned TCP path with the waypoint (Fig. 10), the executed TCP path as it
  happens, and the man-way clearance of the arm and the held dam, live.
Work runs on the feed's own thread; listeners must return at once. The feed measures
clearance with its own collision checker: the motion's checker is not thread-safe (a
clearance query changes its margins), and sharing it made INSERT's verification refuse
sound paths and crashed MuJoCo while the view was open.
"""

from __future__ import annotations

import queue
import threading

import numpy as np

from server.view.viewer import TwinViewer
from twin.camera import transform_points
from twin.kinematics import tcp_pose

MODEL_SPACING_M = 0.03


class ViewerFeed:
    def __init__(self, viewer: TwinViewer, console):
        self.viewer, self.console = viewer, console
        self._jobs: queue.Queue = queue.Queue(maxsize=16)
        self._stop = threading.Event()
        self._model_pts: np.ndarray | None = None
        self._executed: list[np.ndarray] = []
        self._checker = None  # the feed's own CollisionChecker, made on first use
        self._thread = threading.Thread(target=self._run, name="manway-viewer-feed", daemon=True)
        console.listeners.append(self.on_event)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def on_event(self, event: dict) -> None:
        if event.get("type") == "result" and event.get("ok", True):
            try:
                self._jobs.put_nowait(event["phase"])
            except queue.Full:
                pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                phase = self._jobs.get(timeout=0.05)
                getattr(self, f"_show_{phase.lower()}", lambda: None)()
            except queue.Empty:
                pass
            except Exception as e:  # noqa: BLE001 - the view must never take the console down
                self.viewer.clearance_text.content = f"view update failed: {e}"
            self._follow_insert()

    def _result(self, phase: str):
        """This run's result of ``phase`` (its model), or None."""
        return self.console.machine.results.get(phase)

    # --- layers -----------------------------------------------------------------------
    def _model_points(self) -> np.ndarray:
        if self._model_pts is None:
            from perception.icp import sample_compartment_model

            self._model_pts = np.asarray(sample_compartment_model(self.console.sim.twin.model,
                                                                  MODEL_SPACING_M).points)
        return self._model_pts

    def _show_perceive(self) -> None:
        res = self._result("PERCEIVE")
        frame = self.console.sim.render_rgbd()
        self.viewer.show_cloud("depth cloud", frame.point_cloud("world", stride=6), (90, 170, 255), 0.012)
        if res is None:
            return
        pts = self._model_points()
        if res.network_pose_w is not None:
            self.viewer.show_cloud("model before ICP", transform_points(res.network_pose_w.transform(), pts),
                                   (255, 170, 40), 0.012)
        self.viewer.show_cloud("model after ICP", transform_points(res.pose_w.transform(), pts), (60, 220, 90), 0.012)

    def _show_plan_base(self) -> None:
        res, per = self._result("PLAN_BASE"), self._result("PERCEIVE")
        if res is None or per is None:
            return
        comp = per.compartment_w.array()
        con = self.console  # PLAN_BASE's search, from the cache
        result, _ = con.components.get("base_placement").search(con.sim, con.motion.margin_m)
        cells = result.heatmap_cells(comp)
        pos = np.array([[c["wx"], c["wy"]] for c in cells])
        score = np.array([c["score"] for c in cells])
        p = res.p_star_w
        self.viewer.show_heatmap(pos, score, best=np.array([p.x_m, p.y_m, 0.03]))

    def _show_insert(self) -> None:
        res = self._result("INSERT")
        qs = None if res is None else res.trajectory_q
        if not qs:
            return
        with self.console.sim.access() as twin:
            t_wa = twin.arm_base_transform()
            waypoint, _ = twin.site_pose("waypoint")
        tcp = tcp_pose(np.array(qs))[:, :3, 3]
        self.viewer.show_path("planned path", transform_points(t_wa, tcp), (40, 220, 120))
        self.viewer.mark("planned path", "waypoint", waypoint, (20, 255, 60))

    def clearance_checker(self, twin):
        """The feed's private checker, with the motion's margin (made on first use; call
        with the twin held)."""
        from twin.collision import CollisionChecker

        if self._checker is None:
            self._checker = CollisionChecker(twin.model, self.console.motion.margin_m)
        return self._checker

    def _follow_insert(self) -> None:
        """While INSERT runs: record the executed TCP path and show the rim clearance."""
        m = self.console.machine
        if m.state.value != "INSERT":
            if self._executed and m.state.value in ("ATTACH", "RETRACT", "DONE", "FAULT", "ESTOP"):
                self._executed = []
            return
        comp = m.compartment_w()  # where the run perceived it (read before the sim lock: lock order)
        with self.console.sim.access() as twin:
            q = twin.state().q
            tcp, _ = twin.tcp_pose()
            checker = self.clearance_checker(twin)
            checker.sync(twin.model, twin.data, comp)
        clearance = float(checker.clearance(q)[0])
        if not self._executed or np.linalg.norm(tcp - self._executed[-1]) > 0.01:
            self._executed.append(tcp)
            if len(self._executed) >= 2:
                self.viewer.show_path("executed path", np.array(self._executed), (255, 80, 80))
        self.viewer.show_clearance(clearance, tcp + np.array([0, 0, 0.15]))
