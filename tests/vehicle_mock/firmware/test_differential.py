"""The vehicle mock held against the real firmware: one client session, four vehicles.

One scripted MAVLink session (pymavlink message classes over a plain UDP socket)
is flown against each Python personality of ``vehicle-mock`` and against the real
firmware on its own physics (PX4 v1.16 SITL with SIH, ArduCopter 4.7 SITL with
``--model quad``): HEARTBEAT, stream requests, parameter reads (and PX4's
offboard-loss action set to Hold), pre-streamed attitude setpoints, OFFBOARD /
GUIDED_NOGPS, arm, a climb on thrust, then silence until the firmware's own
failsafe (PX4: Hold after COM_OF_LOSS_T; ArduPilot: level after GUID_TIMEOUT),
land and disarm.

What is compared, mock against firmware: the HEARTBEAT mode sequence, every
COMMAND_ACK result, the parameters read, the set of message ids on the link and
the rate of each (within RATE_TOLERANCE), and the failsafe timing (within
FAILSAFE_TOLERANCE_S of vehicle time). Every known difference is an entry of
KNOWN_DIFFERENCES with its reason (docs/firmware.md "Known differences"); any
other difference fails the test.

All times are the vehicle's (``time_boot_ms``), so the firmware's speed-up and a
loaded machine change no figure; waits are on events with generous wall limits.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from offboard.mavlink import mavlink_dialect as mavlink
from offboard.mavlink.params import (
    ParamEncoding,
    decode_param_id,
    decode_param_value,
    encode_param_id,
    encode_param_value,
)
from vehicle_mock.firmware.launch import FirmwareProcess, _px4_command_links
from vehicle_mock.firmware.locate import find_firmware

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[3]
PX4_INSTANCE = 44
PX4_ONBOARD_PORT = 14549  # 14540 + I, but px4-rc.mavlink uses 14549 for every I > 9
ARDUPILOT_INSTANCE = 45
ARDUPILOT_SPEEDUP = 5
SESSION_WALL_S = 120.0  # one session, boot to disarm: a give-up bound, not a measure
RATE_TOLERANCE = 0.30
MOCK_SPEEDUP = 2.0
# what offboard's telemetry decoder, link and pre-flight checks read from a vehicle
CLIENT_READS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
    mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    mavlink.MAVLINK_MSG_ID_TIMESYNC,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
}
FAILSAFE_TOLERANCE_S = 0.5
RATE_MIN_HZ = 2.0  # slower streams are compared by presence only
ROLL_SP_RAD = math.radians(5.0)  # held in the climb; leaving it marks the failsafe
# messages sent on events, not streamed: presence only
EVENT_IDS = {
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
    mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT,
}
MAV_RESULT = {v.name: k for k, v in mavlink.enums["MAV_RESULT"].items()}
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK


@dataclass(frozen=True)
class Stack:
    """What the one session needs to know about an autopilot."""

    name: str
    encoding: ParamEncoding
    read_params: tuple[str, ...]
    set_params: dict[str, tuple[float, int]]  # name: (value, MAV_PARAM_TYPE)
    offboard_mode: tuple[float, float, float]  # DO_SET_MODE p1..p3
    land_mode: tuple[float, float, float]
    request_data_stream: bool
    intervals_hz: dict[int, float]  # SET_MESSAGE_INTERVAL per message id
    hover_param: str | None  # thrust = hover + CLIMB_THRUST_MARGIN; else climb-rate meaning


PX4 = Stack(
    name="px4",
    encoding=ParamEncoding.BYTEWISE,
    read_params=("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER"),
    set_params={"COM_OBL_RC_ACT": (5, mavlink.MAV_PARAM_TYPE_INT32)},
    offboard_mode=(1, 6, 0),
    land_mode=(1, 4, 6),
    request_data_stream=False,
    intervals_hz={
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: 2.0,
    },
    hover_param="MPC_THR_HOVER",
)
ARDUPILOT = Stack(
    name="ardupilot",
    encoding=ParamEncoding.C_CAST,
    read_params=("GUID_TIMEOUT", "GUID_OPTIONS"),
    set_params={},
    offboard_mode=(1, 20, 0),
    land_mode=(1, 9, 0),
    request_data_stream=True,
    intervals_hz={
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: 2.0,
    },
    hover_param=None,
)
STACKS = {"px4": PX4, "ardupilot": ARDUPILOT}
CLIMB_THRUST_MARGIN = 0.12  # above hover (PX4, real thrust)
CLIMB_RATE_THRUST = 0.8  # ArduPilot's default climb-rate meaning: 0.6 x WPNAV_SPEED_UP
HOLD_THRUST = 0.5  # before arming: any thrust-bearing setpoint proves life
CLIMB_TO_M = 2.0
TRACKED_RAD = math.radians(1.5)  # the climb ends once the roll has held for TRACKED_FOR_S
TRACKED_FOR_S = 0.5
SETPOINT_PERIOD_S = 0.05  # vehicle time
PRESTREAM_S = 1.5


class SessionError(AssertionError):
    pass


@dataclass
class Record:
    """What the session saw; the differential compares two of these."""

    target: str
    modes: list[tuple[int, bool]] = field(default_factory=list)
    acks: dict[str, str] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)  # all messages, whole session
    rates_hz: dict[int, float] = field(default_factory=dict)  # over the ground window
    texts: list[tuple[float, str]] = field(default_factory=list)
    last_setpoint_s: float | None = None
    failsafe_text_s: float | None = None  # STATUSTEXT naming the failsafe
    attitude_left_s: float | None = None  # roll left the held setpoint
    mode_left_s: float | None = None  # first HEARTBEAT out of the offboard mode
    climbed_m: float = 0.0
    wall_s: float = 0.0

    @property
    def failsafe_delay_s(self) -> float | None:
        if self.attitude_left_s is None or self.last_setpoint_s is None:
            return None
        return self.attitude_left_s - self.last_setpoint_s

    def summary(self) -> str:
        return (
            f"{self.target}: modes {self.modes}, acks {self.acks}, params {self.params}, "
            f"failsafe text {self._after(self.failsafe_text_s)}, attitude "
            f"{self._after(self.attitude_left_s)}, mode {self._after(self.mode_left_s)} after "
            f"the last setpoint, climbed {self.climbed_m:.1f} m, {self.wall_s:.1f} s wall, "
            f"texts {self.texts[-8:]}"
        )

    def _after(self, t_s: float | None) -> str:
        if t_s is None or self.last_setpoint_s is None:
            return "-"
        return f"{t_s - self.last_setpoint_s:+.2f} s"


class Session:
    """The scripted client: a plain UDP socket, pymavlink's message classes."""

    def __init__(self, stack: Stack, port: int, target: str, wall_s: float = SESSION_WALL_S):
        self.stack = stack
        self.record = Record(target)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.01)
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.sysid = 0
        self.t_s = 0.0  # vehicle time
        self.mode: tuple[int, bool] | None = None
        self.heartbeat_count = 0
        self.prearm_ok = False
        self.rel_alt_m = 0.0
        self.roll_rad = 0.0
        self.acks: dict[int, int] = {}
        self.params: dict[str, float] = {}
        self.log: list[tuple[float, int]] = []  # (vehicle time, msgid)
        self.streaming: tuple[float, float] | None = None  # (roll, thrust)
        self.next_setpoint_s = 0.0
        self.next_heartbeat_wall = 0.0
        self.start_wall = time.monotonic()
        self.deadline = self.start_wall + wall_s
        self.offboard_custom_mode: int | None = None
        self.tracking_since_s: float | None = None  # roll within TRACKED_RAD of the setpoint

    def close(self) -> None:
        self.sock.close()

    # --- link
    def send(self, msg: Any) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def pump(self) -> None:
        try:
            data, address = self.sock.recvfrom(65535)
        except TimeoutError:
            data = b""
        else:
            for msg in self.mav.parse_buffer(data) or []:
                self.handle(msg, address)
        self.tick()

    def tick(self) -> None:
        now = time.monotonic()
        if now > self.deadline:
            raise SessionError(f"session over {SESSION_WALL_S} s; {self.record.summary()}")
        if now >= self.next_heartbeat_wall and self.peer is not None:
            self.next_heartbeat_wall = now + 1.0
            self.send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                )
            )
        if self.streaming is not None and self.t_s >= self.next_setpoint_s:
            self.next_setpoint_s = self.t_s + SETPOINT_PERIOD_S
            roll, thrust = self.streaming
            q = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
            self.send(
                mavlink.MAVLink_set_attitude_target_message(
                    int(self.t_s * 1000) & 0xFFFFFFFF, self.sysid, 1, 7, q, 0, 0, 0, thrust
                )
            )
            self.record.last_setpoint_s = self.t_s

    def handle(self, msg: Any, address: tuple[str, int]) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        if msg.get_srcComponent() != 1 or (self.sysid and msg.get_srcSystem() != self.sysid):
            return
        kind = msg.get_type()
        msgid = msg.get_msgId()
        if kind == "HEARTBEAT":
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            if self.peer is None:
                self.peer, self.sysid = address, msg.get_srcSystem()
            self.heartbeat_count += 1
            mode = (int(msg.custom_mode), bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
            if mode != self.mode:
                self.mode = mode
                self.record.modes.append(mode)
                if (
                    self.record.mode_left_s is None
                    and self.record.last_setpoint_s is not None
                    and self.streaming is None
                    and mode[0] != self.offboard_custom_mode
                ):
                    self.record.mode_left_s = self.t_s
        if self.peer is None:
            return
        self.log.append((self.t_s, msgid))
        self.record.counts[msgid] = self.record.counts.get(msgid, 0) + 1
        if kind == "ATTITUDE":
            self.t_s = max(self.t_s, msg.time_boot_ms / 1000.0)
            self.roll_rad = msg.roll
            if self.streaming is not None and abs(msg.roll - self.streaming[0]) < TRACKED_RAD:
                if self.tracking_since_s is None:
                    self.tracking_since_s = self.t_s
            else:
                self.tracking_since_s = None
            if (
                self.streaming is None
                and self.record.last_setpoint_s is not None
                and self.record.attitude_left_s is None
                and abs(msg.roll - ROLL_SP_RAD) > ROLL_SP_RAD / 2
            ):
                self.record.attitude_left_s = self.t_s
        elif kind == "GLOBAL_POSITION_INT":
            self.t_s = max(self.t_s, msg.time_boot_ms / 1000.0)
            self.rel_alt_m = msg.relative_alt / 1000.0
        elif kind == "SYS_STATUS":
            self.prearm_ok = bool(msg.onboard_control_sensors_health & PREARM_BIT)
        elif kind == "COMMAND_ACK":
            if msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                self.acks.setdefault(msg.command, msg.result)
        elif kind == "PARAM_VALUE":
            name = decode_param_id(msg.param_id)
            self.params[name] = decode_param_value(
                msg.param_value, msg.param_type, self.stack.encoding
            )
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = text.rstrip("\x00")
            self.record.texts.append((self.t_s, text))
            if (
                "failsafe" in text.lower()
                and self.record.failsafe_text_s is None
                and self.record.last_setpoint_s is not None
                and self.streaming is None
            ):
                self.record.failsafe_text_s = self.t_s

    def wait(self, done, what: str, timeout_s: float = 30.0) -> None:
        limit = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > limit:
                raise SessionError(f"timed out waiting for {what}; {self.record.summary()}")
            self.pump()

    def wait_vehicle_s(self, duration_s: float, what: str) -> None:
        until = self.t_s + duration_s
        self.wait(lambda: self.t_s >= until, what, timeout_s=30.0)

    # --- protocols
    def command(self, label: str, command: int, *params: float, retries: int = 5) -> str:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.acks.pop(command, None)
        for attempt in range(retries):
            self.send(mavlink.MAVLink_command_long_message(self.sysid, 1, command, attempt, *p))
            limit = time.monotonic() + 1.0
            while command not in self.acks and time.monotonic() < limit:
                self.pump()
            if command in self.acks:
                break
        result = self.acks.get(command)
        name = "NO_ACK" if result is None else mavlink.enums["MAV_RESULT"][result].name
        name = name.removeprefix("MAV_RESULT_")
        self.record.acks[label] = name
        return name

    def read_param(self, name: str) -> float:
        self.params.pop(name, None)
        for _ in range(10):
            self.send(
                mavlink.MAVLink_param_request_read_message(self.sysid, 1, encode_param_id(name), -1)
            )
            limit = time.monotonic() + 1.0
            while name not in self.params and time.monotonic() < limit:
                self.pump()
            if name in self.params:
                self.record.params[name] = self.params[name]
                return self.params[name]
        raise SessionError(f"no PARAM_VALUE for {name}; {self.record.summary()}")

    def set_param(self, name: str, value: float, param_type: int) -> None:
        wire = encode_param_value(value, param_type, self.stack.encoding)
        for _ in range(10):
            self.params.pop(name, None)
            self.send(
                mavlink.MAVLink_param_set_message(
                    self.sysid, 1, encode_param_id(name), wire, param_type
                )
            )
            limit = time.monotonic() + 1.0
            while name not in self.params and time.monotonic() < limit:
                self.pump()
            if name in self.params and abs(self.params[name] - value) < 1e-6:
                return
        raise SessionError(f"{name} = {value} not confirmed; {self.record.summary()}")

    # --- the script
    def run(self) -> Record:
        stack = self.stack
        self.wait(lambda: self.heartbeat_count >= 1, "HEARTBEAT", timeout_s=40.0)
        if stack.request_data_stream:
            self.send(
                mavlink.MAVLink_request_data_stream_message(
                    self.sysid, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1
                )
            )
        for msgid, hz in stack.intervals_hz.items():
            self.command(
                f"SET_MESSAGE_INTERVAL {mavlink.mavlink_map[msgid].msgname}",
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                msgid,
                1e6 / hz,
            )
        self.wait(lambda: self.t_s > 0.0, "vehicle time (ATTITUDE)")
        window_start = self.t_s + 1.0
        self.wait_vehicle_s(5.0, "the stream window")
        self.record.rates_hz = self.rates(window_start, self.t_s)
        for name in stack.read_params:
            self.read_param(name)
        for name, (value, param_type) in stack.set_params.items():
            self.set_param(name, value, param_type)
            self.record.params[f"{name} (set)"] = self.params[name]
        self.wait(lambda: self.prearm_ok, "pre-arm checks to pass", timeout_s=40.0)

        self.streaming = (0.0, HOLD_THRUST)
        self.wait_vehicle_s(PRESTREAM_S, "the pre-stream")
        self.command("DO_SET_MODE offboard", mavlink.MAV_CMD_DO_SET_MODE, *stack.offboard_mode)
        self.command("ARM", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.wait(lambda: bool(self.mode and self.mode[1]), "armed HEARTBEAT", timeout_s=10.0)
        self.offboard_custom_mode = self.mode[0] if self.mode else None
        if stack.hover_param is not None:
            thrust = self.params[stack.hover_param] + CLIMB_THRUST_MARGIN
        else:
            thrust = CLIMB_RATE_THRUST
        start_alt = self.rel_alt_m
        self.streaming = (ROLL_SP_RAD, thrust)
        self.tracking_since_s = None

        def climbed_and_tracking() -> bool:
            since = self.tracking_since_s
            tracked = since is not None and self.t_s - since >= TRACKED_FOR_S
            return tracked and self.rel_alt_m - start_alt >= CLIMB_TO_M

        self.wait(climbed_and_tracking, "the climb, tracking the roll", timeout_s=30.0)
        self.record.climbed_m = self.rel_alt_m - start_alt
        self.streaming = None  # silence: the firmware's own failsafe now
        self.wait(
            lambda: self.record.attitude_left_s is not None,
            "the attitude to leave the last setpoint",
            timeout_s=20.0,
        )
        self.wait_vehicle_s(3.0, "the failsafe to settle")
        self.command("DO_SET_MODE land", mavlink.MAV_CMD_DO_SET_MODE, *stack.land_mode)
        self.wait(lambda: bool(self.mode and not self.mode[1]), "disarm after landing", 40.0)
        self.command("DISARM (disarmed)", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        self.record.wall_s = time.monotonic() - self.start_wall
        return self.record

    def rates(self, t0_s: float, t1_s: float) -> dict[int, float]:
        counts: dict[int, int] = {}
        for t_s, msgid in self.log:
            if t0_s <= t_s < t1_s:
                counts[msgid] = counts.get(msgid, 0) + 1
        return {msgid: n / (t1_s - t0_s) for msgid, n in counts.items()}


# --- the targets


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_mock(stack: Stack, port: int, work: Path) -> subprocess.Popen:
    link = "--onboard-link" if stack.name == "px4" else "--link"
    argv = [
        sys.executable,
        "-m",
        "vehicle_mock.cli",
        "--autopilot",
        stack.name,
        "--sysid",
        "1",
        "--no-default-links",
        link,
        f"udpout://127.0.0.1:{port}",
        "--params-file",
        str(work / "params.json"),
        "--wipe-params",
        "--quiet",
        # every time the session measures is the vehicle's (time_boot_ms)
        "--speedup",
        str(MOCK_SPEEDUP),
    ]
    log = open(work / "mock.log", "wb")  # noqa: SIM115 - the child writes it
    return subprocess.Popen(
        argv, cwd=REPO, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT
    )


def start_px4_sih(port: int, work: Path) -> FirmwareProcess:
    """PX4 with its built-in SIH quadrotor; its onboard link sends to ``port``."""
    assert port == PX4_ONBOARD_PORT
    firmware = find_firmware("px4")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PX4_", "SPRAYER_"))}
    env.update(PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim")
    # no RC, no data-link action, no log: what the mock assumes
    env.update(PX4_PARAM_COM_RC_IN_MODE="4", PX4_PARAM_NAV_DLL_ACT="0", PX4_PARAM_SDLOG_MODE="-1")
    binary = _px4_command_links(firmware, work)
    env["PATH"] = f"{binary.parent}{os.pathsep}{env.get('PATH', '')}"
    argv = [str(binary), "-d", "-i", str(PX4_INSTANCE), "-w", str(work), str(firmware.px4_etc)]
    return FirmwareProcess(argv, env, work, "px4.log")


def start_arducopter_quad(port: int, work: Path) -> FirmwareProcess:
    firmware = find_firmware("ardupilot")
    argv = [
        str(firmware.binary),
        "--model",
        "quad",
        "--speedup",
        str(ARDUPILOT_SPEEDUP),
        "--defaults",
        str(firmware.ardupilot_defaults),
        f"-I{ARDUPILOT_INSTANCE}",
        "--home",
        "47.397742,8.545594,488.0,0",
        "--serial0",
        f"udpclient:127.0.0.1:{port}",
    ]
    return FirmwareProcess(argv, dict(os.environ), work, "arducopter.log")


class Flight:
    """One session against ``target`` ("mock" or "firmware"): its socket is bound and
    its vehicle started at construction, :meth:`run` flies the script."""

    def __init__(self, stack: Stack, target: str):
        self.work = Path(tempfile.mkdtemp(prefix=f"differential-{stack.name}-{target}-"))
        on_px4 = target == "firmware" and stack.name == "px4"
        port = PX4_ONBOARD_PORT if on_px4 else free_udp_port()
        self.session = Session(stack, port, f"{stack.name} {target}")
        self.process: Any = None
        try:
            if target == "mock":
                self.process = start_mock(stack, port, self.work)
            elif stack.name == "px4":
                self.process = start_px4_sih(port, self.work)
            else:
                self.process = start_arducopter_quad(port, self.work)
        except BaseException:
            self.close()
            raise

    def run(self) -> Record:
        try:
            return self.session.run()
        except SessionError as exc:
            log = next(iter(self.work.glob("*.log")), None)
            tail = log.read_text(errors="replace")[-2000:] if log else ""
            raise SessionError(f"{exc}\n--- {log}:\n{tail}") from None
        finally:
            self.close()

    def close(self) -> None:
        self.session.close()
        if isinstance(self.process, FirmwareProcess):
            self.process.stop()
        elif self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def fly_both(stack: Stack) -> tuple[Record, Record]:
    """The same session against the firmware and against the mock, side by side: each
    has its own socket and vehicle, and every figure compared is vehicle time, so
    flying them at once changes none (each vehicle keeps its own pace)."""
    firmware = Flight(stack, "firmware")
    try:
        # created one after the other: the mock's free port cannot be the firmware's
        mock = Flight(stack, "mock")
    except BaseException:
        firmware.close()
        raise
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        mock_run = pool.submit(mock.run)
        try:
            firmware_record = firmware.run()
        except BaseException:
            mock.session.deadline = 0.0  # the mock's session gives up at its next tick
            with contextlib.suppress(SessionError):
                mock_run.result()
            raise
        return firmware_record, mock_run.result()


# --- the differential

# Every difference the mock is allowed to have, with its reason (docs/firmware.md
# "Known differences"). Keys: ("mode", ...), ("ack", label), ("param", name),
# ("firmware-only", msgid), ("mock-only", msgid), ("rate", msgid).
NOT_MODELLED = "a stream the mock does not model; no client of this project reads it"
NOT_MODELLED_IDS = {
    "px4": (4, 24, 29, 36, 42, 49, 76, 83, 85, 87, 105, 111, 132, 141, 230, 241, 331, 12901, 12904),
    "ardupilot": (
        24,
        27,
        29,
        36,
        42,
        49,
        62,
        65,
        111,
        116,
        125,
        129,
        133,
        136,
        137,
        152,
        163,
        164,
        168,
        178,
        193,
        241,
        11030,
    ),
}
PX4_HOLD, PX4_OFFBOARD, PX4_LAND = "0x3040000", "0x60000", "0x6040000"
KNOWN_DIFFERENCES: dict[str, dict[tuple[Any, ...], str]] = {
    "px4": {
        **{("firmware-only", i): NOT_MODELLED for i in NOT_MODELLED_IDS["px4"]},
        ("mock-only", mavlink.MAVLINK_MSG_ID_FUEL_STATUS): (
            "the mock streams the sprayer tank; PX4 SITL has no fuel_tank_status publisher"
        ),
        ("param", "MPC_THR_HOVER"): "airframes: the mock's 34 kg sprayer vs SIH's 1 kg quad",
        (
            "mode",
            "custom_mode",
            (PX4_HOLD, PX4_OFFBOARD, PX4_HOLD, PX4_LAND),
            (PX4_HOLD, PX4_OFFBOARD, PX4_HOLD, PX4_LAND, PX4_OFFBOARD),
        ): (
            "after a landing that followed an offboard-loss failsafe, PX4 v1.16 shows the "
            "user's OFFBOARD again once disarmed; the mock stays in AUTO.LAND"
        ),
    },
    "ardupilot": {
        **{("firmware-only", i): NOT_MODELLED for i in NOT_MODELLED_IDS["ardupilot"]},
        ("firmware-only", mavlink.MAVLINK_MSG_ID_HOME_POSITION): (
            "ArduCopter sends HOME_POSITION by itself when home is set (EKF origin, arming); "
            "the mock's ArduPilot personality only when asked"
        ),
        ("rate", mavlink.MAVLINK_MSG_ID_BATTERY_STATUS): (
            "the mock's sprayer reports its tank as a second (fuel-level) battery monitor: "
            "two BATTERY_STATUS per period; copter.parm has one monitor"
        ),
    },
}


def differences(mock: Record, firmware: Record) -> dict[tuple[str, Any], str]:
    found: dict[tuple[str, Any], str] = {}
    # custom modes and arming separately: which of two changes close together a 1 Hz
    # HEARTBEAT shows first is chance
    for what, index in (("custom_mode", 0), ("armed", 1)):
        a, b = _changes(mock.modes, index), _changes(firmware.modes, index)
        if a != b:
            found[("mode", what, a, b)] = "mock vs firmware sequence"
    for label in sorted(set(mock.acks) | set(firmware.acks)):
        if mock.acks.get(label) != firmware.acks.get(label):
            found[("ack", label)] = (
                f"mock {mock.acks.get(label)} firmware {firmware.acks.get(label)}"
            )
    for name in sorted(set(mock.params) | set(firmware.params)):
        a, b = mock.params.get(name), firmware.params.get(name)
        if a is None or b is None or not math.isclose(a, b, rel_tol=1e-4, abs_tol=1e-6):
            found[("param", name)] = f"mock {a} firmware {b}"
    seen_mock, seen_firmware = set(mock.counts), set(firmware.counts)
    # a firmware sends dozens of streams now and then (a rare STATUS or a late
    # parameter message); what the mock owes are those a client of ours reads
    for msgid in sorted((seen_firmware - seen_mock) & CLIENT_READS):
        found[("firmware-only", msgid)] = _name(msgid)
    for msgid in sorted(seen_mock - seen_firmware):
        found[("mock-only", msgid)] = _name(msgid)
    for msgid in sorted((seen_mock & seen_firmware & CLIENT_READS) - EVENT_IDS):
        a, b = mock.rates_hz.get(msgid, 0.0), firmware.rates_hz.get(msgid, 0.0)
        if max(a, b) < RATE_MIN_HZ:
            continue
        if b == 0.0 or abs(a / b - 1.0) > RATE_TOLERANCE:
            found[("rate", msgid)] = f"{_name(msgid)}: mock {a:.1f} Hz firmware {b:.1f} Hz"
    texts = (mock.failsafe_text_s is not None, firmware.failsafe_text_s is not None)
    if texts[0] != texts[1]:
        found[("failsafe", "STATUSTEXT")] = f"mock {texts[0]} firmware {texts[1]}"
    delay_mock, delay_firmware = mock.failsafe_delay_s, firmware.failsafe_delay_s
    if delay_mock is None or delay_firmware is None:
        found[("failsafe", "missing")] = f"mock {delay_mock} firmware {delay_firmware}"
    elif abs(delay_mock - delay_firmware) > FAILSAFE_TOLERANCE_S:
        found[("failsafe", "timing")] = f"mock {delay_mock:.2f} s firmware {delay_firmware:.2f} s"
    return found


def _changes(modes: list[tuple[int, bool]], index: int) -> tuple[Any, ...]:
    out: list[Any] = []
    for mode in modes:
        value = mode[index]
        if not out or out[-1] != value:
            out.append(value)
    return tuple(hex(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in out)


def _name(msgid: int) -> str:
    cls = mavlink.mavlink_map.get(msgid)
    return cls.msgname if cls is not None else f"#{msgid}"


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mock_matches_the_firmware(autopilot, request):
    request.getfixturevalue(f"{autopilot}_available")
    stack = STACKS[autopilot]
    firmware, mock = fly_both(stack)
    for record in (firmware, mock):
        print(f"\n{record.summary()}")
        print(f"  failsafe delay {record.failsafe_delay_s}")
        rates = ", ".join(f"{_name(k)} {v:.1f}" for k, v in sorted(record.rates_hz.items()))
        print(f"  rates (Hz): {rates}")
    found = differences(mock, firmware)
    known = KNOWN_DIFFERENCES[autopilot]
    for key, detail in found.items():
        print(f"  diff {key!r}: {detail}{'  (known)' if key in known else ''}")
    new = {key: detail for key, detail in found.items() if key not in known}
    assert not new, f"differences not in KNOWN_DIFFERENCES[{autopilot!r}]: {new}"
    for record in (firmware, mock):
        assert record.climbed_m >= CLIMB_TO_M
