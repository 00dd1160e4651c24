"""What the services see of the vehicle that composes them (Protocols, so the
services depend on this and not on :mod:`vehicle_mock.vehicle` nor on each other),
and its counters."""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from vehicle_mock.autopilot import Autopilot
    from vehicle_mock.autopilot.types import Estimate, StatusText
    from vehicle_mock.plant import QuadrotorPlant
    from vehicle_mock.profile import MockProfile
    from vehicle_mock.services.link import Link

SETPOINT_LOG = 8192


@dataclass
class VehicleStats:
    setpoints_received: int = 0
    setpoints_accepted: int = 0
    foreign_target: int = 0
    commands: Counter[int] = field(default_factory=Counter)
    handler_errors: int = 0
    forwarded: int = 0  # frames routed from one link to the others (LinkSettings.forward)
    # per SET_ATTITUDE_TARGET addressed to us (the most recent ones): time_boot_ms when
    # it was received and at the end of the tick that applied it (see MockVehicle.advance)
    setpoint_received_ms: deque[int] = field(default_factory=lambda: deque(maxlen=SETPOINT_LOG))
    setpoint_applied_ms: deque[int] = field(default_factory=lambda: deque(maxlen=SETPOINT_LOG))


class Streams(Protocol):
    """What the services ask of the stream schedule (``streams.StreamScheduler``)."""

    def flush_events(self) -> None: ...

    def set_message_interval(self, link: Link, msg_id_f: float, interval_us_f: float) -> int: ...

    def message_interval(self, link: Link, msg_id_f: float) -> Any: ...


class Encoders(Protocol):
    """What the services ask of the telemetry encoders (``encoders.TelemetryEncoder``)."""

    def build(self, msg_id: int, estimate: Estimate | None = None) -> list[Any]: ...

    def statustext(self, text: StatusText) -> Any: ...


class Rc(Protocol):
    """What the encoders ask of the RC input (``rc.RcInput``)."""

    def message(self) -> Any: ...


class Vehicle(Protocol):
    ap: Autopilot
    plant: QuadrotorPlant
    profile: MockProfile
    sysid: int
    lockstep: bool
    tick_s: float
    links: list[Link]
    stats: VehicleStats
    on_setpoint: Callable[[], None] | None
    wall_clock: Callable[[], float]

    @property
    def streams(self) -> Streams: ...

    @property
    def encoders(self) -> Encoders: ...

    @property
    def rc(self) -> Rc: ...

    @property
    def t_s(self) -> float: ...

    @property
    def time_boot_ms(self) -> int: ...

    def reported_estimate(self) -> Estimate: ...

    def addressed_to_us(self, target_system: int, target_component: int | None = None) -> bool: ...

    def note_setpoint_awaiting_tick(self) -> None: ...

    def build_messages(self, msg_id: int, estimate: Estimate | None = None) -> list[Any]: ...

    def geodetic(self, position_enu_m: np.ndarray) -> tuple[int, int, int]: ...

    def local_from_geodetic(self, latitude_deg: float, longitude_deg: float) -> np.ndarray: ...
