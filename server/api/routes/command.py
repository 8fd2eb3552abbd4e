"""Command ownership (:mod:`server.task.command_seat`): who holds command, asking for it,
granting it, giving it up, taking it over (logged). These routes need the token, never
command itself; the station is the request's ``X-Manway-Station`` (and ``X-Manway-Client``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends

from manway.server.actor import Actor
from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND_ERRORS, READ, READ_ERRORS, TOKEN, Svc, use_actor

router = APIRouter(prefix="/api/command", tags=["command"])
Who = Annotated[Actor, Depends(use_actor)]


@router.get("", response_model=s.CommandStatus, dependencies=READ, responses=READ_ERRORS)
def get_command(svc: Svc) -> dict:
    """Who holds command and since when, who asks for it, and who latched the stop in force."""
    return svc.seat.status()


@router.post("/claim", response_model=s.CommandStatus, dependencies=TOKEN, responses=COMMAND_ERRORS)
def post_command_claim(svc: Svc, who: Who) -> dict:
    """Take command when nobody holds it (or this station already does); 409 naming the holder otherwise."""
    return svc.seat.claim(who)


@router.post("/request", response_model=s.CommandStatus, dependencies=TOKEN, responses=COMMAND_ERRORS)
def post_command_request(svc: Svc, who: Who) -> dict:
    """Ask the station in command to hand it over (it is this station's at once when nobody holds it)."""
    return svc.seat.request(who)


@router.post("/grant", response_model=s.CommandStatus, dependencies=TOKEN, responses=COMMAND_ERRORS)
def post_command_grant(svc: Svc, who: Who) -> dict:
    """The station in command hands it to the station that asked (409 otherwise)."""
    return svc.seat.grant(who)


@router.post("/release", response_model=s.CommandStatus, dependencies=TOKEN, responses=COMMAND_ERRORS)
def post_command_release(svc: Svc, who: Who) -> dict:
    """The station in command gives it up: nobody holds it."""
    return svc.seat.release(who)


@router.post("/take", response_model=s.CommandStatus, dependencies=TOKEN, responses=COMMAND_ERRORS)
def post_command_take(body: s.TakeCommand, svc: Svc, who: Who) -> dict:
    """Take command without a grant (the holder's station is gone or does not answer), with
    the reason: logged as a take-over naming the station it was taken from."""
    return svc.seat.take(who, body.reason)
