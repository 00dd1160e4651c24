"""The landed detector: on the ground contact (or near the ground and slow) and not
pushing up hard, for a moment; airborne once clearly above the ground."""

from __future__ import annotations

from offboard.frames import GRAVITY_MPS2
from vehicle_mock.plant import PlantState

# near the ground: within this height and slower than this climb rate
NEAR_GROUND_M = 0.05
NEAR_GROUND_CLIMB_MPS = 0.3
# armed, pushing up with more than this share of the weight is not landing
LIFT_OFF_THRUST_RATIO = 1.05
CONFIRM_S = 0.3
AIRBORNE_HEIGHT_M = 0.1


class LandedDetector:
    """``landed`` from the truth state; boots landed."""

    def __init__(self) -> None:
        self.landed = True
        self.landed_since_t_s = 0.0
        self.took_off_since_arming = False
        self._maybe_landed_since_t_s: float | None = 0.0

    def on_arming(self, t_s: float) -> None:
        self.took_off_since_arming = False
        self.landed_since_t_s = t_s

    def update(
        self, state: PlantState, ground_z_m: float, t_s: float, armed: bool, thrust_n: float
    ) -> bool:
        """Update on the state of the start of a tick; True when it has just landed."""
        height = state.position_enu_m[2] - ground_z_m
        near_ground = state.on_ground or (
            height < NEAR_GROUND_M and abs(state.velocity_enu_mps[2]) < NEAR_GROUND_CLIMB_MPS
        )
        weight_n = state.total_mass_kg * GRAVITY_MPS2
        maybe = near_ground and (not armed or thrust_n < LIFT_OFF_THRUST_RATIO * weight_n)
        if maybe:
            if self._maybe_landed_since_t_s is None:
                self._maybe_landed_since_t_s = t_s
            if not self.landed and t_s - self._maybe_landed_since_t_s >= CONFIRM_S:
                self.landed = True
                self.landed_since_t_s = t_s
                return True
        else:
            self._maybe_landed_since_t_s = None
            if self.landed and height > AIRBORNE_HEIGHT_M:
                self.landed = False
                self.took_off_since_arming = True
        return False
