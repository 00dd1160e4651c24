"""The propulsion battery the autopilot reports (BATTERY_STATUS, SYS_STATUS)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle_mock.profile import BatterySettings


@dataclass
class BatteryState:
    voltage_v: float
    current_a: float
    consumed_mah: float
    remaining_fraction: float


class Battery:
    """Propulsion pack: linear open-circuit voltage in state of charge, IR drop, and a
    current from the induced power of the thrust (momentum theory)."""

    def __init__(self, settings: BatterySettings) -> None:
        self.settings = settings
        self.consumed_mah = 0.0
        self.current_a = 0.0

    def step(self, dt_s: float, thrust_n: float, armed: bool) -> None:
        s = self.settings
        voltage = self.voltage_v
        if armed and voltage > 0.0:
            rho = 1.225
            induced_w = max(thrust_n, 0.0) ** 1.5 / math.sqrt(2.0 * rho * s.rotor_disk_area_m2)
            self.current_a = s.idle_current_a + s.power_factor * induced_w / voltage
        else:
            self.current_a = 0.3
        self.consumed_mah += self.current_a * dt_s / 3.6

    def force_remaining(self, fraction: float) -> None:
        """The pack at ``fraction`` of its capacity from now on (a sagging pack)."""
        fraction = min(max(fraction, 0.0), 1.0)
        self.consumed_mah = (1.0 - fraction) * self.settings.capacity_mah

    @property
    def remaining_fraction(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.settings.capacity_mah)

    @property
    def voltage_v(self) -> float:
        s = self.settings
        cell = s.cell_empty_v + (s.cell_full_v - s.cell_empty_v) * self.remaining_fraction
        return max(0.0, s.cells * cell - self.current_a * s.internal_resistance_ohm)

    def state(self) -> BatteryState:
        return BatteryState(
            self.voltage_v, self.current_a, self.consumed_mah, self.remaining_fraction
        )
