"""Fill-scheduled slosh shaping: offboard's slosh model against the plant's, the
notch's response, the ZV shaper on a lightly damped mode, the stage in ControlStep."""

import math

import numpy as np
import pytest

from offboard.app.controllers import build_control_step, make_controller
from offboard.configuration import ConfigError
from offboard.control.shaping import NotchFilter, SloshShaper, ZvShaper, zv_impulses
from offboard.estimation import MassEstimate, TankFault
from offboard.estimation.slosh_mode import TankGeometry, slosh_frequency_radps
from offboard.missions import ReferenceSample
from offboard.profile import apply_overrides, load_profile
from offboard.state import VehicleState

DT = 0.01
PROFILE = "configs/sim-px4.toml"


def _vehicle_with_tank(**tank):
    from vehicle_mock.plant import load_vehicle

    params = load_vehicle("sprayer-30kg")
    data = params.model_dump()
    data["tank"].update(tank)
    return type(params).model_validate(data)


@pytest.mark.parametrize(
    ("tank", "geometry"),
    [
        ({}, TankGeometry(shape="rectangular", length_m=0.32, width_m=0.26)),
        (
            {"shape": "cylindrical", "radius_m": 0.16, "length_m": None, "width_m": None},
            TankGeometry(shape="cylindrical", radius_m=0.16),
        ),
    ],
)
def test_slosh_frequency_follows_the_plants_first_mode(tank, geometry):
    from vehicle_mock.plant import slosh_mode

    params = _vehicle_with_tank(**tank)
    density = params.tank.liquid_density_kgpm3
    frequencies = []
    for fill in (1.0, 0.5, 0.1, 0.03):
        volume_l = fill * params.tank.capacity_l
        mode = slosh_mode(params, volume_l * 1e-3 * density)
        wx, wy = slosh_frequency_radps(geometry, volume_l, params.gravity_mps2)
        assert wx == pytest.approx(mode.frequency_x_radps, rel=0.02)
        assert wy == pytest.approx(mode.frequency_y_radps, rel=0.02)
        frequencies.append(wx)
    # the mode slows as the tank drains (shallow water: omega ~ k sqrt(g h))
    assert frequencies == sorted(frequencies, reverse=True)
    assert frequencies[-1] < 0.5 * frequencies[0]


def _gain_at(frequency_radps, centre_radps, width=0.5, depth=0.02, seconds=20.0):
    """Steady amplitude ratio of the notch for a sinusoid, by simulation."""
    notch = NotchFilter(width, depth)
    t = np.arange(round(seconds / DT)) * DT
    x = np.sin(frequency_radps * t)
    y = np.array([notch.step(float(v), centre_radps, DT) for v in x])
    tail = t > seconds / 2
    return float(np.max(np.abs(y[tail])) / np.max(np.abs(x[tail])))


def test_notch_rejects_its_centre_and_passes_dc():
    centre = 9.6  # rad/s: the full sprayer tank
    assert _gain_at(centre, centre) < 0.05  # depth / width = 0.04
    assert _gain_at(0.2 * centre, centre) > 0.9  # far below: passes
    notch = NotchFilter(0.5, 0.02)
    constant = [notch.step(3.0, centre, DT) for _ in range(500)]
    np.testing.assert_allclose(constant, 3.0, rtol=1e-12)  # DC gain 1, no start transient
    b0, b1, b2, a1, a2 = NotchFilter.coefficients(centre, DT, 0.5, 0.02)
    z = np.exp(1j * centre * DT)
    gain = abs((b0 + b1 / z + b2 / z**2) / (1 + a1 / z + a2 / z**2))
    assert gain == pytest.approx(0.02 / 0.5, rel=1e-6)  # pre-warped: exactly at the centre
    assert NotchFilter.coefficients(0.49 * math.pi / DT * 2, DT, 0.5, 0.02) is None


def _mode_response(acceleration, omega, zeta):
    """A lightly damped slosh mode ``x'' + 2 zeta omega x' + omega^2 x = -a(t)`` driven
    by the tank's acceleration (held over each step, fine sub-steps)."""
    x, v, out, sub = 0.0, 0.0, [], 20
    h = DT / sub
    for a in acceleration:
        for _ in range(sub):
            v += h * (-a - 2 * zeta * omega * v - omega**2 * x)
            x += h * v
        out.append(x)
    return np.array(out)


def test_zv_shaper_cancels_the_residual_vibration_at_its_design_frequency():
    geometry = TankGeometry(shape="rectangular", length_m=0.32, width_m=0.26)
    volume_l, zeta = 8.0, 0.03
    omega = slosh_frequency_radps(geometry, volume_l)[0]
    shaper = SloshShaper("zv", geometry, 16.0, slosh_damping_ratio=zeta)
    # a rest-to-rest move along x: at rest, 1 s at +1 m/s^2, 1 s at -1 m/s^2, at rest
    t = np.arange(round(8.0 / DT)) * DT
    accel = np.where(t < 0.5, 0.0, np.where(t < 1.5, 1.0, np.where(t < 2.5, -1.0, 0.0)))
    velocity = np.cumsum(accel) * DT
    position = np.cumsum(velocity) * DT
    shaped = []
    for p, v, a in zip(position, velocity, accel, strict=True):
        ref = ReferenceSample(np.array([p, 0.0, 3.0]), np.array([v, 0.0, 0.0]),
                              np.array([a, 0.0, 0.0]), 0.0, 0.0, False)  # fmt: skip
        shaped.append(shaper.shape_reference(DT, ref, volume_l))
    shaped_accel = np.array([s.acceleration_enu_mps2[0] for s in shaped])
    raw = _mode_response(accel, omega, zeta)
    zv = _mode_response(shaped_accel, omega, zeta)
    after = t > 4.5
    residual_raw, residual_zv = np.max(np.abs(raw[after])), np.max(np.abs(zv[after]))
    assert residual_raw > 0.01  # the unshaped move leaves the liquid swinging
    assert residual_zv < 0.05 * residual_raw
    # the shaped reference is the same move, delayed by A2 * delay on average
    a1, a2, delay = zv_impulses(omega, zeta)
    assert a1 + a2 == pytest.approx(1.0)
    shaped_velocity = np.array([s.velocity_enu_mps[0] for s in shaped])
    lag = np.sum(t * shaped_velocity) / np.sum(shaped_velocity) - np.sum(t * velocity) / np.sum(
        velocity
    )
    assert lag == pytest.approx(a2 * delay, abs=DT)
    assert shaped[-1].position_enu_m[0] == pytest.approx(position[-1], abs=1e-9)
    np.testing.assert_allclose([s.position_enu_m[1:] for s in shaped], [[0.0, 3.0]] * t.size)


def test_zv_shaper_works_in_the_tanks_heading():
    """Yawed by 90 deg, a move along world y is along the tank's length (body x)."""
    geometry = TankGeometry(shape="rectangular", length_m=0.32, width_m=0.26)
    wx, wy = slosh_frequency_radps(geometry, 8.0)
    assert wx < wy  # the long axis sloshes slower
    shaper = ZvShaper(0.03)
    step = ReferenceSample(np.zeros(3), np.zeros(3), np.array([0.0, 1.0, 0.0]),
                           math.pi / 2, 0.0, False)  # fmt: skip
    shaper.step(DT, ReferenceSample(np.zeros(3), np.zeros(3), np.zeros(3), math.pi / 2, 0.0,
                                    False), (wx, wy))  # fmt: skip
    first = shaper.step(DT, step, (wx, wy))
    a1x = zv_impulses(wx, 0.03)[0]
    assert first.acceleration_enu_mps2[1] == pytest.approx(a1x, rel=1e-9)
    assert first.acceleration_enu_mps2[0] == pytest.approx(0.0, abs=1e-12)


def _mass(volume_l):
    return MassEstimate(volume_l, 0.0, 18.0 + volume_l, True, TankFault.NONE, volume_l, 0.1,
                        0.0, 0.0, 1, 0)  # fmt: skip


def _fly_ticks(step, n=300):
    """ControlStep on a short lateral move at constant state; the commands it answers."""
    state = VehicleState(0.0, 0.0, np.array([0.0, 0.0, 3.0]), np.zeros(3),
                         np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), 0.0)  # fmt: skip
    step.reset(state.q_body_to_enu)
    commands = []
    for k in range(n):
        x = min(k * DT, 1.0)
        ref = ReferenceSample(np.array([x, 0.0, 3.0]), np.zeros(3), np.zeros(3), 0.3, 0.0,
                              False)  # fmt: skip
        commands.append(step.compute(DT, state, ref, _mass(12.0)))
    return commands


def test_the_stage_off_leaves_the_commands_unchanged():
    profile = load_profile(PROFILE)
    assert profile.control.shaper == "off"
    built = build_control_step(profile, make_controller("pid"))
    assert built.shaper is None
    plain = build_control_step(profile, make_controller("pid"))
    plain.shaper = SloshShaper("off", profile.tank.geometry, 16.0)
    for a, b in zip(_fly_ticks(built), _fly_ticks(plain), strict=True):
        np.testing.assert_array_equal(a.force_world_n, b.force_world_n)
        np.testing.assert_array_equal(a.q_body_to_enu, b.q_body_to_enu)
        assert a.thrust_norm == b.thrust_norm
    notched = build_control_step(apply_overrides(profile, ['control.shaper="notch"']),
                                 make_controller("pid"))  # fmt: skip
    assert isinstance(notched.shaper, SloshShaper) and notched.shaper.mode == "notch"
    forces_notch = np.array([c.force_world_n for c in _fly_ticks(notched)])
    forces_off = np.array([c.force_world_n for c in _fly_ticks(built)])
    assert not np.allclose(forces_notch, forces_off)  # the stage does act ...
    np.testing.assert_allclose(forces_notch[:, 2], forces_off[:, 2])  # ... horizontally only


def test_the_profile_names_the_field_of_a_bad_shaper():
    profile = load_profile(PROFILE)
    with pytest.raises(ConfigError, match=r"control\.shaper"):
        apply_overrides(profile, ['control.shaper="wiggle"'])
    field = load_profile("configs/field-px4.toml")  # no [tank.geometry]
    with pytest.raises(ConfigError, match=r"control\.shaper = 'zv' needs .*tank\.geometry"):
        apply_overrides(field, ['control.shaper="zv"'])
    with pytest.raises(ConfigError, match=r"control\.shaping"):
        apply_overrides(profile, ["control.shaping.notch_depth=0.9"])
    with pytest.raises(ConfigError, match=r"tank\.geometry"):
        apply_overrides(profile, ["tank.geometry.radius_m=0.2"])


def test_the_notch_follows_the_fill_and_steps_aside_when_nearly_empty():
    geometry = TankGeometry(shape="rectangular", length_m=0.32, width_m=0.26)
    low = slosh_frequency_radps(geometry, 1.6)[0]  # 10 % fill

    def amplitude(volume_l):
        shaper = SloshShaper("notch", geometry, 16.0, notch_width=0.5, notch_depth=0.02)
        t = np.arange(round(20.0 / DT)) * DT
        out = np.array([shaper.shape_force(DT, np.array([math.sin(low * s), 0.0, 300.0]), 0.0,
                                           volume_l)[0] for s in t])  # fmt: skip
        return float(np.max(np.abs(out[t > 10.0])))

    assert amplitude(1.6) < 0.05  # tuned to this fill: the mode's frequency is notched
    assert amplitude(16.0) > 0.5  # a full tank sloshes faster: the notch has moved up
    assert amplitude(0.2) == pytest.approx(1.0, abs=1e-3)  # below min_fill_fraction: off


@pytest.mark.parametrize("mode", ["notch", "zv"])
def test_the_stage_flies_scheduled_from_the_tank_estimate(mode):
    """Through the field's step and the mock's loops on the draining, sloshing sprayer:
    the stage follows the tank estimator's volume every tick and the flight holds."""
    from vehicle_mock.study.scenario_catalogue import nominal_scenario
    from vehicle_mock.study.setpoint_loop import simulate_setpoint

    profile = apply_overrides(load_profile(PROFILE), [f'control.shaper="{mode}"'])
    scheduled = []

    def check(tick):
        shaper = tick.control_step.shaper
        assert isinstance(shaper, SloshShaper)
        expected = slosh_frequency_radps(profile.tank.geometry, tick.mass.liquid_volume_l)
        scheduled.append(np.allclose(shaper.frequencies_radps, expected, rtol=1e-12))

    scenario = nominal_scenario("sprayer-30kg", duration_s=6.0)
    law = make_controller("pid_dob")
    result = simulate_setpoint(scenario, "pid_dob", profile=profile, law=law, on_tick=check)
    assert result.diverged is None
    assert scheduled and all(scheduled)
    # zv: errors against the unshaped reference include the shaper's ~0.16 s delay
    assert result.metrics["max_position_error_m"] < (0.6 if mode == "zv" else 0.25)
