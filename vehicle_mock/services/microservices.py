"""The small protocols a ground station probes: mission (no mission storage, but a
geofence: MISSION_TYPE_FENCE uploads and downloads of polygon and circle items, as
both stacks take them), MAVFTP (no file system), TIMESYNC and PING; and the
HEARTBEATs of ground stations and companions, which an autopilot's GCS failsafe
listens to."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Any

from offboard.mavlink import mavlink_dialect as mavlink

if TYPE_CHECKING:
    from vehicle_mock.services.context import Vehicle
    from vehicle_mock.services.link import Link

MSG = mavlink
FENCE = MSG.MAV_MISSION_TYPE_FENCE
FENCE_POLYGON_COMMANDS = (
    MSG.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MSG.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
)
FENCE_CIRCLE_COMMANDS = (
    MSG.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MSG.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
)
# ArduCopter's limit (PX4's depends on its storage; more than a field needs)
MAX_FENCE_ITEMS = 255


def fence_problem(items: list[Any]) -> int | None:
    """The MAV_MISSION_RESULT that refuses these fence items, or None if they are good:
    polygons of at least 3 vertices whose param1 is the vertex count, in one run each;
    circles with a positive radius; latitudes and longitudes in range."""
    k = 0
    while k < len(items):
        item = items[k]
        command = int(item.command)
        if not (-90e7 <= int(item.x) <= 90e7 and -180e7 <= int(item.y) <= 180e7):
            return int(MSG.MAV_MISSION_INVALID_PARAM5_X)
        if command in FENCE_CIRCLE_COMMANDS:
            if not float(item.param1) > 0.0:
                return int(MSG.MAV_MISSION_INVALID_PARAM1)
            k += 1
            continue
        if command not in FENCE_POLYGON_COMMANDS:
            return int(MSG.MAV_MISSION_UNSUPPORTED)
        n = int(float(item.param1))
        if n < 3 or k + n > len(items):
            return int(MSG.MAV_MISSION_INVALID_PARAM1)
        for member in items[k : k + n]:
            if int(member.command) != command or int(float(member.param1)) != n:
                return int(MSG.MAV_MISSION_INVALID_PARAM1)
        k += n
    return None


# MAVFTP
FTP_ACK, FTP_NAK = 128, 129
FTP_ERR_FILE_NOT_FOUND = 10
FTP_OP_TERMINATE_SESSION, FTP_OP_RESET_SESSIONS = 1, 13


class MicroServices:
    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        # the stored geofence: MISSION_ITEM_INT messages as uploaded
        self.fence: list[Any] = []
        self.fence_uploads = 0  # completed uploads
        self._fence_incoming: list[Any | None] | None = None

    def fence_polygons(self) -> list[tuple[int, list[tuple[float, float]]]]:
        """The stored fence's polygons: (command, [(lat, lon) deg, ...])."""
        polygons: list[tuple[int, list[tuple[float, float]]]] = []
        k = 0
        while k < len(self.fence):
            item = self.fence[k]
            if int(item.command) in FENCE_CIRCLE_COMMANDS:
                k += 1
                continue
            n = int(float(item.param1))
            ring = [(int(i.x) * 1e-7, int(i.y) * 1e-7) for i in self.fence[k : k + n]]
            polygons.append((int(item.command), ring))
            k += n
        return polygons

    def on_mission_request_list(self, link: Link, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        mission_type = getattr(msg, "mission_type", 0)
        count = len(self.fence) if mission_type == FENCE else 0
        link.send(
            MSG.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), count, mission_type
            ),
            peer=getattr(msg, "_peer", None),
        )

    def on_mission_count(self, link: Link, msg: Any) -> None:
        if getattr(msg, "mission_type", 0) != FENCE:
            # no mission storage: an upload is refused as a stack without it would
            self._reply_mission_ack(link, msg, MSG.MAV_MISSION_UNSUPPORTED)
            return
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        count = int(msg.count)
        if count == 0:
            self.fence = []
            self._fence_incoming = None
            self._reply_mission_ack(link, msg, MSG.MAV_MISSION_ACCEPTED)
            return
        if count > MAX_FENCE_ITEMS:
            self._reply_mission_ack(link, msg, MSG.MAV_MISSION_NO_SPACE)
            return
        self._fence_incoming = [None] * count
        self._request_fence_item(link, msg, 0)

    def on_mission_item_int(self, link: Link, msg: Any) -> None:
        if getattr(msg, "mission_type", 0) != FENCE or self._fence_incoming is None:
            return
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        incoming = self._fence_incoming
        seq = int(msg.seq)
        expected = next((k for k, item in enumerate(incoming) if item is None), len(incoming))
        if seq != expected:
            # a repeat of an item already taken (our request crossed it): ask again
            self._request_fence_item(link, msg, expected)
            return
        incoming[seq] = msg
        if seq + 1 < len(incoming):
            self._request_fence_item(link, msg, seq + 1)
            return
        items = [item for item in incoming if item is not None]
        self._fence_incoming = None
        problem = fence_problem(items)
        if problem is not None:
            self._reply_mission_ack(link, msg, problem)
            return
        self.fence = items
        self.fence_uploads += 1
        self._reply_mission_ack(link, msg, MSG.MAV_MISSION_ACCEPTED)

    def on_mission_request_int(self, link: Link, msg: Any) -> None:
        """A fence download, item by item."""
        if getattr(msg, "mission_type", 0) != FENCE:
            return
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        seq = int(msg.seq)
        if not 0 <= seq < len(self.fence):
            self._reply_mission_ack(link, msg, MSG.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = self.fence[seq]
        link.send(
            MSG.MAVLink_mission_item_int_message(
                msg.get_srcSystem(), msg.get_srcComponent(), seq, item.frame, item.command,
                0, 0, item.param1, item.param2, item.param3, item.param4, item.x, item.y,
                item.z, FENCE,
            ),
            peer=getattr(msg, "_peer", None),
        )  # fmt: skip

    def _request_fence_item(self, link: Link, msg: Any, seq: int) -> None:
        link.send(
            MSG.MAVLink_mission_request_int_message(
                msg.get_srcSystem(), msg.get_srcComponent(), seq, FENCE
            ),
            peer=getattr(msg, "_peer", None),
        )

    def on_mission_clear_all(self, link: Link, msg: Any) -> None:
        if getattr(msg, "mission_type", 0) in (FENCE, MSG.MAV_MISSION_TYPE_ALL):
            self.fence = []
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
