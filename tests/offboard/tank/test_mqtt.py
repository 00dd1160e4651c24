"""Tank level over a real MQTT broker into the mass estimator."""

from __future__ import annotations

import asyncio
import math

import aiomqtt
import pytest

from offboard.estimation import LPM_TO_LPS, TankEstimatorConfig, TankFault, TankMassEstimator
from offboard.profile import MqttConfig
from offboard.tank import format_tank_payload
from offboard.tank.mqtt import MqttTankSource, broker_address

FLOW_LPM = 6.0
PERIOD_S = 0.5


async def wait_until(predicate, timeout_s=10.0):
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.01)


async def run_source(broker_url, readings, extra_payloads=()):
    cfg = MqttConfig(broker_url=broker_url, topic="sprayer/test/tank", client_id="offboard-test")
    received: list[tuple[float, float | None]] = []
    source = MqttTankSource(cfg, lambda _now, volume, t: received.append((volume, t)))
    task = asyncio.create_task(source.run())
    try:
        await asyncio.wait_for(source.connected.wait(), 10.0)
        host, port, _ = broker_address(broker_url)
        async with aiomqtt.Client(host, port, identifier="tank-sensor") as sensor:
            for payload in extra_payloads:
                await sensor.publish(cfg.topic, payload, qos=1)
            for t, volume in readings:
                await sensor.publish(cfg.topic, format_tank_payload(volume, t), qos=1)
        await wait_until(lambda: len(received) == len(readings))
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    return received, source


def drain(t_s: float, start_l: float = 16.0) -> float:
    # the pump has reached its flow; the true flow is 8 % above the model's
    return max(start_l - 1.08 * FLOW_LPM * LPM_TO_LPS * t_s, 0.0)


def fuse(received, reading_at=None):
    est = TankMassEstimator(
        TankEstimatorConfig(capacity_l=16.0, dry_mass_kg=18.0, pump_time_constant_s=1e-3)
    )
    last_t = 0.0
    errors = []
    for volume, t in received:
        steps = max(round((t - last_t) / 0.01), 0)
        for _ in range(steps):
            est.predict(0.01, FLOW_LPM)
        last_t = t
        est.update_level(t, volume, "mqtt")
        errors.append(est.estimate.liquid_volume_l - drain(t))
    return est, errors


async def test_mqtt_tank_level_feeds_the_estimator(mosquitto_broker):
    readings = [(k * PERIOD_S, drain(k * PERIOD_S) + 0.1 * math.sin(7.0 * k)) for k in range(60)]
    received, source = await run_source(
        mosquitto_broker, readings, extra_payloads=[b"garbage", b'{"liquid_volume_l": "x"}']
    )
    assert [v for v, _ in received] == pytest.approx([v for _, v in readings], abs=1e-4)
    assert source.bad_payloads == 2
    est, errors = fuse(received)
    assert est.estimate.healthy
    assert max(abs(e) for e in errors[5:]) < 0.25
    assert est.estimate.liquid_mass_rate_kgps == pytest.approx(
        -1.08 * FLOW_LPM * LPM_TO_LPS, rel=0.1
    )


async def test_frozen_mqtt_sensor_is_caught(mosquitto_broker):
    frozen_after_s = 10.0
    readings = [(k * PERIOD_S, drain(min(k * PERIOD_S, frozen_after_s))) for k in range(50)]
    received, _ = await run_source(mosquitto_broker, readings)
    est, errors = fuse(received)
    assert est.estimate.fault is TankFault.STUCK
    assert abs(errors[-1]) < 0.4  # the model carries on while the sensor is frozen
