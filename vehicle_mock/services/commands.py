"""COMMAND_LONG / COMMAND_INT: the vehicle-level commands (messages, intervals,
reposition) here, the rest to the personality; one COMMAND_ACK for each."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.mavlink import mavlink_dialect as mavlink
from vehicle_mock.autopilot.types import MavResult
from vehicle_mock.services.streams import ID_AUTOPILOT_VERSION, ONE_SHOT, STREAMABLE

if TYPE_CHECKING:
    from vehicle_mock.services.context import Vehicle
    from vehicle_mock.services.link import Link

MSG = mavlink


class CommandService:
    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def on_command_long(self, link: Link, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        )
        self.execute(link, msg, msg.command, params)

    def on_command_int(self, link: Link, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        self.execute(link, msg, msg.command, params)

    def execute(self, link: Link, msg: Any, command: int, p: tuple[float, ...]) -> None:
        vehicle = self.vehicle
        vehicle.stats.commands[command] += 1
        peer = getattr(msg, "_peer", None)
        follow_up: list[Any] = []
        result: int
        if command == MSG.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0]) if math.isfinite(p[0]) else -1
            if msg_id in STREAMABLE or msg_id in ONE_SHOT:
                follow_up = vehicle.build_messages(msg_id)
                result = MavResult.ACCEPTED if follow_up else MavResult.DENIED
            else:
                result = MavResult.UNSUPPORTED
        elif command == MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            follow_up = vehicle.build_messages(ID_AUTOPILOT_VERSION)
            result = MavResult.ACCEPTED
        elif command == MSG.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = vehicle.streams.set_message_interval(link, p[0], p[1])
        elif command == MSG.MAV_CMD_DO_REPOSITION:
            result = self.reposition(p)
        elif command == MSG.MAV_CMD_GET_MESSAGE_INTERVAL:
            follow_up = [vehicle.streams.message_interval(link, p[0])]
            result = MavResult.ACCEPTED
        else:
            result = vehicle.ap.handle_command(command, p)
        ack = MSG.MAVLink_command_ack_message(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        link.send(ack, peer=peer)
        for message in follow_up:
            link.send(message, peer=peer)
        vehicle.streams.flush_events()

    def reposition(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_DO_REPOSITION: p5 lat deg, p6 lon deg, p7 alt AMSL m (NaN: keep)."""
        vehicle = self.vehicle
        ap = vehicle.ap
        if not ap.armed or ap.landed:
            return MavResult.TEMPORARILY_REJECTED
        target = ap.hold_position_enu_m.copy()
        if math.isfinite(p[4]) and math.isfinite(p[5]):
            target[:2] = vehicle.local_from_geodetic(p[4], p[5])
        if math.isfinite(p[6]):
            target[2] = ap.home_origin_enu_m[2] + p[6] - vehicle.profile.home.altitude_amsl_m
        if not np.all(np.abs(target - ap.home_origin_enu_m) < 1e5):
            return MavResult.DENIED
        return ap.reposition(target)
