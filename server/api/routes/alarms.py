"""The alarm list (:mod:`server.task.alarms`): read it, acknowledge an alarm."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Query

from manway.server.actor import Actor
from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND, COMMAND_ERRORS, READ, READ_ERRORS, Svc, use_actor

router = APIRouter(prefix="/api/alarms", tags=["alarms"])


@router.get("", response_model=list[s.AlarmOut], dependencies=READ, responses=READ_ERRORS)
def get_alarms(svc: Svc, past: Annotated[bool, Query(description="also the alarms that left the list "
                                                                 "(acknowledged and back to normal)")] = False):
    """The list: highest priority first, then the newest. An alarm stays until it is both
    acknowledged and back to normal."""
    return svc.alarms.listing(include_gone=past)


@router.post("/{alarm_id}/ack", response_model=s.AlarmOut, dependencies=COMMAND,
             responses={**COMMAND_ERRORS, **READ_ERRORS, 404: {"model": s.ErrorOut}})
def post_alarm_ack(svc: Svc, who: Annotated[Actor, Depends(use_actor)],
                   alarm_id: Annotated[int, Path(ge=1, le=2**31 - 1)]):
    """Acknowledge alarm ``alarm_id`` (the station in command; logged with it); 404 when it
    is not in the list."""
    return svc.alarms.acknowledge(alarm_id, who.to_dict())
