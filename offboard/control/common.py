"""Shared vocabulary of the controllers: channel sets, state layout, errors, the protocol.

State vector ``xi`` (paper eq. 18, world ENU / Euler ZYX):
``[x, vx, y, vy, z, vz, phi, p_phi, theta, p_theta, psi, p_psi]`` — per channel the
position (or angle) followed by its rate (Euler-angle rate for the rotational channels).
``Channels.TRANSLATIONAL`` uses the first six entries (three channels), ``Channels.ALL``
all twelve (six channels). A controller's output ``u`` has one entry per channel: world
ENU force in N for x, y, z (gravity included, ``u_z ~ M g`` at hover) and, for
``Channels.ALL``, body FLU torques in N m.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Protocol, runtime_checkable

import numpy as np
from pydantic import AfterValidator, Field

from offboard.frames import GRAVITY_MPS2 as GRAVITY_MPS2
from offboard.vec import all_finite


class ControllerError(ArithmeticError):
    """Base class of the errors the control library raises at run time."""


class NonFiniteInputError(ControllerError, ValueError):
    """A state, reference or estimate handed to a controller was NaN or infinite.

    The library does not invent a fallback: the caller decides (hold, hover, land).
    """


class NonFiniteOutputError(ControllerError):
    """A controller's internal state diverged; no setpoint is produced."""


class Channels(enum.Enum):
    """Which of the paper's six channels a controller runs on."""

    TRANSLATIONAL = 3
    ALL = 6

    @property
    def count(self) -> int:
        return self.value

    @property
    def state_size(self) -> int:
        return 2 * self.value


def state_vector(
    position: np.ndarray,
    velocity: np.ndarray,
    angles_rad: np.ndarray | None = None,
    angle_rates_radps: np.ndarray | None = None,
) -> np.ndarray:
    """``xi`` in the paper's order (eq. 18): ``[x, vx, y, vy, z, vz]`` and, given the
    ZYX Euler angles and their rates, ``[phi, p_phi, theta, p_theta, psi, p_psi]``.

    The one place a state (or a reference) is laid out for the controllers: the
    field's ``ControlStep`` builds the translational part, the study all twelve.
    """
    size = 6 if angles_rad is None else 12
    xi = np.empty(size)
    xi[0:6:2] = position
    xi[1:6:2] = velocity
    if angles_rad is not None:
        xi[6::2] = angles_rad
        xi[7::2] = angle_rates_radps
    return xi


@dataclass(slots=True)
class ControlInput:
    """What a controller is handed for one step.

    ``xi`` / ``xi_ref`` in the layout above (6 or 12 entries), ``accel_ref`` one entry
    per channel; mass, mass rate and inertia are the caller's estimates, never a
    plant's truth. ``applied_input_prev`` is what the vehicle actually received over
    the last interval (3 force entries, or one per channel), for a controller whose
    observer integrates the input: the commanded force is realised through an
    attitude loop that lags and through clamps. A controller without such an
    observer ignores it. ``fill_fraction`` is the tank's fill: liquid volume over
    tank capacity (0 empty, 1 full), for a controller whose NN takes the fill level as
    an input; None when unknown.
    """

    dt_s: float
    xi: np.ndarray
    xi_ref: np.ndarray
    accel_ref: np.ndarray
    mass_kg: float
    mass_rate_kgps: float
    inertia_diag_kgm2: np.ndarray | None = None
    inertia_rate_diag_kgm2ps: np.ndarray | None = None
    applied_input_prev: np.ndarray | None = None
    fill_fraction: float | None = None


@runtime_checkable
class Controller(Protocol):
    """What every controller shares, in the shape of PX4's PositionControl: the
    inputs in (one :class:`ControlInput`), one call, the output.

    ``step`` advances the controller's internal state by ``inp.dt_s`` and returns
    ``u`` (one entry per channel, a new array); ``reset`` returns it to its state
    before the first step; ``diagnostics`` are copies of the last step's internal
    signals."""

    channels: Channels

    def reset(self) -> None: ...

    def step(self, inp: ControlInput) -> np.ndarray: ...

    @property
    def diagnostics(self) -> dict[str, np.ndarray]: ...


def six_per_channel(
    minimum: float, strict: bool
) -> Callable[[tuple[float, ...]], tuple[float, ...]]:
    """A pydantic validator for a per-channel 6-tuple; one error message for the field."""

    def validate(value: tuple[float, ...]) -> tuple[float, ...]:
        if len(value) != 6:
            raise ValueError(f"needs 6 entries [x, y, z, roll, pitch, yaw], got {len(value)}")
        for index, entry in enumerate(value):
            if not np.isfinite(entry) or (entry <= minimum if strict else entry < minimum):
                relation = ">" if strict else ">="
                raise ValueError(f"entry {index} must be finite and {relation} {minimum}")
        return tuple(float(entry) for entry in value)

    return validate


# Field types of the gain models: per-channel 6-tuples [x, y, z, roll, pitch, yaw].
NonNegative = Annotated[float, Field(ge=0.0)]
Positive = Annotated[float, Field(gt=0.0)]
SixNonNegative = Annotated[tuple[float, ...], AfterValidator(six_per_channel(0.0, strict=False))]
SixPositive = Annotated[tuple[float, ...], AfterValidator(six_per_channel(0.0, strict=True))]


def checked_vector(name: str, value: object, size: int) -> np.ndarray:
    """``value`` as a finite float vector of ``size`` entries, else NonFiniteInputError."""
    array = np.asarray(value, dtype=float)
    if array.ndim != 1:
        array = array.reshape(-1)
    if array.shape != (size,):
        raise ValueError(f"{name} must have {size} entries, got shape {array.shape}")
    if not all_finite(array):
        raise NonFiniteInputError(f"{name} is not finite: {array!r}")
    return array


def checked_scalar(name: str, value: object, *, positive: bool = False) -> float:
    number = float(value)  # type: ignore[arg-type]
    if not math.isfinite(number):
        raise NonFiniteInputError(f"{name} is not finite: {number!r}")
    if positive and number <= 0.0:
        raise ValueError(f"{name} must be positive, got {number!r}")
    return number


def checked_inputs(
    channels: Channels,
    dt_s: float,
    xi: object,
    xi_ref: object,
    accel_ref: object,
    mass_kg: float,
    mass_rate_kgps: float,
    inertia_diag_kgm2: object | None,
    default_inertia_diag_kgm2: tuple[float, float, float] | None,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, float, float, np.ndarray]:
    """Validate the fields of a :class:`ControlInput`; returns them as floats / float arrays.

    The inertia is needed only on ``Channels.ALL``; it falls back to the gains' default.
    ``xi_ref`` may carry NaN in the roll/pitch rows (see AipiSmc) — it is checked by
    the controller itself, not here.
    """
    dt = checked_scalar("dt_s", dt_s, positive=True)
    mass = checked_scalar("mass_kg", mass_kg, positive=True)
    mass_rate = checked_scalar("mass_rate_kgps", mass_rate_kgps)
    state = checked_vector("xi", xi, channels.state_size)
    reference = np.asarray(xi_ref, dtype=float).reshape(-1)
    if reference.shape != (channels.state_size,):
        raise ValueError(
            f"xi_ref must have {channels.state_size} entries, got shape {reference.shape}"
        )
    accel = checked_vector("accel_ref", accel_ref, channels.count)
    if channels is Channels.ALL:
        source = inertia_diag_kgm2 if inertia_diag_kgm2 is not None else default_inertia_diag_kgm2
        if source is None:
            raise ValueError("Channels.ALL needs inertia_diag_kgm2 (argument or gains default)")
        inertia = checked_vector("inertia_diag_kgm2", source, 3)
        if np.any(inertia <= 0.0):
            raise ValueError(f"inertia_diag_kgm2 must be positive, got {inertia!r}")
    else:
        inertia = np.ones(3)
    return dt, state, reference, accel, mass, mass_rate, inertia


def input_gain_inverse(channels: Channels, mass_kg: float, inertia_diag: np.ndarray) -> np.ndarray:
    """``g^-1`` of eq. 15/17 per channel: ``[M, M, M, Ix, Iy, Iz]`` (first three only
    on the translational channels)."""
    if channels is Channels.ALL:
        return np.array([mass_kg, mass_kg, mass_kg, *inertia_diag])
    return np.full(3, mass_kg)


def known_acceleration(
    channels: Channels,
    xi: np.ndarray,
    mass_kg: float,
    mass_rate_kgps: float,
    inertia_diag: np.ndarray,
    inertia_rate_diag: np.ndarray,
    gravity_mps2: float,
) -> np.ndarray:
    """The known drift ``f(xi)`` of eq. 15-17 per channel, gravity included in z.

    Translational: ``-(mdot/M) v`` (eq. 13/15) and ``-g`` on z (the paper lumps it into
    ``d_z``, eq. 14; it is known, so it belongs here). Rotational (eq. 16): the
    ``-(Idot/I) rate`` terms and the gyroscopic Euler-rate products.
    """
    velocity = xi[1:6:2]
    f_trans: np.ndarray = -(mass_rate_kgps / mass_kg) * velocity
    f_trans[2] -= gravity_mps2
    if channels is Channels.TRANSLATIONAL:
        return f_trans
    rates = xi[7:12:2]
    ix, iy, iz = inertia_diag
    p_phi, p_theta, p_psi = rates
    f_rot = -(inertia_rate_diag / inertia_diag) * rates + np.array(
        [
            p_theta * p_psi * (iy - iz) / ix,
            p_phi * p_psi * (iz - ix) / iy,
            p_phi * p_theta * (ix - iy) / iz,
        ]
    )
    return np.concatenate([f_trans, f_rot])
