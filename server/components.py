"""The trained models and planners the task's phases use, found at start-up.

Each entry is looked up once when the service starts; one that is not installed yet is
recorded with the reason, and its phase ends in FAULT saying so (never a canned result).
``GET /api/components`` shows what is loaded.
"""

from __future__ import annotations

from collections.abc import Callable

from twin.errors import UnavailableError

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
        self.loaded: dict[str, Callable] = {}
        self.missing: dict[str, str] = {}
        for name in WHAT:
            self.missing[name] = f"{WHAT[name]} not available (not installed in this build)"

    def get(self, name: str) -> Callable:
        if name in self.loaded:
            return self.loaded[name]
        raise UnavailableError(self.missing.get(name, f"{name} not available"))

    def status(self) -> dict:
        return {name: {"available": name in self.loaded, "reason": self.missing.get(name)} for name in WHAT}


def load_components() -> Components:
    return Components()
