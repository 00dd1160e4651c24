"""A MAVLink endpoint that misbehaves on purpose: the fault injection of the flight tests.

:class:`FaultyEndpoint` wraps a real :class:`~offboard.mavlink.MavlinkEndpoint` and
sits between it and the handlers that the flight registers; rules decide, per
received message, to drop it, to replace it with a corrupted copy, or to hand it
over late. Everything else (send, stats, tlog, close) is the real endpoint's::

    faults = FaultInjector()
    flight = Flight(profile, options, open_endpoint=faults.open)
    faults.drop({"LOCAL_POSITION_NED"}, when=lambda: flight.flight_time_s >= 8.0)
"""

from __future__ import annotations

import asyncio
import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from offboard.mavlink import MavlinkEndpoint

Condition = Callable[[], bool]
Handler = Callable[[Any], None]


def always() -> bool:
    return True


@dataclass
class _Rule:
    types: frozenset[str]
    when: Condition
    kind: str  # "drop" | "corrupt" | "delay"
    corrupt: Callable[[Any], Any] | None = None
    delay_s: float = 0.0


class FaultInjector:
    """The rules, and ``open`` with ``MavlinkEndpoint.open``'s signature."""

    def __init__(self) -> None:
        self.rules: list[_Rule] = []
        self.endpoint: FaultyEndpoint | None = None
        self.dropped = 0
        self.corrupted = 0
        self.delayed = 0

    def drop(self, types: set[str], when: Condition = always) -> None:
        self.rules.append(_Rule(frozenset(types), when, "drop"))

    def corrupt(
        self, types: set[str], corrupt: Callable[[Any], Any], when: Condition = always
    ) -> None:
        """``corrupt(copy_of_msg)`` returns the message the flight receives instead."""
        self.rules.append(_Rule(frozenset(types), when, "corrupt", corrupt=corrupt))

    def delay(self, types: set[str], delay_s: float, when: Condition = always) -> None:
        self.rules.append(_Rule(frozenset(types), when, "delay", delay_s=delay_s))

    def freeze(self, types: set[str], fields: tuple[str, ...], when: Condition) -> None:
        """From ``when`` on, ``fields`` keep the values of the first message seen then."""
        frozen: dict[str, Any] = {}

        def stick(msg: Any) -> Any:
            if not frozen:
                frozen.update({name: getattr(msg, name) for name in fields})
            for name, value in frozen.items():
                setattr(msg, name, value)
            return msg

        self.corrupt(types, stick, when)

    async def open(self, url: str, **kwargs: Any) -> FaultyEndpoint:
        self.endpoint = FaultyEndpoint(await MavlinkEndpoint.open(url, **kwargs), self)
        return self.endpoint

    def deliver(self, msg: Any, forward: Handler) -> None:
        name = msg.get_type()
        for rule in self.rules:
            if name not in rule.types or not rule.when():
                continue
            if rule.kind == "drop":
                self.dropped += 1
                return
            if rule.kind == "corrupt":
                assert rule.corrupt is not None
                self.corrupted += 1
                msg = rule.corrupt(copy.copy(msg))
            elif rule.kind == "delay":
                self.delayed += 1
                asyncio.get_running_loop().call_later(rule.delay_s, forward, msg)
                return
        forward(msg)


class FaultyEndpoint:
    """The real endpoint, with received messages passed through the injector's rules."""

    def __init__(self, inner: MavlinkEndpoint, injector: FaultInjector) -> None:
        self._inner = inner
        self._injector = injector
        self._wrapped: dict[Handler, Handler] = {}

    def add_handler(self, handler: Handler, *type_names: str) -> Handler:
        def filtered(msg: Any) -> None:
            self._injector.deliver(msg, handler)

        self._wrapped[handler] = filtered
        self._inner.add_handler(filtered, *type_names)
        return handler

    def remove_handler(self, handler: Handler) -> None:
        wrapped = self._wrapped.pop(handler, None)
        if wrapped is not None:
            self._inner.remove_handler(wrapped)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)
