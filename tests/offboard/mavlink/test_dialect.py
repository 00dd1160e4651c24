"""FUEL_STATUS (371) must have exactly the upstream wire format: pymavlink's own
generator, fed the common.xml definition, is the reference."""

from __future__ import annotations

import importlib.util
import math
import struct

import pytest
from pymavlink.generator import mavgen

from offboard.mavlink import (
    MAV_FUEL_TYPE_LIQUID,
    MAVLink_fuel_status_message,
    mavlink_dialect,
    new_mavlink,
)

# The FUEL_STATUS definition of MAVLink common.xml (fields in definition order).
FUEL_STATUS_XML = """<?xml version="1.0"?>
<mavlink>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="MAV_FUEL_TYPE">
      <entry value="0" name="MAV_FUEL_TYPE_UNKNOWN"><description>u</description></entry>
      <entry value="1" name="MAV_FUEL_TYPE_LIQUID"><description>l</description></entry>
      <entry value="2" name="MAV_FUEL_TYPE_GAS"><description>g</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="371" name="FUEL_STATUS">
      <description>Fuel status.</description>
      <field type="uint8_t" name="id" instance="true">Fuel ID.</field>
      <field type="float" name="maximum_fuel">Capacity when full.</field>
      <field type="float" name="consumed_fuel">Consumed fuel.</field>
      <field type="float" name="remaining_fuel">Remaining fuel.</field>
      <field type="uint8_t" name="percent_remaining" units="%">Percent.</field>
      <field type="float" name="flow_rate">Flow rate.</field>
      <field type="float" name="temperature" units="K">Temperature.</field>
      <field type="uint32_t" name="fuel_type" enum="MAV_FUEL_TYPE">Fuel type.</field>
    </message>
  </messages>
</mavlink>
"""


@pytest.fixture(scope="module")
def reference_module(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mavgen")
    xml = folder / "fuel.xml"
    xml.write_text(FUEL_STATUS_XML)
    output = folder / "fuel_ref.py"
    opts = mavgen.Opts(str(output), wire_protocol="2.0", language="Python3", validate=False)
    assert mavgen.mavgen(opts, [str(xml)])
    spec = importlib.util.spec_from_file_location("fuel_ref", output)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sample_args():
    return (3, 15000.0, 1250.5, 13749.5, 91, 16.7, math.nan, MAV_FUEL_TYPE_LIQUID)


def test_crc_extra_and_layout_match_mavgen(reference_module):
    ref = reference_module.MAVLink_fuel_status_message
    assert MAVLink_fuel_status_message.crc_extra == ref.crc_extra == 10
    assert MAVLink_fuel_status_message.id == ref.id == 371
    assert MAVLink_fuel_status_message.fieldnames == ref.fieldnames
    assert MAVLink_fuel_status_message.ordered_fieldnames == ref.ordered_fieldnames
    assert MAVLink_fuel_status_message.orders == ref.orders
    assert MAVLink_fuel_status_message.unpacker.size == ref.unpacker.size == 26


def test_wire_bytes_identical_to_mavgen(reference_module):
    ours = new_mavlink(7, 1)
    theirs = reference_module.MAVLink(None, srcSystem=7, srcComponent=1)
    frame_ours = MAVLink_fuel_status_message(*_sample_args()).pack(ours)
    frame_theirs = reference_module.MAVLink_fuel_status_message(*_sample_args()).pack(theirs)
    assert frame_ours == frame_theirs
    # wire order: floats and uint32 first, id at payload offset 24, percent at 25
    payload = frame_ours[10:-2]
    assert payload[24] == 3 and payload[25] == 91
    assert struct.unpack_from("<f", payload, 0)[0] == 15000.0


def test_pack_unpack_roundtrip_through_parser():
    mav = new_mavlink(1, 1)
    frame = mav.fuel_status_encode(*_sample_args()).pack(mav)
    (decoded,) = new_mavlink().parse_buffer(frame)
    assert decoded.get_type() == "FUEL_STATUS"
    assert decoded.id == 3 and decoded.percent_remaining == 91
    assert decoded.maximum_fuel == 15000.0
    assert decoded.remaining_fuel == pytest.approx(13749.5)
    assert math.isnan(decoded.temperature)
    assert decoded.fuel_type == MAV_FUEL_TYPE_LIQUID


def test_corrupted_fuel_status_fails_crc():
    mav = new_mavlink(1, 1)
    frame = bytearray(mav.fuel_status_encode(*_sample_args()).pack(mav))
    frame[12] ^= 0xFF
    (decoded,) = new_mavlink().parse_buffer(bytes(frame))
    assert decoded.get_type() == "BAD_DATA" and "CRC" in decoded.reason


def test_registered_in_pymavlink_module_for_mavutil():
    assert mavlink_dialect.mavlink_map[371] is MAVLink_fuel_status_message
    assert mavlink_dialect.MAVLINK_MSG_ID_FUEL_STATUS == 371
