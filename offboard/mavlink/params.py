"""The MAVLink parameter protocol's value and name encoding.

PARAM_VALUE / PARAM_SET carry every value in one float field, and the two
stacks fill it differently for integer types:

* PX4 (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the integer's bytes
  sit in the float's bytes as in ``mavlink_param_union_t``: the value of the
  declared width at the low end (little-endian), the unused bytes zero. An
  INT32 of -1 is the float with bit pattern ``0xFFFFFFFF``; a UINT32 above
  2**31 is not negative.
* ArduPilot (``..._PARAM_ENCODE_C_CAST``): the float of the same numeric value.

``param_id`` is a 16-byte, NUL-padded ASCII field (no terminator at 16 chars).
"""

from __future__ import annotations

import enum
import struct
from typing import Any

from offboard.mavlink.dialect import mavlink_dialect as _mav

PARAM_ID_LENGTH = 16

# MAV_PARAM_TYPE -> (struct format of that width, signed)
_INTEGER_FORMATS: dict[int, str] = {
    _mav.MAV_PARAM_TYPE_UINT8: "<B",
    _mav.MAV_PARAM_TYPE_INT8: "<b",
    _mav.MAV_PARAM_TYPE_UINT16: "<H",
    _mav.MAV_PARAM_TYPE_INT16: "<h",
    _mav.MAV_PARAM_TYPE_UINT32: "<I",
    _mav.MAV_PARAM_TYPE_INT32: "<i",
}
INTEGER_PARAM_TYPES = frozenset(_INTEGER_FORMATS)
_FLOAT_BYTES = struct.Struct("<f")


class ParamEncoding(enum.Enum):
    BYTEWISE = "bytewise"  # PX4
    C_CAST = "c_cast"  # ArduPilot


def integer_range(param_type: int) -> tuple[int, int]:
    """The values an integer ``MAV_PARAM_TYPE`` can hold (``KeyError`` if not integer)."""
    bits = struct.calcsize(_INTEGER_FORMATS[param_type]) * 8
    signed = _INTEGER_FORMATS[param_type].islower()
    return (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)


def encode_param_value(value: float, param_type: int, encoding: ParamEncoding) -> float:
    """The float that carries ``value`` of ``param_type`` in PARAM_VALUE / PARAM_SET."""
    fmt = _INTEGER_FORMATS.get(param_type)
    if fmt is None or encoding is ParamEncoding.C_CAST:
        return float(value)
    lowest, highest = integer_range(param_type)
    integer = int(value)
    if not lowest <= integer <= highest:
        raise ValueError(f"{value} does not fit MAV_PARAM_TYPE {param_type} ({lowest}..{highest})")
    raw = struct.pack(fmt, integer).ljust(4, b"\x00")
    return float(_FLOAT_BYTES.unpack(raw)[0])


def decode_param_value(wire_value: float, param_type: int, encoding: ParamEncoding) -> float:
    """The parameter value meant by the float ``wire_value`` of ``param_type``."""
    fmt = _INTEGER_FORMATS.get(param_type)
    if fmt is None:
        return float(wire_value)
    if encoding is ParamEncoding.C_CAST:
        return float(round(wire_value))
    raw = _FLOAT_BYTES.pack(wire_value)
    return float(struct.unpack_from(fmt, raw)[0])


def encode_param_id(name: str) -> bytes:
    """The ``param_id`` field for ``name`` (at most 16 ASCII characters)."""
    raw = name.encode("ascii")
    if len(raw) > PARAM_ID_LENGTH:
        raise ValueError(f"parameter name {name!r} is longer than {PARAM_ID_LENGTH} characters")
    return raw


def decode_param_id(raw: Any) -> str:
    """The name in a received ``param_id`` (bytes or str; NUL padding removed)."""
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()
