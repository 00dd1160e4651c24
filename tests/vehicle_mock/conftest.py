"""Helpers for the vehicle-mock tests: a synchronous harness around MockVehicle
(no sockets, simulated time only) and free-port pickers for the wire tests."""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from offboard.frames import quat_enu_flu_to_ned_frd, quat_from_euler
from offboard.mavlink import mavlink_dialect as mav
from offboard.mavlink import new_mavlink
from vehicle_mock.profile import load_profile
from vehicle_mock.vehicle import MockVehicle

REPO = Path(__file__).resolve().parents[2]
FAST_PROFILE = REPO / "configs" / "mock" / "fast-test.toml"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@dataclass(frozen=True)
class _Spec:
    url: str = "fake://"
    listens: bool = False


class FakeEndpoint:
    """Collects what the vehicle sends; lets a test inject messages."""

    def __init__(self) -> None:
        self.spec = _Spec()
        self.sent: list = []
        self.handlers: list = []

    def add_handler(self, handler, *names) -> None:
        self.handlers.append(handler)

    def send(self, message, peer=None) -> bool:
        self.sent.append(message)
        return True

    def send_all(self, message) -> int:
        self.sent.append(message)
        return 1

    def of_type(self, name: str) -> list:
        return [m for m in self.sent if m.get_type() == name]

    def clear(self) -> None:
        self.sent.clear()


class Harness:
    """A vehicle on simulated time with one fake GCS link (sysid 255 / comp 190)."""

    def __init__(self, autopilot: str, tmp_path: Path | None = None, lockstep: bool = False):
        profile, _ = load_profile(FAST_PROFILE)
        params_path = None if tmp_path is None else tmp_path / f"{autopilot}-params.json"
        self.vehicle = MockVehicle(autopilot, profile, params_path=params_path, lockstep=lockstep)
        self.ap = self.vehicle.ap
        self.link_endpoint = FakeEndpoint()
        self.link = self.vehicle.add_link(self.link_endpoint, mode="onboard")
        self._sender = new_mavlink(255, 190)
        self._parser = new_mavlink()

    # --- time -------------------------------------------------------------------------
    def run(self, seconds: float, setpoint=None) -> None:
        """Advance in lockstep periods (10 ms), calling ``setpoint()`` each period if given."""
        periods = round(seconds / self.vehicle.period_s)
        for _ in range(periods):
            if setpoint is not None:
                setpoint()
            self.vehicle.advance(self.vehicle.period_s)

    # --- messages --------------------------------------------------------------------
    def deliver(self, message, src_system: int = 255) -> None:
        self._sender.srcSystem = src_system
        frame = message.pack(self._sender)
        (parsed,) = self._parser.parse_buffer(frame)
        self.vehicle.handle(self.link, parsed)

    def command(self, command: int, *params: float, target_system: int = 1):
        values = [*params] + [0.0] * (7 - len(params))
        self.link_endpoint.clear()
        self.deliver(mav.MAVLink_command_long_message(target_system, 1, command, 0, *values))
        acks = self.link_endpoint.of_type("COMMAND_ACK")
        return acks[0].result if acks else None

    def attitude(self, roll=0.0, pitch=0.0, yaw_enu=None, thrust=0.5, type_mask=7, q=None):
        """SET_ATTITUDE_TARGET from an ENU/FLU attitude (converted as a client would)."""
        if q is None:
            yaw = self.ap.estimate.yaw_rad if yaw_enu is None else yaw_enu
            q = quat_enu_flu_to_ned_frd(quat_from_euler(roll, pitch, yaw))
        self.deliver(
            mav.MAVLink_set_attitude_target_message(
                0, 1, 1, type_mask, [float(v) for v in q], 0.0, 0.0, 0.0, thrust
            )
        )

    def heartbeat(self):
        return self.vehicle.build_messages(mav.MAVLINK_MSG_ID_HEARTBEAT)[0]

    # --- truth ------------------------------------------------------------------------
    @property
    def height_m(self) -> float:
        return float(self.vehicle.plant.state.position_enu_m[2] - self.ap.ground_z_m)

    @property
    def vz_mps(self) -> float:
        return float(self.vehicle.plant.state.velocity_enu_mps[2])

    @property
    def tilt_rad(self) -> float:
        q = self.vehicle.plant.state.q_body_to_enu
        return math.acos(max(-1.0, min(1.0, 1 - 2 * (q[1] ** 2 + q[2] ** 2))))

    @property
    def hover_fraction(self) -> float:
        """The thrust fraction that carries the current mass (physics, not a parameter)."""
        state = self.vehicle.plant.state
        return state.total_mass_kg * self.vehicle.plant.params.gravity_mps2 / self.ap.thrust_max_n


@pytest.fixture
def px4(tmp_path) -> Harness:
    return Harness("px4", tmp_path)


@pytest.fixture
def ardupilot(tmp_path) -> Harness:
    return Harness("ardupilot", tmp_path)


def ready_px4_offboard(h: Harness, thrust: float) -> None:
    """Boot past pre-arm, stream setpoints, enter OFFBOARD and arm (PX4)."""
    h.run(1.2)
    h.run(1.2, setpoint=lambda: h.attitude(thrust=thrust))
    assert h.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
    assert h.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


def ready_ardupilot_guided(h: Harness) -> None:
    h.run(1.2)
    assert h.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED
    assert h.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


__all__ = ["Harness", "free_tcp_port", "free_udp_port", "np"]
