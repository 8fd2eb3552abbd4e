"""The phase handlers of the task, one module per phase, registered in ``HANDLERS``.

A handler uses only real components: the twin through the loop, verified motion, and the
trained models and planners that :mod:`server.task.components` finds installed. A phase
whose component is missing raises UnavailableError with the reason, so the task ends in
FAULT saying what is missing; nothing is ever filled in with a canned result.

| phase | module | component |
|---|---|---|
| PERCEIVE | :mod:`.perceive` | ``perception`` (:class:`.perceive.Perception`) |
| PLAN_BASE | :mod:`.plan_base` | ``base_placement`` (:class:`.plan_base.BasePlacement`) |
| NAVIGATE | :mod:`.navigate` | ``navigation`` (:class:`.navigate.Navigation`) |
| PICK | :mod:`.pick` | ``pick`` (:class:`.pick.Pick`) |
| INSERT | :mod:`.insert` | ``policy`` (:class:`.insert.Policy`) |
| ATTACH | :mod:`.attach` | the twin's attach check |
| RETRACT | :mod:`.retract` | verified reversed path, then home |
| REACH, DETACH, EXTRACT, PLACE | :mod:`.removal` | the ways in reversed, verified again; the twin's seal and lock |
"""

from __future__ import annotations

from manway.server.task.phases.attach import attach
from manway.server.task.phases.insert import insert
from manway.server.task.phases.navigate import navigate
from manway.server.task.phases.perceive import perceive
from manway.server.task.phases.pick import pick
from manway.server.task.phases.plan_base import plan_base
from manway.server.task.phases.removal import detach, extract, place, reach
from manway.server.task.phases.retract import retract

HANDLERS = {
    "PERCEIVE": perceive,
    "PLAN_BASE": plan_base,
    "NAVIGATE": navigate,
    "PICK": pick,
    "INSERT": insert,
    "ATTACH": attach,
    "RETRACT": retract,
    "REACH": reach,
    "DETACH": detach,
    "EXTRACT": extract,
    "PLACE": place,
}
