"""PX4 ``simulator_mavlink`` HIL bridge: the plant as PX4's physics, in lockstep.

PX4 connects as a TCP client to 4560 + instance. Every physics period the
bridge sends HIL_SENSOR (IMU every period; magnetometer and barometer at
``mag_baro_hz``), HIL_GPS at ``gps_hz`` and then waits for PX4's
HIL_ACTUATOR_CONTROLS before it advances the plant: PX4's lockstep clock is
the ``time_usec`` of these messages, so PX4 runs exactly as fast as the plant.
Motor outputs 0..3 drive the rotors; ``pump_channel`` (function 301, the
offboard actuator set 1 of DO_SET_ACTUATOR) drives the pump.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .airframe import FirmwareAirframe
from .companion import CompanionGate
from .pacing import Pacer, RunPace, phase_speedup

logger = logging.getLogger(__name__)

# HIL_SENSOR fields_updated bits
_IMU_BITS = 0x3F
_MAG_BITS = 0x1C0
_BARO_BITS = 0x200 | 0x800 | 0x1000  # abs pressure, pressure altitude, temperature
_ARMED_FLAG = 128  # HIL_ACTUATOR_CONTROLS mode: MAV_MODE_FLAG_SAFETY_ARMED


@dataclass(frozen=True)
class Px4BridgeSettings:
    instance: int = 0
    imu_hz: float = 250.0
    mag_baro_hz: float = 50.0
    gps_hz: float = 10.0
    pump_channel: int = 4  # controls[4]: PWM_MAIN_FUNC5 = 301 (actuator set 1)
    # sim seconds per wall second at most (None: as fast as PX4 keeps up)
    speedup: float | None = None
    # wall seconds to wait for PX4's actuator answer before stepping on regardless
    actuator_timeout_s: float = 2.0

    @property
    def port(self) -> int:
        return 4560 + self.instance


class Px4HilBridge(RunPace):
    """Serve one PX4 instance; ``run()`` blocks until ``stop()`` or PX4 hangs up."""

    def __init__(self, airframe: FirmwareAirframe, settings: Px4BridgeSettings) -> None:
        super().__init__()
        self.airframe = airframe
        self.settings = settings
        self._mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
        self._mav.robust_parsing = True
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        # set from another thread (stop()) or on a closed connection
        self._stop = threading.Event()
        self.steps = 0
        self.actuator_timeouts = 0
        self.last_controls = np.zeros(16)
        self.armed = False
        # the companion's setpoints hold the plant back (vehicle_mock/firmware/companion.py)
        self.gate: CompanionGate | None = None
        self.armed_once = False
        # ground truth every ``trace_every`` steps: t, position ENU, velocity ENU, q, outputs
        self.trace: list[list[float]] | None = None
        self.trace_every = 5

    def listen(self) -> None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.settings.port))
        listener.listen(1)
        self._listener = listener

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        for sock in (self._conn, self._listener):
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.close()
        self._conn = self._listener = None

    @property
    def sim_time_s(self) -> float:
        return self.airframe.plant.t_s

    def _accept(self, timeout_s: float) -> bool:
        assert self._listener is not None
        self._listener.settimeout(0.5)
        deadline = time.monotonic() + timeout_s
        while not self._stop.is_set() and time.monotonic() < deadline:
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conn = conn
            return True
        return False

    def run(self, accept_timeout_s: float = 60.0, duration_s: float | None = None) -> None:
        if self._listener is None:
            self.listen()
        if not self._accept(accept_timeout_s):
            raise TimeoutError(f"PX4 did not connect to TCP {self.settings.port}")
        logger.info("PX4 connected on TCP %d", self.settings.port)
        s = self.settings
        period = 1.0 / s.imu_hz
        mag_every = max(1, round(s.imu_hz / s.mag_baro_hz))
        gps_every = max(1, round(s.imu_hz / s.gps_hz))
        pacer = Pacer(s.speedup)
        self.wall_started = time.monotonic()
        got_first_answer = False
        conn = self._conn
        assert conn is not None
        while not self._stop.is_set():
            if duration_s is not None and self.sim_time_s >= duration_s:
                break
            # PX4's clock starts at 1 s: zero is "no time yet" to some of its modules
            t_us = round((self.sim_time_s + 1.0) * 1e6)
            self._send_sensors(t_us, self.steps % mag_every == 0)
            if self.steps % gps_every == 0:
                self._send_gps(t_us)
            answered = self._await_actuators(
                t_us, s.actuator_timeout_s if got_first_answer else 0.05
            )
            if answered:
                got_first_answer = True
            elif got_first_answer:
                self.actuator_timeouts += 1
            if self._stop.is_set():
                break
            if self.gate is not None:
                self.gate.wait(self.sim_time_s)
            self.airframe.step(period)
            self.steps += 1
            if self.trace is not None and self.steps % self.trace_every == 0:
                self.trace.append(self.airframe.truth_row())
            pacer.set_speedup(phase_speedup(self.awaiting_companion, self.armed_once, s.speedup))
            pacer.pace(self.sim_time_s)

    # --- wire -------------------------------------------------------------------------
    def _write(self, message: Any) -> None:
        assert self._conn is not None
        self._conn.sendall(message.pack(self._mav))

    def _send_sensors(self, t_us: int, with_mag_baro: bool) -> None:
        state = self.airframe.plant.state
        sensors = self.airframe.sensors
        imu = sensors.imu(state)
        fields = _IMU_BITS
        mag = np.zeros(3)
        pressure = altitude = temperature = 0.0
        if with_mag_baro:
            mag = sensors.mag_frd_gauss(state)
            pressure, altitude, temperature = sensors.baro(state)
            fields |= _MAG_BITS | _BARO_BITS
        a, g = imu.accel_frd_mps2, imu.gyro_frd_radps
        self._write(
            mavlink.MAVLink_hil_sensor_message(
                t_us,
                a[0],
                a[1],
                a[2],
                g[0],
                g[1],
                g[2],
                mag[0],
                mag[1],
                mag[2],
                pressure,
                0.0,
                altitude,
                temperature,
                fields,
                0,
            )
        )

    def _send_gps(self, t_us: int) -> None:
        fix = self.airframe.sensors.gps(self.airframe.plant.state)
        if fix is None:
            return
        vn, ve, vd = fix.velocity_ned_mps
        ground = math.hypot(vn, ve)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0 if ground > 0.2 else 0.0
        self._write(
            mavlink.MAVLink_hil_gps_message(
                t_us,
                3,
                round(fix.lat_deg * 1e7),
                round(fix.lon_deg * 1e7),
                round(fix.alt_amsl_m * 1000),
                round(fix.eph_m * 100),
                round(fix.epv_m * 100),
                round(ground * 100),
                round(vn * 100),
                round(ve * 100),
                round(vd * 100),
                round(cog * 100) % 36000,
                fix.satellites,
                0,
                0,
            )
        )

    def _await_actuators(self, t_us: int, timeout_s: float) -> bool:
        conn = self._conn
        assert conn is not None
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            conn.settimeout(remaining)
            try:
                data = conn.recv(4096)
            except TimeoutError:
                return False
            if not data:
                logger.info("PX4 closed the simulator connection")
                self._stop.set()
                return False
            answered = False
            for message in self._mav.parse_buffer(data) or []:
                if message.get_type() == "HIL_ACTUATOR_CONTROLS":
                    self._apply(message)
                    answered = True
            if answered:
                return True

    def _apply(self, message: Any) -> None:
        controls = np.asarray(message.controls, dtype=float)
        self.last_controls = controls
        self.armed = bool(message.mode & _ARMED_FLAG)
        if self.armed and not self.armed_once:
            self.armed_once = True
            self.mark("armed")
        self.airframe.armed = self.armed
        self.airframe.set_motor_outputs(controls[:4] if self.armed else np.zeros(4))
        self.airframe.set_pump_fraction(controls[self.settings.pump_channel] if self.armed else 0.0)
