"""One router module per resource, included by :func:`server.api.main.create_app` in ``ROUTERS``'s order."""

from __future__ import annotations

from server.api.routes import components, health, history, policy, robot, safety, scene, task, view

ROUTERS = tuple(m.router for m in (health, robot, safety, scene, policy, task, components, history, view))
