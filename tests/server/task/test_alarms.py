"""The alarm list's own rules: raise, acknowledge, return to normal, leave the list; a
chattering condition raises its alarm again instead of flooding the list."""

from __future__ import annotations

import time

import pytest

from manway.server.task.alarms import AlarmList
from manway.twin.errors import NotFoundError

STOP = {"estop": {"priority": 1, "text": "E-STOP latched", "data": {"reason": "test"}}}


def test_an_alarm_leaves_the_list_once_acknowledged_and_back_to_normal_and_chatter_raises_it_again():
    rows = []
    alarms = AlarmList(lambda: {}, lambda name, p: rows.append((name, p)), clear_after_s=0.05)
    alarms.evaluate(STOP)
    (a,) = alarms.listing()
    assert (a["priority"], a["active"], a["acknowledged"], a["data"]) == (1, True, None, {"reason": "test"})
    alarms.evaluate({})  # gone for less than clear_after_s: still active
    assert alarms.listing()[0]["active"]
    time.sleep(0.06)
    alarms.evaluate({})
    assert not alarms.listing()[0]["active"] and alarms.listing()[0]["cleared"] is not None
    alarms.evaluate(STOP)  # back before it was acknowledged: the same alarm, counted
    (again,) = alarms.listing()
    assert again["id"] == a["id"] and again["active"] and again["returns"] == 1
    acked = alarms.acknowledge(a["id"], {"station": "desk 1", "client": "page"})
    assert acked["acknowledged_by"]["station"] == "desk 1" and alarms.summary()["unacknowledged"] == 0
    time.sleep(0.06)
    alarms.evaluate({})
    time.sleep(0.06)
    alarms.evaluate({})
    assert alarms.listing() == [] and alarms.listing(include_gone=True)[0]["id"] == a["id"]
    with pytest.raises(NotFoundError, match=f"no alarm {a['id']}"):
        alarms.acknowledge(a["id"], {"station": "desk 1", "client": "page"})
    alarms.evaluate(STOP)  # after it left the list: a new alarm
    assert alarms.listing()[0]["id"] != a["id"]
    assert [n for n, _ in rows] == ["alarm_raised", "alarm_cleared", "alarm_raised", "alarm_acknowledged",
                                    "alarm_cleared", "alarm_raised"]
