"""A field over two tank loads on the vehicle mock, in lockstep: plan, fence (ours and
the autopilot's), spray until the tank runs dry, hand back (return), land, refill,
``--resume`` from the breakpoint, finish; the as-applied figures of both flights.

The field is configs/fields/example-field.kml (one exclusion zone) with less liquid
aboard than it needs (``--liquid`` L at the start, refilled to the tank's capacity),
flown by configs/sim-px4-field's profile (or its ArduPilot twin). Prints each
flight's outcome, the breakpoint, the as-applied figures and the CPU seconds.

    python benchmarks/field_refill.py [--json OUT.json] [--personality px4] [--liquid 8]
        [--records DIR]
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from offboard.app.flight import Flight  # noqa: E402
from offboard.profile import load_profile  # noqa: E402
from tests.offboard.mock_harness import running_mock, vehicle_clock_options, wait_for  # noqa: E402


async def run(personality: str, liquid_l: float, folder: Path) -> dict[str, object]:
    profile = load_profile(REPO / "configs" / "sim-px4-field.toml")
    if personality == "ardupilot":
        base = load_profile(REPO / "configs" / "sim-ardupilot.toml")
        profile = base.model_copy(
            update={"mission": profile.mission, "name": "sim-ardupilot-field"}
        )
    out: dict[str, object] = {"personality": personality, "liquid_start_l": liquid_l}
    cpu0, wall0 = time.process_time(), time.monotonic()
    async with running_mock(personality, folder, liquid_l=liquid_l) as (vehicle, _runner, url):
        first = await Flight(profile, vehicle_clock_options(folder, url)).run()
        out["flight_1"] = {
            "outcome": first.outcome.value,
            "reason": first.reason,
            "breakpoint": {
                k: v
                for k, v in (first.summary.get("breakpoint") or {}).items()
                if k != "remaining_lines_lat_lon_deg"
            },
            "as_applied": first.summary.get("as_applied"),
            "fence_uploads": vehicle.microservices.fence_uploads,
            "record": str(first.record_dir),
        }
        await wait_for(lambda: not vehicle.ap.armed, timeout_s=600.0)
        density = vehicle.plant.params.tank.liquid_density_kgpm3 / 1000.0
        vehicle.plant.set_liquid_mass_kg(profile.tank.capacity_l * density)
        options = dataclasses.replace(vehicle_clock_options(folder, url), resume=first.record_dir)
        second = await Flight(profile, options).run()
        out["flight_2"] = {
            "outcome": second.outcome.value,
            "reason": second.reason,
            "as_applied": second.summary.get("as_applied"),
            "liquid_left_l": vehicle.plant.state.liquid_volume_l,
            "record": str(second.record_dir),
        }
    out["cpu_s"] = round(time.process_time() - cpu0, 1)
    out["wall_s"] = round(time.monotonic() - wall0, 1)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--personality", choices=("px4", "ardupilot"), default="px4")
    parser.add_argument("--liquid", type=float, default=8.0, help="litres at the start")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--records", type=Path, help="keep the two flight records here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.records or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        result = asyncio.run(run(args.personality, args.liquid, folder))
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text)


if __name__ == "__main__":
    main()
