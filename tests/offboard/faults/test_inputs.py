"""Every input is bounded: tank payloads, the MQTT source, profiles, the MAVLink endpoint.

Hand-picked hostile cases, then property-based ones (hypothesis): nothing escapes but
the one documented error, and every rejection is counted.
"""

from __future__ import annotations

import copy
import logging
import math
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from offboard.configuration import ConfigError, validate_config
from offboard.mavlink import MavlinkEndpoint, mavlink_dialect, new_mavlink
from offboard.profile import MqttConfig, Profile, load_profile
from offboard.tank import PayloadError, TankPayload, parse_tank_payload
from offboard.tank.mqtt import MqttTankSource
from tests.offboard.mock_harness import REPO

SIM_PX4 = REPO / "configs" / "sim-px4.toml"
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --- tank payloads --------------------------------------------------------------------


@pytest.mark.parametrize(
    "raw",
    [
        b'{"liquid_volume_l": ' + b"9" * 400 + b"}",
        b'{"liquid_volume_l": ' + b"9" * 5000 + b"}",
        b"[" * 100_000,
        b'{"liquid_volume_l": NaN}',
        b'{"liquid_volume_l": Infinity}',
        b'{"liquid_volume_l": 1e400}',
        b'{"liquid_volume_l": 3.0, "t": 1e300}',
        b'{"liquid_volume_l": 3.0, "t": -5}',
        b'{"liquid_volume_l": 3.0, "pad": "' + b"x" * 5000 + b'"}',
        b'{"a": [[[[[[[[[[1]]]]]]]]]], "liquid_volume_l": 1}',
        b"\xff\xfe\x00",
        b"",
    ],
)
def test_hostile_payloads_are_rejected_with_a_payload_error(raw):
    with pytest.raises(PayloadError):
        parse_tank_payload(raw)


def test_brackets_inside_strings_do_not_count_as_nesting():
    reading = parse_tank_payload(b'{"note": "[[[[[[[[[[[[", "liquid_volume_l": 2.5}')
    assert reading.liquid_volume_l == 2.5


@FAST
@given(st.binary(max_size=600))
def test_any_bytes_parse_or_raise_payload_error(raw):
    try:
        reading = parse_tank_payload(raw)
    except PayloadError:
        return
    assert isinstance(reading, TankPayload) and math.isfinite(reading.liquid_volume_l)


json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=20,
)


@FAST
@given(json_values, json_values)
def test_any_json_document_parses_or_raises_payload_error(volume, stamp):
    import json

    raw = json.dumps({"liquid_volume_l": volume, "t": stamp}).encode()
    try:
        reading = parse_tank_payload(raw)
    except PayloadError:
        return
    assert math.isfinite(reading.liquid_volume_l)
    assert reading.sensor_time_s is None or 0.0 <= reading.sensor_time_s <= 1e11


# --- the MQTT source --------------------------------------------------------------------


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _source():
    clock = _Clock()
    got: list[tuple[float, float, float | None]] = []
    source = MqttTankSource(MqttConfig(), lambda *r: got.append(r), clock=clock)
    source._warn.clock = clock
    return source, got, clock


def test_the_source_survives_hostile_payloads_and_counts_them(caplog):
    source, got, clock = _source()
    hostile = [b"9" * 5000, b"[" * 100_000, b"{", b"\x00", "é".encode("latin-1")] * 2000
    with caplog.at_level(logging.WARNING, logger="offboard.tank.mqtt"):
        for raw in hostile:
            source._handle(raw)
            clock.t += 0.0001  # a flood: 10k messages a second
        source._handle(b'{"liquid_volume_l": 4.0, "t": 1000.0}')
    assert source.bad_payloads == len(hostile)
    assert got == [(clock.t, 4.0, 1000.0)]  # and the next good reading still lands
    assert len(caplog.records) <= 3  # rate-limited, not 10k lines


def test_one_reading_off_the_sensor_clock_does_not_make_the_rest_stale():
    source, got, clock = _source()
    source._handle(b'{"liquid_volume_l": 8.0, "t": 5000.0}')
    clock.t += 1.0
    source._handle(b'{"liquid_volume_l": 7.9, "t": 99999999.0}')  # far future of its clock
    clock.t += 1.0
    source._handle(b'{"liquid_volume_l": 7.8, "t": 5002.0}')
    assert [r[1] for r in got] == [8.0, 7.8]
    assert source.implausible_times == 1


def test_a_sensor_clock_reset_is_followed_after_a_few_readings():
    source, got, clock = _source()
    source._handle(b'{"liquid_volume_l": 8.0, "t": 5000.0}')
    for i in range(6):  # the sensor rebooted: its uptime clock starts again
        clock.t += 1.0
        source._handle(f'{{"liquid_volume_l": 7.0, "t": {1.0 + i}}}'.encode())
    assert len(got) >= 2 and got[-1][2] == 6.0


def test_an_exception_in_the_consumer_is_counted_and_survived():
    source = MqttTankSource(MqttConfig(), lambda *r: 1 / 0)
    source._handle(b'{"liquid_volume_l": 4.0}')
    source._handle(b'{"liquid_volume_l": 4.0}')
    assert source.errors == 2


# --- profiles ---------------------------------------------------------------------------


def _sim_dict() -> dict:
    return tomllib.loads(SIM_PX4.read_text())


def _with(data: dict, dotted: str, value) -> dict:
    data = copy.deepcopy(data)
    *parents, leaf = dotted.split(".")
    node = data
    for key in parents:
        node = node.setdefault(key, {})
    node[leaf] = value
    return data


BROKEN = [
    ("connection.heartbeat_lost_s", math.inf, "heartbeat_lost_s"),
    ("geofence.max_radius_m", math.inf, "max_radius_m"),
    ("tank.capacity_l", math.inf, "capacity_l"),
    ("vehicle.max_thrust_n", math.inf, "max_thrust_n"),
    ("vehicle.dry_mass_kg", math.nan, "dry_mass_kg"),
    ("mission.hover.position_enu_m", [math.nan, 0.0, 2.0], "position_enu_m"),
    ("mission.hover.yaw_rad", math.inf, "yaw_rad"),
    ("mission.spray_pass.speed_mps", math.nan, "speed_mps"),
    ("connection.url", "bogus://x", "url"),
    ("connection.url", "udpin:0.0.0.0:99999", "url"),
    ("connection.command_timeout_s", 1e9, "command_timeout_s"),
    ("failsafe.telemetry_timeout_s", math.inf, "telemetry_timeout_s"),
    ("failsafe.max_round_trip_s", math.inf, "max_round_trip_s"),
    ("tank.source", "mqtt", "mqtt"),
    ("tank.mqtt", {"broker_url": "mqtt://host:notaport"}, "broker_url"),
    ("tank.mqtt", {"broker_url": "mqtt://:1883"}, "broker_url"),
    ("tank.mqtt", {"topic": "a/#"}, "topic"),
    ("tank.mqtt", {"client_id": "nul\x00"}, "client_id"),
    ("name", "../outside", "name"),
    ("name", "nul\x00name", "name"),
    ("name", "", "name"),
    ("name", "a/b", "name"),
    ("flight.arm_timeout_s", math.inf, "arm_timeout_s"),
]


@pytest.mark.parametrize(("dotted", "value", "field"), BROKEN)
def test_a_broken_profile_is_one_config_error_naming_the_field(dotted, value, field):
    with pytest.raises(ConfigError) as info:
        validate_config(Profile, _with(_sim_dict(), dotted, value), "p.toml")
    assert field in str(info.value)


def test_a_profile_that_is_not_utf8_is_a_config_error(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(SIM_PX4.read_bytes().replace(b'name = "sim-px4"', b'name = "\xff\xfe"'))
    with pytest.raises(ConfigError, match=r"bad\.toml"):
        load_profile(path)


NUMERIC_FIELDS = [
    "connection.heartbeat_lost_s", "connection.connect_timeout_s", "control.rate_hz",
    "failsafe.telemetry_timeout_s", "failsafe.setpoint_watchdog_s", "failsafe.max_link_loss",
    "geofence.max_radius_m", "geofence.max_altitude_m", "tank.capacity_l",
    "vehicle.dry_mass_kg", "vehicle.max_thrust_n", "limits.max_tilt_deg",
    "mission.hover.duration_s", "autopilot.telemetry_rate_hz",
]  # fmt: skip


@FAST
@given(
    st.sampled_from(NUMERIC_FIELDS),
    st.floats(allow_nan=True, allow_infinity=True) | st.integers() | st.text(max_size=5),
)
def test_any_value_in_a_numeric_field_gives_a_profile_or_a_config_error(dotted, value):
    try:
        profile = validate_config(Profile, _with(_sim_dict(), dotted, value), "p.toml")
    except ConfigError as exc:
        assert dotted.split(".")[-1] in str(exc) or "finite" in str(exc)
        return
    section, field = dotted.split(".", 1)
    node = getattr(profile, section)
    for part in field.split("."):
        node = getattr(node, part)
    assert math.isfinite(float(node))


# --- the MAVLink endpoint -----------------------------------------------------------------


def _valid_frames() -> list[bytes]:
    packer = new_mavlink(1, 1)
    mav = mavlink_dialect
    return [
        mav.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(packer),
        mav.MAVLink_system_time_message(1, 2).pack(packer),
    ]


@FAST
@given(st.lists(st.binary(max_size=300) | st.sampled_from(_valid_frames()), max_size=20))
async def test_the_endpoint_survives_any_datagrams_and_counts_them(datagrams):
    endpoint = await MavlinkEndpoint.open("udpin:127.0.0.1:0")
    try:
        for i, data in enumerate(datagrams):
            endpoint._on_datagram(data, ("127.0.0.1", 40000 + i % 3))
        stats = endpoint.stats
        assert stats.datagrams == len(datagrams)
        valid = stats.received + stats.foreign
        # every datagram gave a valid message or landed in a counter (or was empty)
        empty = sum(1 for d in datagrams if not d)
        assert valid + stats.malformed + empty >= len(datagrams)
    finally:
        await endpoint.close()
