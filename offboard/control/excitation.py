"""Attitude excitation for identifying the autopilot's attitude loop, pure.

A short program of roll and pitch steps and doublets, a few degrees, added to the
attitude the control law sends, so that the closed attitude loop (the autopilot's
attitude and rate controllers, its estimator, the motors, the airframe) can be
identified from what was commanded and what the airframe did
(``benchmarks/attitude_calibration.py``). The law keeps flying underneath: the
offsets are small and short, and the position loop pulls the vehicle back between
them. Nothing here is flown unless a profile's ``[excitation]`` asks for it.

One program, started at each of ``starts_s`` (mission time), per axis in
``axes``: a step pulse (``+A`` for ``hold_s``, back to 0 for ``hold_s``), then a
doublet (``+A``, ``-A``, 0, each ``hold_s``). Its length is ``5 * hold_s`` per axis.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.frames import quat_from_euler, quat_multiply, quat_normalize

AXES = ("roll", "pitch")
_PULSE = (1.0, 0.0)  # step and back, each hold_s
_DOUBLET = (1.0, -1.0, 0.0)
_SHAPE = _PULSE + _DOUBLET  # 5 holds per axis


@dataclass(frozen=True)
class ExcitationProgram:
    """Roll / pitch steps and doublets of ``amplitude_rad`` at each of ``starts_s``."""

    starts_s: tuple[float, ...]
    amplitude_rad: float = math.radians(3.0)
    hold_s: float = 0.8
    axes: tuple[str, ...] = AXES

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude_rad) and 0.0 < self.amplitude_rad <= 0.2):
            raise ValueError("amplitude_rad must be within (0, 0.2] rad")
        if not (math.isfinite(self.hold_s) and self.hold_s > 0.0):
            raise ValueError("hold_s must be positive")
        if not self.axes or any(a not in AXES for a in self.axes):
            raise ValueError(f"axes must be a non-empty subset of {AXES}")
        if any(not math.isfinite(t) for t in self.starts_s):
            raise ValueError("starts_s must be finite")
        ends = sorted(self.starts_s)
        if any(b - a < self.duration_s for a, b in itertools.pairwise(ends)):
            raise ValueError("programs overlap: starts_s closer than one program's length")

    @property
    def duration_s(self) -> float:
        """The length of one program (every axis)."""
        return len(_SHAPE) * self.hold_s * len(self.axes)

    def offset_rad(self, t_s: float) -> tuple[float, float]:
        """(roll, pitch) offset at mission time ``t_s`` (0, 0 outside the programs)."""
        for start in self.starts_s:
            local = t_s - start
            if 0.0 <= local < self.duration_s:
                hold = int(local // self.hold_s)
                axis = self.axes[hold // len(_SHAPE)]
                value = self.amplitude_rad * _SHAPE[hold % len(_SHAPE)]
                return (value, 0.0) if axis == "roll" else (0.0, value)
        return 0.0, 0.0

    def windows_s(self) -> list[tuple[str, float, float]]:
        """(axis, start, end) of every axis's part of every program, mission time."""
        out: list[tuple[str, float, float]] = []
        per_axis = len(_SHAPE) * self.hold_s
        for start in self.starts_s:
            for i, axis in enumerate(self.axes):
                out.append((axis, start + i * per_axis, start + (i + 1) * per_axis))
        return out

    def apply(self, q_body_to_enu: np.ndarray, t_s: float) -> np.ndarray:
        """The attitude with the offset at ``t_s`` turned in, about the body's own axes."""
        roll, pitch = self.offset_rad(t_s)
        if roll == 0.0 and pitch == 0.0:
            return q_body_to_enu
        return quat_normalize(quat_multiply(q_body_to_enu, quat_from_euler(roll, pitch, 0.0)))


def program_from(
    starts_s: Sequence[float], amplitude_deg: float, hold_s: float, axes: Sequence[str]
) -> ExcitationProgram:
    """The program a profile's ``[excitation]`` table describes."""
    return ExcitationProgram(
        tuple(float(t) for t in starts_s), math.radians(amplitude_deg), float(hold_s), tuple(axes)
    )
