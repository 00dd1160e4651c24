"""Tank level from an MQTT topic (aiomqtt), reconnecting with back-off."""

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

logger = logging.getLogger(__name__)

TankCallback = Callable[[float, float, float | None], None]  # (received_s, volume_l, sensor_t)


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
        self.connected = asyncio.Event()
        self.last_error: str | None = None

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
            except aiomqtt.MqttError as exc:
                self.connected.clear()
                self.last_error = str(exc)
                logger.warning("MQTT tank source: %s; retrying in %.1f s", exc, backoff_s)
                await asyncio.sleep(backoff_s)
                backoff_s = min(backoff_s * 2, 5.0)

    def _handle(self, payload: Any) -> None:
        try:
            reading = parse_tank_payload(payload, self.cfg.volume_key, self.cfg.time_key)
        except PayloadError as exc:
            self.bad_payloads += 1
            logger.warning("MQTT tank payload rejected: %s", exc)
            return
        self.received += 1
        self.on_reading(self.clock(), reading.liquid_volume_l, reading.sensor_time_s)
