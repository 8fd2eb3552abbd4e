"""The trained models and planners the task's phases use, found at start-up.

Each component is an adapter from a phase's context to one project module (perception,
planning), kept in its phase's module under :mod:`server.task.phases`; it holds no
algorithm of its own. One that is not installed or not trained yet is recorded with the
reason, and its phase ends in FAULT saying so (never a canned result).
``GET /api/components`` shows what is loaded, and under ``stack`` the versions of the software
it runs on (:mod:`twin.stack`).

| component | phase | adapter |
|---|---|---|
| ``perception`` | PERCEIVE | :class:`server.task.phases.perceive.Perception` |
| ``base_placement`` | PLAN_BASE | :class:`server.task.phases.plan_base.BasePlacement` |
| ``navigation`` | NAVIGATE | :class:`server.task.phases.navigate.Navigation` |
| ``pick`` | PICK | :class:`server.task.phases.pick.Pick` |
| ``policy`` | INSERT, ``POST /api/policy/execute`` | :class:`server.task.phases.insert.Policy` |
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from manway.server.task.context import PhaseContext
from manway.server.task.phases.insert import Policy
from manway.server.task.phases.navigate import Navigation
from manway.server.task.phases.perceive import Perception
from manway.server.task.phases.pick import Pick
from manway.server.task.phases.plan_base import BasePlacement
from manway.twin.errors import UnavailableError
from manway.twin.stack import describe, versions

WHAT = {
    "perception": "perception model",
    "base_placement": "base placement (IRM)",
    "navigation": "navigation controller",
    "pick": "pick planner",
    "policy": "insertion policy",
}


class Components:
    """Name -> phase callable, plus the reason for every one that is missing."""

    def __init__(self) -> None:
        self.loaded: dict[str, Callable[[PhaseContext], dict]] = {}
        self.missing: dict[str, str] = {}
        self.notes: dict[str, str] = {}

    def get(self, name: str) -> Callable[[PhaseContext], dict]:
        if name in self.loaded:
            return self.loaded[name]
        raise UnavailableError(self.missing.get(name, f"{WHAT.get(name, name)} not available"))

    def status(self) -> dict:
        out = {name: {"available": name in self.loaded, "reason": self.missing.get(name) or self.notes.get(name)}
               for name in WHAT}
        out["stack"] = {"available": True, "reason": describe(), "versions": versions()}
        return out



def load_components(perception_method: str = "hybrid", site: str | None = None,
                    site_manway: str | None = None) -> Components:
    """The task's models; ``site`` (a site file or a shipped site's name) and ``site_manway``
    (None: its job's): INSERT's policy is the one trained for that man-way in the prepared
    directory this process uses (``manway site prepare``), where there is one."""
    comp = Components()
    try:
        from manway.perception.train import DEFAULT_CHECKPOINT

        if perception_method in ("hybrid", "dope") and not Path(DEFAULT_CHECKPOINT).exists():
            raise FileNotFoundError(f"{Path(DEFAULT_CHECKPOINT).name} has not been trained yet (manway train pose)")
        comp.loaded["perception"] = Perception(perception_method)
        comp.notes["perception"] = f"method {perception_method}"
    except Exception as e:  # noqa: BLE001 - any import or load failure means "not available"
        comp.missing["perception"] = f"perception model not available ({perception_method}): {e}"
    for name, cls in (("base_placement", BasePlacement), ("navigation", Navigation)):
        try:
            comp.loaded[name] = cls()
        except Exception as e:  # noqa: BLE001
            comp.missing[name] = f"{WHAT[name]} not available: {e}"
    try:
        comp.loaded["pick"] = Pick()
    except Exception as e:  # noqa: BLE001
        comp.missing["pick"] = f"pick planner not available: {e}"
    try:
        if site is not None:
            from manway.twin.site import load_site

            comp.loaded["policy"] = Policy(site=load_site(site), manway=site_manway)
        else:
            comp.loaded["policy"] = Policy()
        comp.notes["policy"] = f"policy {comp.loaded['policy'].name}"
    except Exception as e:  # noqa: BLE001
        comp.missing["policy"] = f"insertion policy not available: {e}"
    return comp
