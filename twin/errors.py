"""The project's one error tree. Only ``server/`` maps these to HTTP status codes."""

from __future__ import annotations


class ManwayError(Exception):
    """Base of every error the project raises on purpose."""


class InvalidInputError(ManwayError, ValueError):
    """An argument has the wrong shape, type, a non-finite value, or is out of range."""


class UnknownNameError(ManwayError, KeyError):
    """A name (joint, site, camera, phase, method) that does not exist; lists the valid ones."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class LimitError(InvalidInputError):
    """A command outside the robot's position, velocity or torque limits (never clipped)."""


class StateError(ManwayError):
    """A command that the current state does not allow (e.g. motion while e-stopped)."""


class VerificationError(ManwayError):
    """A trajectory or pose failed its verification; nothing was executed."""


class NotFoundError(ManwayError):
    """Perception found no object, or a lookup found no record."""


class PlanningError(ManwayError):
    """No plan exists within the given budget (unreachable goal, no free path)."""


class UnavailableError(ManwayError):
    """A component (trained model, planner) that is not installed or not loaded yet."""


def check_finite(name: str, value, shape: tuple[int, ...] | None = None):
    """Return ``value`` as a float array, or raise InvalidInputError naming what was expected."""
    import numpy as np

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(f"{name} must be numeric, got {value!r}") from e
    if shape is not None and arr.shape != shape:
        raise InvalidInputError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr
