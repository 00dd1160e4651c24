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
from itertools import islice

import numpy as np

from offboard.estimation.hover_thrust import GRAVITY_MPS2
from offboard.vec import clip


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
        # the newest few of a long history: walk in from the newest end, not copy it all
        newest = list(islice(reversed(self._items), count))
        newest.reverse()
        return newest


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
        velocity = np.array(velocity_enu_mps, dtype=float)
        prev, self._velocity_prev = self._velocity_prev, velocity
        if prev is None or applied_force_n is None or dt_s <= 0.0 or cfg.residual_filter_s <= 0:
            return
        if not (mass_kg > 0.0 and math.isfinite(mass_kg)):
            return
        # in floats: numpy's per-call overhead is most of the cost on 3-vectors
        v = velocity.tolist()
        v0 = prev.tolist()
        f = np.asarray(applied_force_n, float).tolist()
        seen = [(v[i] - v0[i]) / dt_s - f[i] / mass_kg for i in range(3)]
        seen[2] += cfg.gravity_mps2
        if not all(map(math.isfinite, seen)):
            return
        blend = 1.0 - math.exp(-dt_s / cfg.residual_filter_s)
        r = self.residual_mps2.tolist()
        limit = cfg.max_residual_mps2
        self.residual_mps2 = np.array(
            [clip(r[i] + blend * (seen[i] - r[i]), -limit, limit) for i in range(3)]
        )

    def acceleration(self, command: SentCommand) -> np.ndarray:
        """The acceleration ``command`` gives the point mass (bounded)."""
        return np.array(self._acceleration(command, self.residual_mps2.tolist()))

    def _acceleration(self, command: SentCommand, residual: list[float]) -> list[float]:
        cfg = self.config
        mass = command.mass_kg
        fx, fy, fz = np.asarray(command.force_world_n, dtype=float).tolist()
        ax = fx / mass + residual[0]
        ay = fy / mass + residual[1]
        az = (fz / mass - cfg.gravity_mps2) + residual[2]
        norm = math.hypot(ax, ay, az)
        if norm > cfg.max_accel_mps2:
            scale = cfg.max_accel_mps2 / norm
            ax, ay, az = ax * scale, ay * scale, az * scale
        return [ax, ay, az]

    def predict(
        self,
        position_enu_m: np.ndarray,
        velocity_enu_mps: np.ndarray,
        in_flight: Sequence[SentCommand],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity after every command of ``in_flight`` (oldest first)
        has been held for its tick: exact for a point mass under those forces."""
        p = np.asarray(position_enu_m, dtype=float).tolist()
        v = np.asarray(velocity_enu_mps, dtype=float).tolist()
        residual = self.residual_mps2.tolist()
        for command in in_flight:
            if not (command.mass_kg > 0.0 and command.dt_s > 0.0):
                raise ValueError(f"in-flight command with mass/dt not positive: {command!r}")
            accel = self._acceleration(command, residual)
            dt = command.dt_s
            for i in range(3):
                p[i] += v[i] * dt + 0.5 * accel[i] * dt * dt
                v[i] += accel[i] * dt
        if not (all(map(math.isfinite, p)) and all(map(math.isfinite, v))):
            raise ValueError("state prediction is not finite")
        return np.array(p), np.array(v)


__all__ = ["CommandHistory", "PredictorConfig", "SentCommand", "StatePredictor"]
