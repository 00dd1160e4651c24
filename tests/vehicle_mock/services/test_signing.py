"""The mock's SETUP_SIGNING, as ArduCopter's: ignored while armed and by PX4; the key
makes every link sign; an all-zero key turns signing off."""

from __future__ import annotations

from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import Harness, ready_ardupilot_guided

KEY = bytes(range(32))


class SigningEndpoint:
    def __init__(self) -> None:
        self.signing = "untouched"

    def set_signing(self, signing) -> None:
        self.signing = signing


def setup(h: Harness, key: bytes) -> SigningEndpoint:
    endpoint = SigningEndpoint()
    h.link.endpoint.set_signing = endpoint.set_signing  # the fake link records the call
    h.deliver(mav.MAVLink_setup_signing_message(1, 1, list(key), 1))
    return endpoint


def test_ardupilot_takes_the_key_when_disarmed_and_zero_turns_signing_off(tmp_path):
    h = Harness("ardupilot", tmp_path)
    endpoint = setup(h, KEY)
    assert h.vehicle.signing.key == KEY
    assert endpoint.signing.secret_key == KEY and endpoint.signing.sign_outgoing
    assert endpoint.signing.accept_unsigned(mav.MAVLINK_MSG_ID_RADIO_STATUS)
    assert not endpoint.signing.accept_unsigned(mav.MAVLINK_MSG_ID_HEARTBEAT)
    endpoint = setup(h, bytes(32))
    assert endpoint.signing is None and h.vehicle.signing.key is None


def test_ardupilot_ignores_it_while_armed(tmp_path):
    h = Harness("ardupilot", tmp_path)
    ready_ardupilot_guided(h)
    endpoint = setup(h, KEY)
    assert endpoint.signing == "untouched" and h.vehicle.signing.key is None
    assert h.vehicle.signing.refused_armed == 1


def test_px4_has_no_signing(tmp_path):
    h = Harness("px4", tmp_path)
    endpoint = setup(h, KEY)
    assert endpoint.signing == "untouched" and h.vehicle.signing.key is None
