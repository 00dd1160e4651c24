"""Telemetry streams: one :class:`Link` per endpoint and the schedule of what is due on it.

Each link keeps its own interval per message (the personality's defaults, then
SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM); :meth:`StreamScheduler.publish`
runs after every step of simulated time and sends what has come due.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from offboard.mavlink import MAVLINK_MSG_ID_FUEL_STATUS
from offboard.mavlink import mavlink_dialect as mavlink
from vehicle_mock.autopilot.types import MavResult
from vehicle_mock.services.link import Link

if TYPE_CHECKING:
    from vehicle_mock.autopilot.types import Estimate
    from vehicle_mock.services.context import Vehicle

MSG = mavlink
ID_HEARTBEAT = MSG.MAVLINK_MSG_ID_HEARTBEAT
ID_SYS_STATUS = MSG.MAVLINK_MSG_ID_SYS_STATUS
ID_SYSTEM_TIME = MSG.MAVLINK_MSG_ID_SYSTEM_TIME
ID_ATTITUDE = MSG.MAVLINK_MSG_ID_ATTITUDE
ID_ATTITUDE_QUATERNION = MSG.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
ID_LOCAL_POSITION_NED = MSG.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ID_GLOBAL_POSITION_INT = MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
ID_VFR_HUD = MSG.MAVLINK_MSG_ID_VFR_HUD
ID_BATTERY_STATUS = MSG.MAVLINK_MSG_ID_BATTERY_STATUS
ID_HOME_POSITION = MSG.MAVLINK_MSG_ID_HOME_POSITION
ID_EXTENDED_SYS_STATE = MSG.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
ID_AUTOPILOT_VERSION = MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION
ID_FUEL_STATUS = MAVLINK_MSG_ID_FUEL_STATUS
ID_RC_CHANNELS = MSG.MAVLINK_MSG_ID_RC_CHANNELS
ID_ESTIMATOR_STATUS = MSG.MAVLINK_MSG_ID_ESTIMATOR_STATUS

# Messages the mock can stream (and send once on MAV_CMD_REQUEST_MESSAGE).
STREAMABLE = (
    ID_HEARTBEAT,
    ID_SYS_STATUS,
    ID_SYSTEM_TIME,
    ID_ATTITUDE,
    ID_ATTITUDE_QUATERNION,
    ID_LOCAL_POSITION_NED,
    ID_GLOBAL_POSITION_INT,
    ID_VFR_HUD,
    ID_BATTERY_STATUS,
    ID_HOME_POSITION,
    ID_EXTENDED_SYS_STATE,
    ID_FUEL_STATUS,
    ID_RC_CHANNELS,
    ID_ESTIMATOR_STATUS,
)
ONE_SHOT = (ID_AUTOPILOT_VERSION,)
# lockstep: these go out every lockstep period, whatever the intervals say
LOCKSTEP_STREAMS = (ID_ATTITUDE, ID_ATTITUDE_QUATERNION, ID_LOCAL_POSITION_NED)


class StreamScheduler:
    """What each link streams and when (simulated time), and the immediate events."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def new_link(self, endpoint: Any, mode: str, name: str) -> Link:
        """A link streaming the personality's defaults for ``mode``, all due now."""
        vehicle = self.vehicle
        link = Link(endpoint=endpoint, mode=mode, name=name)
        for msg_id, hz in vehicle.ap.default_stream_rates_hz(mode).items():
            link.intervals_s[msg_id] = 1.0 / hz
            link.next_due_s[msg_id] = vehicle.t_s
        return link

    def publish(self) -> None:
        vehicle = self.vehicle
        ap = vehicle.ap
        now = vehicle.t_s
        heartbeat_now = ap.heartbeat_due
        ap.heartbeat_due = False
        estimate = vehicle.reported_estimate()
        texts = ap.statustexts
        ap.statustexts = []
        cache: dict[int, list[Any]] = {}
        for link in vehicle.links:
            if heartbeat_now:
                link.send(self._build(ID_HEARTBEAT, estimate, cache)[0])
                link.next_due_s[ID_HEARTBEAT] = now + link.intervals_s.get(ID_HEARTBEAT, 1.0)
            for text in texts:
                link.send(vehicle.encoders.statustext(text))
            for msg_id, interval in link.intervals_s.items():
                if interval <= 0.0:
                    continue
                if vehicle.lockstep and msg_id in LOCKSTEP_STREAMS:
                    continue
                due = link.next_due_s.get(msg_id, now)
                if now + 1e-9 >= due:
                    for message in self._build(msg_id, estimate, cache):
                        link.send(message)
                    link.next_due_s[msg_id] = max(due + interval, now + 0.5 * interval)
            if vehicle.lockstep:
                for msg_id in LOCKSTEP_STREAMS:
                    for message in self._build(msg_id, estimate, cache):
                        link.send(message)

    def _build(self, msg_id: int, estimate: Estimate, cache: dict[int, list[Any]]) -> list[Any]:
        if msg_id not in cache:
            cache[msg_id] = self.vehicle.encoders.build(msg_id, estimate)
        return cache[msg_id]

    def flush_events(self) -> None:
        """After a command: the immediate HEARTBEAT and any STATUSTEXT, on every link."""
        vehicle = self.vehicle
        ap = vehicle.ap
        if ap.heartbeat_due or ap.statustexts:
            heartbeat = vehicle.encoders.build(ID_HEARTBEAT)[0] if ap.heartbeat_due else None
            texts = ap.statustexts
            ap.statustexts = []
            ap.heartbeat_due = False
            for link in vehicle.links:
                if heartbeat is not None:
                    link.send(heartbeat)
                for text in texts:
                    link.send(vehicle.encoders.statustext(text))

    # --- the client's requests ----------------------------------------------------------

    def set_message_interval(self, link: Link, msg_id_f: float, interval_us_f: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL; MAV_RESULT."""
        vehicle = self.vehicle
        if not (math.isfinite(msg_id_f) and math.isfinite(interval_us_f)):
            return MavResult.DENIED
        msg_id = int(msg_id_f)
        interval_us = int(interval_us_f)
        if msg_id == ID_HEARTBEAT and not vehicle.ap.heartbeat_interval_settable:
            return MavResult.FAILED  # as PX4 v1.16 answers it
        if msg_id not in STREAMABLE:
            return MavResult.UNSUPPORTED
        if interval_us < 0:
            link.intervals_s[msg_id] = 0.0
        elif interval_us == 0:
            default = vehicle.ap.default_stream_rates_hz(link.mode).get(msg_id)
            link.intervals_s[msg_id] = 1.0 / default if default else 0.0
        else:
            # the finest period is one tick (PX4 serves ATTITUDE up to its topic rate)
            link.intervals_s[msg_id] = max(interval_us * 1e-6, vehicle.tick_s)
        link.next_due_s[msg_id] = vehicle.t_s
        return MavResult.ACCEPTED

    def message_interval(self, link: Link, msg_id_f: float) -> Any:
        """The MESSAGE_INTERVAL answering MAV_CMD_GET_MESSAGE_INTERVAL."""
        msg_id = int(msg_id_f) if math.isfinite(msg_id_f) else -1
        interval = link.intervals_s.get(msg_id, 0.0)
        interval_us = int(interval * 1e6) if interval > 0 else -1
        if msg_id not in STREAMABLE:
            interval_us = 0
        return MSG.MAVLink_message_interval_message(msg_id, interval_us)

    def on_request_data_stream(self, link: Link, msg: Any) -> None:
        vehicle = self.vehicle
        if not vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        stream_groups = vehicle.ap.data_stream_groups
        if not stream_groups:
            return  # a stack without the deprecated stream requests ignores them
        groups = (
            list(stream_groups)
            if msg.req_stream_id == MSG.MAV_DATA_STREAM_ALL
            else [msg.req_stream_id]
        )
        rate = msg.req_message_rate
        for group in groups:
            for msg_id in stream_groups.get(group, ()):
                if msg.start_stop and rate > 0:
                    link.intervals_s[msg_id] = max(1.0 / rate, vehicle.tick_s)
                    link.next_due_s[msg_id] = vehicle.t_s
                else:
                    link.intervals_s[msg_id] = 0.0
