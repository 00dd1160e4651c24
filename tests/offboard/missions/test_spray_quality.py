"""Spray-quality metrics on synthetic tracks whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.missions.spray_quality import (
    cross_track_error,
    recovery_after,
    spray_lines,
    spray_quality,
    tilt_from_euler,
    tilt_from_quaternions,
)

DT = 0.01
SPEED = 4.0


def straight_line(duration_s: float = 10.0, heading_rad: float = 0.0):
    """A reference along a straight line at SPEED m/s, 3 m up, pump on throughout."""
    t = np.arange(0.0, duration_s, DT)
    direction = np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0])
    ref = np.array([2.0, -1.0, 3.0]) + np.outer(SPEED * t, direction)
    vel_ref = np.tile(SPEED * direction, (t.size, 1))
    return t, ref, vel_ref, np.ones(t.size, dtype=bool), direction


def left_of(direction: np.ndarray) -> np.ndarray:
    return np.array([-direction[1], direction[0], 0.0])


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.5])
def test_a_track_offset_by_a_tenth_of_a_metre_has_an_xte_of_a_tenth(heading):
    t, ref, vel_ref, pump, direction = straight_line(heading_rad=heading)
    track = ref + 0.1 * left_of(direction)
    xte = cross_track_error(track, ref, pump)
    np.testing.assert_allclose(xte, 0.1, atol=1e-9)  # left of travel is positive
    np.testing.assert_allclose(cross_track_error(ref - 0.1 * left_of(direction), ref, pump), -0.1)
    quality = spray_quality(t, track, ref, vel_ref, vel_ref, pump)
    assert quality.lines == 1
    assert quality.xte_rms_m == pytest.approx(0.1)
    assert quality.xte_p95_m == pytest.approx(0.1)
    assert quality.xte_fraction_over_limit == 0.0
    assert quality.sprayed_length_m == pytest.approx(SPEED * (t[-1] - t[0]))


def test_an_along_track_lag_is_no_cross_track_error():
    t, ref, vel_ref, pump, direction = straight_line()
    lagging = ref - 0.8 * direction  # 0.8 m behind on the line
    quality = spray_quality(t, lagging, ref, vel_ref, vel_ref, pump)
    assert quality.xte_rms_m == pytest.approx(0.0, abs=1e-12)


def test_pump_off_samples_are_excluded():
    t, ref, vel_ref, pump, direction = straight_line()
    track = ref + 0.1 * left_of(direction)
    off = (t >= 3.0) & (t < 6.0)
    track[off] += 2.0 * left_of(direction)  # far off the line, but not spraying
    pump = pump & ~off
    quality = spray_quality(t, track, ref, vel_ref, vel_ref, pump)
    assert quality.lines == 2
    assert quality.xte_rms_m == pytest.approx(0.1)
    assert quality.xte_fraction_over_limit == 0.0
    assert np.all(np.isnan(cross_track_error(track, ref, pump)[off]))
    assert quality.sprayed_length_m == pytest.approx(SPEED * (10.0 - 3.0 - 2 * DT), rel=1e-3)


def test_fraction_over_the_limit_is_by_sprayed_length():
    t, ref, vel_ref, pump, direction = straight_line()
    # 0.4 m off for the first quarter of the time at the same ground speed
    track = ref + np.where(t[:, None] < 2.5, 0.4, 0.1) * left_of(direction)
    quality = spray_quality(t, track, ref, vel_ref, vel_ref, pump)
    assert quality.xte_fraction_over_limit == pytest.approx(0.25, abs=0.01)
    assert quality.xte_p95_m == pytest.approx(0.4)
    assert quality.xte_rms_m == pytest.approx(math.sqrt(0.25 * 0.16 + 0.75 * 0.01), rel=1e-2)


def test_each_spray_line_is_its_own_reference():
    """Two lines in opposite directions (a lawnmower), the turn unsprayed: a track
    5 cm to the left of travel on both has an XTE of +5 cm on both."""
    t1, ref1, vel1, _, d1 = straight_line(5.0)
    ref2 = ref1[-1] + np.array([0.0, 5.0, 0.0]) - np.outer(SPEED * t1, d1)
    turn = np.linspace(ref1[-1], ref2[0], 50)
    ref = np.concatenate([ref1, turn, ref2])
    vel = np.concatenate([vel1, np.zeros((50, 3)), -vel1])
    pump = np.concatenate([np.ones(t1.size), np.zeros(50), np.ones(t1.size)]).astype(bool)
    t = DT * np.arange(ref.shape[0])
    left = np.concatenate([np.tile(left_of(d1), (t1.size, 1)), np.zeros((50, 3)),
                           np.tile(-left_of(d1), (t1.size, 1))])  # fmt: skip
    track = ref + 0.05 * left
    assert len(spray_lines(ref, pump)) == 2
    np.testing.assert_allclose(cross_track_error(track, ref, pump)[pump], 0.05, atol=1e-9)
    assert spray_quality(t, track, ref, vel, vel, pump).xte_rms_m == pytest.approx(0.05)


def test_height_and_speed_errors():
    t, ref, vel_ref, pump, _ = straight_line()
    track = ref + np.array([0.0, 0.0, 0.3])
    velocity = 0.9 * vel_ref  # 10 % slow along the line
    quality = spray_quality(t, track, ref, velocity, vel_ref, pump)
    assert quality.height_error_p95_m == pytest.approx(0.3)
    assert quality.speed_error_p95_rel == pytest.approx(0.1)


def test_no_spraying_gives_no_spray_figures():
    t, ref, vel_ref, _, _ = straight_line()
    quality = spray_quality(t, ref, ref, vel_ref, vel_ref, np.zeros(t.size, bool))
    assert quality.lines == 0
    assert quality.xte_rms_m is None
    assert quality.xte_fraction_over_limit is None
    assert quality.speed_error_p95_rel is None


def test_recovery_peak_and_settling_time():
    """An error of 0.3 m decaying as 0.3 exp(-t / 0.5) after an event at 2 s is back
    within 5 cm after 0.5 ln(6) s."""
    t = np.arange(0.0, 10.0, 0.001)
    error = np.where(t >= 2.0, 0.3 * np.exp(-(t - 2.0) / 0.5), 0.0)
    found = recovery_after(t, error, 2.0, window_s=5.0, tolerance_m=0.05)
    assert found is not None
    assert found.peak_error_m == pytest.approx(0.3)
    assert found.time_to_within_tolerance_s == pytest.approx(0.5 * math.log(6.0), abs=2e-3)
    # an error that never settles inside the window
    assert recovery_after(t, np.full(t.size, 0.2), 2.0).time_to_within_tolerance_s is None
    assert recovery_after(t, np.zeros(t.size), 20.0) is None


def test_recovery_is_measured_on_the_position_error():
    t, ref, vel_ref, pump, direction = straight_line()
    bump = np.where((t >= 4.0) & (t < 4.5), 0.2, 0.0)
    track = ref + bump[:, None] * left_of(direction)
    quality = spray_quality(t, track, ref, vel_ref, vel_ref, pump, events_s=[4.0])
    (recovery,) = quality.recovery
    assert recovery.peak_error_m == pytest.approx(0.2)
    assert recovery.time_to_within_tolerance_s == pytest.approx(0.5, abs=DT)


def test_effort_tilt_rate_thrust_and_saturation():
    t, ref, vel_ref, pump, _ = straight_line()
    tilt = 0.1 * np.sin(2.0 * t)  # rate 0.2 cos(2 t): RMS 0.2 / sqrt 2
    thrust = 300.0 + 5.0 * np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    saturated = t < 1.0
    quality = spray_quality(
        t, ref, ref, vel_ref, vel_ref, pump, tilt_rad=tilt, thrust=thrust, saturated=saturated
    )
    assert quality.tilt_rate_rms_radps == pytest.approx(0.2 / math.sqrt(2.0), rel=1e-2)
    assert quality.thrust_std == pytest.approx(5.0)
    assert quality.saturated_time_s == pytest.approx(1.0, abs=DT / 2)


def test_tilt_from_attitude():
    from offboard.frames import quat_from_euler

    q = np.array([quat_from_euler(0.3, 0.0, 1.0), quat_from_euler(0.0, -0.2, 0.0)])
    np.testing.assert_allclose(tilt_from_quaternions(q), [0.3, 0.2], atol=1e-12)
    assert tilt_from_euler(np.array([0.3]), np.array([0.4]))[0] == pytest.approx(
        math.acos(math.cos(0.3) * math.cos(0.4))
    )


def test_bad_input_is_refused():
    t, ref, vel_ref, pump, _ = straight_line()
    with pytest.raises(ValueError, match="position_enu_m"):
        spray_quality(t, ref[:, :2], ref, vel_ref, vel_ref, pump)
    with pytest.raises(ValueError, match="increasing"):
        spray_quality(t[::-1], ref, ref, vel_ref, vel_ref, pump)
    with pytest.raises(ValueError, match="pump_on"):
        spray_quality(t, ref, ref, vel_ref, vel_ref, pump[:-1])
