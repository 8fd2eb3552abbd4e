"""The command WebSocket's messages: the REST request models (:mod:`server.api.schemas`)
with an ``id`` and a ``type``, one discriminated union keyed on ``type``.

Each message is ``{"id": <string of at most 128 characters, or an integer within
+-2**53, or null>, "type": ..., <the REST body's fields>}``; motion commands add an
``idempotency_key`` (the REST ``Idempotency-Key`` header's rule: required for arm and base
moves and ``task_step``, optional for the gripper and ``task_run``).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, TypeAdapter

from manway.server.api import schemas as s

ID_MAX = 2**53  # integers a JavaScript client gets back exactly
MessageId = Annotated[str, StringConstraints(max_length=128)] | Annotated[int, Field(ge=-ID_MAX, le=ID_MAX)] | None
IdempotencyKey = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9._:\-]{1,128}$")]


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    id: MessageId = None


class _Motion(_Message):
    idempotency_key: IdempotencyKey = Field(description="one key per command; a retry runs once")


class _MaybeMotion(_Message):
    idempotency_key: IdempotencyKey | None = Field(None, description="optional, as on REST: with a key a retry "
                                                                     "runs once")


class Auth(_Message):
    type: Literal["auth"]
    token: Annotated[str, StringConstraints(max_length=512)]


class EStop(_Message):
    type: Literal["estop"]


class Reset(_Message):
    type: Literal["reset"]


class State(_Message):
    type: Literal["state"]


class Heartbeat(_Message):
    type: Literal["heartbeat"]


class TaskAbort(_Message):
    type: Literal["task_abort"]


class Gripper(s.Gripper, _MaybeMotion):
    type: Literal["gripper"]


class MoveJoints(s.JointMove, _Motion):
    type: Literal["move_joints"]


class MoveBase(s.BaseMove, _Motion):
    type: Literal["move_base"]


class TaskStep(_Motion):
    type: Literal["task_step"]


class TaskRun(_MaybeMotion):
    type: Literal["task_run"]


Message = Annotated[Auth | EStop | Reset | State | Heartbeat | TaskAbort | Gripper | MoveJoints | MoveBase | TaskStep
                    | TaskRun, Field(discriminator="type")]
MESSAGE = TypeAdapter(Message)
TYPES = ("auth", "estop", "reset", "state", "heartbeat", "task_abort", "gripper", "move_joints", "move_base",
         "task_step", "task_run")
MOTION = ("move_joints", "move_base", "task_step", "task_run")  # watched by the link's heartbeat
ID = TypeAdapter(MessageId)
