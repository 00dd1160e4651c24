"""ArduCopter's GUIDED take-off for position targets: our targets wait while it lifts
the vehicle (each target would switch GUIDED out of its take-off sub-mode)."""

from __future__ import annotations

import asyncio
import math
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from offboard.app import critical
from offboard.app.stream import SetpointStream
from offboard.autopilot import CommandResult


class _Link:
    target_system = 1
    target_component = 1

    def __init__(self) -> None:
        self.sent: list[Any] = []

    def send(self, message: Any) -> None:
        self.sent.append(message)


def _output() -> Any:
    ref = SimpleNamespace(
        position_enu_m=np.array([0.0, 0.0, 2.5]),
        velocity_enu_mps=np.zeros(3),
        acceleration_enu_mps2=np.zeros(3),
        yaw_rad=0.0,
    )
    return SimpleNamespace(target=None, position_target=ref)


def test_held_position_targets_are_not_sent_but_keep_the_watchdog_fed() -> None:
    link = _Link()
    stream = SetpointStream(link)  # type: ignore[arg-type]
    stream.on = True
    stream.hold_position_targets(True)
    stream.send_output(_output(), 1.0)
    assert link.sent == []
    assert not math.isnan(stream.last_sent_s)
    stream.hold_position_targets(False)
    stream.send_output(_output(), 1.01)
    assert len(link.sent) == 1


class _Decoder:
    """A vehicle climbing 1 m/s once the take-off command has come."""

    def __init__(self) -> None:
        self.t0: float | None = None
        self.has_state = True

    @property
    def on_ground(self) -> bool:
        return self._z() < 0.2

    def _z(self) -> float:
        return 0.0 if self.t0 is None else 1.0 * (time.monotonic() - self.t0)

    def state(self) -> Any:
        return SimpleNamespace(position_enu_m=np.array([0.0, 0.0, self._z()]))


class _Driver:
    def __init__(self) -> None:
        self.link = SimpleNamespace(decoder=_Decoder())
        self.commands: list[float] = []

    async def lift_off(self, height_m: float) -> CommandResult:
        self.commands.append(height_m)
        self.link.decoder.t0 = time.monotonic()
        return CommandResult.ACCEPTED


def test_lift_off_releases_the_hold_once_the_vehicle_has_climbed() -> None:
    driver = _Driver()
    holds: list[tuple[bool, float]] = []
    events: list[str] = []

    def hold(on: bool) -> None:
        holds.append((on, driver.link.decoder._z()))

    asyncio.run(
        critical.lift_off(driver, 2.5, lambda kind, text: events.append(text), hold)  # type: ignore[arg-type]
    )
    assert driver.commands == [2.5]
    assert len(holds) == 1 and holds[0][0] is False
    assert holds[0][1] >= critical.LIFTED_HEIGHT_M  # not released before it had climbed
    assert any("airborne" in e for e in events)


def test_arducopter_driver_holds_targets_only_for_position_targets() -> None:
    from offboard.autopilot.drivers import ArduPilotDriver, Px4Driver

    ardupilot = ArduPilotDriver.__new__(ArduPilotDriver)
    ardupilot.position_targets = False
    assert not ardupilot.takeoff_holds_targets
    ardupilot.position_targets = True
    assert ardupilot.takeoff_holds_targets
    px4 = Px4Driver.__new__(Px4Driver)
    px4.position_targets = True
    assert not px4.takeoff_holds_targets
