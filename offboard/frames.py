"""Frame conventions and the conversions at the MAVLink boundary.

Inside the project everything is expressed in one convention (see docs/frames.md):

* world frame **ENU**: x east, y north, z up (the paper's z-up world);
* body frame **FLU**: x forward, y left, z up (thrust acts along +z body);
* quaternions are ``[w, x, y, z]`` and named for the rotation they perform,
  ``q_body_to_world`` maps body-frame vectors into the world frame;
* Euler angles are ZYX (yaw, then pitch, then roll), right-handed about the
  FLU axes: positive pitch is nose *down* (thrust tilts towards +x body, the
  vehicle accelerates forward), positive roll is right wing down (thrust tilts
  towards -y body, the vehicle accelerates to its right), positive yaw is
  counter-clockwise seen from above, and zero yaw faces east.

MAVLink uses world **NED** and body **FRD**. Only the functions named
``*_ned*`` / ``*_frd*`` here convert between the two, and only MAVLink code
(``offboard.mavlink``, the mock's wire layer) calls them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# standard gravity (m/s^2): the one value every model, estimator and controller uses
GRAVITY_MPS2 = 9.80665

# ENU -> NED: swap east/north, flip up. A proper rotation (det +1): 180 deg about
# the north-east bisector, so it is its own inverse.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# FLU -> FRD: 180 deg about the forward axis.
FLU_TO_FRD = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])

# The same rotations as quaternions [w, x, y, z].
_Q_ENU_TO_NED = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
_Q_FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def _entries(v: Any) -> Any:
    """An array's entries as Python floats (numpy scalars are slow to compute with;
    the arithmetic is the same IEEE double arithmetic), anything else as given."""
    return v.tolist() if isinstance(v, np.ndarray) else v


def quat_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 * q2`` (apply ``q2`` first, then ``q1``)."""
    w1, x1, y1, z1 = _entries(q1)
    w2, x2, y2, z2 = _entries(q2)
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    norm = math.hypot(*_entries(q))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"cannot normalise quaternion {q!r}")
    normalized: np.ndarray = np.asarray(q, dtype=float) / norm
    return normalized


def quat_to_rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (``v_to = R @ v_from``)."""
    w, x, y, z = _entries(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def body_z_axis(q: np.ndarray) -> np.ndarray:
    """The body z axis in the world: ``quat_to_rotation_matrix(q)[:, 2]``."""
    w, x, y, z = _entries(q)
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def body_z_up(q: np.ndarray) -> float:
    """The world z component of the body z axis: ``quat_to_rotation_matrix(q)[2, 2]``."""
    _, x, y, _ = _entries(q)
    return float(1 - 2 * (x * x + y * y))


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion of ZYX Euler angles: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles ``(roll, pitch, yaw)`` of a unit quaternion."""
    w, x, y, z = _entries(q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sin_pitch = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_pi(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


# --- MAVLink boundary: ENU/FLU <-> NED/FRD -------------------------------------------


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """A world-frame vector (position, velocity, force) from ENU to NED."""
    v = np.asarray(v_enu, dtype=float)
    return np.array([v[1], v[0], -v[2]])


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """A world-frame vector from NED to ENU (the same swap, it is an involution)."""
    return enu_to_ned(v_ned)


def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """A body-frame vector (body rate, torque) from FLU to FRD."""
    v = np.asarray(v_flu, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    return flu_to_frd(v_frd)


def quat_enu_flu_to_ned_frd(q_flu_to_enu: np.ndarray) -> np.ndarray:
    """Attitude ``q_body_to_world`` from (FLU -> ENU) to MAVLink's (FRD -> NED).

    MAVLink's ``q`` fields describe the rotation from NED into FRD body axes as
    the body-to-NED quaternion, the same as PX4's ``q`` in ``vehicle_attitude``.
    ``q_frd_to_ned = q_enu_to_ned * q_flu_to_enu * q_frd_to_flu``.
    """
    q = quat_multiply(_Q_ENU_TO_NED, quat_multiply(q_flu_to_enu, _Q_FLU_TO_FRD))
    return _canonical(q)


def quat_ned_frd_to_enu_flu(q_frd_to_ned: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quat_enu_flu_to_ned_frd`."""
    q = quat_multiply(_Q_ENU_TO_NED, quat_multiply(q_frd_to_ned, _Q_FLU_TO_FRD))
    return _canonical(q)


def euler_enu_flu_to_ned_frd(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """ZYX Euler angles from the internal convention to MAVLink's.

    Roll keeps its sign (positive is right wing down in both), pitch flips
    (nose down is positive in FLU, negative in FRD), and yaw is measured from
    north clockwise in NED but from east counter-clockwise in ENU.
    """
    return roll, -pitch, wrap_pi(math.pi / 2 - yaw)


def euler_ned_frd_to_enu_flu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    return roll, -pitch, wrap_pi(math.pi / 2 - yaw)


def _canonical(q: np.ndarray) -> np.ndarray:
    """Quaternion sign fixed to w >= 0 (q and -q are the same rotation)."""
    return -q if q[0] < 0 else q
