"""The parameter protocol: PARAM_REQUEST_LIST / _READ / PARAM_SET over the
personality's parameter table, in the stack's wire encoding."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from offboard.mavlink import mavlink_dialect as mavlink
from offboard.mavlink.params import decode_param_id, encode_param_id
from vehicle_mock.autopilot.parameter_table import ParamError

if TYPE_CHECKING:
    from vehicle_mock.services.context import Vehicle
    from vehicle_mock.services.link import Link

MSG = mavlink


class ParameterService:
    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def param_value(self, name: str) -> Any:
        params = self.vehicle.ap.params
        spec = params.specs[name]
        return MSG.MAVLink_param_value_message(
            encode_param_id(name),
            params.wire_value(name),
            spec.param_type,
            len(params.names),
            params.index_of(name),
        )

    def on_param_request_list(self, link: Link, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        peer = getattr(msg, "_peer", None)
        for name in self.vehicle.ap.params.names:
            link.send(self.param_value(name), peer=peer)

    def on_param_request_read(self, link: Link, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        params = self.vehicle.ap.params
        if msg.param_index >= 0:
            if msg.param_index >= len(params.names):
                return
            name = params.names[msg.param_index]
        else:
            name = decode_param_id(msg.param_id)
            if name not in params:
                return  # unknown: PX4 and ArduPilot stay silent
        link.send(self.param_value(name), peer=getattr(msg, "_peer", None))

    def on_param_set(self, link: Link, msg: Any) -> None:
        vehicle = self.vehicle
        if not vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        ap = vehicle.ap
        params = ap.params
        name = decode_param_id(msg.param_id)
        if name not in params:
            ap.counters.count("param_set_unknown")
            return
        try:
            value = params.value_from_wire(name, msg.param_value, msg.param_type)
            params.set(name, value)
        except ParamError as exc:
            ap.counters.count("param_set_rejected")
            ap.say(MSG.MAV_SEVERITY_WARNING, str(exc))
        # the answer is always the value now in force
        for each in vehicle.links:
            each.send(self.param_value(name))
        vehicle.streams.flush_events()
