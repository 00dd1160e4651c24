"""The pilot's transmitter as the autopilot sees it: RC channels in, RC_CHANNELS out.

18 channels (PWM, us), centred at start with the throttle (channel 3) low, as a
SITL without a receiver. ``RC_CHANNELS_OVERRIDE`` sets them, as the real SITL's RC
input takes them from a ground station (ArduPilot from ``MAV_GCS_SYSID`` only, PX4
with ``COM_RC_IN_MODE`` allowing MAVLink; the mock from anyone); a test may call
:meth:`RcInput.set` instead. The vehicle streams them as ``RC_CHANNELS`` (65).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from offboard.mavlink import mavlink_dialect as mavlink

if TYPE_CHECKING:
    from vehicle_mock.services.context import Vehicle

CHANNELS = 18
CENTRE_PWM = 1500
THROTTLE_LOW_PWM = 1000
UINT16_MAX = 65535


def default_pwm(channel: int) -> int:
    return THROTTLE_LOW_PWM if channel == 3 else CENTRE_PWM


class RcInput:
    """See the module docstring."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.pwm = [default_pwm(ch) for ch in range(1, CHANNELS + 1)]
        self.rssi = 255  # "unknown", as SITL reports it

    def set(self, channel: int, pwm: int) -> None:
        if not 1 <= channel <= CHANNELS or not 800 <= pwm <= 2200:
            raise ValueError(f"RC channel {channel} = {pwm}: channel 1..18, 800..2200 us")
        self.pwm[channel - 1] = pwm

    def on_rc_channels_override(self, _link: Any, msg: Any) -> None:
        if not self.vehicle.addressed_to_us(msg.target_system, msg.target_component):
            return
        for channel in range(1, CHANNELS + 1):
            value = int(getattr(msg, f"chan{channel}_raw", 0))
            # channels 1-8: 0 releases, UINT16_MAX leaves; 9-18: 0 / UINT16_MAX leave,
            # UINT16_MAX - 1 releases (MAVLink's RC_CHANNELS_OVERRIDE)
            release = value == 0 if channel <= 8 else value == UINT16_MAX - 1
            if release:
                self.pwm[channel - 1] = default_pwm(channel)
            elif 800 <= value <= 2200:
                self.pwm[channel - 1] = value

    def message(self) -> Any:
        return mavlink.MAVLink_rc_channels_message(
            self.vehicle.time_boot_ms, CHANNELS, *self.pwm, self.rssi
        )


__all__ = ["CHANNELS", "RcInput"]
