"""Pure estimators: liquid mass from tank level + pump model, thrust model learning."""

from offboard.estimation.hover_thrust import GRAVITY_MPS2, HoverThrustConfig, HoverThrustEstimator
from offboard.estimation.liquid_mass import (
    LPM_TO_LPS,
    MassEstimate,
    TankEstimatorConfig,
    TankFault,
    TankLevelSource,
    TankMassEstimator,
)

__all__ = [
    "GRAVITY_MPS2",
    "LPM_TO_LPS",
    "HoverThrustConfig",
    "HoverThrustEstimator",
    "MassEstimate",
    "TankEstimatorConfig",
    "TankFault",
    "TankLevelSource",
    "TankMassEstimator",
]
