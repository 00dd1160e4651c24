"""Run the vehicle mock in-process (same event loop) for closed-loop tests.

The mock runs in lockstep: sim time only advances when our setpoint arrives, so
results do not depend on how loaded the machine is.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from pathlib import Path

from offboard.app.flight import FlightOptions
from offboard.missions import SprayPassConfig
from offboard.profile import Profile, load_profile
from vehicle_mock.profile import LinkSettings
from vehicle_mock.profile import load_profile as load_mock_profile
from vehicle_mock.runner import VehicleRunner
from vehicle_mock.vehicle import MockVehicle

REPO = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextlib.asynccontextmanager
async def running_mock(
    personality: str,
    state_dir: Path,
    *,
    lockstep: bool = True,
    liquid_l: float | None = None,
    params: dict[str, float] | None = None,
    mock_sections: dict[str, dict] | None = None,
    port: int | None = None,
    ground_station_port: int | None = None,
    forward: bool = False,
):
    """Yields ``(vehicle, runner, url_for_offboard)``; ``mock_sections`` replace fields
    of the mock profile's sections (e.g. ``{"px4": {"offboard_stream_min_s": 3.0}}``);
    ``port``: where the mock sends (a relay in between), else a free port;
    ``ground_station_port``: also send a GCS link (normal mode) to that UDP port;
    ``forward``: route between the links (a companion's STATUSTEXT reaches the GCS)."""
    port = port or free_udp_port()
    mock_profile, path = load_mock_profile(REPO / "configs" / "mock" / "fast-test")
    if mock_sections:
        mock_profile = mock_profile.model_copy(
            update={
                section: getattr(mock_profile, section).model_copy(update=fields)
                for section, fields in mock_sections.items()
            }
        )
    vehicle = MockVehicle(
        personality,
        mock_profile,
        params_path=state_dir / f"{personality}-params.json",
        profile_dir=path.parent,
        lockstep=lockstep,
    )
    if liquid_l is not None:
        density_kg_per_l = vehicle.plant.params.tank.liquid_density_kgpm3 / 1000.0
        vehicle.plant.set_liquid_mass_kg(liquid_l * density_kg_per_l)
    for name, value in (params or {}).items():
        vehicle.ap.params.set(name, value, persist=False)
    runner = VehicleRunner(vehicle, lockstep=lockstep)
    links = [LinkSettings(url=f"udpout://127.0.0.1:{port}", mode="onboard", forward=forward)]
    if ground_station_port is not None:
        links.append(LinkSettings(url=f"udpout://127.0.0.1:{ground_station_port}", forward=forward))
    await runner.open_links(links)
    task = asyncio.create_task(runner.run())
    try:
        yield vehicle, runner, f"udpin://127.0.0.1:{port}"
    finally:
        runner.stop()
        await asyncio.wait_for(task, 10.0)
        await runner.close()


def vehicle_clock_options(tmp_path: Path, url: str) -> FlightOptions:
    """A test flight: on the vehicle's clock, records under ``tmp_path``, no console."""
    return FlightOptions(
        connect_url=url,
        clock="vehicle",
        record_dir=tmp_path / "records",
        console=False,
        install_signal_handlers=False,
    )


def sim_profile(personality: str, **sections) -> Profile:
    """configs/sim-<personality> with whole sections or fields replaced."""
    profile = load_profile(REPO / "configs" / f"sim-{personality}")
    updates = {}
    for section, fields in sections.items():
        current = getattr(profile, section)
        updates[section] = current.model_copy(update=fields)
    return profile.model_copy(update=updates)


SHORT_PASS = SprayPassConfig(
    width_m=10.0, length_m=20.0, line_spacing_m=5.0, speed_mps=4.0, altitude_m=3.0, hold_s=1.0
)


async def wait_for(predicate, timeout_s: float = 20.0, poll_s: float = 0.02) -> None:
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(poll_s)
