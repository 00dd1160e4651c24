"""The control step and the final setpoint guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.app.step import (
    ControlFault,
    ControlStep,
    StepLimits,
    clamp_tilt,
    slew_limit,
)
from offboard.estimation import (
    GRAVITY_MPS2,
    HoverThrustConfig,
    HoverThrustEstimator,
    TankEstimatorConfig,
    TankMassEstimator,
)
from offboard.frames import (
    euler_from_quat,
    quat_enu_flu_to_ned_frd,
    quat_from_euler,
    quat_to_rotation_matrix,
)
from offboard.missions import HoverReference
from offboard.wire import check_setpoint


class HoverPd:
    """A plain PD force law standing in for the controller library."""

    def reset(self) -> None:
        pass

    def step(self, inp):
        e = inp.xi_ref - inp.xi
        acc = 2.0 * e[0::2] + 3.0 * e[1::2] + inp.accel_ref + np.array([0, 0, GRAVITY_MPS2])
        return inp.mass_kg * acc


class Broken(HoverPd):
    def step(self, inp):
        return np.array([np.nan, 0.0, 300.0])


def make_step(controller=None, k_n=900.0, max_tilt_deg=30.0):
    return ControlStep(
        controller or HoverPd(),
        HoverThrustEstimator(HoverThrustConfig(max_thrust_n=k_n)),
        StepLimits(math.radians(max_tilt_deg), 0.05, 0.9, math.radians(200.0)),
    )


def state_at(position, velocity=(0, 0, 0), yaw=0.0):
    from offboard.state import VehicleState

    return VehicleState(
        0.0,
        0.0,
        np.array(position, float),
        np.array(velocity, float),
        quat_from_euler(0, 0, yaw),
        np.zeros(3),
        0.0,
    )


def mass_of(total_kg):
    est = TankMassEstimator(TankEstimatorConfig(capacity_l=16, dry_mass_kg=total_kg - 16.0))
    return est.estimate


def test_hover_equilibrium_gives_weight_over_thrust_scale_and_level_attitude():
    step = make_step()
    ref = HoverReference(position_enu_m=np.array([0.0, 0.0, 3.0]), yaw_rad=0.7).sample(0)
    command = step.compute(0.01, state_at([0, 0, 3.0]), ref, mass_of(34.0))
    assert command.thrust_norm == pytest.approx(34.0 * GRAVITY_MPS2 / 900.0)
    roll, pitch, yaw = euler_from_quat(command.q_body_to_enu)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert yaw == pytest.approx(0.7)


def test_position_error_tilts_towards_the_reference():
    step = make_step()
    ref = HoverReference(position_enu_m=np.array([1.0, 0.0, 3.0])).sample(0)
    command = step.compute(0.01, state_at([0, 0, 3.0]), ref, mass_of(34.0))
    body_z = quat_to_rotation_matrix(command.q_body_to_enu)[:, 2]
    assert body_z[0] > 0.05  # thrust tilts east, where the reference is
    assert euler_from_quat(command.q_body_to_enu)[1] > 0  # positive pitch = nose down


def test_tilt_and_thrust_limits_hold_for_huge_errors():
    step = make_step(max_tilt_deg=20.0)
    ref = HoverReference(position_enu_m=np.array([500.0, -300.0, 100.0])).sample(0)
    for _ in range(50):
        command = step.compute(0.01, state_at([0, 0, 3.0]), ref, mass_of(34.0))
    tilt = math.acos(quat_to_rotation_matrix(command.q_body_to_enu)[2, 2])
    assert tilt <= math.radians(20.0) + 1e-9
    assert command.thrust_norm <= 0.9
    q_ned = quat_enu_flu_to_ned_frd(command.q_body_to_enu)
    assert check_setpoint(q_ned, command.thrust_norm, math.radians(20.0), 0.9) is None


def test_attitude_slew_is_limited_per_tick():
    q0 = quat_from_euler(0, 0, 0)
    q1 = quat_from_euler(0, math.radians(30), 0)
    q, limited = slew_limit(q0, q1, math.radians(2.0))
    assert limited
    assert euler_from_quat(q)[1] == pytest.approx(math.radians(2.0))
    q, limited = slew_limit(q0, q1, math.radians(40.0))
    assert not limited


def test_non_finite_control_is_a_control_fault():
    step = make_step(Broken())
    ref = HoverReference().sample(0)
    with pytest.raises(ControlFault):
        step.compute(0.01, state_at([0, 0, 2.0]), ref, mass_of(34.0))


@pytest.mark.parametrize(
    ("q", "thrust", "why"),
    [
        ([math.nan, 0, 0, 0], 0.5, "non-finite"),
        ([0.9, 0, 0, 0], 0.5, "unit"),
        ([1, 0, 0, 0], math.nan, "non-finite thrust"),
        ([1, 0, 0, 0], 0.95, "outside"),
        (list(quat_from_euler(math.radians(40), 0, 0)), 0.5, "tilt"),
    ],
)
def test_final_guard_names_what_is_wrong(q, thrust, why):
    problem = check_setpoint(np.array(q, float), thrust, math.radians(30.0), 0.9)
    assert problem is not None and why in problem


def tilt_deg(q) -> float:
    return math.degrees(math.acos(min(1.0, quat_to_rotation_matrix(q)[2, 2])))


def test_clamp_tilt_tips_back_to_the_limit_keeping_the_heading():
    q = quat_from_euler(math.radians(25), math.radians(25), 1.2)  # ~35 deg of tilt
    clamped, changed = clamp_tilt(q, math.radians(30.0))
    assert changed and tilt_deg(clamped) == pytest.approx(30.0, abs=1e-3)
    lean = quat_to_rotation_matrix(q)[:2, 2]
    lean_after = quat_to_rotation_matrix(clamped)[:2, 2]
    assert math.atan2(lean[1], lean[0]) == pytest.approx(math.atan2(lean_after[1], lean_after[0]))
    assert euler_from_quat(clamped)[2] == pytest.approx(1.2, abs=0.05)
    inside = quat_from_euler(0.1, 0.0, 0.3)
    assert clamp_tilt(inside, math.radians(30.0)) == (inside, False)


def test_control_started_from_a_tilted_vehicle_never_leaves_the_tilt_limit():
    # the slew starts at the vehicle's own attitude, here beyond the limit
    step = make_step(max_tilt_deg=20.0)
    step.reset(quat_from_euler(math.radians(35.0), 0.0, 0.0))
    ref = HoverReference(position_enu_m=np.array([-50.0, 0.0, 3.0]), yaw_rad=2.5).sample(0)
    for _ in range(30):
        command = step.compute(0.01, state_at([0, 0, 3.0]), ref, mass_of(34.0))
        q_ned = quat_enu_flu_to_ned_frd(command.q_body_to_enu)
        assert check_setpoint(q_ned, command.thrust_norm, math.radians(20.0), 0.9) is None


def test_on_the_ground_the_attitude_goes_level_and_the_thrust_ramps_to_zero():
    step = make_step(max_tilt_deg=30.0)
    ref = HoverReference(position_enu_m=np.array([3.0, 0.0, 0.0]), yaw_rad=0.4).sample(0)
    step.reset(quat_from_euler(0.0, math.radians(29.0), 0.4))
    flying = step.compute(0.01, state_at([0, 0, 0.1]), ref, mass_of(34.0))
    thrusts, tilts = [], []
    for _ in range(150):  # 1.5 s at 100 Hz, ramp 1 s
        command = step.ground(0.01, 0.4, ramp_s=1.0)
        thrusts.append(command.thrust_norm)
        tilts.append(tilt_deg(command.q_body_to_enu))
        q_ned = quat_enu_flu_to_ned_frd(command.q_body_to_enu)
        assert check_setpoint(q_ned, command.thrust_norm, math.radians(30.0), 0.9) is None
    steps = np.abs(np.diff([flying.thrust_norm, *thrusts]))
    assert steps.max() < 0.02  # a ramp, not a cut
    assert np.all(np.diff(thrusts) <= 1e-12) and thrusts[-1] == 0.0
    assert tilts[-1] < 1e-6 and tilts[0] < 29.0
    assert euler_from_quat(command.q_body_to_enu)[2] == pytest.approx(0.4)
