"""The attitude excitation program: its shape, its timing, its validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.excitation import ExcitationProgram, program_from
from offboard.frames import euler_from_quat, quat_from_euler

A = math.radians(3.0)


def test_each_axis_gets_a_pulse_then_a_doublet_in_turn() -> None:
    prog = ExcitationProgram((10.0,), A, 1.0)
    assert prog.duration_s == pytest.approx(10.0)
    roll = [prog.offset_rad(10.5 + k)[0] for k in range(10)]
    pitch = [prog.offset_rad(10.5 + k)[1] for k in range(10)]
    assert roll == pytest.approx([A, 0, A, -A, 0, 0, 0, 0, 0, 0])
    assert pitch == pytest.approx([0, 0, 0, 0, 0, A, 0, A, -A, 0])
    assert prog.offset_rad(9.99) == (0.0, 0.0)
    assert prog.offset_rad(20.01) == (0.0, 0.0)
    assert prog.windows_s() == [("roll", 10.0, 15.0), ("pitch", 15.0, 20.0)]


def test_the_offset_turns_the_attitude_about_the_body_axes() -> None:
    prog = ExcitationProgram((0.0,), A, 0.5)
    q = quat_from_euler(0.0, 0.0, 1.2)  # heading does not change what roll means
    roll, pitch, yaw = euler_from_quat(prog.apply(q, 0.1))
    assert (roll, pitch, yaw) == pytest.approx((A, 0.0, 1.2), abs=1e-9)
    assert prog.apply(q, 0.6) is q  # between the steps: untouched
    roll, pitch, _ = euler_from_quat(prog.apply(q, 2.5 + 1.6))  # pitch doublet, minus half
    assert (roll, pitch) == pytest.approx((0.0, -A), abs=1e-9)
    assert np.linalg.norm(prog.apply(q, 0.1)) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"starts_s": (0.0,), "amplitude_rad": 0.5},
        {"starts_s": (0.0,), "hold_s": 0.0},
        {"starts_s": (0.0,), "axes": ("yaw",)},
        {"starts_s": (0.0, 3.0), "hold_s": 0.8},  # 8 s programs 3 s apart
        {"starts_s": (math.nan,)},
    ],
)
def test_bad_programs_are_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        ExcitationProgram(**kwargs)


def test_program_from_degrees() -> None:
    prog = program_from([1.0, 20.0], 2.0, 0.5, ["pitch"])
    assert prog.amplitude_rad == pytest.approx(math.radians(2.0))
    assert prog.offset_rad(1.1) == pytest.approx((0.0, math.radians(2.0)))
