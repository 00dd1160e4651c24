"""A scripted ground station (pymavlink, blocking: run it in a thread next to an
asyncio flight): arms and takes off with the autopilot's own take-off, as a pilot
does before handing over to the companion."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from collections.abc import Callable

from pymavlink import mavutil

mav = mavutil.mavlink

PX4_AUTO = 4
PX4_AUTO_LOITER = 3
ARDUPILOT_GUIDED = 4
ARDUPILOT_LOITER = 5
# settled: within SETTLE_BAND_M of the take-off height, vertical speed under STILL_MPS
# for SETTLE_S of the vehicle's time (PX4 overshoots its take-off by 0.2 m and comes
# back at 0.2 m/s: a take-over then starts from a descent)
STILL_MPS = 0.1
SETTLE_S = 2.0
SETTLE_BAND_M = 0.25
# ArduPilot SITL's RC input (UDP, 16 x uint16 PWM): roll, pitch, yaw centred; throttle
# low to arm, centred once in the air so that Loiter holds height (SITL's own RC leaves
# it at 1000, and Loiter would descend); channels 5..8 as SITL starts them, so no mode
# switch moves
THROTTLE_LOW, THROTTLE_CENTRED = 1000, 1500


def sticks(throttle_pwm: int) -> bytes:
    return struct.pack("<16H", 1500, 1500, throttle_pwm, 1500, 1800, 1000, 1000, 1800, *[0] * 8)


class GroundStation:
    def __init__(self, url: str, source_system: int = 255, rc_udp_port: int | None = None):
        """``rc_udp_port``: ArduPilot SITL's RC input port (5501 + 10 x instance): the
        pilot's transmitter, sticks centred, while the heartbeat runs."""
        self.rc_udp_port = rc_udp_port
        self.throttle_pwm = THROTTLE_LOW
        self.conn = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=mav.MAV_COMP_ID_MISSIONPLANNER
        )
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.heartbeat: object | None = None
        self.z_up_m = math.nan  # LOCAL_POSITION_NED, up
        self.vz_up_mps = math.nan
        self.t_boot_s = math.nan  # the vehicle's clock (LOCAL_POSITION_NED time_boot_ms)
        self.still_since_s = math.nan  # vehicle time since |vz| stayed under STILL_MPS
        self.home_up_m = math.nan
        self.thrust_target = math.nan
        self.texts: list[str] = []  # STATUSTEXT, for the failure messages
        self.modes: list[int] = []  # HEARTBEAT custom_mode, each change
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None

    # --- plumbing -------------------------------------------------------------------

    def _pump(self, until: float, want: str | None = None, predicate=None):
        while time.monotonic() < until:
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.heartbeat = msg
                if not self.modes or self.modes[-1] != msg.custom_mode:
                    self.modes.append(int(msg.custom_mode))
            elif kind == "LOCAL_POSITION_NED":
                self.z_up_m, self.vz_up_mps = -msg.z, -msg.vz
                self.t_boot_s = msg.time_boot_ms / 1000.0
                if abs(msg.vz) > STILL_MPS or not math.isfinite(self.still_since_s):
                    self.still_since_s = self.t_boot_s
            elif kind == "HOME_POSITION":
                self.home_up_m = -msg.z
            elif kind == "ATTITUDE_TARGET":
                self.thrust_target = msg.thrust
            elif kind == "STATUSTEXT":
                self.texts.append(str(msg.text))
            if want is not None and kind == want and (predicate is None or predicate(msg)):
                return msg
        return None

    def start_heartbeat(self) -> None:
        """HEARTBEAT at 1 Hz (and the RC sticks at 10 Hz) until ``close()``."""
        rc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        def beat() -> None:
            tick = 0
            while not self._stop.wait(0.1):
                if self.rc_udp_port is not None:
                    rc.sendto(sticks(self.throttle_pwm), ("127.0.0.1", self.rc_udp_port))
                if tick % 10 == 0:
                    self.conn.mav.heartbeat_send(
                        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0
                    )
                tick += 1
            rc.close()

        self._beat = threading.Thread(target=beat, daemon=True)
        self._beat.start()

    def close(self) -> None:
        self._stop.set()
        if self._beat is not None:
            self._beat.join(2.0)
        self.conn.close()

    def wait_heartbeat(self, timeout_s: float) -> None:
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        deadline = time.monotonic() + timeout_s
        while self.heartbeat is None and time.monotonic() < deadline:
            self._pump(time.monotonic() + 0.5, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if self.heartbeat is None:
            raise TimeoutError("no autopilot heartbeat")
        self.conn.target_system = self.heartbeat.get_srcSystem()
        self.conn.target_component = 1

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> int:
        values = (list(params) + [0.0] * 7)[:7]
        for _ in range(3):
            self.conn.mav.command_long_send(
                self.conn.target_system, self.conn.target_component, command, 0, *values
            )
            ack = self._pump(
                time.monotonic() + timeout_s / 3, "COMMAND_ACK", lambda m: m.command == command
            )
            if ack is not None and ack.result != mav.MAV_RESULT_IN_PROGRESS:
                return int(ack.result)
        return -1

    def request_streams(self) -> None:
        for message_id, hz in (
            (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0),
            (mav.MAVLINK_MSG_ID_HOME_POSITION, 1.0),
            (mav.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0),
        ):
            self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / hz, timeout_s=1.5)

    # --- what a pilot does ---------------------------------------------------------

    def armed(self) -> bool:
        hb = self.heartbeat
        return hb is not None and bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    def until_accepted(self, what: str, timeout_s: float, command: int, *params: float) -> None:
        """Repeat ``command`` until the autopilot accepts it (a booting autopilot refuses
        arming, and ArduCopter GUIDED, until its estimator has a position)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.command(command, *params) == mav.MAV_RESULT_ACCEPTED:
                return
            self._pump(time.monotonic() + 1.0)
        raise TimeoutError(f"{what} refused for {timeout_s:g} s; said {self.texts[-5:]}")

    def arm(self, timeout_s: float) -> None:
        self.until_accepted("arming", timeout_s, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def wait_for(self, what: str, timeout_s: float, predicate: Callable[[], bool]) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"no {what} in {timeout_s:g} s (height {self.height_m:.2f} m, vz "
                    f"{self.vz_up_mps:.2f} m/s, {self.heartbeat}); said {self.texts[-5:]}"
                )
            self._pump(time.monotonic() + 0.1)

    @property
    def height_m(self) -> float:
        """Above home (the estimator's origin until HOME_POSITION arrives)."""
        return self.z_up_m - (self.home_up_m if math.isfinite(self.home_up_m) else 0.0)

    def take_off(self, autopilot: str, altitude_m: float, timeout_s: float) -> None:
        """Arm and climb with the autopilot's own take-off; then it holds (PX4 Hold,
        ArduPilot Loiter). Returns once it holds still near ``altitude_m`` above home
        for SETTLE_S of the vehicle's time (ArduPilot: in GUIDED, then in Loiter)."""
        # neither arms for a take-off before its estimator has a local position
        self.wait_for("local position", timeout_s, lambda: math.isfinite(self.z_up_m))
        if autopilot == "px4":
            self.arm(timeout_s)
            # param7 NaN: PX4 climbs to MIS_TAKEOFF_ALT
            takeoff = (-1, 0, 0, math.nan, math.nan, math.nan, math.nan)
        else:
            self.until_accepted("GUIDED", timeout_s, mav.MAV_CMD_DO_SET_MODE, 1, ARDUPILOT_GUIDED)
            self.arm(timeout_s)
            takeoff = (0, 0, 0, 0, 0, 0, altitude_m)
        self.until_accepted("take-off", 5.0, mav.MAV_CMD_NAV_TAKEOFF, *takeoff)
        self.wait_for(f"hover at {altitude_m} m", timeout_s, lambda: self.settled(altitude_m))
        if autopilot == "ardupilot":
            self.throttle_pwm = THROTTLE_CENTRED
            self.until_accepted("LOITER", 5.0, mav.MAV_CMD_DO_SET_MODE, 1, ARDUPILOT_LOITER)
            self.still_since_s = self.t_boot_s  # settled again, in Loiter
        self.wait_for(
            "settled hold",
            timeout_s,
            lambda: self.mode_is_hold(autopilot) and self.settled(altitude_m),
        )

    def settled(self, altitude_m: float) -> bool:
        return (
            abs(self.height_m - altitude_m) < SETTLE_BAND_M
            and self.t_boot_s - self.still_since_s >= SETTLE_S
        )

    def mode_is_hold(self, autopilot: str) -> bool:
        hb = self.heartbeat
        if hb is None:
            return False
        if autopilot == "px4":
            return (hb.custom_mode >> 16) & 0xFF == PX4_AUTO and (
                hb.custom_mode >> 24
            ) == PX4_AUTO_LOITER
        return hb.custom_mode == ARDUPILOT_LOITER

    def listen(self, seconds: float) -> None:
        self._pump(time.monotonic() + seconds)
