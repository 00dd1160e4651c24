"""The small protocols a ground station probes: mission (empty, no storage), MAVFTP
(no file system), TIMESYNC and PING; and the HEARTBEATs of ground stations and
companions, which an autopilot's GCS failsafe listens to."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Any

from offboard.mavlink import mavlink_dialect as mavlink

if TYPE_CHECKING:
    from vehicle_mock.services.context import Vehicle
    from vehicle_mock.services.link import Link

MSG = mavlink

# MAVFTP
FTP_ACK, FTP_NAK = 128, 129
FTP_ERR_FILE_NOT_FOUND = 10
FTP_OP_TERMINATE_SESSION, FTP_OP_RESET_SESSIONS = 1, 13


class MicroServices:
    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def on_mission_request_list(self, link: Link, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        mission_type = getattr(msg, "mission_type", 0)
        link.send(
            MSG.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, mission_type
            ),
            peer=getattr(msg, "_peer", None),
        )

    def on_mission_count(self, link: Link, msg: Any) -> None:
        # no mission storage: an upload is refused as a stack without it would
        self._reply_mission_ack(link, msg, MSG.MAV_MISSION_UNSUPPORTED)

    def on_mission_clear_all(self, link: Link, msg: Any) -> None:
        self._reply_mission_ack(link, msg, MSG.MAV_MISSION_ACCEPTED)

    def _reply_mission_ack(self, link: Link, msg: Any, result: int) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        link.send(
            MSG.MAVLink_mission_ack_message(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                result,
                getattr(msg, "mission_type", 0),
            ),
            peer=getattr(msg, "_peer", None),
        )

    def on_file_transfer_protocol(self, link: Link, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq, session, opcode = struct.unpack_from("<HBB", payload, 0)
        reply = bytearray(251)
        if opcode in (FTP_OP_TERMINATE_SESSION, FTP_OP_RESET_SESSIONS):
            struct.pack_into(
                "<HBBBBBB", reply, 0, (seq + 1) & 0xFFFF, session, FTP_ACK, 0, opcode, 0, 0
            )
        else:
            # no file system: every request fails with FileNotFound, so MAVProxy
            # falls back to the parameter protocol at once
            struct.pack_into(
                "<HBBBBBB", reply, 0, (seq + 1) & 0xFFFF, session, FTP_NAK, 1, opcode, 0, 0
            )
            reply[12] = FTP_ERR_FILE_NOT_FOUND
        link.send(
            MSG.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            ),
            peer=getattr(msg, "_peer", None),
        )

    def on_timesync(self, link: Link, msg: Any) -> None:
        if msg.tc1 != 0:
            return  # a response to someone else's request
        target_system = getattr(msg, "target_system", 0)
        if target_system not in (0, self.vehicle.sysid):
            return
        now_ns = int(self.vehicle.t_s * 1e9)
        reply = MSG.MAVLink_timesync_message(now_ns, msg.ts1)
        if hasattr(reply, "target_system"):
            reply.target_system = msg.get_srcSystem()
            reply.target_component = msg.get_srcComponent()
        link.send(reply, peer=getattr(msg, "_peer", None))

    def on_heartbeat(self, link: Link, msg: Any) -> None:
        if int(msg.autopilot) == MSG.MAV_AUTOPILOT_INVALID:  # not another autopilot
            self.vehicle.ap.on_peer_heartbeat(msg.get_srcSystem(), msg.get_srcComponent())

    def on_ping(self, link: Link, msg: Any) -> None:
        if msg.target_system != 0:
            return  # a ping response, not a request
        link.send(
            MSG.MAVLink_ping_message(
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
            ),
            peer=getattr(msg, "_peer", None),
        )
