"""The example field's fence uploaded to real firmware and read back: PX4 v1.16 SITL
(SIH) or ArduCopter 4.7 SITL (its own quad), over the MAVLink mission protocol
(MISSION_TYPE_FENCE), as offboard uploads it before a field flight.

Prints the upload time, whether the items read back (MISSION_REQUEST_LIST /
MISSION_REQUEST_INT) are the ones sent, the largest coordinate difference and the
autopilot's last STATUSTEXTs. Both firmware bind 0.0.0.0: run it in its own
network namespace, e.g.

    unshare -n bash -c 'ip link set lo up && .venv/bin/python \\
        benchmarks/field_fence_firmware.py --autopilot px4 [--json OUT.json]'
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from offboard.app.mission_factory import FieldSite, fence_for_autopilot  # noqa: E402
from offboard.autopilot import TelemetryDecoder, VehicleLink  # noqa: E402
from offboard.autopilot.fence_upload import MISSION_TYPE_FENCE, upload_fence  # noqa: E402
from offboard.mavlink import MavlinkEndpoint  # noqa: E402
from offboard.mavlink import mavlink_dialect as mav  # noqa: E402
from offboard.profile import load_profile  # noqa: E402
from vehicle_mock.firmware.launch import start_arducopter, start_px4_sih  # noqa: E402
from vehicle_mock.firmware.locate import find_firmware  # noqa: E402

HOME = (47.397742, 8.545594)  # both SITLs' default home, next to the example field


async def run(autopilot: str, work: Path) -> dict[str, object]:
    if autopilot == "px4":
        process = start_px4_sih(find_firmware("px4"), 41, {"COM_RC_IN_MODE": "4"}, work / "px4")
        url = "udpin://127.0.0.1:14549"  # px4-rc.mavlink: instances above 9 send here
    else:
        process = start_arducopter(
            find_firmware("ardupilot"), 43, ["udpclient:127.0.0.1:14551"],
            params_path=None, workdir=work / "arducopter", model="quad",
        )  # fmt: skip
        url = "udpin://127.0.0.1:14551"
    try:
        endpoint = await MavlinkEndpoint.open(url, source_system=1, source_component=191)
        link = VehicleLink(endpoint, TelemetryDecoder(), command_timeout_s=2.0)
        await asyncio.wait_for(link.autopilot_heartbeat.wait(), 90.0)
        site = FieldSite(load_profile(REPO / "configs" / "sim-px4-field.toml"))
        vertices = fence_for_autopilot(site, site.place(HOME, np.zeros(3)))
        started = time.monotonic()
        await upload_fence(link, vertices, timeout_s=2.0, retries=5)
        upload_s = time.monotonic() - started
        system = link.target_system or 1
        endpoint.send(mav.MAVLink_mission_request_list_message(system, 1, MISSION_TYPE_FENCE))
        count = await endpoint.recv_match(
            "MISSION_COUNT", timeout_s=5.0, condition=lambda m: m.mission_type == MISSION_TYPE_FENCE
        )
        items = []
        for seq in range(int(count.count)):
            endpoint.send(
                mav.MAVLink_mission_request_int_message(system, 1, seq, MISSION_TYPE_FENCE)
            )
            items.append(
                await endpoint.recv_match(
                    "MISSION_ITEM_INT",
                    timeout_s=5.0,
                    condition=lambda m, s=seq: m.seq == s and m.mission_type == MISSION_TYPE_FENCE,
                )
            )
        endpoint.send(mav.MAVLink_mission_ack_message(system, 1, 0, MISSION_TYPE_FENCE))
        back = [(int(i.command), int(i.param1), i.x * 1e-7, i.y * 1e-7) for i in items]
        sent = [(v.command, v.vertex_count, v.lat_deg, v.lon_deg) for v in vertices]
        error = max(
            (max(abs(a[2] - b[2]), abs(a[3] - b[3])) for a, b in zip(back, sent, strict=False)),
            default=float("nan"),
        )
        result: dict[str, object] = {
            "autopilot": autopilot,
            "vertices": len(vertices),
            "upload_s": round(upload_s, 3),
            "read_back": len(back),
            "commands_match": [b[:2] for b in back] == [s[:2] for s in sent],
            "max_error_deg": error,
            "statustext": [t.text for t in link.status_texts][-5:],
        }
        await link.stop()
        await endpoint.close()
        return result
    finally:
        process.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        result = asyncio.run(run(args.autopilot, Path(tmp)))
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text)


if __name__ == "__main__":
    main()
