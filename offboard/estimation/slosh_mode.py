"""The spray tank's first lateral sloshing mode as a function of the liquid level (pure).

Linear potential-flow sloshing: for a liquid depth ``h`` (the estimated volume over the
tank's floor area) the first mode along a horizontal axis has

    omega^2 = g k tanh(k h),   k = pi / L (rectangular, L the length along that axis),
                               k = 1.841 / R (vertical cylinder, the first root of J1')

(Ibrahim, *Liquid Sloshing Dynamics*, ch. 1; Abramson, NASA SP-106). The plant of the
vehicle mock uses the same first mode; offboard derives it from its own profile
(``[tank.geometry]``) and the tank estimator's volume, never from the plant.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from offboard.configuration import StrictModel
from offboard.frames import GRAVITY_MPS2

BESSEL_ROOT_1 = 1.8412  # first root of J1': the first antisymmetric mode of a cylinder


class TankGeometry(StrictModel):
    """The spray tank's shape as the slosh model needs it (no height: the depth is the
    volume over the floor area). Rectangular: ``length_m`` along body x, ``width_m``
    along body y; cylindrical (vertical axis): ``radius_m``."""

    shape: Literal["rectangular", "cylindrical"] = "rectangular"
    length_m: float | None = Field(default=None, gt=0.0, le=10.0)
    width_m: float | None = Field(default=None, gt=0.0, le=10.0)
    radius_m: float | None = Field(default=None, gt=0.0, le=5.0)

    @model_validator(mode="after")
    def _dimensions(self) -> TankGeometry:
        if self.shape == "rectangular":
            if self.length_m is None or self.width_m is None or self.radius_m is not None:
                raise ValueError("a rectangular tank needs length_m and width_m (no radius_m)")
        elif self.radius_m is None or self.length_m is not None or self.width_m is not None:
            raise ValueError("a cylindrical tank needs radius_m (no length_m/width_m)")
        return self

    @property
    def floor_area_m2(self) -> float:
        if self.shape == "rectangular":
            return float(self.length_m) * float(self.width_m)  # type: ignore[arg-type]
        return math.pi * float(self.radius_m) ** 2  # type: ignore[arg-type]

    def wavenumbers_per_m(self) -> tuple[float, float]:
        """First-mode wavenumber along body x and y."""
        if self.shape == "rectangular":
            return math.pi / float(self.length_m), math.pi / float(self.width_m)  # type: ignore[arg-type]
        k = BESSEL_ROOT_1 / float(self.radius_m)  # type: ignore[arg-type]
        return k, k


def fill_height_m(geometry: TankGeometry, liquid_volume_l: float) -> float:
    return max(float(liquid_volume_l), 0.0) * 1e-3 / geometry.floor_area_m2


def slosh_frequency_radps(
    geometry: TankGeometry, liquid_volume_l: float, gravity_mps2: float = GRAVITY_MPS2
) -> tuple[float, float]:
    """First lateral slosh mode's natural frequency along body x and y (rad/s); 0 for
    an empty tank."""
    h = fill_height_m(geometry, liquid_volume_l)
    if h <= 0.0:
        return 0.0, 0.0
    kx, ky = geometry.wavenumbers_per_m()
    return (
        math.sqrt(gravity_mps2 * kx * math.tanh(kx * h)),
        math.sqrt(gravity_mps2 * ky * math.tanh(ky * h)),
    )
