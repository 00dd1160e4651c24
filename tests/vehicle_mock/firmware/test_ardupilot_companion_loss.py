"""Real ArduCopter SITL: when ``offboard`` dies mid-pass, the autopilot holds position.

ArduCopter 4.7-dev SITL flies its own quadrotor physics (``--model quad``);
``offboard`` (its CLI, ``configs/sim-ardupilot-quad``) flies the spray pass in
GUIDED_NOGPS and is killed with SIGKILL on a spray line. An observer on a
second SITL serial port (it sends no HEARTBEAT, so it never counts as a
ground station) watches what the firmware does on its own: with the profile's
companion-loss failsafe (the GCS failsafe keyed to offboard's HEARTBEAT) it
must be in Brake within 1 s, stop within about 5 m from 4 m/s and stay within 2 m for 30 s;
without it, offboard's pre-flight check refuses to fly.

Times are the firmware's (``time_boot_ms``), so ``--speedup`` does not change
what is asserted. The firmware runs at x2 while ``offboard`` runs (it ticks on
the vehicle clock and must keep pace), and as fast as it can (``SIM_SPEEDUP``)
while nothing of ours does: from boot until it has a local position and passes
its pre-arm checks, and over the 45 s watched after the kill. Skipped when the
firmware is absent or when this process is not inside a private network
namespace (SITL binds 0.0.0.0).
"""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink import mavutil

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[3]
PROFILE = REPO / "configs" / "sim-ardupilot-quad.toml"
ENV_VAR = "SPRAYER_ARDUPILOT_SITL"
BUILD = "arducopter-4.7-dev"
INSTANCE = 21
SPEEDUP = 2  # firmware time runs twice as fast; offboard ticks on the vehicle clock
FAST_SPEEDUP = 10  # nothing of ours runs (boot, the watch after the kill): all it can
HOME = "-35.363261,149.165230,584,0"
OFFBOARD_PORT = 14550  # SERIAL0: offboard
OBSERVER_PORT = 14560  # SERIAL1: the test's observer
BRAKE, LOITER, GUIDED_NOGPS = 17, 5, 20
MODE_NAMES = {BRAKE: "BRAKE", LOITER: "LOITER", GUIDED_NOGPS: "GUIDED_NOGPS"}
HOLD_MODES = (BRAKE, LOITER)


def sitl_build() -> Path | None:
    """The SITL build: $SPRAYER_ARDUPILOT_SITL, else ../shared/sitl next to the repo."""
    env = os.environ.get(ENV_VAR)
    root = Path(env) if env else REPO.parent / "shared" / "sitl" / BUILD
    for candidate in (root, root / BUILD):
        if (candidate / "bin" / "arducopter").is_file():
            return candidate
    return None


def isolation_problem() -> str | None:
    """None inside a private network namespace with only loopback (and it up)."""
    with open("/proc/net/dev", encoding="ascii") as handle:
        names = [line.split(":", 1)[0].strip() for line in handle.read().splitlines()[2:]]
    if names != ["lo"]:
        return (
            "ArduPilot SITL binds 0.0.0.0: run inside a private network namespace "
            f"(unshare -n, ip link set lo up); interfaces here: {', '.join(names)}"
        )
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", 0))
        except OSError:
            return "loopback is down in this network namespace (ip link set lo up)"
    return None


@dataclass
class Sample:
    t_s: float  # firmware time
    north_m: float
    east_m: float
    speed_mps: float


@dataclass
class Observer:
    """What the firmware reports on its own serial port: positions, modes, messages."""

    conn: mavutil.mavfile
    t_s: float = 0.0
    mode: int | None = None
    armed: bool = False
    prearm_ok: bool = False
    track: list[Sample] = field(default_factory=list)
    modes: list[tuple[float, int, bool]] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)

    def request_streams(self) -> None:
        # LOCAL_POSITION_NED, HEARTBEAT, SYS_STATUS
        for message_id, hz in ((32, 20.0), (0, 10.0), (1, 2.0)):
            self.conn.mav.command_long_send(1, 1, 511, 0, message_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def pump(self, timeout_s: float = 0.1) -> None:
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            self._handle(msg)
            msg = self.conn.recv_match(blocking=False)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.t_s = max(self.t_s, msg.time_boot_ms / 1000.0)
            self.track.append(Sample(self.t_s, msg.x, msg.y, math.hypot(msg.vx, msg.vy)))
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.autopilot == 3:
            mode, armed = int(msg.custom_mode), bool(msg.base_mode & 128)
            if (mode, armed) != (self.mode, self.armed):
                self.modes.append((self.t_s, mode, armed))
            self.mode, self.armed = mode, armed
        elif kind == "STATUSTEXT":
            self.texts.append((self.t_s, str(msg.text)))
        elif kind == "SYS_STATUS":
            prearm = mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
            self.prearm_ok = bool(msg.onboard_control_sensors_health & prearm)
        elif kind == "PARAM_VALUE":
            self.params[str(msg.param_id).rstrip("\x00")] = float(msg.param_value)

    def wait(self, what, timeout_s: float, describe: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not what():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {describe}; {self.summary()}")
            self.pump()

    def set_param(self, name: str, value: float) -> None:
        for _ in range(10):
            self.params.pop(name, None)
            self.conn.mav.param_set_send(1, 1, name.encode(), value, 9)  # REAL32
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and name not in self.params:
                self.pump(0.05)
            if name in self.params and abs(self.params[name] - value) < 1e-3:
                return
        raise AssertionError(f"{name} = {value} not confirmed by the firmware")

    def summary(self) -> str:
        last = self.track[-1] if self.track else None
        return (
            f"firmware t {self.t_s:.1f} s, mode {self.mode}, armed {self.armed}, "
            f"last sample {last}, modes {self.modes[-5:]}, texts {self.texts[-5:]}"
        )


@dataclass
class Sitl:
    process: subprocess.Popen
    observer: Observer
    workdir: Path


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    build = sitl_build()
    if build is None:
        pytest.skip(
            f"no ArduCopter SITL firmware ({BUILD}): set {ENV_VAR} or put it in "
            f"{REPO.parent / 'shared' / 'sitl'}"
        )
    problem = isolation_problem()
    if problem is not None:
        pytest.skip(problem)
    workdir = tmp_path_factory.mktemp("arducopter")
    argv = [
        str(build / "bin" / "arducopter"),
        "--model",
        "quad",
        "--speedup",
        str(FAST_SPEEDUP),
        "--defaults",
        str(build / "defaults" / "copter.parm"),
        f"-I{INSTANCE}",
        "--home",
        HOME,
        "--serial0",
        f"udpclient:127.0.0.1:{OFFBOARD_PORT}",
        "--serial1",
        f"udpclient:127.0.0.1:{OBSERVER_PORT}",
    ]
    with open(workdir / "arducopter.log", "wb") as log:
        process = subprocess.Popen(
            argv, cwd=workdir, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT
        )
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{OBSERVER_PORT}", source_system=250, source_component=190
    )
    observer = Observer(conn)
    try:
        if conn.wait_heartbeat(timeout=30) is None:
            pytest.fail(f"no HEARTBEAT from SITL; see {workdir / 'arducopter.log'}")
        observer.request_streams()
        # boot, EKF and GPS settling at full speed; offboard meets at x2 a vehicle with
        # what its pre-flight waits for: a local position and pre-arm checks passing
        observer.wait(
            lambda: observer.prearm_ok and bool(observer.track),
            120.0,
            "a local position and the pre-arm checks to pass",
        )
        observer.set_param("SIM_SPEEDUP", SPEEDUP)
        yield Sitl(process, observer, workdir)
    finally:
        conn.close()
        process.terminate()
        try:
            process.wait(5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def start_offboard(profile: Path, workdir: Path, *extra: str) -> subprocess.Popen:
    argv = [
        sys.executable,
        "-m",
        "offboard.cli",
        "--connect",
        f"udpin:127.0.0.1:{OFFBOARD_PORT}",
        "--profile",
        str(profile),
        "--clock",
        "vehicle" if SPEEDUP > 1 else "wall",
        "--record-dir",
        str(workdir / "records"),
        "--quiet",
        "--verbose",
        *extra,
    ]
    log = open(workdir / "offboard.log", "w")  # noqa: SIM115 - the child writes it
    return subprocess.Popen(argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, text=True)


def offboard_output(workdir: Path) -> str:
    return (workdir / "offboard.log").read_text()[-4000:]


def test_offboard_refuses_a_vehicle_without_the_companion_failsafe(sitl, tmp_path):
    """The firmware's defaults (no GCS failsafe) leave the vehicle drifting when offboard
    dies: a profile that may not set the failsafe is refused before arming."""
    observer = sitl.observer
    for name, default in (("MAV_GCS_SYSID", 255), ("FS_GCS_ENABLE", 0), ("FS_GCS_TIMEOUT", 5)):
        observer.set_param(name, default)
    text = PROFILE.read_text().replace(
        "set_companion_failsafe = true", "set_companion_failsafe = false"
    )
    assert "set_companion_failsafe = false" in text
    text = text.replace('"gains/', f'"{REPO / "configs" / "gains"}/')
    profile = tmp_path / "sim-ardupilot-quad-unconfigured.toml"
    profile.write_text(text)

    offboard = start_offboard(profile, tmp_path, "--dry-run")
    try:
        deadline = time.monotonic() + 150.0 / SPEEDUP
        while offboard.poll() is None and time.monotonic() < deadline:
            observer.pump()
    finally:
        if offboard.poll() is None:
            offboard.kill()
        offboard.wait()
    output = offboard_output(tmp_path)
    assert offboard.returncode == 3, output
    refusal = next(line for line in output.splitlines() if line.startswith("offboard: refused"))
    assert "FS_GCS_ENABLE: 0" in refusal, refusal
    assert "MAV_GCS_SYSID: 255" in refusal, refusal
    assert not observer.armed


def test_killed_offboard_ends_in_brake_held_by_the_autopilot(sitl, tmp_path):
    """SIGKILL on a spray line at a sprayer's 4 m/s: Brake within 1 s, stopped within
    about 5 m of where offboard died (the field guide's FS_GCS_TIMEOUT 0.5 s and
    PSC_JERK_XY 20), and within 2 m of that stop for the next 30 s (firmware time)."""
    observer = sitl.observer
    pass_speed = 4.0
    text = PROFILE.read_text()
    assert "companion_loss_timeout_s = 0.5" in text
    text, count = re.subn(r"(?m)^speed_mps = .*$", f"speed_mps = {pass_speed}", text)
    assert count == 1
    text = text.replace('"gains/', f'"{REPO / "configs" / "gains"}/')
    profile = tmp_path / "sim-ardupilot-quad-4mps.toml"
    profile.write_text(text)
    # the field guide's brake jerk: Brake's stop from 4 m/s is jerk-limited (the default
    # 5 m/s^3 stopped this quad 10.5 m on)
    observer.set_param("PSC_JERK_XY", 20.0)
    offboard = start_offboard(profile, tmp_path)
    try:

        def on_a_spray_line() -> bool:
            if offboard.poll() is not None:
                raise AssertionError(f"offboard ended first:\n{offboard_output(tmp_path)}")
            if not observer.track or observer.mode != GUIDED_NOGPS or not observer.armed:
                return False
            s = observer.track[-1]
            # the field: 30 m east x 10 m north of the start, lines along east
            in_field = 3.0 < s.east_m < 27.0 and 0.0 < s.north_m < 10.0
            return in_field and s.speed_mps > 0.85 * pass_speed

        observer.wait(on_a_spray_line, 200.0 / SPEEDUP + 30.0, "offboard on a spray line")
    finally:
        offboard.send_signal(signal.SIGKILL)
        offboard.wait()
    died = observer.track[-1]
    t_kill = died.t_s
    observer.set_param("SIM_SPEEDUP", FAST_SPEEDUP)  # only the firmware from here on

    def held_for_30_s_after_stopping() -> bool:
        return observer.t_s >= t_kill + 45.0

    try:
        observer.wait(held_for_30_s_after_stopping, 60.0 / SPEEDUP + 30.0, "45 s after the kill")
    finally:
        observer.set_param("SIM_SPEEDUP", SPEEDUP)

    hold = next(
        ((t, mode) for t, mode, armed in observer.modes if t >= t_kill and mode in HOLD_MODES),
        None,
    )
    assert hold is not None, f"no position hold after the kill; {observer.summary()}"
    t_hold = hold[0]
    after = [s for s in observer.track if s.t_s >= t_hold]
    stop = next((s for s in after if s.speed_mps < 0.2), None)
    assert stop is not None, observer.summary()
    stopped_m = math.hypot(stop.north_m - died.north_m, stop.east_m - died.east_m)
    window = [s for s in after if stop.t_s <= s.t_s <= stop.t_s + 30.0]
    drift_m = max(math.hypot(s.north_m - stop.north_m, s.east_m - stop.east_m) for s in window)
    print(
        f"\nkilled at {died.speed_mps:.2f} m/s; {MODE_NAMES[hold[1]]} after "
        f"{t_hold - t_kill:.2f} s; stopped {stop.t_s - t_kill:.2f} s after the kill, "
        f"{stopped_m:.2f} m from where offboard died; drift over 30 s {drift_m:.2f} m"
    )
    assert t_hold - t_kill <= 1.0
    assert stopped_m <= 6.0
    assert window[-1].t_s - stop.t_s >= 29.0  # the whole 30 s were observed
    assert drift_m <= 2.0
    later_modes = [mode for t, mode, armed in observer.modes if t > t_hold]
    assert all(mode in HOLD_MODES for mode in later_modes), observer.modes
    assert observer.armed and observer.mode in HOLD_MODES
