"""The attitude lead and the body-rate feed-forward against the lag they exist for."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from offboard.app.controllers import build_control_step, lag_compensation
from offboard.app.step import ControlStep, LagCompensation, StepLimits
from offboard.autopilot.setpoints import attitude_target_message
from offboard.configuration import ConfigError
from offboard.estimation import GRAVITY_MPS2, HoverThrustConfig, HoverThrustEstimator
from offboard.estimation.attitude_response import tilt_vector
from offboard.frames import quat_from_euler
from offboard.mavlink import new_mavlink
from offboard.missions import ReferenceSample
from offboard.profile import Profile, apply_overrides
from offboard.wire import ARDUPILOT, BODY_RATES_IGNORE, PX4, attitude_target
from tests.offboard.app.test_step import HoverPd, mass_of, state_at

DT = 0.01
MASS_KG = 30.0


class FeedForward:
    """The force the reference asks for, no feedback: the step's stages alone."""

    def reset(self) -> None:
        pass

    def step(self, inp):
        return inp.mass_kg * (inp.accel_ref + np.array([0.0, 0.0, GRAVITY_MPS2]))


def _step(lag: LagCompensation | None, controller=None) -> ControlStep:
    return ControlStep(
        controller or FeedForward(),
        HoverThrustEstimator(HoverThrustConfig(max_thrust_n=900.0)),
        StepLimits(math.radians(30.0), 0.05, 0.9, math.radians(200.0)),
        lag=lag,
    )


def _ref(accel_x: float, yaw_rate: float = 0.0) -> ReferenceSample:
    return ReferenceSample(
        np.array([0.0, 0.0, 3.0]), np.zeros(3), np.array([accel_x, 0.0, 0.0]), 0.0, yaw_rate,
        False,
    )  # fmt: skip


def test_positive_jerk_east_at_hover_pitches_forward_and_encodes_nose_down_in_frd():
    step = _step(LagCompensation(rate_feedforward=True))
    mass = mass_of(MASS_KG)
    state = state_at([0.0, 0.0, 3.0])  # level, facing east (ENU yaw 0): nose along +x
    jerk = 2.0  # m/s^3 along +x
    command = None
    for k in range(100):
        command = step.compute(DT, state, _ref(jerk * k * DT), mass)
    assert command is not None and command.body_rate_flu_radps is not None
    p, q, r = command.body_rate_flu_radps
    # the thrust axis turns towards +x at jerk / (thrust / m), about FLU +y (nose down)
    specific = math.hypot(jerk * 99 * DT, GRAVITY_MPS2)
    assert q == pytest.approx(jerk / specific, rel=0.1)
    assert abs(p) < 1e-3 * abs(q) and abs(r) < 0.05 * abs(q)
    packer = new_mavlink()
    ardupilot = attitude_target_message(
        attitude_target(
            command.q_body_to_enu, 0.5, command.body_rate_flu_radps, ARDUPILOT.rate_ignore_mask
        ),
        1.0, 1, 1,
    )  # fmt: skip
    wire = packer.parse_char(ardupilot.pack(packer))
    assert wire.type_mask == 0  # ArduCopter: all three rates or none
    assert wire.body_pitch_rate == pytest.approx(-q, rel=1e-6)  # FRD: nose down is negative
    assert wire.body_roll_rate == pytest.approx(p, abs=1e-6)
    assert wire.body_yaw_rate == pytest.approx(-r, abs=1e-6)
    rates = command.body_rate_flu_radps
    px4 = attitude_target_message(
        attitude_target(command.q_body_to_enu, 0.5, rates, PX4.rate_ignore_mask), 1.0, 1, 1
    )
    wire = packer.parse_char(px4.pack(packer))
    # PX4 drops roll/pitch rates beside an attitude; only the yaw rate goes out
    assert wire.type_mask == 0b011
    assert wire.body_roll_rate == 0.0 and wire.body_pitch_rate == 0.0
    assert wire.body_yaw_rate == pytest.approx(-r, abs=1e-6)


def test_yaw_rate_of_the_reference_goes_out_as_a_body_yaw_rate():
    step = _step(LagCompensation(rate_feedforward=True))
    command = step.compute(DT, state_at([0.0, 0.0, 3.0]), _ref(0.0, yaw_rate=0.3), mass_of(30))
    assert command.body_rate_flu_radps is not None
    np.testing.assert_allclose(command.body_rate_flu_radps, [0.0, 0.0, 0.3], atol=1e-9)


def test_without_rates_the_encoder_ignores_all_three():
    target = attitude_target(quat_from_euler(0.0, 0.0, 0.0), 0.5)
    assert target.type_mask == BODY_RATES_IGNORE == 0b111
    with pytest.raises(ValueError, match="non-finite"):
        attitude_target(quat_from_euler(0.0, 0.0, 0.0), 0.5, np.array([0.0, math.nan, 0.0]))


def _fly_ramp(lag: LagCompensation | None, tau_s: float, seconds: float = 3.0):
    """A desired lean growing at 0.1 rad/s, sent through the step into a first-order
    attitude loop with time constant ``tau_s``: (wanted, flown) tilt about +x."""
    step = _step(lag)
    mass = mass_of(MASS_KG)
    a = math.exp(-DT / tau_s)
    flown = np.zeros(2)
    wanted, got = [], []
    for k in range(int(seconds / DT)):
        lean = 0.1 * k * DT
        q_body = quat_from_euler(0.0, math.asin(min(flown[0], 0.99)), 0.0)
        state = dataclasses.replace(state_at([0.0, 0.0, 3.0]), q_body_to_enu=q_body)
        command = step.compute(DT, state, _ref(GRAVITY_MPS2 * math.tan(lean)), mass)
        flown = a * flown + (1 - a) * tilt_vector(command.q_body_to_enu)
        wanted.append(math.sin(lean))
        got.append(flown[0])
    return np.array(wanted), np.array(got)


def test_the_lead_makes_a_first_order_attitude_loop_meet_a_ramp():
    tau = 0.15
    wanted, off = _fly_ramp(None, tau)
    _, on = _fly_ramp(LagCompensation(mode="fixed", time_constant_s=tau), tau)
    late = slice(200, None)  # after the derivative filter has settled
    lag_off = float(np.mean(wanted[late] - off[late]))
    lag_on = float(np.mean(np.abs(wanted[late] - on[late])))
    assert lag_off == pytest.approx(0.1 * tau, rel=0.1)  # a ramp lags by rate x tau
    assert lag_on < 0.1 * lag_off


def test_the_lead_is_bounded_and_the_tilt_limit_still_holds():
    lag = LagCompensation(mode="fixed", time_constant_s=1.0, max_lead_rad=math.radians(5.0))
    step, plain = _step(lag, HoverPd()), _step(None, HoverPd())
    mass = mass_of(MASS_KG)
    for k in range(60):  # a hard pull east: the desired lean rises to the 30 deg limit
        ref = _ref(min(k * 0.5, 20.0))
        led = step.compute(DT, state_at([0.0, 0.0, 3.0]), ref, mass)
        base = plain.compute(DT, state_at([0.0, 0.0, 3.0]), ref, mass)
        lead = math.asin(min(1.0, abs(tilt_vector(led.q_body_to_enu)[0])))
        lean = math.asin(min(1.0, abs(tilt_vector(base.q_body_to_enu)[0])))
        assert lead <= math.radians(30.0) + 1e-6
        assert lead - lean <= math.radians(5.0) + 1e-6


def test_off_is_bit_identical_to_the_step_without_compensation():
    profile = Profile.model_validate({"vehicle": {"dry_mass_kg": 14.0, "max_thrust_n": 900.0}})
    assert lag_compensation(profile) == LagCompensation(derivative_filter_s=0.2)
    built = build_control_step(profile, HoverPd())
    # the step as it was before the lag stage existed: no lag argument at all
    plain = ControlStep(
        HoverPd(), HoverThrustEstimator(profile.vehicle.thrust_config()), built.limits
    )
    mass = mass_of(MASS_KG)
    rng = np.random.default_rng(4)
    for k in range(200):
        state = state_at(rng.normal(0.0, 0.5, 3) + np.array([0, 0, 3]), rng.normal(0.0, 0.5, 3))
        ref = _ref(math.sin(0.05 * k), yaw_rate=0.1)
        a, b = built.compute(DT, state, ref, mass), plain.compute(DT, state, ref, mass)
        assert np.array_equal(a.q_body_to_enu, b.q_body_to_enu)
        assert a.thrust_norm == b.thrust_norm
        assert a.body_rate_flu_radps is None and b.body_rate_flu_radps is None


def test_identified_lead_learns_the_loop_it_flies_through():
    tau = 0.3
    step = _step(LagCompensation(mode="identified", time_constant_s=0.1))
    mass = mass_of(MASS_KG)
    a = math.exp(-DT / tau)
    flown = np.zeros(2)
    for k in range(3000):  # leans back and forth, as in a pass with turns
        lean = 0.15 * math.sin(2 * math.pi * k * DT / 4.0)
        q_body = quat_from_euler(0.0, math.asin(max(-0.99, min(flown[0], 0.99))), 0.0)
        state = dataclasses.replace(state_at([0.0, 0.0, 3.0]), q_body_to_enu=q_body)
        command = step.compute(DT, state, _ref(GRAVITY_MPS2 * math.tan(lean)), mass)
        flown = a * flown + (1 - a) * tilt_vector(command.q_body_to_enu)
    assert step.attitude_response is not None
    response = step.attitude_response.estimate()
    assert response.identified
    assert step.lead_s() == pytest.approx(tau, rel=0.15)


@pytest.mark.parametrize(
    ("assignment", "field"),
    [
        ("control.attitude_lag=sometimes", "control.attitude_lag"),
        ("control.attitude_time_constant_s=3.0", "control.attitude_time_constant_s"),
        ("control.attitude_delay_s=-0.1", "control.attitude_delay_s"),
        ("control.rate_feedforward=7", "control.rate_feedforward"),
    ],
)
def test_a_bad_lag_setting_names_its_field(assignment, field):
    profile = Profile.model_validate({"vehicle": {"dry_mass_kg": 14.0, "max_thrust_n": 900.0}})
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        apply_overrides(profile, [assignment])
