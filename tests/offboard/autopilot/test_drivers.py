"""Driver behaviour that needs no vehicle: command encodings and pump-flow laws."""

from __future__ import annotations

import math
import struct

import pytest

from offboard.autopilot import PrepareReport
from offboard.autopilot.drivers import ArduPilotDriver, Px4Driver
from offboard.autopilot.link import CommandResult, VehicleLink
from offboard.autopilot.telemetry import TelemetryDecoder
from offboard.mavlink import mavlink_dialect as mav


class FakeLink:
    """Records commands; parameters from a dict."""

    def __init__(self, params=None) -> None:
        self.commands: list[tuple[int, tuple[float, ...]]] = []
        self.params = dict(params or {})
        self.heartbeat = None

    async def command(self, command, *params, retries=None):
        self.commands.append((command, params))
        return CommandResult.ACCEPTED

    async def read_param(self, name, retries=None):
        return self.params.get(name)

    async def set_param(self, name, value, integer=True):
        self.params[name] = value
        return value


async def test_px4_pump_actuator_ranges():
    link = FakeLink()
    await Px4Driver(link, 50.0, actuator_index=2).pump(True, 0.75)
    await Px4Driver(link, 50.0, actuator_index=2, actuator_range="zero_to_one").pump(True, 0.75)
    await Px4Driver(link, 50.0, actuator_index=2).pump(False, 0.75)
    (c1, p1), (c2, p2), (_, p3) = link.commands
    assert c1 == c2 == mav.MAV_CMD_DO_SET_ACTUATOR
    assert p1[1] == pytest.approx(0.5) and p2[1] == pytest.approx(0.75) and p3[1] == -1.0
    assert math.isnan(p1[0]) and all(math.isnan(v) for v in p1[2:6])  # others unchanged


class IntervalLink(FakeLink):
    def __init__(self) -> None:
        super().__init__()
        self.intervals: dict[int, float] = {}

    async def set_message_interval(self, message_id, rate_hz):
        self.intervals[message_id] = rate_hz
        return CommandResult.ACCEPTED


@pytest.mark.parametrize("stop_unused", [False, True])
async def test_streams_the_flight_never_reads_are_stopped_only_when_asked(stop_unused):
    link = IntervalLink()
    await Px4Driver(link, 100.0).request_streams("none", stop_unused)
    assert link.intervals[mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == 100.0
    assert link.intervals[mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] == 100.0
    stopped = {k for k, hz in link.intervals.items() if hz == 0.0}  # interval -1 on the wire
    expected = {mav.MAVLINK_MSG_ID_HIGHRES_IMU, mav.MAVLINK_MSG_ID_ODOMETRY, 290, 291}
    assert expected <= stopped if stop_unused else not stopped
    # nothing the flight reads is ever among them
    read = {mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION}
    assert not read & stopped


async def test_hand_back_modes():
    px4, ardupilot = FakeLink(), FakeLink()
    for action in ("hold", "land", "return"):
        await Px4Driver(px4, 50.0).hand_back(action)
        await ArduPilotDriver(ardupilot, 50.0, "refuse").hand_back(action)
    assert [p[1:3] for _, p in px4.commands] == [(4, 3), (4, 6), (4, 5)]  # AUTO.LOITER/LAND/RTL
    assert [p[1] for _, p in ardupilot.commands] == [5, 9, 6]  # LOITER, LAND, RTL
    assert {c for c, _ in px4.commands + ardupilot.commands} == {mav.MAV_CMD_DO_SET_MODE}


async def test_ardupilot_sprayer_flow_follows_its_spray_parameters():
    spray = {
        "SPRAY_ENABLE": 1,
        "SPRAY_PUMP_RATE": 10.0,
        "SPRAY_PUMP_MIN": 5,
        "SPRAY_SPEED_MIN": 100,
    }
    link = FakeLink({"GUID_OPTIONS": 8, "GUID_TIMEOUT": 3.0, **spray})
    driver = ArduPilotDriver(link, 50.0, "refuse")
    await driver.prepare(PrepareReport(), check_failsafe_params=True)
    assert driver.pump_flow_lpm(True, 4.0, 6.0, 8.0) == pytest.approx(0.40 * 8.0)
    assert driver.pump_flow_lpm(True, 0.5, 6.0, 8.0) == 0.0  # below SPRAY_SPEED_MIN
    assert driver.pump_flow_lpm(True, 20.0, 6.0, 8.0) == pytest.approx(8.0)  # 100 % cap
    assert driver.pump_flow_lpm(False, 4.0, 6.0, 8.0) == 0.0
    await driver.pump(True, 0.5)
    assert link.commands[-1] == (mav.MAV_CMD_DO_SPRAYER, (1.0,))


@pytest.mark.parametrize(("options", "policy", "ok", "after"), [
    (0, "refuse", False, 0), (0, "set_bit3", True, 8), (9, "refuse", True, 9),
])  # fmt: skip
async def test_guid_options_policy(options, policy, ok, after):
    link = FakeLink({"GUID_OPTIONS": options, "GUID_TIMEOUT": 3.0})
    report = PrepareReport()
    await ArduPilotDriver(link, 50.0, policy).prepare(report, check_failsafe_params=True)
    check = next(c for c in report.checks if c.name == "GUID_OPTIONS")
    assert check.ok is ok and int(link.params["GUID_OPTIONS"]) == after
    assert bool(report.refused) is (not ok)


async def test_px4_int32_parameters_are_decoded_bytewise():
    class Endpoint:
        def add_handler(self, handler, *names):
            self.handler = handler

    endpoint = Endpoint()
    link = VehicleLink(endpoint, TelemetryDecoder())
    hb = mav.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    hb._header = mav.MAVLink_header(0, srcSystem=1, srcComponent=1)
    endpoint.handler(hb)
    assert link.autopilot == 12
    raw = struct.unpack("<f", struct.pack("<i", 5))[0]
    value = mav.MAVLink_param_value_message(b"COM_OBL_RC_ACT", raw, 6, 100, 3)
    assert link._param_value(value) == 5.0


@pytest.mark.parametrize(
    ("make_driver", "params", "unreadable"),
    [
        (lambda link: Px4Driver(link, 50.0), {"COM_OBL_RC_ACT": 5}, "COM_OF_LOSS_T"),
        (lambda link: Px4Driver(link, 50.0), {"COM_OF_LOSS_T": 1.0}, "COM_OBL_RC_ACT"),
        (
            lambda link: ArduPilotDriver(link, 50.0, "refuse"),
            {"GUID_OPTIONS": 8},
            "GUID_TIMEOUT",
        ),
    ],
)
async def test_an_unreadable_loss_parameter_refuses_on_every_profile(
    make_driver, params, unreadable
):
    """What the autopilot does when our stream stops must be known: a simulation profile
    (no findings refuse) refuses too."""
    report = PrepareReport(findings_refuse=False)
    await make_driver(FakeLink(params)).prepare(report, check_failsafe_params=True)
    assert [c.name for c in report.refused] == [unreadable]
    assert "not readable" in report.refused[0].detail


def test_the_mock_answers_every_loss_parameter_the_drivers_read():
    """The sim flights pass because the mock's parameter tables hold them."""
    from vehicle_mock.autopilot.ardupilot import ardupilot_param_specs
    from vehicle_mock.autopilot.px4 import px4_param_specs

    px4 = {spec.name for spec in px4_param_specs(0.5, 16.0, 8.0, 16000.0, 6, 1)}
    ardupilot = {spec.name for spec in ardupilot_param_specs(0.5, 16000.0, 8.0, 16000.0, 1)}
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT"} <= px4
    assert {"GUID_OPTIONS", "GUID_TIMEOUT"} <= ardupilot
