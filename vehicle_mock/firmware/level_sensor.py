"""The sprayer's tank level sensor on the companion's network, publishing over MQTT.

A float or hydrostatic pressure sensor in the tank, read by a small board on
the companion's network that publishes JSON to the broker offboard subscribes
to (``offboard/tank/mqtt.py``): ``{"liquid_volume_l": 8.21, "t": 1712.503}``.

:class:`LevelSensorModel` (pure) is what the sensor reads of the plant's
liquid volume, sampled at ``rate_hz`` of plant time: the float's damping (a
first-order lag), white noise, the resolution of its ADC, and dropouts (the
board misses readings for a while: a loose connector, a Wi-Fi hiccup), which
start at random and last ``dropout_s``. :class:`MqttLevelPublisher` sends the
readings to a real broker from paho-mqtt's network thread; ``t`` is the
sensor's own clock (this machine's monotonic clock, as a sensor board keeps
wall time, not the simulation's).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlparse

import numpy as np

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class LevelSensorSpec:
    rate_hz: float = 10.0
    noise_l: float = 0.08  # 1 sigma, white
    resolution_l: float = 0.05  # ADC step
    time_constant_s: float = 0.15  # the float's damping of the sloshing surface
    dropouts_per_min: float = 1.0  # outages starting per minute of plant time
    dropout_s: tuple[float, float] = (0.3, 1.0)  # each outage lasts within this

    def __post_init__(self) -> None:
        if not self.rate_hz > 0 or self.noise_l < 0 or self.resolution_l < 0:
            raise ValueError("level sensor: rate_hz > 0, noise_l and resolution_l >= 0")
        if self.time_constant_s < 0 or self.dropouts_per_min < 0:
            raise ValueError("level sensor: time_constant_s and dropouts_per_min >= 0")
        low, high = self.dropout_s
        if not 0 <= low <= high:
            raise ValueError("level sensor: dropout_s is (shortest, longest), 0 <= shortest")


class LevelSensorModel:
    """``sample(t_s, volume_l)`` every plant step; returns a reading when one is due."""

    def __init__(self, spec: LevelSensorSpec | None = None, seed: int = 0) -> None:
        self.spec = spec or LevelSensorSpec()
        self._rng = np.random.default_rng(seed)
        self._next_t_s: float | None = None
        self._filtered_l: float | None = None
        self._last_t_s: float | None = None
        self._silent_until_s = -math.inf
        self.readings = 0
        self.dropped = 0

    def sample(self, t_s: float, volume_l: float) -> float | None:
        spec = self.spec
        if self._filtered_l is None or self._last_t_s is None:
            self._filtered_l = float(volume_l)
        else:
            dt = max(t_s - self._last_t_s, 0.0)
            alpha = 1.0 if spec.time_constant_s <= 0 else 1.0 - math.exp(-dt / spec.time_constant_s)
            self._filtered_l += alpha * (float(volume_l) - self._filtered_l)
        self._last_t_s = t_s
        if self._next_t_s is None:
            self._next_t_s = t_s
        if t_s < self._next_t_s:
            return None
        period = 1.0 / spec.rate_hz
        self._next_t_s += period * max(1, math.floor((t_s - self._next_t_s) / period) + 1)
        if t_s < self._silent_until_s:
            self.dropped += 1
            return None
        if self._rng.random() < spec.dropouts_per_min / 60.0 * period:
            self._silent_until_s = t_s + float(self._rng.uniform(*spec.dropout_s))
            self.dropped += 1
            return None
        value = self._filtered_l + float(self._rng.normal(0.0, spec.noise_l))
        if spec.resolution_l > 0:
            value = round(value / spec.resolution_l) * spec.resolution_l
        self.readings += 1
        return max(value, 0.0)


class MqttLevelPublisher:
    """Publish readings to ``broker_url`` (``mqtt://host:port``) on ``topic``, QoS 0."""

    def __init__(
        self, broker_url: str, topic: str = "sprayer/tank", client_id: str = "tank-level"
    ) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        parsed = urlparse(broker_url)
        if parsed.scheme != "mqtt" or not parsed.hostname:
            raise ValueError(f"level sensor: expected mqtt://host:port, got {broker_url!r}")
        self.topic = topic
        self.published = 0
        self._client: Any = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=client_id)
        # connect in the background: the broker may come up after us, and a lost
        # connection is retried by paho's loop
        self._client.connect_async(parsed.hostname, parsed.port or 1883, keepalive=10)
        self._client.loop_start()

    def publish(self, volume_l: float) -> None:
        payload = json.dumps({"liquid_volume_l": round(volume_l, 3), "t": time.monotonic()})
        info = self._client.publish(self.topic, payload, qos=0)
        if info.rc == 0:
            self.published += 1

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._client.loop_stop()
            self._client.disconnect()


class TankLevelSensor:
    """The model feeding the publisher: ``on_step(t_s, volume_l)`` from the bridge's loop."""

    def __init__(self, model: LevelSensorModel, publisher: MqttLevelPublisher) -> None:
        self.model = model
        self.publisher = publisher

    def on_step(self, t_s: float, volume_l: float) -> None:
        reading = self.model.sample(t_s, volume_l)
        if reading is not None:
            self.publisher.publish(reading)

    def stats(self) -> dict[str, int]:
        return {
            "readings": self.model.readings,
            "dropped": self.model.dropped,
            "published": self.publisher.published,
        }

    def close(self) -> None:
        self.publisher.close()
