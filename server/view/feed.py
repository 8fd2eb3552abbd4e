"""Feeds the 3D view from the console: it follows the task.

- results onto the layers: PERCEIVE the depth cloud of a fresh frame and the compartment
  model cloud at the network's pose (before ICP) and at the refined pose (after), as in the
  paper's Fig. 8; PLAN_BASE the IRM feasibility heat map on the floor with b_opt (Fig. 5a);
  INSERT the planned TCP path with the waypoint (Fig. 10);
- the hold before INSERT: the verified path the operator is asked to approve;
- while the arm is near the man-way: the executed TCP path as it happens, and the man-way
  clearance (:class:`server.task.clearance.ClearanceWatch`, the console's) by the tool;
- each phase: the camera framed on it (the cell, the stand, the man-way: fitted around the
  robot, :mod:`server.view.framing`) and its layers shown, the others hidden; the camera
  re-fitted when the robot nears the view's edge, and back on the robot at DONE, IDLE and a
  new scene; a new scene or a new run clears every layer of the last.

Work runs on the feed's own thread; listeners must return at once. Nothing here queries
the motion's collision checker (it is not thread-safe: sharing it once made INSERT's
verification refuse sound paths and crashed MuJoCo while the view was open).
"""

from __future__ import annotations

import queue
import threading

import numpy as np

from manway.server.view.palette import view_rgb
from manway.server.view.viewer import PHASE_FRAMING, TwinViewer
from manway.twin.camera import transform_points
from manway.twin.kinematics import tcp_pose

MODEL_SPACING_M = 0.03
FOLLOWED = ("INSERT", "RETRACT", "RECOVERY")  # states whose executed TCP path is drawn
HALTED = ("HOLD", "ESTOP", "STOPPED", "FAULT", "ATTACH")  # the clearance label stays, updated
FOLLOW_PERIOD_S = 0.4  # the executed path and the clearance label are redrawn this often at most


class ViewerFeed:
    def __init__(self, viewer: TwinViewer, console):
        self.viewer, self.console = viewer, console
        self._jobs: queue.Queue = queue.Queue(maxsize=64)
        self._stop = threading.Event()
        self._model_pts: np.ndarray | None = None
        self._executed: list[np.ndarray] = []
        self._followed_at = 0.0
        self._kept_at = 0.0
        self._label = None
        self._thread = threading.Thread(target=self._run, name="manway-viewer-feed", daemon=True)
        console.listeners.append(self.on_event)

    def start(self) -> None:
        self._jobs.put_nowait(("state", None, self.console.machine.state.value, None))  # framed from the start
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def on_event(self, event: dict) -> None:
        kind = event.get("type")
        job = None
        if kind == "result" and event.get("ok", True):
            job = ("result", event["phase"])
        elif kind == "state":
            job = ("state", event.get("from"), event.get("to"), event.get("phase"))
        elif kind == "scene":
            job = ("clear",)
        elif kind == "hold":
            job = ("hold", event.get("point"))
        if job is not None:
            try:
                self._jobs.put_nowait(job)
            except queue.Full:
                pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._do(self._jobs.get(timeout=0.05))
            except queue.Empty:
                pass
            except Exception as e:  # noqa: BLE001 - the view must never take the console down
                self.viewer.note.content = f"view update failed: {e}"
            try:
                self._follow()
                self._keep_in_frame()
            except Exception as e:  # noqa: BLE001 - the view must never take the console down
                self.viewer.note.content = f"view update failed: {e}"

    def _keep_in_frame(self) -> None:
        """The camera re-fitted once the robot nears the view's edge (the base drives)."""
        import time

        if time.monotonic() - self._kept_at >= FOLLOW_PERIOD_S:
            self._kept_at = time.monotonic()
            self.viewer.keep_in_frame()

    def _do(self, job: tuple) -> None:
        if job[0] == "result":
            getattr(self, f"_show_{job[1].lower()}", lambda: None)()
        elif job[0] == "clear":
            self._clear()
            self.viewer.frame("cell", force=True)  # a new scene: the camera back on the robot
        elif job[0] == "hold":
            if job[1] == "before INSERT":
                self._show_hold_path()
            self.viewer.frame("manway" if job[1] == "before INSERT" else "perceive")
        elif job[0] == "state":
            _, frm, to, phase = job
            if frm == "IDLE" and to == "PERCEIVE":
                self._clear()  # a new run: nothing of the last one stays
            if to in ("HOLD", "ESTOP", "FAULT", "STOPPED"):
                return  # keep the view where the operator was looking
            self.viewer.show_phase(to)
            if to in PHASE_FRAMING:  # at DONE (and IDLE) back on the robot even if the operator turned away
                self.viewer.frame(PHASE_FRAMING[to], force=to in ("DONE", "IDLE"))

    def _clear(self) -> None:
        self._executed = []
        self.viewer.clear_overlays()

    def _result(self, phase: str):
        """This run's result of ``phase`` (its model), or None."""
        return self.console.machine.results.get(phase)

    # --- layers -----------------------------------------------------------------------
    def _model_points(self) -> np.ndarray:
        if self._model_pts is None:
            from manway.perception.estimator import default_model
            from manway.perception.icp import sample_compartment_model

            # the design's model (what ICP registers), never the twin's: that may be built as-built
            self._model_pts = np.asarray(sample_compartment_model(default_model(), MODEL_SPACING_M).points)
        return self._model_pts

    def _show_perceive(self) -> None:
        res = self._result("PERCEIVE")
        if res is None:
            return
        frame = self.console.sim.render_rgbd()
        self.viewer.show_cloud("depth cloud", frame.point_cloud("world", stride=6), view_rgb("depth cloud"), 0.012)
        pts = self._model_points()
        if res.network_pose_w is not None:
            self.viewer.show_cloud("model before ICP", transform_points(res.network_pose_w.transform(), pts),
                                   view_rgb("model before ICP"), 0.012)
        self.viewer.show_cloud("model after ICP", transform_points(res.pose_w.transform(), pts),
                               view_rgb("model after ICP"), 0.012)
        self._show_plant(res)

    def _show_plant(self, res) -> None:
        """The run's plant model over the design, on the perceived compartment."""
        from manway.twin.plant_model import PlantModel
        from manway.twin.transforms import planar

        plant = res.plant_model or PlantModel.design_prior(res.compartment_w.array(), self.console.sim.twin.site)
        self.viewer.show_plant(plant, planar(*res.compartment_w.array()))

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

    def _show_path(self, qs) -> None:
        if not qs:
            return
        with self.console.sim.access() as twin:
            t_wa = twin.arm_base_transform()
            waypoint, _ = twin.site_pose("waypoint")
        tcp = tcp_pose(np.array(qs))[:, :3, 3]
        self.viewer.show_path("planned path", transform_points(t_wa, tcp), view_rgb("planned path"))
        self.viewer.mark("planned path", "waypoint", waypoint, view_rgb("waypoint"))

    def _show_insert(self) -> None:
        res = self._result("INSERT")
        self._show_path(None if res is None else res.trajectory_q)

    def _show_hold_path(self) -> None:
        """The verified path the operator is asked to approve before INSERT moves."""
        hold = self.console.machine.hold
        self._executed = []
        self.viewer.show_phase("INSERT")
        self._show_path(None if hold is None else hold.details.trajectory_q)

    def _follow(self) -> None:
        """Near the man-way: record the executed TCP path and label the clearance (also
        while stopped or on hold there); away from it, no label."""
        import time

        state = self.console.machine.state.value
        if state not in FOLLOWED and state not in HALTED:
            if self._label is not None:
                self._label = None  # away from the man-way: no stale number by the tool
                self.viewer.clear_layer("clearance")
            return
        if time.monotonic() - self._followed_at < FOLLOW_PERIOD_S:
            return
        self._followed_at = time.monotonic()
        with self.console.sim.access() as twin:
            tcp, _ = twin.tcp_pose()
        moved = not self._executed or np.linalg.norm(tcp - self._executed[-1]) > 0.01
        if state in FOLLOWED and moved:
            self._executed.append(tcp)
            if len(self._executed) >= 2:
                self.viewer.show_path("executed path", np.array(self._executed), view_rgb("executed path"))
        now = self.console.clearance.now
        label = None if now is None else round(now["m"] * 1000)
        if label != self._label or (moved and state in FOLLOWED):
            self._label = label
            self.viewer.show_clearance(None if now is None else now["m"], tcp + np.array([0, 0, 0.15]))
