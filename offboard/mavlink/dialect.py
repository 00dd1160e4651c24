"""The MAVLink dialect used on every link: ArduPilot's ``ardupilotmega`` (which
includes ``common``) plus ``FUEL_STATUS`` (id 371).

``FUEL_STATUS`` is a common-set message that the pymavlink 2.4.x dialects on PyPI
do not carry yet. It is defined here with exactly the upstream wire format
(fields, wire order, length 26, CRC extra 10 — ``tests/offboard/mavlink/test_dialect.py``
checks it against pymavlink's own ``mavgen`` output) and registered in the
ardupilotmega module's ``mavlink_map`` so that every parser of that module —
ours and pymavlink's ``mavutil`` — decodes it. Registering is idempotent and
only adds an id the module does not know, so it cannot change any other
message.

Use ``mavlink_dialect`` (the module) for message classes and constants, and
:func:`new_mavlink` for a packer/parser.
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink_dialect

MAVLINK_MSG_ID_FUEL_STATUS = 371

# MAV_FUEL_TYPE (common.xml): the units of FUEL_STATUS capacity/consumption fields.
MAV_FUEL_TYPE_UNKNOWN = 0  # normalised: maximum_fuel 1.0, others in the same unit
MAV_FUEL_TYPE_LIQUID = 1  # ml, ml/s
MAV_FUEL_TYPE_GAS = 2  # kPa, kPa/s


class MAVLink_fuel_status_message(mavlink_dialect.MAVLink_message):  # type: ignore[misc]
    """Fuel (here: spray liquid) status of one tank; NaN marks an unmeasured float.

    Same shape as a mavgen-generated class so pymavlink's decoder can use it.
    """

    id = MAVLINK_MSG_ID_FUEL_STATUS
    msgname = "FUEL_STATUS"
    # definition order (the constructor order)
    fieldnames = [  # noqa: RUF012 (pymavlink class protocol)
        "id",
        "maximum_fuel",
        "consumed_fuel",
        "remaining_fuel",
        "percent_remaining",
        "flow_rate",
        "temperature",
        "fuel_type",
    ]
    # wire order: sorted by type size (floats and uint32 first, then the uint8s)
    ordered_fieldnames = [  # noqa: RUF012
        "maximum_fuel",
        "consumed_fuel",
        "remaining_fuel",
        "flow_rate",
        "temperature",
        "fuel_type",
        "id",
        "percent_remaining",
    ]
    fieldtypes = [  # noqa: RUF012
        "uint8_t",
        "float",
        "float",
        "float",
        "uint8_t",
        "float",
        "float",
        "uint32_t",
    ]
    fielddisplays_by_name: dict[str, str] = {}  # noqa: RUF012
    fieldenums_by_name: dict[str, str] = {"fuel_type": "MAV_FUEL_TYPE"}  # noqa: RUF012
    fieldunits_by_name: dict[str, str] = {"percent_remaining": "%", "temperature": "K"}  # noqa: RUF012
    native_format = bytearray(b"<fffffIBB")
    # orders[i] = wire position of the i-th field in definition order
    orders = [6, 0, 1, 2, 7, 3, 4, 5]  # noqa: RUF012
    lengths = [1, 1, 1, 1, 1, 1, 1, 1]  # noqa: RUF012
    array_lengths = [0, 0, 0, 0, 0, 0, 0, 0]  # noqa: RUF012
    crc_extra = 10
    unpacker = struct.Struct("<fffffIBB")
    instance_field = "id"
    instance_offset = 24

    def __init__(
        self,
        id: int,
        maximum_fuel: float,
        consumed_fuel: float,
        remaining_fuel: float,
        percent_remaining: int,
        flow_rate: float,
        temperature: float,
        fuel_type: int,
    ):
        mavlink_dialect.MAVLink_message.__init__(
            self, MAVLink_fuel_status_message.id, MAVLink_fuel_status_message.msgname
        )
        self._fieldnames = MAVLink_fuel_status_message.fieldnames
        self._instance_field = MAVLink_fuel_status_message.instance_field
        self._instance_offset = MAVLink_fuel_status_message.instance_offset
        self.id = id
        self.maximum_fuel = maximum_fuel
        self.consumed_fuel = consumed_fuel
        self.remaining_fuel = remaining_fuel
        self.percent_remaining = percent_remaining
        self.flow_rate = flow_rate
        self.temperature = temperature
        self.fuel_type = fuel_type

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(
            self.maximum_fuel,
            self.consumed_fuel,
            self.remaining_fuel,
            self.flow_rate,
            self.temperature,
            self.fuel_type,
            self.id,
            self.percent_remaining,
        )
        frame: bytes = self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)
        return frame


def _fuel_status_encode(self: Any, *args: Any, **kwargs: Any) -> MAVLink_fuel_status_message:
    return MAVLink_fuel_status_message(*args, **kwargs)


def _fuel_status_send(self: Any, *args: Any, force_mavlink1: bool = False, **kwargs: Any) -> None:
    self.send(_fuel_status_encode(self, *args, **kwargs), force_mavlink1=force_mavlink1)


def _register() -> None:
    module = mavlink_dialect
    existing = module.mavlink_map.get(MAVLINK_MSG_ID_FUEL_STATUS)
    if existing is not None and existing.crc_extra != MAVLink_fuel_status_message.crc_extra:
        raise RuntimeError("pymavlink carries a different message with id 371")
    if existing is None:
        module.mavlink_map[MAVLINK_MSG_ID_FUEL_STATUS] = MAVLink_fuel_status_message
        module.MAVLINK_MSG_ID_FUEL_STATUS = MAVLINK_MSG_ID_FUEL_STATUS
        module.MAVLink_fuel_status_message = MAVLink_fuel_status_message
        for name, value in (
            ("MAV_FUEL_TYPE_UNKNOWN", MAV_FUEL_TYPE_UNKNOWN),
            ("MAV_FUEL_TYPE_LIQUID", MAV_FUEL_TYPE_LIQUID),
            ("MAV_FUEL_TYPE_GAS", MAV_FUEL_TYPE_GAS),
        ):
            setattr(module, name, value)
    if not hasattr(module.MAVLink, "fuel_status_encode"):
        module.MAVLink.fuel_status_encode = _fuel_status_encode
        module.MAVLink.fuel_status_send = _fuel_status_send


_register()


def new_mavlink(source_system: int = 255, source_component: int = 190) -> Any:
    """A pymavlink ``MAVLink`` packer/parser of this dialect (MAVLink 2, robust parsing).

    ``file`` is None: nothing is written by pymavlink itself; callers pack with
    ``msg.pack(mav)`` and write the bytes to their own transport.
    """
    mav = mavlink_dialect.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    return mav


__all__ = [
    "MAVLINK_MSG_ID_FUEL_STATUS",
    "MAV_FUEL_TYPE_GAS",
    "MAV_FUEL_TYPE_LIQUID",
    "MAV_FUEL_TYPE_UNKNOWN",
    "MAVLink_fuel_status_message",
    "mavlink_dialect",
    "new_mavlink",
]
