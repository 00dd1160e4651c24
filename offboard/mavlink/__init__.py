"""The asyncio MAVLink wire layer shared by the offboard process and the vehicle mock.

```python
from offboard.mavlink import MavlinkEndpoint, parse_connection_url, mavlink_dialect
ep = await MavlinkEndpoint.open("udpin://0.0.0.0:14540", source_system=1, source_component=191)
ep.send(ep.mav.heartbeat_encode(...))          # or any pymavlink message object
async for msg in ep.messages("HEARTBEAT"): ...  # or ep.subscribe(...) -> asyncio.Queue
ep.add_handler(callback, "ATTITUDE")            # synchronous, lowest latency
hb = await ep.recv_match("HEARTBEAT", timeout_s=3)
ep.stats.as_dict() ; await ep.close()
```
"""

from offboard.connection_url import ConnectionSpec, parse_connection_url
from offboard.mavlink.dialect import (
    MAV_FUEL_TYPE_GAS,
    MAV_FUEL_TYPE_LIQUID,
    MAV_FUEL_TYPE_UNKNOWN,
    MAVLINK_MSG_ID_FUEL_STATUS,
    MAVLink_fuel_status_message,
    mavlink_dialect,
    new_mavlink,
)
from offboard.mavlink.endpoint import EndpointStats, MavlinkEndpoint
from offboard.mavlink.signing import SigningConfig, signing_timestamp_now
from offboard.mavlink.tlog import TlogWriter, read_tlog

__all__ = [
    "MAVLINK_MSG_ID_FUEL_STATUS",
    "MAV_FUEL_TYPE_GAS",
    "MAV_FUEL_TYPE_LIQUID",
    "MAV_FUEL_TYPE_UNKNOWN",
    "ConnectionSpec",
    "EndpointStats",
    "MAVLink_fuel_status_message",
    "MavlinkEndpoint",
    "SigningConfig",
    "TlogWriter",
    "mavlink_dialect",
    "new_mavlink",
    "parse_connection_url",
    "read_tlog",
    "signing_timestamp_now",
]
