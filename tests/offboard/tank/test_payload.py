"""The MQTT tank payload."""

from __future__ import annotations

import pytest

from offboard.tank import PayloadError, format_tank_payload, parse_tank_payload


def test_tank_payload_round_trip_and_errors():
    reading = parse_tank_payload(format_tank_payload(8.2, 1712.5))
    assert (reading.liquid_volume_l, reading.sensor_time_s) == (8.2, 1712.5)
    assert parse_tank_payload(b'{"liquid_volume_l": 3, "extra": "x"}').sensor_time_s is None
    for raw in (
        b"nope",
        b"[1, 2]",
        b'{"t": 1}',
        b'{"liquid_volume_l": "full"}',
        b'{"liquid_volume_l": true}',
    ):
        with pytest.raises(PayloadError):
            parse_tank_payload(raw)
