"""Parameter protocol (PX4 bytewise / ArduPilot C-cast), MAVFTP NAK,
mission list, REQUEST_MESSAGE / SET_MESSAGE_INTERVAL, TIMESYNC, PING."""

from __future__ import annotations

import math
import struct

import pytest

from offboard.mavlink import mavlink_dialect as mav
from tests.vehicle_mock.conftest import Harness


def test_px4_param_list_read_set_bytewise(tmp_path):
    h = Harness("px4", tmp_path)
    h.deliver(mav.MAVLink_param_request_list_message(1, 1))
    values = h.link_endpoint.of_type("PARAM_VALUE")
    names = {v.param_id for v in values}
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "SIM_PUMP_ACT"} <= names
    assert all(v.param_count == len(values) for v in values)
    assert sorted(v.param_index for v in values) == list(range(len(values)))
    autostart = next(v for v in values if v.param_id == "SYS_AUTOSTART")
    assert autostart.param_type == mav.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", autostart.param_value))[0] == 10040
    # set an INT32 the PX4 way: bytes of the int in the float
    h.link_endpoint.clear()
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]
    h.deliver(
        mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", wire, mav.MAV_PARAM_TYPE_INT32)
    )
    (echo,) = h.link_endpoint.of_type("PARAM_VALUE")
    assert echo.param_id == "COM_OBL_RC_ACT" and echo.param_value == wire
    assert h.ap.params["COM_OBL_RC_ACT"] == 4
    # out of range: rejected, the answer carries the value in force
    h.link_endpoint.clear()
    h.deliver(
        mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 99.0, mav.MAV_PARAM_TYPE_REAL32)
    )
    (echo,) = h.link_endpoint.of_type("PARAM_VALUE")
    assert echo.param_value == 1.0
    # read by name and by index
    h.link_endpoint.clear()
    h.deliver(mav.MAVLink_param_request_read_message(1, 1, b"MPC_THR_HOVER", -1))
    h.deliver(mav.MAVLink_param_request_read_message(1, 1, b"", 0))
    first, second = h.link_endpoint.of_type("PARAM_VALUE")
    assert first.param_id == "MPC_THR_HOVER"
    assert first.param_value == pytest.approx(h.hover_fraction, rel=0.01)
    assert second.param_index == 0
    # persisted: a new vehicle on the same file starts with the changed value
    again = Harness("px4", tmp_path)
    assert again.ap.params["COM_OBL_RC_ACT"] == 4


def test_ardupilot_params_are_c_cast_and_cover_guided_and_sprayer(tmp_path):
    h = Harness("ardupilot", tmp_path)
    h.deliver(mav.MAVLink_param_request_list_message(1, 1))
    values = {v.param_id: v for v in h.link_endpoint.of_type("PARAM_VALUE")}
    for name in (
        "GUID_OPTIONS",
        "GUID_TIMEOUT",
        "SPRAY_ENABLE",
        "SPRAY_PUMP_RATE",
        "SPRAY_PUMP_MIN",
        "SPRAY_SPEED_MIN",
        "BATT2_MONITOR",
        "MOT_THST_HOVER",
    ):
        assert name in values
    assert values["ANGLE_MAX"].param_value == 3000.0
    assert values["ANGLE_MAX"].param_type == mav.MAV_PARAM_TYPE_INT16
    assert values["BATT2_CAPACITY"].param_value == pytest.approx(16000)  # tank ml


def test_mavftp_nak_and_empty_mission(px4):
    request = bytearray(251)
    struct.pack_into("<HBBBBBBI", request, 0, 7, 0, 4, 15, 0, 0, 0, 0)  # OpenFileRO
    request[12:27] = b"@PARAM/param.pck"[:15]
    px4.deliver(mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(request)))
    (reply,) = px4.link_endpoint.of_type("FILE_TRANSFER_PROTOCOL")
    payload = bytes(reply.payload)
    seq, _session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", payload, 0)
    assert (seq, opcode, size, req_opcode, payload[12]) == (8, 129, 1, 4, 10)  # NAK FileNotFound
    assert reply.target_system == 255
    px4.deliver(mav.MAVLink_mission_request_list_message(1, 1, 0))
    (count,) = px4.link_endpoint.of_type("MISSION_COUNT")
    assert count.count == 0 and count.target_system == 255


def test_request_message_and_message_interval(px4):
    px4.link_endpoint.clear()
    assert px4.command(mav.MAV_CMD_REQUEST_MESSAGE, 148) == mav.MAV_RESULT_ACCEPTED
    (version,) = px4.link_endpoint.of_type("AUTOPILOT_VERSION")
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert px4.command(mav.MAV_CMD_REQUEST_MESSAGE, 242) == mav.MAV_RESULT_ACCEPTED
    assert px4.link_endpoint.of_type("HOME_POSITION")
    assert px4.command(mav.MAV_CMD_REQUEST_MESSAGE, 9999) == mav.MAV_RESULT_UNSUPPORTED
    # PX4 refuses to change the heartbeat rate (FAILED, as v1.16 SITL), accepts the others
    assert px4.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100000) == mav.MAV_RESULT_FAILED
    assert px4.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 100000) == mav.MAV_RESULT_ACCEPTED
    assert px4.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 1, 500000) == mav.MAV_RESULT_ACCEPTED
    px4.link_endpoint.clear()
    px4.run(2.0)
    assert len(px4.link_endpoint.of_type("LOCAL_POSITION_NED")) == pytest.approx(20, abs=1)
    assert len(px4.link_endpoint.of_type("SYS_STATUS")) == pytest.approx(4, abs=1)
    assert len(px4.link_endpoint.of_type("HEARTBEAT")) == pytest.approx(2, abs=1)
    assert px4.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 32, -1) == mav.MAV_RESULT_ACCEPTED
    px4.link_endpoint.clear()
    px4.run(0.5)
    assert not px4.link_endpoint.of_type("LOCAL_POSITION_NED")


def test_px4_onboard_link_default_rates_are_the_firmwares(px4):
    """PX4 v1.16 SITL's onboard link, measured by test_differential.py."""
    px4.run(1.0)
    px4.link_endpoint.clear()
    px4.run(4.0)
    assert len(px4.link_endpoint.of_type("LOCAL_POSITION_NED")) == pytest.approx(120, abs=2)
    assert len(px4.link_endpoint.of_type("BATTERY_STATUS")) == pytest.approx(2, abs=1)
    assert len(px4.link_endpoint.of_type("ATTITUDE_QUATERNION")) == pytest.approx(200, abs=2)


def test_timesync_and_ping_answers(px4):
    px4.run(0.5)
    px4.deliver(mav.MAVLink_timesync_message(0, 123456789))
    (sync,) = px4.link_endpoint.of_type("TIMESYNC")
    assert sync.ts1 == 123456789 and sync.tc1 == pytest.approx(px4.ap.t_s * 1e9, rel=1e-6)
    px4.deliver(mav.MAVLink_ping_message(42, 7, 0, 0))
    (ping,) = px4.link_endpoint.of_type("PING")
    assert (ping.time_usec, ping.seq, ping.target_system) == (42, 7, 255)


def test_telemetry_frames_are_ned(px4):
    """After a PX4 takeoff to 2.5 m the wire says z = -2.5 (NED), heading north = 0."""
    px4.run(1.2)
    px4.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    px4.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    px4.run(6.0)
    (local,) = px4.vehicle.build_messages(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert local.z == pytest.approx(-2.5, abs=0.25)
    (attitude,) = px4.vehicle.build_messages(mav.MAVLINK_MSG_ID_ATTITUDE)
    assert abs(attitude.yaw) < 0.05  # the profile boots facing north
    (glob,) = px4.vehicle.build_messages(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert glob.relative_alt == pytest.approx(2500, abs=250)
    assert glob.alt == pytest.approx(488000 + 2500, abs=250)
    (state,) = px4.vehicle.build_messages(mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
    assert state.landed_state == mav.MAV_LANDED_STATE_IN_AIR


def test_reported_state_lags_the_truth_by_the_report_delay(tmp_path):
    h = Harness("px4", tmp_path)
    sensors = h.vehicle.profile.sensors.model_copy(update={"report_delay_s": 0.05})
    h.vehicle.profile = h.vehicle.profile.model_copy(update={"sensors": sensors})
    h.run(1.2)
    h.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    h.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    h.run(1.5)  # climbing at MPC_TKO_SPEED
    (local,) = h.vehicle.build_messages(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    truth_up = h.vehicle.plant.state.position_enu_m[2] - h.ap.home_origin_enu_m[2]
    climb = h.vz_mps
    assert climb > 0.5
    assert -local.z == pytest.approx(truth_up - climb * 0.05, abs=0.02)


def test_default_links_follow_sitl_instances():
    from vehicle_mock.runner import default_links

    px4 = default_links("px4", instance=2)
    assert [link.url for link in px4] == ["udpout://127.0.0.1:14550", "udpout://127.0.0.1:14542"]
    assert px4[1].mode == "onboard"
    ardupilot = default_links("ardupilot", instance=1)
    assert "tcpin://0.0.0.0:5770" in [link.url for link in ardupilot]
