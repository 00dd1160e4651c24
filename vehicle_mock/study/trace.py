"""What a closed-loop run records, one row per control period (plain numpy arrays)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

# rows of xi (paper eq. 18): position/angle then rate, per subsystem
SUBSYSTEMS = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass
class Trace:
    """Time series of one run. Angles in rad, positions in m, world ENU / body FLU.

    ``xi`` and ``xi_ref`` follow the controllers' state layout
    ``[x, vx, y, vy, z, vz, phi, p_phi, theta, p_theta, psi, p_psi]``; the roll and
    pitch references are each controller's own attitude command (what its inner loop
    tracks), yaw the mission's. ``estimates`` / ``truth`` hold disturbance signals by
    name (``slosh_force_world_n`` ...) where a controller reports one.
    """

    t_s: np.ndarray
    xi: np.ndarray
    xi_ref: np.ndarray
    accel_ref_enu_mps2: np.ndarray
    force_cmd_world_n: np.ndarray
    thrust_cmd_n: np.ndarray
    torque_cmd_body_nm: np.ndarray
    rotor_speed_cmd_radps: np.ndarray
    saturated: np.ndarray
    total_mass_true_kg: np.ndarray
    total_mass_est_kg: np.ndarray
    liquid_mass_true_kg: np.ndarray
    liquid_mass_est_kg: np.ndarray
    mass_rate_true_kgps: np.ndarray
    mass_rate_est_kgps: np.ndarray
    pump_on: np.ndarray
    pump_flow_lpm: np.ndarray
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    estimates: dict[str, np.ndarray] = field(default_factory=dict)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def position_enu_m(self) -> np.ndarray:
        return self.xi[:, 0:6:2]

    @property
    def position_ref_enu_m(self) -> np.ndarray:
        return self.xi_ref[:, 0:6:2]

    @property
    def euler_rad(self) -> np.ndarray:
        return self.xi[:, 6:12:2]

    @property
    def euler_ref_rad(self) -> np.ndarray:
        return self.xi_ref[:, 6:12:2]

    @property
    def error(self) -> np.ndarray:
        """``z = xi - y_r`` with the angle rows wrapped to [-pi, pi)."""
        error: np.ndarray = self.xi - self.xi_ref
        error[:, 6:12:2] = (error[:, 6:12:2] + np.pi) % (2 * np.pi) - np.pi
        return error


class TraceRecorder:
    """Preallocated row-by-row recorder (appending to lists is slow at 250 Hz)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.count = 0
        self._arrays: dict[str, np.ndarray] = {}
        self._groups: dict[str, dict[str, np.ndarray]] = {
            "truth": {},
            "estimates": {},
            "diagnostics": {},
        }

    def _slot(self, store: dict[str, np.ndarray], name: str, value: ArrayLike) -> None:
        value = np.asarray(value, dtype=float)
        array = store.get(name)
        if array is None:
            array = np.full((self.capacity, *value.shape), np.nan)
            store[name] = array
        if array.shape[1:] == value.shape:
            array[self.count] = value

    def record(self, group: str | None = None, **values: ArrayLike) -> None:
        store = self._arrays if group is None else self._groups[group]
        for name, value in values.items():
            self._slot(store, name, value)

    def next_row(self) -> None:
        self.count += 1

    def finish(self) -> Trace:
        n = self.count
        # the recorded columns, by name: Trace's array fields
        cut: dict[str, Any] = {name: array[:n] for name, array in self._arrays.items()}
        groups = {g: {k: v[:n] for k, v in d.items()} for g, d in self._groups.items()}
        cut["saturated"] = cut["saturated"].astype(bool)
        cut["pump_on"] = cut["pump_on"].astype(bool)
        return Trace(
            **cut,
            truth=groups["truth"],
            estimates=groups["estimates"],
            diagnostics=groups["diagnostics"],
        )
