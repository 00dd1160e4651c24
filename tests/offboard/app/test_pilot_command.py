"""The ground station's engage / abort (MAV_CMD_USER_1 to our component): taken and
answered ACCEPTED when the profile names the ground station, DENIED otherwise."""

from __future__ import annotations

import math

import pytest

from offboard.app.flight import Flight
from offboard.app.pilot_gate import GCS_ABORT, GCS_ENGAGE
from offboard.autopilot import TelemetryDecoder
from offboard.autopilot.link import VehicleLink
from offboard.mavlink import mavlink_dialect as mav
from offboard.mavlink import new_mavlink
from offboard.profile import PILOT_COMMAND
from tests.offboard.mock_harness import sim_profile, vehicle_clock_options


class Endpoint:
    """What the link needs of an endpoint: who we are, handlers, and what we send."""

    def __init__(self) -> None:
        self.mav = new_mavlink(1, 191)
        self.handlers: list = []
        self.sent: list = []

    def add_handler(self, handler, *names) -> None:
        self.handlers.append(handler)

    def send(self, msg) -> bool:
        self.sent.append(msg)
        return True


class Session:
    def __init__(self, link) -> None:
        self.link = link
        self.decoder = link.decoder
        self.ground_station = type("Quiet", (), {"event": lambda *_: None})()


def deliver(endpoint: Endpoint, param1: float, target=(1, 191), command=PILOT_COMMAND) -> None:
    packer = new_mavlink(255, 190)
    msg = mav.MAVLink_command_long_message(*target, command, 0, param1, 0, 0, 0, 0, 0, 0)
    (parsed,) = new_mavlink().parse_buffer(msg.pack(packer))
    for handler in endpoint.handlers:
        handler(parsed)


def flight_on_a_link(tmp_path, source: str):
    profile = sim_profile("px4", engage={"source": source})
    flight = Flight(profile, vehicle_clock_options(tmp_path, "udpin://127.0.0.1:1"))
    endpoint = Endpoint()
    link = VehicleLink(endpoint, TelemetryDecoder(), target_system=1)
    link.add_listener(flight._on_telemetry)
    flight.session = Session(link)
    return flight, endpoint


def acks(endpoint: Endpoint) -> list[tuple[int, int, int, int]]:
    return [
        (m.command, m.result, m.target_system, m.target_component)
        for m in endpoint.sent
        if m.get_type() == "COMMAND_ACK"
    ]


@pytest.mark.parametrize(("param1", "wanted"), [(1.0, GCS_ENGAGE), (0.0, GCS_ABORT)])
def test_taken_and_accepted_when_the_profile_names_the_ground_station(tmp_path, param1, wanted):
    flight, endpoint = flight_on_a_link(tmp_path, "gcs")
    deliver(endpoint, param1)
    assert acks(endpoint) == [(PILOT_COMMAND, mav.MAV_RESULT_ACCEPTED, 255, 190)]
    assert flight._pilot_input(flight.session.decoder, 0.0).gcs_request == wanted
    assert flight._pilot_input(flight.session.decoder, 0.0).gcs_request is None  # once


@pytest.mark.parametrize(
    ("source", "param1"), [("rc", 1.0), ("none", 1.0), ("gcs", 2.0), ("gcs", math.nan)]
)
def test_denied_and_ignored_otherwise(tmp_path, source, param1):
    flight, endpoint = flight_on_a_link(tmp_path, source)
    deliver(endpoint, param1)
    assert acks(endpoint) == [(PILOT_COMMAND, mav.MAV_RESULT_DENIED, 255, 190)]
    assert flight._pilot_input(flight.session.decoder, 0.0).gcs_request is None


def test_a_command_for_the_autopilot_or_another_command_is_not_ours(tmp_path):
    flight, endpoint = flight_on_a_link(tmp_path, "gcs")
    deliver(endpoint, 1.0, target=(1, 1))  # the autopilot's, seen on our link
    deliver(endpoint, 1.0, command=mav.MAV_CMD_USER_2)
    assert acks(endpoint) == []
    assert flight._pilot_input(flight.session.decoder, 0.0).gcs_request is None
