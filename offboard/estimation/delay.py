"""Link delay, pure: the history of the commands sent and a state predictor over the
round trip (docs/control.md, "Through the link's delay").

The telemetry leg delays the state by ``d_obs``, the command leg delays each command by
``d_cmd``; the round trip ``d = d_obs + d_cmd``. With the control tick ``dt`` and
``n = round(d / dt)``, the state received at tick ``k`` was produced by the commands sent
up to tick ``k - 1 - n``: that one is the input "applied over the last interval" an
observer must integrate. The ``n`` commands sent since (ticks ``k - n .. k - 1``) are
still in flight; propagating the received position and velocity over them (each held
for its tick, acceleration ``F / m - g e_z + r`` with ``r`` the filtered residual
acceleration the measurements show) gives the state when the command now computed
lands: a Smith predictor on the point-mass model.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.estimation.hover_thrust import GRAVITY_MPS2


@dataclass(frozen=True)
class SentCommand:
    """What one tick sent: the world force it asked for (the sent thrust along the
    attitude it asked for), the thrust itself (N, through the thrust map; None when no
    thrust was flown on the law's behalf) and the mass the law was told."""

    force_world_n: np.ndarray
    thrust_n: float | None
    thrust_norm: float
    mass_kg: float
    dt_s: float


class CommandHistory:
    """The last ``capacity`` commands sent, newest last."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self._items: deque[SentCommand] = deque(maxlen=capacity)

    @property
    def capacity(self) -> int:
        maxlen = self._items.maxlen
        assert maxlen is not None
        return maxlen

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        self._items.clear()

    def push(self, command: SentCommand) -> None:
        self._items.append(command)

    def ago(self, ticks: int) -> SentCommand | None:
        """The command sent ``ticks`` ticks before the newest (0: the newest); None if
        the history does not reach that far."""
        if ticks < 0 or ticks >= len(self._items):
            return None
        return self._items[-1 - ticks]

    def newest(self, count: int) -> list[SentCommand]:
        """The newest ``count`` commands (fewer if not yet sent), oldest first."""
        if count <= 0:
            return []
        return list(self._items)[-count:]


@dataclass(frozen=True)
class PredictorConfig:
    # first-order filter on the residual acceleration (what the force model misses:
    # the thrust map's error, a biased mass, steady wind); 0 disables the residual
    residual_filter_s: float = 0.5
    max_residual_mps2: float = 5.0
    # every in-flight acceleration is bounded by this (the vehicle cannot do more)
    max_accel_mps2: float = 2.0 * GRAVITY_MPS2
    gravity_mps2: float = GRAVITY_MPS2


class StatePredictor:
    """Propagates a delayed position/velocity over the commands still in flight."""

    def __init__(self, config: PredictorConfig | None = None) -> None:
        self.config = config or PredictorConfig()
        self.reset()

    def reset(self) -> None:
        self.residual_mps2: np.ndarray = np.zeros(3)
        self._velocity_prev: np.ndarray | None = None

    def observe(
        self,
        dt_s: float,
        velocity_enu_mps: np.ndarray,
        applied_force_n: np.ndarray | None,
        mass_kg: float,
    ) -> None:
        """Update the residual from the received velocity and the force that produced
        it (the aligned applied force, None if not known); ``mass_kg`` the mass the law
        was told when that force was sent."""
        cfg = self.config
        velocity = np.asarray(velocity_enu_mps, dtype=float)
        prev, self._velocity_prev = self._velocity_prev, velocity.copy()
        if prev is None or applied_force_n is None or dt_s <= 0.0 or cfg.residual_filter_s <= 0:
            return
        if not (mass_kg > 0.0 and math.isfinite(mass_kg)):
            return
        seen = (velocity - prev) / dt_s - np.asarray(applied_force_n, float) / mass_kg
        seen[2] += cfg.gravity_mps2
        if not np.all(np.isfinite(seen)):
            return
        blend = 1.0 - math.exp(-dt_s / cfg.residual_filter_s)
        residual = self.residual_mps2 + blend * (seen - self.residual_mps2)
        limit = cfg.max_residual_mps2
        self.residual_mps2 = np.asarray(np.clip(residual, -limit, limit), dtype=float)

    def acceleration(self, command: SentCommand) -> np.ndarray:
        """The acceleration ``command`` gives the point mass (bounded)."""
        cfg = self.config
        accel = np.asarray(command.force_world_n, dtype=float) / command.mass_kg
        accel[2] -= cfg.gravity_mps2
        accel += self.residual_mps2
        norm = float(np.linalg.norm(accel))
        if norm > cfg.max_accel_mps2:
            accel *= cfg.max_accel_mps2 / norm
        bounded: np.ndarray = accel
        return bounded

    def predict(
        self,
        position_enu_m: np.ndarray,
        velocity_enu_mps: np.ndarray,
        in_flight: Sequence[SentCommand],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity after every command of ``in_flight`` (oldest first)
        has been held for its tick: exact for a point mass under those forces."""
        position = np.asarray(position_enu_m, dtype=float).copy()
        velocity = np.asarray(velocity_enu_mps, dtype=float).copy()
        for command in in_flight:
            if not (command.mass_kg > 0.0 and command.dt_s > 0.0):
                raise ValueError(f"in-flight command with mass/dt not positive: {command!r}")
            accel = self.acceleration(command)
            dt = command.dt_s
            position += velocity * dt + 0.5 * accel * dt * dt
            velocity += accel * dt
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            raise ValueError("state prediction is not finite")
        return position, velocity


__all__ = ["CommandHistory", "PredictorConfig", "SentCommand", "StatePredictor"]
