"""One router module per resource, included by :func:`server.api.main.create_app` in ``ROUTERS``'s order."""

from __future__ import annotations

from manway.server.api.routes import (
    alarms,
    command,
    components,
    events,
    health,
    history,
    irm,
    job,
    layers,
    navigation,
    perception,
    policy,
    replay,
    robot,
    safety,
    scene,
    task,
    view,
)

ROUTERS = tuple(m.router for m in (health, command, alarms, robot, safety, scene, policy, task, perception, irm,
                                   navigation, events, components, history, layers, view, job, replay))
