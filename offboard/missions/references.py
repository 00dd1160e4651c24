"""The reference-trajectory interface shared by the offboard process and the study.

A reference is a pure function of time: :meth:`Reference.sample` returns the
desired position, velocity, acceleration (feed-forward), yaw and yaw rate in the
world ENU frame, plus whether the spray pump should run. No I/O, no clocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from offboard.vec import all_finite

_isfinite = math.isfinite


def _vector3(values: object, name: str) -> np.ndarray:
    if type(values) is np.ndarray and values.shape == (3,) and values.dtype == np.float64:
        # the common case (a path's own arrays): the same copy, checked in floats
        x, y, z = values.tolist()
        if _isfinite(x) and _isfinite(y) and _isfinite(z):
            return values.copy()
    array = np.array(values, dtype=float)
    if array.shape != (3,):
        array = array.reshape(-1)
    if array.shape != (3,):
        raise ValueError(f"{name} must have 3 components, got {array.shape}")
    if not all_finite(array):
        raise ValueError(f"{name} must be finite, got {array!r}")
    return array


@dataclass(frozen=True)
class ReferenceSample:
    """One desired state, world ENU, yaw ZYX from east counter-clockwise.

    ``acceleration_enu_mps2`` excludes gravity (it is the kinematic acceleration of
    the desired path). ``yaw_rad`` is wrapped to [-pi, pi); consumers that form a
    yaw error must wrap the difference.
    """

    position_enu_m: np.ndarray
    velocity_enu_mps: np.ndarray
    acceleration_enu_mps2: np.ndarray
    yaw_rad: float
    yaw_rate_radps: float
    pump_on: bool
    yaw_acceleration_radps2: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_enu_m", _vector3(self.position_enu_m, "position"))
        object.__setattr__(self, "velocity_enu_mps", _vector3(self.velocity_enu_mps, "velocity"))
        object.__setattr__(
            self, "acceleration_enu_mps2", _vector3(self.acceleration_enu_mps2, "acceleration")
        )
        for name in ("yaw_rad", "yaw_rate_radps", "yaw_acceleration_radps2"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "pump_on", bool(self.pump_on))

    def moved(self, offset_enu_m: np.ndarray, pump_on: bool) -> ReferenceSample:
        """This sample shifted by ``offset_enu_m``, with ``pump_on``, and no yaw
        acceleration: ``ReferenceSample(position + offset, velocity, acceleration, yaw,
        yaw rate, pump_on)``, without checking again what this sample already holds
        (only the new position is checked; the arrays are copies, as the constructor's)."""
        position = _vector3(self.position_enu_m + offset_enu_m, "position")
        moved: ReferenceSample = object.__new__(ReferenceSample)
        moved.__dict__.update(
            position_enu_m=position,
            velocity_enu_mps=self.velocity_enu_mps.copy(),
            acceleration_enu_mps2=self.acceleration_enu_mps2.copy(),
            yaw_rad=self.yaw_rad,
            yaw_rate_radps=self.yaw_rate_radps,
            pump_on=bool(pump_on),
            yaw_acceleration_radps2=0.0,
        )
        return moved


@runtime_checkable
class Reference(Protocol):
    """Anything with a duration and a pure ``sample(t_s)``.

    Sampling before 0 returns the start; sampling past ``duration_s`` returns the
    final state held (zero velocity and acceleration for references that end at
    rest), so a consumer never receives a non-finite setpoint.
    """

    @property
    def duration_s(self) -> float: ...

    def sample(self, t_s: float) -> ReferenceSample: ...


@dataclass(frozen=True)
class HoverReference:
    """Hold one position and yaw, pump off (or on, for a static spray test)."""

    position_enu_m: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 2.0]))
    yaw_rad: float = 0.0
    duration_s: float = 10.0
    pump_on: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_enu_m", _vector3(self.position_enu_m, "position"))
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be positive and finite, got {self.duration_s!r}")

    def sample(self, t_s: float) -> ReferenceSample:
        zero = np.zeros(3)
        return ReferenceSample(self.position_enu_m, zero, zero, self.yaw_rad, 0.0, self.pump_on)
