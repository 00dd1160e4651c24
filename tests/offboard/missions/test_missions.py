"""Reference trajectories: continuity, derivative consistency, pump logic, CSV errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.configuration import ConfigError
from offboard.missions import (
    CsvReference,
    CsvReferenceError,
    HoverReference,
    PaperTrajectory,
    Reference,
    SprayPass,
)

DT = 0.005


def _trace(ref, dt=DT, t_end=None):
    t_end = ref.duration_s if t_end is None else t_end
    times = np.arange(0.0, t_end, dt)
    samples = [ref.sample(t) for t in times]
    return (
        times,
        np.array([s.position_enu_m for s in samples]),
        np.array([s.velocity_enu_mps for s in samples]),
        np.array([s.acceleration_enu_mps2 for s in samples]),
        np.unwrap([s.yaw_rad for s in samples]),
        np.array([s.yaw_rate_radps for s in samples]),
        np.array([s.pump_on for s in samples]),
    )


def _check_derivatives(times, position, velocity, acceleration, accel_tol_fraction=0.98):
    dt = times[1] - times[0]
    # position -> velocity: trapezoid rule is exact to O(jerk dt^2) even across
    # acceleration jumps (velocity is continuous)
    velocity_mid = (velocity[1:] + velocity[:-1]) / 2
    np.testing.assert_allclose(np.diff(position, axis=0) / dt, velocity_mid, atol=5e-3)
    # velocity -> acceleration: exact except in the sample where the acceleration jumps
    accel_fd = np.diff(velocity, axis=0) / dt
    accel_mid = (acceleration[1:] + acceleration[:-1]) / 2
    close = np.all(np.abs(accel_fd - accel_mid) < 0.02, axis=1)
    assert close.mean() > accel_tol_fraction


def test_hover_reference_holds_still():
    ref = HoverReference(position_enu_m=[1.0, 2.0, 3.0], yaw_rad=0.3, duration_s=5.0)
    assert isinstance(ref, Reference)
    sample = ref.sample(2.0)
    np.testing.assert_array_equal(sample.position_enu_m, [1.0, 2.0, 3.0])
    assert not np.any(sample.velocity_enu_mps) and sample.yaw_rad == 0.3


def test_paper_trajectory_matches_section_5_1():
    ref = PaperTrajectory()
    assert isinstance(ref, Reference)
    for t in (0.0, 3.0, 9.99, 10.0, 15.0, 19.99, 20.0, 29.0):
        s = ref.sample(t)
        assert s.position_enu_m[0] == pytest.approx(math.cos(0.5 * t))
        assert s.position_enu_m[2] == pytest.approx(1.0 + t)
        assert s.yaw_rad == pytest.approx(0.5)
        expected_y = 2.0 if t < 10 else (1.0 if t < 20 else 2.0)
        assert s.position_enu_m[1] == expected_y
        # the step has no usable derivative: zero feed-forward in y
        assert s.velocity_enu_mps[1] == 0.0 and s.acceleration_enu_mps2[1] == 0.0
    # x and z derivatives are analytic: compare with finite differences away from steps
    times, pos, vel, acc, *_ = _trace(ref, t_end=9.0)
    _check_derivatives(times, pos[:, [0, 2]], vel[:, [0, 2]], acc[:, [0, 2]], 0.999)
    # past the end: finite, at rest
    late = ref.sample(100.0)
    assert np.all(np.isfinite(late.position_enu_m)) and not np.any(late.velocity_enu_mps)


@pytest.mark.parametrize("speed", [3.0, 4.5, 6.0])
def test_spray_pass_is_continuous_and_bounded(speed):
    ref = SprayPass(
        width_m=15.0,
        length_m=30.0,
        line_spacing_m=5.0,
        speed_mps=speed,
        altitude_m=3.0,
        start_enu_m=(-4.0, -6.0, 0.0),
    )
    times, pos, vel, acc, yaw, yaw_rate, pump = _trace(ref)
    # velocity continuous: no jump larger than a_max * dt between samples
    cfg = ref.config
    a_bound = math.hypot(cfg.max_accel_mps2, cfg.max_lateral_accel_mps2) + 1e-9
    assert np.max(np.linalg.norm(np.diff(vel, axis=0), axis=1)) <= a_bound * DT + 1e-9
    assert np.max(np.linalg.norm(acc, axis=1)) <= a_bound
    assert np.max(np.linalg.norm(vel, axis=1)) <= speed + 1e-9
    _check_derivatives(times, pos, vel, acc)
    # yaw follows the track on the lines and turns: yaw rate integrates to yaw
    # (the rate jumps from 0 to v/r entering a turn, so compare integrals)
    integrated = yaw[0] + np.concatenate(
        [[0.0], np.cumsum((yaw_rate[1:] + yaw_rate[:-1]) / 2) * DT]
    )
    np.testing.assert_allclose(yaw, integrated, atol=2e-2)  # dt/2 * rate jump per turn
    # starts at the start point, flies at altitude over the field
    np.testing.assert_allclose(pos[0], [-4.0, -6.0, 0.0], atol=1e-9)
    assert np.all(np.abs(pos[pump, 2] - 3.0) < 1e-9)
    # pump: on only inside the field rectangle and only at the spray speed
    assert pump.any()
    inside = (
        (pos[:, 0] >= -1e-6) & (pos[:, 0] <= 30.0 + 1e-6) & (pos[:, 1] >= 0) & (pos[:, 1] <= 15)
    )
    assert np.all(inside[pump])
    np.testing.assert_allclose(np.linalg.norm(vel[pump], axis=1), speed, atol=1e-6)
    # 3 lines at 2.5, 7.5, 12.5 m, each sprayed for its full 30 m length
    assert sorted(set(np.round(pos[pump, 1], 6))) == [2.5, 7.5, 12.5]
    sprayed_distance = np.sum(np.linalg.norm(vel[pump], axis=1)) * DT
    assert sprayed_distance == pytest.approx(3 * 30.0, rel=0.01)


def test_spray_pass_pump_off_in_turns():
    ref = SprayPass(width_m=10.0, length_m=20.0, line_spacing_m=5.0, speed_mps=5.0)
    _, pos, _vel, acc, _, _, pump = _trace(ref)
    # in the headland (outside 0 <= x <= 20 at altitude) the pump is off
    headland = (pos[:, 0] < -1e-6) | (pos[:, 0] > 20.0 + 1e-6)
    assert not np.any(pump & headland)
    # the turn is flown: lateral acceleration appears somewhere with the pump off
    lateral = np.abs(acc[:, 1])
    assert lateral[~pump].max() > 1.0 and lateral[pump].max() < 1e-9
    assert ref.turn_speed_mps == pytest.approx(math.sqrt(2.5 * 2.5))


def test_spray_pass_tight_turn_and_rotated_field():
    ref = SprayPass(
        width_m=18.0,
        length_m=25.0,
        line_spacing_m=6.0,
        turn_radius_m=2.0,
        heading_rad=0.7,
        origin_enu_m=(10.0, -5.0),
        speed_mps=4.0,
    )
    times, pos, vel, acc, *_ = _trace(ref)
    _check_derivatives(times, pos, vel, acc)
    assert np.max(np.linalg.norm(np.diff(vel, axis=0), axis=1)) < 3.0 * DT
    final = ref.sample(ref.duration_s + 10.0)
    assert not np.any(final.velocity_enu_mps)


def test_spray_pass_rejects_impossible_turn():
    with pytest.raises(ConfigError, match="turn_radius_m"):
        SprayPass(line_spacing_m=4.0, turn_radius_m=3.0)
    with pytest.raises(ConfigError, match="speed_mps"):
        SprayPass(speed_mps=-1.0)


def test_csv_timed_setpoints(tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("# a comment\nt,x,y,z,yaw,pump\n0,0,0,1,0,0\n2,2,0,1,0.5,1\n4,2,2,2,1.0,0\n")
    ref = CsvReference(path)
    assert ref.duration_s == 4.0
    np.testing.assert_allclose(ref.sample(2.0).position_enu_m, [2, 0, 1])
    assert ref.sample(1.0).pump_on is False and ref.sample(3.0).pump_on is True
    assert not np.any(ref.sample(0.0).velocity_enu_mps)
    times, pos, vel, acc, _yaw, _yaw_rate, _ = _trace(ref, dt=0.001)
    _check_derivatives(times, pos, vel, acc, 0.99)
    assert np.max(np.linalg.norm(np.diff(vel, axis=0), axis=1)) < 0.01


def test_csv_waypoints_with_speed():
    ref = CsvReference.from_text("x,y,z,speed\n0,0,2,0\n10,0,2,2\n10,5,2,5\n")
    np.testing.assert_allclose(ref.times_s, [0.0, 5.0, 6.0])
    np.testing.assert_allclose(ref.sample(5.0).position_enu_m, [10, 0, 2])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,x,y\n0,0,0\n1,1,1\n", "line 1|:1: missing column 'z'"),
        ("t,x,y,z\n0,0,0,1\n1,1,oops,1\n", ":3: y: not a number"),
        ("t,x,y,z\n0,0,0,1\n0,1,1,1\n", ":3: time must increase"),
        ("t,x,y,z\n0,0,0,1\n1,1,1\n", ":3: expected 4 values"),
        ("t,x,y,z\n0,0,0,1\n1,nan,1,1\n", ":3: x: not finite"),
        ("x,y,z,speed\n0,0,0,1\n1,0,0,-2\n", ":3: speed must be positive"),
        ("t,x,y,z,colour\n0,0,0,1,1\n", ":1: unknown column 'colour'"),
        ("t,x,y,z\n0,0,0,1\n", "at least two"),
    ],
)
def test_csv_errors_name_the_line(text, match):
    with pytest.raises(CsvReferenceError, match=match):
        CsvReference.from_text(text, name="ref.csv")


def test_csv_missing_file(tmp_path):
    with pytest.raises(CsvReferenceError, match="no such file"):
        CsvReference(tmp_path / "nope.csv")
