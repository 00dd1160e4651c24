"""The mock's RC input: RC_CHANNELS_OVERRIDE sets the channels, RC_CHANNELS reports them;
a ground station's command to the companion's component is routed on to it."""

from __future__ import annotations

import pytest

from offboard.mavlink import mavlink_dialect as mav
from offboard.mavlink import new_mavlink
from tests.vehicle_mock.conftest import FakeEndpoint, Harness

UNCHANGED = 65535


class RoutedEndpoint(FakeEndpoint):
    """Also takes the frames the vehicle routes on unchanged."""

    def __init__(self) -> None:
        super().__init__()
        self._parser = new_mavlink()

    def send_bytes(self, frame: bytes) -> None:
        self.sent.extend(self._parser.parse_buffer(frame) or [])


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_override_sets_a_channel_and_rc_channels_reports_it(personality, tmp_path):
    h = Harness(personality, tmp_path)
    (before,) = h.vehicle.build_messages(mav.MAVLINK_MSG_ID_RC_CHANNELS)
    assert before.chancount == 18 and before.chan3_raw == 1000 and before.chan7_raw == 1500
    channels = [UNCHANGED] * 8 + [0] * 10
    channels[6] = 1900  # channel 7
    h.deliver(mav.MAVLink_rc_channels_override_message(1, 1, *channels))
    (after,) = h.vehicle.build_messages(mav.MAVLINK_MSG_ID_RC_CHANNELS)
    assert after.chan7_raw == 1900
    assert after.chan3_raw == 1000 and after.chan12_raw == 1500  # left as they were
    # another system's override is not ours to apply
    channels[6] = 1100
    h.deliver(mav.MAVLink_rc_channels_override_message(2, 1, *channels))
    (same,) = h.vehicle.build_messages(mav.MAVLINK_MSG_ID_RC_CHANNELS)
    assert same.chan7_raw == 1900
    # released (0 on channels 1-8): back to where SITL starts it
    channels[6] = 0
    h.deliver(mav.MAVLink_rc_channels_override_message(1, 1, *channels))
    (released,) = h.vehicle.build_messages(mav.MAVLINK_MSG_ID_RC_CHANNELS)
    assert released.chan7_raw == 1500


def test_rc_channels_streams_when_asked(tmp_path):
    h = Harness("px4", tmp_path)
    h.vehicle.rc.set(7, 1000)
    assert h.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 65, 100_000) == mav.MAV_RESULT_ACCEPTED
    h.link_endpoint.clear()
    h.run(1.0)
    sent = h.link_endpoint.of_type("RC_CHANNELS")
    assert 8 <= len(sent) <= 12  # 10 Hz for a second of simulated time
    assert all(m.chan7_raw == 1000 for m in sent)


def test_a_command_to_the_companion_is_routed_to_it_and_not_one_to_the_autopilot(tmp_path):
    h = Harness("ardupilot", tmp_path)
    h.link.forward = True
    companion = RoutedEndpoint()
    h.vehicle.add_link(companion, mode="onboard", forward=True)
    h.deliver(mav.MAVLink_command_long_message(1, 191, 31010, 0, 1, 0, 0, 0, 0, 0, 0))
    routed = companion.of_type("COMMAND_LONG")
    assert len(routed) == 1 and routed[0].target_component == 191 and routed[0].param1 == 1
    companion.clear()
    h.deliver(mav.MAVLink_command_long_message(1, 1, 31010, 0, 1, 0, 0, 0, 0, 0, 0))
    assert companion.of_type("COMMAND_LONG") == []
