"""A scripted ground station (pymavlink, blocking: run it in a thread next to an
asyncio flight): arms and takes off with the autopilot's own take-off, as a pilot
does before handing over to the companion."""

from __future__ import annotations

import math
import threading
import time

from pymavlink import mavutil

mav = mavutil.mavlink

PX4_AUTO = 4
PX4_AUTO_LOITER = 3
ARDUPILOT_GUIDED = 4
ARDUPILOT_LOITER = 5


class GroundStation:
    def __init__(self, url: str, source_system: int = 255) -> None:
        self.conn = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=mav.MAV_COMP_ID_MISSIONPLANNER
        )
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.heartbeat: object | None = None
        self.z_up_m = math.nan  # LOCAL_POSITION_NED, up
        self.vz_up_mps = math.nan
        self.home_up_m = math.nan
        self.thrust_target = math.nan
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
            elif kind == "LOCAL_POSITION_NED":
                self.z_up_m, self.vz_up_mps = -msg.z, -msg.vz
            elif kind == "HOME_POSITION":
                self.home_up_m = -msg.z
            elif kind == "ATTITUDE_TARGET":
                self.thrust_target = msg.thrust
            if want is not None and kind == want and (predicate is None or predicate(msg)):
                return msg
        return None

    def start_heartbeat(self) -> None:
        def beat() -> None:
            while not self._stop.wait(1.0):
                self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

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

    def arm(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_ACCEPTED:
                return
            self._pump(time.monotonic() + 1.0)
        raise TimeoutError("arming refused")

    def take_off(self, autopilot: str, altitude_m: float, timeout_s: float) -> None:
        """Arm and climb with the autopilot's own take-off; then it holds (PX4 Hold,
        ArduPilot Loiter). Returns once it holds near ``altitude_m`` above home."""
        if autopilot == "px4":
            self.arm(timeout_s)
            # param7 NaN: PX4 climbs to MIS_TAKEOFF_ALT
            result = self.command(
                mav.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan
            )
        else:
            self.command(mav.MAV_CMD_DO_SET_MODE, 1, ARDUPILOT_GUIDED)
            self.arm(timeout_s)
            result = self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)
        if result != mav.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"take-off refused ({result})")
        deadline = time.monotonic() + timeout_s
        home = 0.0
        while time.monotonic() < deadline:
            self._pump(time.monotonic() + 0.2)
            home = self.home_up_m if math.isfinite(self.home_up_m) else 0.0
            if self.z_up_m - home > altitude_m - 0.3 and abs(self.vz_up_mps) < 0.2:
                break
        else:
            raise TimeoutError(
                f"take-off did not reach {altitude_m} m (at {self.z_up_m - home:.2f})"
            )
        if autopilot == "ardupilot":
            self.command(mav.MAV_CMD_DO_SET_MODE, 1, ARDUPILOT_LOITER)
        # let it settle in its hold
        self._pump(time.monotonic() + 2.0)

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
