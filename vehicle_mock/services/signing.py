"""SETUP_SIGNING: a ground station (or ``offboard signing``) sets the link key, as on
ArduPilot (PX4 v1.16 has no signing and ignores it, as the mock's PX4 does).

As ArduCopter's ``handle_setup_signing``: ignored while armed or when addressed to
another system; an all-zero key turns signing off; otherwise every link signs what
it sends with the key from then on and drops unsigned input except RADIO_STATUS.
Unlike ArduPilot the key is not kept across a restart of the mock.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from offboard.mavlink import SigningConfig
from offboard.mavlink import mavlink_dialect as mavlink
from vehicle_mock.autopilot.types import StatusText

if TYPE_CHECKING:
    from vehicle_mock.services.context import Vehicle

logger = logging.getLogger(__name__)

RADIO_STATUS: int = mavlink.MAVLINK_MSG_ID_RADIO_STATUS


class SigningService:
    """See the module docstring."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.key: bytes | None = None
        self.refused_armed = 0

    def on_setup_signing(self, _link: Any, msg: Any) -> None:
        vehicle = self.vehicle
        if vehicle.ap.autopilot_type != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return  # PX4 v1.16: no signing
        if not vehicle.addressed_to_us(msg.target_system):
            return
        if vehicle.ap.armed:
            self.refused_armed += 1
            return  # ArduPilot: "don't allow setup of signing while armed", silently
        key = bytes(msg.secret_key)
        if len(key) != 32:
            return
        if not any(key):
            self.key = None
            signing = None
        else:
            self.key = key
            signing = SigningConfig(key, link_id=0, accept_unsigned=self._accept_unsigned)
        for link in vehicle.links:
            set_signing = getattr(link.endpoint, "set_signing", None)
            if set_signing is not None:
                set_signing(signing)
        text = "signing off" if signing is None else "signing key set"
        logger.info("SETUP_SIGNING: %s", text)
        vehicle.ap.statustexts.append(StatusText(mavlink.MAV_SEVERITY_INFO, f"Mock: {text}"))

    @staticmethod
    def _accept_unsigned(msg_id: int) -> bool:
        return bool(msg_id == RADIO_STATUS)


__all__ = ["SigningService"]
