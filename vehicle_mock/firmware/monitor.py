"""Watch a firmware's own MAVLink output until it is ready to be flown.

Ready means what a pilot would wait for: a home position, the pre-arm checks
passing (SYS_STATUS ``MAV_SYS_STATUS_PREARM_CHECK`` healthy) and a local
position estimate, then ``settle_s`` more so the estimator's height has
converged before a companion takes its start point. It also records the
references a geofence depends on (home altitude, GPS altitude, local height
at boot) so a disagreement between them shows in the log, not as a fence trip.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil

PREARM_BIT = 0x10000000


@dataclass
class BootReport:
    home_alt_m: float | None = None
    gps_alt_m: float | None = None
    local_z_up_m: float | None = None
    prearm_ok: bool = False
    local_position: bool = False
    texts: list[str] = field(default_factory=list)

    def summary(self) -> str:
        def fmt(v: float | None) -> str:
            return "?" if v is None else f"{v:.2f} m"

        return (
            f"home alt {fmt(self.home_alt_m)}, GPS alt {fmt(self.gps_alt_m)}, "
            f"local height {fmt(self.local_z_up_m)}"
        )


class ReadinessMonitor:
    """A daemon thread on ``url``; ``wait_ready()`` blocks until ready or timeout."""

    def __init__(
        self,
        url: str,
        autopilot: str,
        settle_s: float = 2.0,
        sim_time: Callable[[], float] | None = None,
    ) -> None:
        self.autopilot = autopilot
        self.settle_s = settle_s
        self.report = BootReport()
        self._sim_time = sim_time or time.monotonic
        self._conn = mavutil.mavlink_connection(url, source_system=245, source_component=190)
        self._ready = threading.Event()
        self._stop = False
        self._ready_candidate_t: float | None = None
        self._last_request = 0.0
        self._thread = threading.Thread(target=self._run, name="firmware-monitor", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop = True
        self._thread.join(timeout=2.0)
        with contextlib.suppress(OSError):
            self._conn.close()

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET on the monitor's link (once ready: its thread no longer uses it)."""
        conn = self._conn
        if conn.target_system:
            conn.mav.param_set_send(
                conn.target_system,
                1,
                name.encode(),
                float(value),
                9,  # MAV_PARAM_TYPE_REAL32
            )

    def wait_ready(self, timeout_s: float) -> bool:
        return self._ready.wait(timeout_s)

    @property
    def ready(self) -> bool:
        return self._ready.is_set()

    def _request_streams(self) -> None:
        now = time.monotonic()
        if now - self._last_request < 1.0 or self._conn.target_system == 0:
            return
        self._last_request = now
        mav = self._conn.mav
        target = self._conn.target_system
        for msg_id, hz in ((1, 2.0), (33, 5.0), (32, 5.0), (242, 1.0), (24, 2.0)):
            mav.command_long_send(target, 1, 511, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
        if self.autopilot == "px4":
            mav.command_long_send(target, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)

    def _run(self) -> None:
        report = self.report
        while not self._stop and not self._ready.is_set():
            msg = self._conn.recv_match(blocking=True, timeout=0.2)
            if not report.local_position or report.home_alt_m is None:
                self._request_streams()
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "HOME_POSITION":
                report.home_alt_m = msg.altitude / 1000.0
            elif kind == "GPS_RAW_INT" and msg.fix_type >= 3:
                report.gps_alt_m = msg.alt / 1000.0
            elif kind == "LOCAL_POSITION_NED":
                report.local_position = True
                report.local_z_up_m = -msg.z
            elif kind == "SYS_STATUS":
                report.prearm_ok = bool(msg.onboard_control_sensors_health & PREARM_BIT)
            elif kind == "STATUSTEXT":
                report.texts.append(msg.text)
            candidate = report.prearm_ok and report.local_position and report.home_alt_m is not None
            if not candidate:
                self._ready_candidate_t = None
                continue
            now = self._sim_time()
            if self._ready_candidate_t is None:
                self._ready_candidate_t = now
            elif now - self._ready_candidate_t >= self.settle_s:
                self._ready.set()
        # ready: nothing more is read. Parsing the firmware's ground-station stream
        # (hundreds of frames a second) for the rest of the run cost the bridge's
        # process a share of its CPU; unread datagrams are dropped by the kernel
        # once the socket's buffer is full, and the firmware does not notice.
