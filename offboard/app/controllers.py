"""Build the translational controller a profile asks for."""

from __future__ import annotations

from pathlib import Path

from offboard.configuration import ConfigError, ModelT, load_config
from offboard.control import Channels, Controller


def make_controller(kind: str, gains_file: Path | None = None) -> Controller:
    """``aipi_smc`` or ``pid`` on the translational channels (world force out)."""
    if kind == "aipi_smc":
        from offboard.control import AipiSmc, AipiSmcGains

        gains = AipiSmcGains() if gains_file is None else _load_gains(AipiSmcGains, gains_file)
        return AipiSmc(gains, channels=Channels.TRANSLATIONAL)
    if kind == "pid":
        from offboard.control import PidController, PidGains

        pid_gains = PidGains() if gains_file is None else _load_gains(PidGains, gains_file)
        return PidController(pid_gains, channels=Channels.TRANSLATIONAL)
    raise ConfigError(f"control.controller: unknown controller {kind!r}")


def _load_gains(model: type[ModelT], path: Path) -> ModelT:
    # a gains file may hold the table at the top level or under [gains]
    from offboard.configuration import read_toml

    data = read_toml(path)
    if "gains" in data and isinstance(data["gains"], dict):
        return load_config(model, path, section="gains")
    return load_config(model, path)
