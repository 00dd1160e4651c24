"""ArduPilot SITL JSON physics backend: the plant as ArduCopter's physics, in lockstep.

ArduCopter (``--model JSON:127.0.0.1``) sends one binary servo frame per
physics step to UDP 9002 + 10 * instance: little-endian ``uint16 magic``
(18458: 16 channels, 29569: 32), ``uint16 frame_rate``, ``uint32 frame_count``,
``uint16 pwm[16|32]``. The bridge advances the plant by ``1 / frame_rate`` and
answers, to the address the frame came from, with one JSON line: time, IMU
(specific force and rates, body FRD), NED position and velocity, attitude
quaternion. ArduPilot waits for that answer before its next step, so its
clock is the plant's. GPS, compass and barometer are ArduPilot's own SITL
models fed from this state (SIM_* parameters set their noise).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
import time
from dataclasses import dataclass

import numpy as np

from offboard.frames import quat_enu_flu_to_ned_frd

from .airframe import FirmwareAirframe
from .companion import CompanionGate
from .pacing import Pacer, RunPace, phase_speedup
from .sensors import ned_from_enu

logger = logging.getLogger(__name__)

MAGIC_16 = 18458
MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")


@dataclass(frozen=True)
class ServoFrame:
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def parse_servo_frame(data: bytes) -> ServoFrame | None:
    """The frame in ``data``, or None when it is not one (wrong magic or length)."""
    if len(data) < _HEADER.size:
        return None
    magic, rate, count = _HEADER.unpack_from(data)
    channels = {MAGIC_16: 16, MAGIC_32: 32}.get(magic)
    if channels is None or len(data) != _HEADER.size + 2 * channels:
        return None
    pwm = struct.unpack_from(f"<{channels}H", data, _HEADER.size)
    return ServoFrame(rate, count, pwm)


def pack_servo_frame(frame: ServoFrame) -> bytes:
    """The wire form of ``frame`` (the tests' stand-in for ArduPilot)."""
    magic = MAGIC_16 if len(frame.pwm_us) == 16 else MAGIC_32
    return _HEADER.pack(magic, frame.frame_rate_hz, frame.frame_count) + struct.pack(
        f"<{len(frame.pwm_us)}H", *frame.pwm_us
    )


def motor_output_from_pwm(pwm_us: np.ndarray) -> np.ndarray:
    """MOT_PWM_MIN 1000 .. MOT_PWM_MAX 2000 -> 0..1."""
    output: np.ndarray = np.clip((np.asarray(pwm_us, dtype=float) - 1000.0) / 1000.0, 0.0, 1.0)
    return output


def pump_fraction_from_pwm(pwm_us: int, pwm_min: float = 1100.0, pwm_max: float = 1900.0) -> float:
    """SprayerPump servo (SERVOn_MIN / MAX defaults 1100 / 1900) -> fraction of full flow."""
    if pwm_us <= 0:
        return 0.0
    return float(min(max((pwm_us - pwm_min) / (pwm_max - pwm_min), 0.0), 1.0))


@dataclass(frozen=True)
class ArduPilotBridgeSettings:
    instance: int = 0
    pump_channel: int = 8  # SERVO9_FUNCTION 22 (SprayerPump)
    speedup: float | None = None

    @property
    def port(self) -> int:
        return 9002 + 10 * self.instance


class ArduPilotJsonBridge(RunPace):
    """Serve one ArduCopter instance; ``run()`` blocks until ``stop()``."""

    def __init__(self, airframe: FirmwareAirframe, settings: ArduPilotBridgeSettings) -> None:
        super().__init__()
        self.airframe = airframe
        self.settings = settings
        self._sock: socket.socket | None = None
        self._stop = False
        self.steps = 0
        self.frames = 0
        self.repeated_frames = 0
        self.lost_frames = 0
        self.armed = False
        self.armed_once = False
        # the companion's setpoints hold the plant back (vehicle_mock/firmware/companion.py)
        self.gate: CompanionGate | None = None
        self.trace: list[list[float]] | None = None
        self.trace_every = 8
        self._last_count: int | None = None
        self._last_reply: bytes | None = None
        self._frame_time_s = 0.0
        self._last_pwm: tuple[int, ...] | None = None

    @property
    def sim_time_s(self) -> float:
        return self.airframe.plant.t_s

    def listen(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", self.settings.port))
        self._sock = sock

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
        self._sock = None

    @property
    def actuator_timeouts(self) -> int:
        return self.lost_frames

    def run(self, duration_s: float | None = None, first_frame_timeout_s: float = 60.0) -> None:
        if self._sock is None:
            self.listen()
        sock = self._sock
        assert sock is not None
        pacer = Pacer(self.settings.speedup)
        deadline = time.monotonic() + first_frame_timeout_s
        while not self._stop:
            if duration_s is not None and self.sim_time_s >= duration_s:
                break
            sock.settimeout(0.5)
            try:
                data, peer = sock.recvfrom(512)
            except TimeoutError:
                if self.frames == 0 and time.monotonic() > deadline:
                    raise TimeoutError(
                        f"ArduPilot sent no servo frame to UDP {self.settings.port}"
                    ) from None
                continue
            frame = parse_servo_frame(data)
            if frame is None:
                continue
            if self.wall_started is None:
                self.wall_started = time.monotonic()
                logger.info("ArduPilot connected: %d Hz frames", frame.frame_rate_hz)
            self.frames += 1
            reply = self._handle(frame)
            sock.sendto(reply, peer)
            pacer.set_speedup(
                phase_speedup(self.awaiting_companion, self.armed_once, self.settings.speedup)
            )
            pacer.pace(self.sim_time_s)

    def _handle(self, frame: ServoFrame) -> bytes:
        last = self._last_count
        if last is not None and frame.frame_count == last and self._last_reply is not None:
            self.repeated_frames += 1
            return self._last_reply
        if last is not None and frame.frame_count < last:
            logger.info("ArduPilot restarted (frame count %d after %d)", frame.frame_count, last)
        elif last is not None and frame.frame_count > last + 1:
            self.lost_frames += frame.frame_count - last - 1
        self._last_count = frame.frame_count
        if frame.pwm_us != self._last_pwm:  # outputs change far less often than frames
            self._last_pwm = frame.pwm_us
            pwm = np.asarray(frame.pwm_us, dtype=float)
            outputs = motor_output_from_pwm(pwm[:4])
            self.armed = bool(np.any(pwm[:4] > 1000.0))
            if self.armed and not self.armed_once:
                self.armed_once = True
                self.mark("armed")
            self.airframe.armed = self.armed
            self.airframe.set_motor_outputs(outputs)
            channel = self.settings.pump_channel
            self.airframe.set_pump_fraction(
                pump_fraction_from_pwm(int(pwm[channel])) if channel < len(pwm) else 0.0
            )
        if last is not None:  # the first frame answers the initial state at t = 0
            if self.gate is not None:
                self.gate.wait(self.sim_time_s)
            # frame periods need not be whole physics steps (400 Hz on 1 kHz): aim at the
            # frame's own time so the rounding never accumulates
            self.steps += 1
            self._frame_time_s += 1.0 / max(frame.frame_rate_hz, 1)
            self.airframe.step(self._frame_time_s - self.sim_time_s)
            if self.trace is not None and self.steps % self.trace_every == 0:
                self.trace.append(self.airframe.truth_row())
        reply = self.state_line()
        self._last_reply = reply
        return reply

    def state_line(self) -> bytes:
        state = self.airframe.plant.state
        imu = self.airframe.sensors.imu(state)
        q_ned_frd = quat_enu_flu_to_ned_frd(state.q_body_to_enu)
        g, a = imu.gyro_frd_radps, imu.accel_frd_mps2
        p = ned_from_enu(state.position_enu_m)
        v = ned_from_enu(state.velocity_enu_mps)
        q = q_ned_frd
        # formatted by hand: json.dumps with rounding costs more than the physics step
        line = (
            f'{{"timestamp":{state.t_s:.6f},'
            f'"imu":{{"gyro":[{g[0]:.6f},{g[1]:.6f},{g[2]:.6f}],'
            f'"accel_body":[{a[0]:.5f},{a[1]:.5f},{a[2]:.5f}]}},'
            f'"position":[{p[0]:.4f},{p[1]:.4f},{p[2]:.4f}],'
            f'"velocity":[{v[0]:.4f},{v[1]:.4f},{v[2]:.4f}],'
            f'"quaternion":[{q[0]:.7f},{q[1]:.7f},{q[2]:.7f},{q[3]:.7f}]}}'
        )
        return ("\n" + line + "\n").encode()
