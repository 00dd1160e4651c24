"""The tank level sensor of the firmware flights: its readings, and its way to offboard
through a real mosquitto."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.profile import MqttConfig
from offboard.tank.mqtt import MqttTankSource
from vehicle_mock.firmware.broker import Broker, mosquitto_path
from vehicle_mock.firmware.level_sensor import (
    LevelSensorModel,
    LevelSensorSpec,
    MqttLevelPublisher,
    TankLevelSensor,
)

STEP_S = 0.004  # the PX4 bridge's physics period


def _fly(model: LevelSensorModel, volume, duration_s: float) -> list[tuple[float, float]]:
    out = []
    for k in range(round(duration_s / STEP_S)):
        t = k * STEP_S
        reading = model.sample(t, volume(t))
        if reading is not None:
            out.append((t, reading))
    return out


def test_readings_come_at_the_rate_with_the_noise_and_resolution_asked():
    spec = LevelSensorSpec(rate_hz=10.0, noise_l=0.1, resolution_l=0.05, dropouts_per_min=0.0)
    readings = _fly(LevelSensorModel(spec, seed=3), lambda t: 8.0, 60.0)
    assert len(readings) == pytest.approx(600, abs=2)
    values = np.array([v for _, v in readings])
    assert values.mean() == pytest.approx(8.0, abs=0.02)
    assert values.std() == pytest.approx(0.1, rel=0.15)
    steps = values / 0.05
    assert np.allclose(steps, np.round(steps), atol=1e-6)  # on the ADC's grid


def test_a_dump_shows_after_the_float_settles_and_dropouts_silence_it():
    spec = LevelSensorSpec(noise_l=0.0, resolution_l=0.0, dropouts_per_min=0.0)
    readings = _fly(LevelSensorModel(spec), lambda t: 10.0 if t < 5.0 else 6.0, 7.0)
    after = [(t, v) for t, v in readings if t >= 5.0]
    # a first-order float: 1 - e^(-t/tau) of the step, all of it a second later
    t1, v1 = next((t, v) for t, v in after if t >= 5.0 + spec.time_constant_s)
    expected = 4.0 * (1 - math.exp(-(t1 - 5.0) / spec.time_constant_s))
    assert 10.0 - v1 == pytest.approx(expected, abs=0.15)
    assert after[-1][1] == pytest.approx(6.0, abs=0.01)
    # dropouts: silent stretches of the configured length, about as often as asked
    spec = LevelSensorSpec(dropouts_per_min=6.0, dropout_s=(0.5, 1.0))
    model = LevelSensorModel(spec, seed=1)
    times = np.array([t for t, _ in _fly(model, lambda t: 8.0, 600.0)])
    gaps = np.diff(times)
    long_gaps = gaps[gaps > 0.3]
    assert 30 <= long_gaps.size <= 90  # 60 expected in 10 minutes
    assert long_gaps.max() <= 1.0 + 0.2
    assert model.dropped > 0


@pytest.mark.skipif(mosquitto_path() is None, reason="mosquitto is not installed")
async def test_the_sensor_reaches_offboard_through_mosquitto(tmp_path: Path):
    broker = Broker(tmp_path)
    url = broker.start()
    publisher = MqttLevelPublisher(url)
    sensor = TankLevelSensor(
        LevelSensorModel(LevelSensorSpec(dropouts_per_min=0.0), seed=2), publisher
    )
    got: list[float] = []
    source = MqttTankSource(
        MqttConfig(broker_url=url, qos=0), lambda _r, volume, _t: got.append(volume)
    )
    task = asyncio.create_task(source.run())
    try:
        await asyncio.wait_for(source.connected.wait(), 10)
        t = 0.0
        for _ in range(200):  # 40 readings at 10 Hz of plant time over a few wall seconds
            for _ in range(25):
                sensor.on_step(t, 12.0)
                t += STEP_S
            await asyncio.sleep(0.01)
            if len(got) >= 20:
                break
        assert len(got) >= 20, (got, sensor.stats())
        assert np.mean(got) == pytest.approx(12.0, abs=0.1)
        assert source.bad_payloads == 0 and source.implausible_times == 0
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        sensor.close()
        broker.stop()
