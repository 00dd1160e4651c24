"""Tank level from an MQTT topic (aiomqtt), reconnecting with back-off.

The source never dies of its input: every rejected payload and every exception
(inside the client or our handling) is counted, warned about at a bounded rate,
and the subscription goes on. Sensor timestamps must keep a steady offset to our
clock (within ``CLOCK_WINDOW_S``): one reading stamped far in the future cannot
make every later one look stale.
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import urlparse

import aiomqtt

from offboard.profile import MqttConfig
from offboard.tank.payload import PayloadError, parse_tank_payload
from offboard.throttled_log import ThrottledWarning

logger = logging.getLogger(__name__)

TankCallback = Callable[[float, float, float | None], None]  # (received_s, volume_l, sensor_t)
# a sensor clock may drift against ours, not jump: readings off the running offset by more
# than this are rejected; this many in a row in agreement mean the sensor clock was reset
CLOCK_WINDOW_S = 60.0
CLOCK_RESET_AFTER = 5


def broker_address(url: str) -> tuple[str, int, bool]:
    parsed = urlparse(url)
    tls = parsed.scheme == "mqtts"
    return parsed.hostname or "127.0.0.1", parsed.port or (8883 if tls else 1883), tls


class MqttTankSource:
    """Subscribes to the tank topic and calls ``on_reading`` for every valid payload."""

    def __init__(
        self, cfg: MqttConfig, on_reading: TankCallback, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.cfg = cfg
        self.on_reading = on_reading
        self.clock = clock
        self.received = 0
        self.bad_payloads = 0
        self.implausible_times = 0
        self.errors = 0  # exceptions survived (client or handling)
        self.connected = asyncio.Event()
        self.last_error: str | None = None
        self._warn = ThrottledWarning(logger)
        self._clock_offset_s: float | None = None
        self._off_window: list[float] = []

    def _password(self) -> str | None:
        if self.cfg.password_env is None:
            return None
        return os.environ.get(self.cfg.password_env)

    async def run(self) -> None:
        host, port, tls = broker_address(self.cfg.broker_url)
        backoff_s = 0.5
        while True:
            try:
                async with aiomqtt.Client(
                    host,
                    port,
                    username=self.cfg.username,
                    password=self._password(),
                    identifier=self.cfg.client_id,
                    keepalive=self.cfg.keepalive_s,
                    tls_params=aiomqtt.TLSParameters() if tls else None,
                ) as client:
                    await client.subscribe(self.cfg.topic, qos=self.cfg.qos)
                    self.connected.set()
                    backoff_s = 0.5
                    async for message in client.messages:
                        self._handle(message.payload)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # MqttError, or anything else: keep the source alive
                self.connected.clear()
                self.last_error = str(exc)[:200]
                if not isinstance(exc, aiomqtt.MqttError):
                    self.errors += 1
                self._warn.warn(
                    "MQTT tank source: %s; retrying in %.1f s", self.last_error, backoff_s
                )
                await asyncio.sleep(backoff_s)
                backoff_s = min(backoff_s * 2, 5.0)

    def _handle(self, payload: Any) -> None:
        try:
            reading = parse_tank_payload(payload, self.cfg.volume_key, self.cfg.time_key)
        except PayloadError as exc:
            self.bad_payloads += 1
            self._warn.warn("MQTT tank payload rejected: %s", exc)
            return
        except Exception as exc:  # a parser bug must not end the source
            self.errors += 1
            self.bad_payloads += 1
            self._warn.warn("MQTT tank payload failed: %s: %s", type(exc).__name__, exc)
            return
        received_s = self.clock()
        if reading.sensor_time_s is not None and not self._plausible(
            reading.sensor_time_s, received_s
        ):
            self.implausible_times += 1
            self.bad_payloads += 1
            self._warn.warn(
                "MQTT tank reading at t=%.6g s is off the sensor's clock", reading.sensor_time_s
            )
            return
        self.received += 1
        try:
            self.on_reading(received_s, reading.liquid_volume_l, reading.sensor_time_s)
        except Exception as exc:
            self.errors += 1
            self._warn.warn("MQTT tank reading not taken: %s: %s", type(exc).__name__, exc)

    def _plausible(self, sensor_t: float, received_s: float) -> bool:
        offset = sensor_t - received_s
        if self._clock_offset_s is None:
            self._clock_offset_s = offset
            return True
        if abs(offset - self._clock_offset_s) <= CLOCK_WINDOW_S:
            self._clock_offset_s = offset  # follow slow drift
            self._off_window.clear()
            return True
        # off the clock: a new clock only if several readings agree on it
        self._off_window = [o for o in self._off_window if abs(o - offset) <= CLOCK_WINDOW_S]
        self._off_window.append(offset)
        if len(self._off_window) >= CLOCK_RESET_AFTER:
            self._clock_offset_s = offset
            self._off_window.clear()
            return True
        return False
