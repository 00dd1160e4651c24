"""The MAVLink face of the mock: the vehicle that composes its services (synchronous core).

:class:`MockVehicle` owns the plant and the autopilot personality and speaks
MAVLink through :class:`~vehicle_mock.services.link.Link` objects (one per
endpoint). It has no event loop of its own: ``handle(link, msg)`` is called for
every received message and ``advance()`` steps simulated time (one tick, or in
lockstep one lockstep period) and publishes the streams that are due.
:mod:`vehicle_mock.runner` drives it in real time or in lockstep; tests can drive
it directly.

The services in :mod:`vehicle_mock.services` do the protocol work; theirs are the
only ENU/FLU <-> NED/FRD conversions of the mock (through ``offboard.frames``).
Where PX4 and ArduPilot differ on the wire, the personality says how.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from offboard.frames import quat_from_euler
from vehicle_mock import geodesy
from vehicle_mock.autopilot import Autopilot, AutopilotKind, build_autopilot, cascade_kernels
from vehicle_mock.autopilot.types import Estimate
from vehicle_mock.plant import QuadrotorPlant, load_vehicle
from vehicle_mock.profile import MockProfile
from vehicle_mock.services.commands import CommandService
from vehicle_mock.services.context import VehicleStats
from vehicle_mock.services.encoders import TelemetryEncoder
from vehicle_mock.services.link import Link
from vehicle_mock.services.microservices import MicroServices
from vehicle_mock.services.parameters import ParameterService
from vehicle_mock.services.rc import RcInput
from vehicle_mock.services.setpoints import SetpointService
from vehicle_mock.services.signing import SigningService
from vehicle_mock.services.streams import StreamScheduler

logger = logging.getLogger(__name__)

__all__ = ["Link", "MockVehicle", "VehicleStats"]


class MockVehicle:
    """A PX4 or ArduPilot vehicle around the plant; see the module docstring."""

    def __init__(
        self,
        autopilot: AutopilotKind,
        profile: MockProfile,
        *,
        sysid: int = 1,
        compid: int = 1,
        params_path: str | Path | None = None,
        profile_dir: Path | None = None,
        lockstep: bool = False,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.profile = profile
        self.sysid = sysid
        self.compid = compid
        self.lockstep = lockstep
        self.wall_clock = wall_clock
        vehicle_params = load_vehicle(profile.vehicle_path(profile_dir))
        if vehicle_params.airframe.ground_contact != profile.ground_contact:
            airframe = vehicle_params.airframe.model_copy(
                update={"ground_contact": profile.ground_contact}
            )
            vehicle_params = vehicle_params.model_copy(update={"airframe": airframe})
        self.plant = QuadrotorPlant(
            vehicle_params, physics_hz=profile.sim.physics_hz, seed=profile.sim.seed
        )
        yaw_enu = math.pi / 2 - math.radians(profile.home.heading_deg)
        self.plant.reset(q_body_to_enu=quat_from_euler(0.0, 0.0, yaw_enu))
        rng = np.random.default_rng(profile.sim.seed + 1)
        self.ap: Autopilot = build_autopilot(
            autopilot, self.plant, profile, sysid=sysid, params_path=params_path, rng=rng
        )
        self.kind = autopilot
        # the real-time tick (finest telemetry period) and the lockstep period
        self.tick_s = profile.sim.tick_s
        self.period_s = profile.sim.lockstep_period_s
        self.links: list[Link] = []
        self.stats = VehicleStats()
        # enough estimates to cover the longest report delay (0.5 s) at one per tick
        self._history: deque[Estimate] = deque(maxlen=round(0.5 / self.tick_s) + 8)
        self._setpoints_awaiting_tick = 0
        self.on_setpoint: Callable[[], None] | None = None  # lockstep hook
        self._statustext_sent = 0
        self.home_position_set = True
        self.streams = StreamScheduler(self)
        self.encoders = TelemetryEncoder(self)
        self.setpoints = SetpointService(self)
        self.commands = CommandService(self)
        self.parameters = ParameterService(self)
        self.microservices = MicroServices(self)
        self.rc = RcInput(self)
        self.signing = SigningService(self)
        self._handlers: dict[str, Callable[[Link, Any], None]] = {
            "SET_ATTITUDE_TARGET": self.setpoints.on_set_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self.setpoints.on_set_position_target_local_ned,
            "COMMAND_LONG": self.commands.on_command_long,
            "COMMAND_INT": self.commands.on_command_int,
            "REQUEST_DATA_STREAM": self.streams.on_request_data_stream,
            "PARAM_REQUEST_LIST": self.parameters.on_param_request_list,
            "PARAM_REQUEST_READ": self.parameters.on_param_request_read,
            "PARAM_SET": self.parameters.on_param_set,
            "MISSION_REQUEST_LIST": self.microservices.on_mission_request_list,
            "MISSION_COUNT": self.microservices.on_mission_count,
            "MISSION_CLEAR_ALL": self.microservices.on_mission_clear_all,
            "MISSION_ITEM_INT": self.microservices.on_mission_item_int,
            "MISSION_REQUEST_INT": self.microservices.on_mission_request_int,
            "FILE_TRANSFER_PROTOCOL": self.microservices.on_file_transfer_protocol,
            "TIMESYNC": self.microservices.on_timesync,
            "PING": self.microservices.on_ping,
            "HEARTBEAT": self.microservices.on_heartbeat,
            "RC_CHANNELS_OVERRIDE": self.rc.on_rc_channels_override,
            "SETUP_SIGNING": self.signing.on_setup_signing,
        }

    def warm_up(self) -> None:
        """Compile the plant's and the autopilot loops' kernels (or load them from the
        cache) without stepping anything: compiled on first use instead, a cold cache
        would stall the vehicle for seconds mid-flight (its first position target, say)."""
        self.plant.warm_up()
        cascade_kernels.compile_kernels()

    # --- links ---------------------------------------------------------------------------

    def add_link(
        self, endpoint: Any, mode: str = "normal", name: str = "", forward: bool = False
    ) -> Link:
        link = self.streams.new_link(endpoint, mode, name or str(endpoint.spec.url))
        link.forward = forward
        self.links.append(link)
        endpoint.add_handler(lambda msg, link=link: self.handle(link, msg))
        return link

    # --- time ----------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.ap.t_s

    @property
    def time_boot_ms(self) -> int:
        return round(self.ap.t_s * 1000.0) & 0xFFFFFFFF

    def advance(self, duration_s: float | None = None) -> None:
        """Step ``duration_s`` of simulated time, then publish the telemetry that is due.

        The default is one tick (``tick_s``), or in lockstep one lockstep period
        (``period_s``). Setpoints received since the last call act from the first
        autopilot tick of this one; their stamp in ``stats.setpoint_applied_ms`` is
        the end of the first real-time tick (the earliest ATTITUDE that can show it).
        """
        if duration_s is None:
            duration_s = self.period_s if self.lockstep else self.tick_s
        if self._setpoints_awaiting_tick:
            applied_ms = round((self.t_s + min(self.tick_s, duration_s)) * 1000.0) & 0xFFFFFFFF
            self.stats.setpoint_applied_ms.extend([applied_ms] * self._setpoints_awaiting_tick)
            self._setpoints_awaiting_tick = 0
        self.ap.step(duration_s)
        self._history.append(self.ap.estimate)
        self.publish()

    def note_setpoint_awaiting_tick(self) -> None:
        """A setpoint arrived; the next ``advance`` stamps when it was applied."""
        self._setpoints_awaiting_tick += 1

    def reported_estimate(self) -> Estimate:
        delay = self.profile.sensors.report_delay_s
        if delay <= 0.0 or not self._history:
            return self.ap.estimate
        target = self.t_s - delay
        for estimate in reversed(self._history):
            if estimate.t_s <= target:
                return estimate
        return self._history[0]

    # --- telemetry -------------------------------------------------------------------------

    def publish(self) -> None:
        """Send what is due on every link now."""
        self.streams.publish()

    def build_messages(self, msg_id: int, estimate: Estimate | None = None) -> list[Any]:
        """The message(s) for ``msg_id`` now (BATTERY_STATUS may be two)."""
        return self.encoders.build(msg_id, estimate)

    def geodetic(self, position_enu_m: np.ndarray) -> tuple[int, int, int]:
        """(lat 1e7 deg, lon 1e7 deg, alt mm AMSL) of an ENU position (flat earth at home)."""
        return geodesy.geodetic(self.profile.home, self.ap.home_origin_enu_m, position_enu_m)

    def local_from_geodetic(self, latitude_deg: float, longitude_deg: float) -> np.ndarray:
        """East/north (m) of a lat/lon in the flat-earth frame at home."""
        return geodesy.local_from_geodetic(
            self.profile.home, self.ap.home_origin_enu_m, latitude_deg, longitude_deg
        )

    # --- receiving -------------------------------------------------------------------------

    def addressed_to_us(self, target_system: int, target_component: int | None = None) -> bool:
        """True if the target is us or broadcast; others are counted and ignored."""
        if target_system not in (0, self.sysid):
            self.stats.foreign_target += 1
            return False
        if target_component is not None and target_component not in (0, self.compid):
            self.stats.foreign_target += 1
            return False
        return True

    def handle(self, link: Link, msg: Any) -> None:
        """Entry point for every received message; never raises."""
        try:
            handler = self._handlers.get(msg.get_type())
            if handler is not None:
                handler(link, msg)
            if link.forward:
                self._forward(link, msg)
        except Exception:
            self.stats.handler_errors += 1
            logger.exception("handling %s", msg.get_type())

    def _forward(self, came_on: Link, msg: Any) -> None:
        """Route another system's message to the other forwarding links, bytes unchanged
        (source, sequence and signature as sent); not what is addressed to us alone."""
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            return
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        # addressed to us alone; one of our system's other components (the companion:
        # a ground station's command to offboard) is routed on, as ArduPilot and PX4 do
        if target == self.sysid and component in (0, self.compid):
            return
        frame = msg.get_msgbuf()
        for link in self.links:
            if link is not came_on and link.forward:
                link.endpoint.send_bytes(frame)
                self.stats.forwarded += 1
