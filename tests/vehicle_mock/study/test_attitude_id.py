"""The attitude loop's identification against synthetic systems of known parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.excitation import ExcitationProgram
from offboard.frames import quat_from_euler
from vehicle_mock.study.attitude_id import (
    DT_S,
    Segment,
    held,
    identify_loop,
    program_starts,
    relative_gaps,
    segments_of,
    sopdt_response,
    step_figures,
)

A = math.radians(3.0)


def _excitation(hold_s: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    prog = ExcitationProgram((0.3,), A, hold_s, ("roll",))
    t = np.arange(0.0, 0.3 + prog.duration_s, DT_S)
    return t, np.array([prog.offset_rad(x)[0] for x in t])


def test_second_order_step_figures_match_the_closed_forms() -> None:
    wn, zeta = 10.0, 0.5
    t63, overshoot, bandwidth = step_figures(wn, zeta)
    # overshoot of an underdamped second order: exp(-pi zeta / sqrt(1 - zeta^2))
    assert overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-3)
    # -3 dB bandwidth: |G(j w)| = 1 / sqrt(2) evaluated at the reported frequency
    w = 2 * math.pi * bandwidth
    assert wn**2 / abs(complex(wn**2 - w**2, 2 * zeta * wn * w)) == pytest.approx(2**-0.5, rel=1e-6)
    # the 63 % time of the step response, from its analytic form
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)

    def step(t: float) -> float:
        return 1 - math.exp(-zeta * wn * t) * math.sin(wd * t + phi) / math.sqrt(1 - zeta**2)

    assert step(t63) == pytest.approx(1 - math.exp(-1), abs=1e-3)
    # a heavily damped second order tends to a first-order lag of 2 zeta / wn
    t63_slow, overshoot_slow, _ = step_figures(50.0, 5.0)
    assert overshoot_slow == 0.0
    assert t63_slow == pytest.approx(2 * 5.0 / 50.0, rel=0.03)


def test_the_response_of_a_pure_delay_is_the_shifted_input() -> None:
    u = np.zeros(200)
    u[50:] = 1.0
    y = sopdt_response(u, 0.001, 2000.0, 1.0, 1.0, delay_s=0.030)
    assert y[79] < 0.2 and y[95] > 0.99  # 50 + 30 samples, then a 1 ms-scale lag


@pytest.mark.parametrize(
    ("wn", "zeta", "gain", "delay"), [(9.0, 0.55, 0.97, 0.085), (5.0, 0.9, 1.0, 0.16)]
)
def test_identification_recovers_a_known_system_through_noise(
    wn: float, zeta: float, gain: float, delay: float
) -> None:
    _, u = _excitation()
    rng = np.random.default_rng(3)
    truth = sopdt_response(u, DT_S, wn, zeta, gain, delay)
    segments = [
        Segment(u, truth + 0.01 + 0.002 * rng.standard_normal(u.size)),  # a trim offset
        Segment(-u, -truth - 0.02 + 0.002 * rng.standard_normal(u.size)),
    ]
    fit = identify_loop(segments)
    t63, overshoot, bandwidth = step_figures(wn, zeta)
    assert fit.delay_s == pytest.approx(delay, abs=0.006)
    assert fit.time_constant_s == pytest.approx(t63, rel=0.05)
    assert fit.bandwidth_hz == pytest.approx(bandwidth, rel=0.05)
    assert fit.overshoot == pytest.approx(overshoot, abs=0.03)
    assert fit.gain == pytest.approx(gain, rel=0.03)
    assert fit.rms_rad == pytest.approx(0.002, rel=0.2)  # the noise, not model error


def test_segments_are_cut_from_setpoints_and_truth_on_their_own_clocks() -> None:
    # setpoints at 100 Hz (held), truth at 1 kHz: the flown angle follows 40 ms later
    prog = ExcitationProgram((2.0,), A, 0.5)
    t_cmd = np.arange(0.0, 8.0, 0.01)
    roll = np.array([prog.offset_rad(t)[0] for t in t_cmd])
    pitch = np.array([prog.offset_rad(t)[1] for t in t_cmd])
    q_cmd = np.array([quat_from_euler(r, p, 0.3) for r, p in zip(roll, pitch, strict=True)])
    t_truth = np.arange(0.0, 8.0, 0.001)
    late = np.clip(t_truth - 0.04, 0.0, None)
    q_truth = np.array([quat_from_euler(*prog.offset_rad(t), 0.3) for t in late])
    starts = program_starts(t_cmd, roll, A, prog.duration_s)
    assert starts == pytest.approx([2.0])
    segments = segments_of(t_cmd, q_cmd, t_truth, q_truth, prog.windows_s())
    assert [s.label[:4] for s in segments] == ["roll", "pitc"]
    fit = identify_loop(segments)
    # a pure delay is the model's limit (no lag): the fit splits 40 ms between its
    # delay and the fastest lag it may use, and loses up to a grid step to the hold
    assert fit.delay_s + fit.time_constant_s == pytest.approx(0.04, abs=0.004)
    assert 0.03 <= fit.delay_s <= 0.04
    assert fit.gain == pytest.approx(1.0, abs=0.01)


def test_held_takes_the_latest_setpoint() -> None:
    out = held(np.array([0.0, 1.0, 2.0]), np.array([5.0, 6.0, 7.0]), np.array([0.5, 1.0, 3.0]))
    assert out.tolist() == [5.0, 6.0, 7.0]


def test_relative_gaps() -> None:
    fw = {"time_constant_s": 0.2, "delay_s": 0.1, "overshoot": 0.2, "bandwidth_hz": 1.0}
    mock = {"time_constant_s": 0.22, "delay_s": 0.08, "overshoot": 0.1, "bandwidth_hz": 1.3}
    gaps = relative_gaps(mock, fw)
    assert gaps["time_constant_s"] == pytest.approx(0.1)
    assert gaps["delay_s"] == pytest.approx(0.2)
    assert gaps["bandwidth_hz"] == pytest.approx(0.3)
    assert gaps["overshoot"] == pytest.approx(0.1)


def test_identification_refuses_what_it_cannot_fit() -> None:
    with pytest.raises(ValueError):
        identify_loop([])
    with pytest.raises(ValueError):
        identify_loop([Segment(np.zeros(20), np.zeros(19))])
    with pytest.raises(ValueError):
        identify_loop([Segment(np.full(20, np.nan), np.zeros(20))])
