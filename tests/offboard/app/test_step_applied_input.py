"""ControlStep hands every controller one ControlInput, with the force the rotors
produced last tick as the applied input."""

import math

import numpy as np

from offboard.app.step import ControlStep, StepLimits
from offboard.estimation import (
    HoverThrustConfig,
    HoverThrustEstimator,
    TankEstimatorConfig,
    TankMassEstimator,
)
from offboard.frames import quat_from_euler, quat_to_rotation_matrix
from offboard.missions import HoverReference
from offboard.state import VehicleState


class Recording:
    """Hover force law that keeps every input it is handed."""

    def __init__(self) -> None:
        self.inputs = []

    def reset(self) -> None:
        self.inputs.clear()

    def step(self, inp):
        self.inputs.append(inp)
        return np.array([0.0, 0.0, inp.mass_kg * 9.80665])


def test_the_applied_input_is_the_measured_thrust_axis_times_the_thrust_sent():
    controller = Recording()
    step = ControlStep(
        controller,
        HoverThrustEstimator(HoverThrustConfig(max_thrust_n=900.0)),
        StepLimits(math.radians(30.0), 0.05, 0.9, math.radians(200.0)),
    )
    mass = TankMassEstimator(TankEstimatorConfig(capacity_l=16, dry_mass_kg=18.0)).estimate
    ref = HoverReference(position_enu_m=np.array([0.0, 0.0, 3.0])).sample(0.0)
    level = VehicleState(0.0, 0.0, np.array([0.0, 0.0, 3.0]), np.zeros(3),
                         np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), 0.0)  # fmt: skip
    first = step.compute(0.01, level, ref, mass)
    tilted_q = quat_from_euler(0.1, 0.0, 0.0)
    tilted = VehicleState(0.01, 0.01, np.array([0.0, 0.0, 3.0]), np.array([0.1, 0.2, 0.3]),
                          tilted_q, np.zeros(3), 0.0)  # fmt: skip
    step.compute(0.01, tilted, ref, mass)
    before, after = controller.inputs
    assert before.applied_input_prev is None  # nothing sent yet
    expected = quat_to_rotation_matrix(tilted_q)[:, 2] * first.thrust_norm * 900.0
    np.testing.assert_allclose(after.applied_input_prev, expected)
    np.testing.assert_array_equal(after.xi, [0.0, 0.1, 0.0, 0.2, 3.0, 0.3])
    np.testing.assert_array_equal(after.xi_ref, [0.0, 0.0, 0.0, 0.0, 3.0, 0.0])
    assert after.mass_kg == mass.total_mass_kg
