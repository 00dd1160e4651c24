"""The real-firmware tier: skipped, with the reason, without firmware or a private network."""

from __future__ import annotations

import pytest

from vehicle_mock.firmware.locate import firmware_missing_reason, isolation_missing_reason


def require_firmware(autopilot: str) -> None:
    reason = firmware_missing_reason(autopilot) or isolation_missing_reason()
    if reason is not None:
        pytest.skip(reason)


@pytest.fixture
def px4_available():
    require_firmware("px4")


@pytest.fixture
def ardupilot_available():
    require_firmware("ardupilot")
