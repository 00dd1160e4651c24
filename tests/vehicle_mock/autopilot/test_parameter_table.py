"""The autopilot's parameter table: the stack's wire encoding, ranges, persistence."""

from __future__ import annotations

import math
import struct

import pytest

from vehicle_mock.autopilot.parameter_table import (
    INT32,
    REAL32,
    ParamEncoding,
    ParamError,
    ParameterStore,
    ParamSpec,
    decode_param_value,
    encode_param_value,
)


def test_bytewise_encoding_puts_the_int_bytes_in_the_float():
    wire = encode_param_value(10040, INT32, ParamEncoding.BYTEWISE)
    assert struct.pack("<f", wire) == struct.pack("<i", 10040)
    assert decode_param_value(wire, INT32, ParamEncoding.BYTEWISE) == 10040
    assert encode_param_value(7, INT32, ParamEncoding.C_CAST) == 7.0
    assert encode_param_value(0.7, REAL32, ParamEncoding.BYTEWISE) == 0.7


def test_store_checks_ranges_and_persists(tmp_path):
    path = tmp_path / "params.json"
    specs = [ParamSpec("A_INT", INT32, 3, 0, 10), ParamSpec("B_REAL", REAL32, 0.5, 0.0, 1.0)]
    store = ParameterStore(specs, ParamEncoding.BYTEWISE, path)
    with pytest.raises(ParamError):
        store.set("A_INT", 11)
    with pytest.raises(ParamError):
        store.set("B_REAL", math.nan)
    with pytest.raises(ParamError):
        store.set("NOPE", 1)
    store.set("A_INT", 7.4)  # rounded for an integer type
    again = ParameterStore(specs, ParamEncoding.BYTEWISE, path)
    assert again["A_INT"] == 7 and again["B_REAL"] == 0.5
    path.write_text("{not json")
    broken = ParameterStore(specs, ParamEncoding.BYTEWISE, path)
    assert broken["A_INT"] == 3 and broken.load_errors
