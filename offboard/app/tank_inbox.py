"""Tank levels as they arrive (FUEL_STATUS or the tank battery over MAVLink, or MQTT),
kept for the next tick: only the profile's own source counts."""

from __future__ import annotations

import asyncio

from offboard.app.tick import TankLevel
from offboard.configuration import ConfigError
from offboard.profile import TankConfig


class TankInbox:
    def __init__(self, source: str) -> None:
        self.source = source
        self._levels: list[TankLevel] = []

    def put(self, stamp_s: float, volume_l: float, source: str) -> None:
        if source == self.source:
            self._levels.append(TankLevel(stamp_s, volume_l, source))

    def take(self) -> list[TankLevel]:
        """Everything since the last tick, oldest first."""
        levels, self._levels = self._levels, []
        return levels

    def latest_l(self) -> float | None:
        """The newest level not yet taken (the pre-flight check waits for one)."""
        return self._levels[-1].volume_l if self._levels else None

    def start_mqtt(self, tank: TankConfig) -> asyncio.Task[None]:
        """Subscribe to the tank's MQTT level topic until the task is cancelled."""
        from offboard.tank.mqtt import MqttTankSource  # aiomqtt only where MQTT is used

        if tank.mqtt is None:
            raise ConfigError("tank.mqtt: tank.source = 'mqtt' needs a [tank.mqtt] table")

        def on_reading(received_s: float, volume_l: float, sensor_t: float | None) -> None:
            self.put(received_s if sensor_t is None else sensor_t, volume_l, "mqtt")

        return asyncio.create_task(MqttTankSource(tank.mqtt, on_reading).run())
