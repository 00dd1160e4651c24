"""The field's fence uploaded to the vehicle mock over the mission protocol
(MISSION_TYPE_FENCE), both personalities, and read back from what the mock stored."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from offboard.app.mission_factory import FieldSite, fence_for_autopilot
from offboard.autopilot import TelemetryDecoder, VehicleLink
from offboard.autopilot.fence_upload import FenceUploadError, upload_fence
from offboard.mavlink import MavlinkEndpoint
from offboard.missions.fields.fence import (
    FENCE_VERTEX_EXCLUSION,
    FENCE_VERTEX_INCLUSION,
    FenceVertex,
)
from offboard.profile import load_profile
from tests.offboard.mock_harness import REPO, running_mock

HOME = (47.397742, 8.545594)  # the mock's home (vehicle_mock/profile.py)


async def _link(url: str) -> tuple[MavlinkEndpoint, VehicleLink]:
    endpoint = await MavlinkEndpoint.open(url, source_system=1, source_component=191)
    link = VehicleLink(endpoint, TelemetryDecoder(), command_timeout_s=2.0)
    await asyncio.wait_for(link.autopilot_heartbeat.wait(), 10)
    return endpoint, link


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
async def test_the_example_fields_fence_is_stored_by_the_mock(personality, tmp_path) -> None:
    profile = load_profile(REPO / "configs" / "sim-px4-field.toml")
    site = FieldSite(profile)
    coverage = site.place(HOME, np.zeros(3))
    vertices = fence_for_autopilot(site, coverage)
    async with running_mock(personality, tmp_path) as (vehicle, _runner, url):
        endpoint, link = await _link(url)
        try:
            await upload_fence(link, vertices)
        finally:
            await link.stop()
            await endpoint.close()
        stored = vehicle.microservices.fence_polygons()
        uploads = vehicle.microservices.fence_uploads
    assert uploads == 1
    assert [command for command, _ in stored] == [FENCE_VERTEX_INCLUSION, FENCE_VERTEX_EXCLUSION]
    inclusion = [(v.lat_deg, v.lon_deg) for v in vertices if v.command == FENCE_VERTEX_INCLUSION]
    assert np.abs(np.array(stored[0][1]) - np.array(inclusion)).max() < 1.5e-7
    # the exclusion zone as drawn in the KML
    assert np.abs(np.array(stored[1][1]) - np.array(site.field.exclusions[0])).max() < 1.5e-7
    # the inclusion polygon is the boundary grown by the fence margin: 4 corners, each
    # outside the field
    assert len(inclusion) == 4


async def test_a_fence_the_autopilot_refuses_is_an_error_naming_its_answer(tmp_path) -> None:
    # param1 says 4 vertices, only 3 follow: the mock answers as the stacks do
    bad = [FenceVertex(FENCE_VERTEX_INCLUSION, 4, HOME[0] + k * 1e-4, HOME[1]) for k in range(3)]
    async with running_mock("px4", tmp_path) as (vehicle, _runner, url):
        endpoint, link = await _link(url)
        try:
            with pytest.raises(FenceUploadError, match="MAV_MISSION_INVALID_PARAM1 after 3 of 3"):
                await upload_fence(link, bad)
        finally:
            await link.stop()
            await endpoint.close()
        assert vehicle.microservices.fence == []
