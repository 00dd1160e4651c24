"""Pure reference trajectories (missions), shared by the offboard process and the study.

Every reference has ``duration_s`` and a pure ``sample(t_s) -> ReferenceSample`` in
world ENU. See each module for the exact geometry and timing.
"""

from offboard.missions.csv_reference import CsvReference, CsvReferenceError
from offboard.missions.paper import PaperTrajectory
from offboard.missions.references import HoverReference, Reference, ReferenceSample
from offboard.missions.spray_pass import SprayPass, SprayPassConfig

__all__ = [
    "CsvReference",
    "CsvReferenceError",
    "HoverReference",
    "PaperTrajectory",
    "Reference",
    "ReferenceSample",
    "SprayPass",
    "SprayPassConfig",
]
