"""The reference a profile's ``[mission]`` asks for."""

from __future__ import annotations

import numpy as np

from offboard.configuration import ConfigError
from offboard.missions import CsvReference, HoverReference, PaperTrajectory, Reference, SprayPass
from offboard.profile import Profile


def build_mission(profile: Profile) -> Reference:
    mission = profile.mission
    if mission.kind == "hover":
        h = mission.hover
        return HoverReference(
            position_enu_m=np.array(h.position_enu_m),
            yaw_rad=h.yaw_rad,
            duration_s=h.duration_s,
            pump_on=h.pump_on,
        )
    if mission.kind == "paper":
        return PaperTrajectory(duration_s=mission.paper.duration_s)
    if mission.kind == "spray_pass":
        return SprayPass(mission.spray_pass)
    if mission.kind == "csv":
        if mission.csv is None:
            raise ConfigError("mission.csv: kind 'csv' needs a [mission.csv] table")
        try:
            return CsvReference(mission.csv.path, default_yaw_rad=mission.csv.default_yaw_rad)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"mission.csv.path: {exc}") from None
    raise ConfigError(f"mission.kind: unknown {mission.kind!r}")
