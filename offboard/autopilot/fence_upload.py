"""A fence uploaded to the autopilot over the MAVLink mission protocol
(MISSION_TYPE_FENCE), so the autopilot's own geofence backs offboard's.

MISSION_COUNT -> the autopilot asks for each item (MISSION_REQUEST_INT, or the
older MISSION_REQUEST) -> MISSION_ITEM_INT per vertex
(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION, param1 the polygon's
vertex count, global frame) -> MISSION_ACK. Both PX4 and ArduPilot speak it.
A silent autopilot gets the count (or the last item) again, a few times.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Sequence
from typing import Any

from offboard.autopilot.link import VehicleLink
from offboard.mavlink import mavlink_dialect as mav
from offboard.missions.fields.fence import FenceVertex

logger = logging.getLogger(__name__)

MISSION_TYPE_FENCE = mav.MAV_MISSION_TYPE_FENCE


class FenceUploadError(RuntimeError):
    """The autopilot did not take the fence; the message says how far it got."""


def _result_name(result: int) -> str:
    entry = mav.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


async def upload_fence(
    link: VehicleLink,
    vertices: Sequence[FenceVertex],
    *,
    timeout_s: float | None = None,
    retries: int | None = None,
) -> None:
    """Upload ``vertices`` as the autopilot's fence; raises :class:`FenceUploadError`."""
    timeout = link.command_timeout_s if timeout_s is None else timeout_s
    attempts = link.command_retries if retries is None else retries
    system, component = link.target_system or 1, link.target_component
    queue: asyncio.Queue[Any] = asyncio.Queue()

    def on_message(msg: Any) -> None:
        if msg.get_srcSystem() != system:
            return
        if getattr(msg, "mission_type", 0) != MISSION_TYPE_FENCE:
            return
        queue.put_nowait(msg)

    def item(seq: int) -> Any:
        v = vertices[seq]
        return mav.MAVLink_mission_item_int_message(
            system,
            component,
            seq,
            mav.MAV_FRAME_GLOBAL,
            v.command,
            0,
            0,
            float(v.vertex_count),
            0.0,
            0.0,
            0.0,
            round(v.lat_deg * 1e7),
            round(v.lon_deg * 1e7),
            0.0,
            MISSION_TYPE_FENCE,
        )

    count = mav.MAVLink_mission_count_message(system, component, len(vertices), MISSION_TYPE_FENCE)
    link.endpoint.add_handler(on_message, "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
    try:
        last_sent: Any = count
        link.send(count)
        silent = 0
        sent = 0
        while True:
            try:
                msg = await asyncio.wait_for(queue.get(), timeout)
            except TimeoutError:
                silent += 1
                if silent >= attempts:
                    raise FenceUploadError(
                        f"fence upload: no answer after {sent} of {len(vertices)} items "
                        f"({attempts} x {timeout:g} s)"
                    ) from None
                link.send(last_sent)
                continue
            silent = 0
            kind = msg.get_type()
            if kind == "MISSION_ACK":
                result = int(msg.type)
                if result == mav.MAV_MISSION_ACCEPTED and sent >= len(vertices):
                    logger.info("fence: %d vertices uploaded", len(vertices))
                    return
                raise FenceUploadError(
                    f"fence upload: the autopilot answered {_result_name(result)} "
                    f"after {sent} of {len(vertices)} items"
                )
            seq = int(msg.seq)
            if not 0 <= seq < len(vertices):
                raise FenceUploadError(f"fence upload: the autopilot asked for item {seq}")
            last_sent = item(seq)
            link.send(last_sent)
            sent = max(sent, seq + 1)
    finally:
        link.endpoint.remove_handler(on_message)
