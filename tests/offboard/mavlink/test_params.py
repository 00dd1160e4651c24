"""The parameter codec: every MAV_PARAM_TYPE round-trips in both stacks' encodings."""

from __future__ import annotations

import math
import struct

import pytest

from offboard.mavlink import mavlink_dialect as mav
from offboard.mavlink.params import (
    ParamEncoding,
    decode_param_id,
    decode_param_value,
    encode_param_id,
    encode_param_value,
    integer_range,
)

CASES = [
    (mav.MAV_PARAM_TYPE_UINT8, 0),
    (mav.MAV_PARAM_TYPE_UINT8, 255),
    (mav.MAV_PARAM_TYPE_INT8, -1),
    (mav.MAV_PARAM_TYPE_INT8, -128),
    (mav.MAV_PARAM_TYPE_INT8, 127),
    (mav.MAV_PARAM_TYPE_UINT16, 65535),
    (mav.MAV_PARAM_TYPE_INT16, -32768),
    (mav.MAV_PARAM_TYPE_INT16, 12345),
    (mav.MAV_PARAM_TYPE_UINT32, 2**31 + 5),
    (mav.MAV_PARAM_TYPE_UINT32, 2**32 - 1),
    (mav.MAV_PARAM_TYPE_INT32, -1),
    (mav.MAV_PARAM_TYPE_INT32, -(2**31)),
    (mav.MAV_PARAM_TYPE_INT32, 2**31 - 1),
    (mav.MAV_PARAM_TYPE_INT32, 6),
    (mav.MAV_PARAM_TYPE_REAL32, 0.25),
    (mav.MAV_PARAM_TYPE_REAL32, -3.5),
]


def _through_float32(wire: float) -> float:
    """What the receiver sees: the wire float passes a float32 field."""
    return struct.unpack("<f", struct.pack("<f", wire))[0]


@pytest.mark.parametrize(("param_type", "value"), CASES)
def test_bytewise_round_trip(param_type, value):
    wire = _through_float32(encode_param_value(value, param_type, ParamEncoding.BYTEWISE))
    assert decode_param_value(wire, param_type, ParamEncoding.BYTEWISE) == value


@pytest.mark.parametrize(
    ("param_type", "value"), [(t, v) for t, v in CASES if abs(v) < 2**24 or v == 2**31 - 1]
)
def test_c_cast_round_trip(param_type, value):
    wire = _through_float32(encode_param_value(value, param_type, ParamEncoding.C_CAST))
    decoded = decode_param_value(wire, param_type, ParamEncoding.C_CAST)
    # float32 holds integers exactly up to 2**24; INT32_MAX rounds to 2**31 on the wire
    assert decoded == pytest.approx(value, rel=1e-7)


def test_bytewise_puts_the_integer_bytes_in_the_float_bytes():
    wire = encode_param_value(-1, mav.MAV_PARAM_TYPE_INT32, ParamEncoding.BYTEWISE)
    assert struct.pack("<f", wire) == b"\xff\xff\xff\xff"
    wire = encode_param_value(2**31 + 5, mav.MAV_PARAM_TYPE_UINT32, ParamEncoding.BYTEWISE)
    assert struct.unpack("<I", struct.pack("<f", wire))[0] == 2**31 + 5
    # a narrow type sits at the low end, the unused bytes zero (mavlink_param_union_t)
    wire = encode_param_value(-2, mav.MAV_PARAM_TYPE_INT8, ParamEncoding.BYTEWISE)
    assert struct.pack("<f", wire) == b"\xfe\x00\x00\x00"


def test_bytewise_unsigned_is_not_read_as_signed():
    raw = struct.unpack("<f", struct.pack("<I", 0xFFFFFFF0))[0]
    assert decode_param_value(raw, mav.MAV_PARAM_TYPE_UINT32, ParamEncoding.BYTEWISE) == 0xFFFFFFF0
    assert decode_param_value(raw, mav.MAV_PARAM_TYPE_INT32, ParamEncoding.BYTEWISE) == -16


def test_bytewise_narrow_types_read_their_own_width_only():
    # a sender that sign-extends INT8 -1 into all four bytes still means -1
    raw = struct.unpack("<f", b"\xff\xff\xff\xff")[0]
    assert decode_param_value(raw, mav.MAV_PARAM_TYPE_INT8, ParamEncoding.BYTEWISE) == -1
    assert decode_param_value(raw, mav.MAV_PARAM_TYPE_UINT8, ParamEncoding.BYTEWISE) == 255


def test_c_cast_integer_is_the_float_of_the_value():
    assert encode_param_value(8, mav.MAV_PARAM_TYPE_INT32, ParamEncoding.C_CAST) == 8.0
    assert decode_param_value(8.0, mav.MAV_PARAM_TYPE_INT32, ParamEncoding.C_CAST) == 8


def test_real32_is_the_float_itself_in_both_encodings():
    for encoding in ParamEncoding:
        assert encode_param_value(0.5, mav.MAV_PARAM_TYPE_REAL32, encoding) == 0.5
        assert math.isnan(decode_param_value(math.nan, mav.MAV_PARAM_TYPE_REAL32, encoding))


@pytest.mark.parametrize(
    ("param_type", "value"),
    [
        (mav.MAV_PARAM_TYPE_UINT8, 256),
        (mav.MAV_PARAM_TYPE_INT8, -129),
        (mav.MAV_PARAM_TYPE_UINT32, -1),
    ],
)
def test_bytewise_refuses_a_value_the_type_cannot_hold(param_type, value):
    with pytest.raises(ValueError, match="does not fit"):
        encode_param_value(value, param_type, ParamEncoding.BYTEWISE)


def test_integer_ranges_follow_signedness():
    assert integer_range(mav.MAV_PARAM_TYPE_UINT32) == (0, 2**32 - 1)
    assert integer_range(mav.MAV_PARAM_TYPE_INT8) == (-128, 127)
    with pytest.raises(KeyError):
        integer_range(mav.MAV_PARAM_TYPE_REAL32)


def test_param_id_round_trip_with_nul_padding():
    assert decode_param_id(encode_param_id("COM_OF_LOSS_T").ljust(16, b"\x00")) == "COM_OF_LOSS_T"
    assert decode_param_id("GUID_OPTIONS\x00\x00") == "GUID_OPTIONS"
    assert decode_param_id(b"SIXTEEN_CHARS_ID") == "SIXTEEN_CHARS_ID"
    with pytest.raises(ValueError, match="longer than 16"):
        encode_param_id("SEVENTEEN_CHARS_X")
