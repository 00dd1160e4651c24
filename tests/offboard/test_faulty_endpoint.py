"""The fault-injecting endpoint wrapper does what the flight tests rely on."""

from __future__ import annotations

import asyncio

from offboard.mavlink import mavlink_dialect as mav
from tests.offboard.faulty_endpoint import FaultInjector, FaultyEndpoint


class FakeEndpoint:
    def __init__(self) -> None:
        self.handlers: list = []
        self.stats = "real stats"

    def add_handler(self, handler, *type_names):
        self.handlers.append(handler)
        return handler

    def remove_handler(self, handler):
        self.handlers.remove(handler)

    def receive(self, msg) -> None:
        for handler in list(self.handlers):
            handler(msg)


def _heartbeat():
    return mav.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)


def _fuel(remaining: float):
    return mav.MAVLink_fuel_status_message(1, 5000.0, 0.0, remaining, 50, 0.0, 300.0, 1)


def _wired(injector: FaultInjector):
    inner = FakeEndpoint()
    outer = FaultyEndpoint(inner, injector)
    seen: list = []
    outer.add_handler(seen.append)
    return inner, outer, seen


def test_drop_only_while_the_condition_holds():
    injector = FaultInjector()
    cut = {"on": False}
    injector.drop({"HEARTBEAT"}, when=lambda: cut["on"])
    inner, _outer, seen = _wired(injector)
    inner.receive(_heartbeat())
    cut["on"] = True
    inner.receive(_heartbeat())
    inner.receive(_fuel(1000.0))  # not a dropped type
    assert [m.get_type() for m in seen] == ["HEARTBEAT", "FUEL_STATUS"]
    assert injector.dropped == 1


def test_freeze_keeps_the_first_values_and_leaves_the_original_alone():
    injector = FaultInjector()
    injector.freeze({"FUEL_STATUS"}, ("remaining_fuel",), when=lambda: True)
    inner, _outer, seen = _wired(injector)
    original = _fuel(3000.0)
    inner.receive(original)
    inner.receive(_fuel(2500.0))
    assert [m.remaining_fuel for m in seen] == [3000.0, 3000.0]
    assert original.remaining_fuel == 3000.0 and seen[0] is not original


async def test_delay_hands_the_message_over_later():
    injector = FaultInjector()
    injector.delay({"HEARTBEAT"}, 0.05)
    inner, _outer, seen = _wired(injector)
    inner.receive(_heartbeat())
    assert seen == []
    await asyncio.sleep(0.2)
    assert len(seen) == 1


def test_everything_else_is_the_real_endpoint():
    injector = FaultInjector()
    inner, outer, seen = _wired(injector)
    assert outer.stats == "real stats"
    outer.remove_handler(seen.append)
    inner.receive(_heartbeat())
    assert seen == [] and inner.handlers == []
