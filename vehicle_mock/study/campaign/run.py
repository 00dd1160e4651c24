"""One campaign run: ``(controller, cell, seed)`` -> a flat row of metrics.

The controller is built from the profile (``configs/sim-px4.toml``) or, when a gains
directory is given (the campaign's default: the sprayer's, ``configs/gains/sprayer-30kg``),
from its ``<controller>.toml``; the PX4-style cascade's tuned file
(:mod:`vehicle_mock.study.fair_tuning`) is set as the autopilot's PX4 parameters before
the first tick, as the tuner flew it. Everything a run does follows from
its arguments and its seed: the same row whichever process computes it.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vehicle_mock.study.campaign.grid import Cell, RunSpec
from vehicle_mock.study.campaign.mission import DUMP_FRACTION, EVENT_WINDOW_S, campaign_scenario
from vehicle_mock.study.gain_files import flown_gains_path, vehicle_gains_dir

REPO = Path(__file__).resolve().parents[3]
DEFAULT_PROFILE = REPO / "configs" / "sim-px4.toml"
# the fair tuning's output (fair_tuning.TUNED_GAINS_DIR), which the profile's gains name
DEFAULT_GAINS_DIR = vehicle_gains_dir("sprayer-30kg")
# campaign name -> the setpoint loop's controller name
SETPOINT_NAME = {
    "aipi_smc": "aipi_smc",
    "pid": "pid",
    "pid_dob": "pid_dob",
    "px4_cascade": "autopilot_cascade",
}
CONTROLLERS = tuple(SETPOINT_NAME)
# The ablation: AIPI-SMC on the same gains with its parts switched off, cumulatively
# (observer only, + NN, + switching; ``aipi_smc`` is the whole law with the adaptive PI)
ABLATIONS: dict[str, dict[str, bool]] = {
    "aipi_smc_observer": {"use_nn": False, "use_switching": False, "adaptive_pi": False},
    "aipi_smc_nn": {"use_nn": True, "use_switching": False, "adaptive_pi": False},
    "aipi_smc_switching": {"use_nn": True, "use_switching": True, "adaptive_pi": False},
}
SETPOINT_NAME.update({name: "aipi_smc" for name in ABLATIONS})
ALL_CONTROLLERS = tuple(SETPOINT_NAME)
EVENT_TYPES = ("pump", "mass", "gust")
# bump when the mission, the perturbations or the metrics change: old rows are redone
CODE_VERSION = "campaign/2"  # 2: the offboard tick knows its link's round trip

METRIC_COLUMNS = (
    "xte_rms_m",
    "xte_p95_m",
    "xte_fraction_over_limit",
    "height_err_p95_m",
    "speed_err_p95_rel",
    *(f"recovery_{e}_peak_m" for e in EVENT_TYPES),
    *(f"recovery_{e}_s" for e in EVENT_TYPES),
    "tilt_rate_rms_radps",
    "thrust_std_n",
    "saturated_fraction",
    "diverged",
)


@dataclass(frozen=True)
class RunConfig:
    """What every run of one campaign shares (picklable: it goes to the workers)."""

    profile: Path = DEFAULT_PROFILE
    gains_dir: Path | None = None
    duration_s: float | None = None  # None: the whole mission
    # the offboard controllers know their link's round trip (control.link_delay_s set to
    # the cell's, as the field measures it); False: they fly as if there were none
    link_delay_known: bool = True
    # the mock calibrated to the firmware (vehicle_mock/autopilot/response.py: the
    # firmware's attitude parameters and fitted response); False: the stock personality
    calibrated: bool = False

    def gains_file(self, controller: str) -> Path | None:
        if self.gains_dir is None:
            return None
        for name in {controller, SETPOINT_NAME[controller]}:
            path = flown_gains_path(name, Path(self.gains_dir))
            if path.is_file():
                return path
        return None

    def gains_hash(self, controller: str) -> str:
        """Hash of what sets this controller's gains (the tuned file or the profile's)."""
        digest = hashlib.sha256(CODE_VERSION.encode())
        calibrated = "|calibrated" if self.calibrated else ""  # old rows keep their hash
        digest.update(f"{self.duration_s!r}|{self.link_delay_known!r}{calibrated}".encode())
        path = self.gains_file(controller)
        if path is not None:
            digest.update(path.read_bytes())
        else:
            digest.update(Path(self.profile).read_bytes())
            own = _profile_gains_path(Path(self.profile), controller)
            if own is not None and own.is_file():
                digest.update(own.read_bytes())
        return digest.hexdigest()[:12]


def _profile_gains_path(profile_path: Path, controller: str) -> Path | None:
    from offboard.profile import load_profile

    gains = load_profile(profile_path).control.gains
    value = getattr(gains, SETPOINT_NAME[controller], None)
    return Path(value) if value is not None else None


def controller_available(controller: str, config: RunConfig | None = None) -> str | None:
    """None if the controller can be built here, else why not (e.g. not on this branch)."""
    try:
        _control_step(controller, config or RunConfig())
    except Exception as exc:  # an unknown kind is a ConfigError or an AttributeError
        return f"{type(exc).__name__}: {exc}"
    return None


def _control_step(controller: str, config: RunConfig, round_trip_s: float = 0.0) -> Any:
    """The control step a run flies (its stages, its law), as the tick builds it."""
    from offboard.app.controllers import build_control_step

    return build_control_step(*flight_setup(controller, config, round_trip_s))


def flight_setup(controller: str, config: RunConfig, round_trip_s: float = 0.0) -> tuple[Any, Any]:
    """The profile (with the tuned stages and the link delay the controller knows) and the
    control law a run flies (None: the autopilot's own position loop)."""
    from offboard.app.controllers import controller_for, make_controller
    from offboard.profile import load_profile

    profile = load_profile(config.profile)
    kind = SETPOINT_NAME[controller]
    if kind == "autopilot_cascade":  # closes on board: no link inside its loop
        return profile, None
    if config.link_delay_known and round_trip_s > 0.0:
        control = profile.control.model_copy(update={"link_delay_s": round_trip_s})
        profile = profile.model_copy(update={"control": control})
    path = config.gains_file(controller)
    if path is None:
        law = controller_for(profile, kind)
    else:
        from vehicle_mock.study.fair_tuning import load_stages, staged_profile

        # the tuned file's gains through the stages the tuner chose for them
        profile = staged_profile(profile, load_stages(path))
        law = make_controller(kind, path)
    if controller in ABLATIONS:
        from offboard.control import AipiSmc, Channels

        gains = law.gains  # type: ignore[union-attr]
        switched = type(gains).model_validate({**gains.model_dump(), **ABLATIONS[controller]})
        law = AipiSmc(switched, channels=Channels.TRANSLATIONAL)
    return profile, law


def configure_autopilot(
    attitude_gain: float, cascade_gains_file: Path | None = None
) -> Callable[[Any], None]:
    """The hook that scales the autopilot's attitude P gains (and, for the cascade
    baseline, sets its tuned gains as PX4 parameters, as the tuner flew them) before
    the first tick."""
    set_cascade_gains: Callable[[Any], None] | None = None
    if cascade_gains_file is not None:
        from vehicle_mock.study.fair_tuning import cascade_configurer, load_tuned

        set_cascade_gains = cascade_configurer(load_tuned(cascade_gains_file)[1])

    def configure(autopilot: Any) -> None:
        from vehicle_mock.autopilot.cascade import AttitudeControl

        if set_cascade_gains is not None:
            set_cascade_gains(autopilot)  # parameters rebuild the autopilot's loops
        gains = autopilot.gains
        gains = gains.model_copy(
            update={
                "roll_p": gains.roll_p * attitude_gain,
                "pitch_p": gains.pitch_p * attitude_gain,
                "yaw_p": gains.yaw_p * attitude_gain,
            }
        )
        autopilot.gains = gains
        autopilot.attitude_ctrl = AttitudeControl(gains)

    return configure


def simulate_run(spec: RunSpec, config: RunConfig, **overrides: Any) -> tuple[Any, Any]:
    """Fly one run; returns the :class:`SetpointResult` (trace and metrics) and the
    mission's :class:`~.mission.CampaignEvents`."""
    from vehicle_mock.study.setpoint_loop import simulate_setpoint

    cell = spec.cell
    scenario = campaign_scenario(cell, spec.seed, config.duration_s)
    events = scenario.metadata["events"]
    cascade_file = config.gains_file(spec.controller) if spec.controller == "px4_cascade" else None
    profile, law = flight_setup(spec.controller, config, 2.0 * cell.latency_s)
    kwargs: dict[str, Any] = dict(
        profile=profile,
        law=law,
        configure_autopilot=configure_autopilot(cell.attitude_gain, cascade_file),
        observation_delay_s=cell.latency_s,
        command_delay_s=cell.latency_s,
        mass_estimate_scale=1.0 + cell.mass_bias,
        liquid_dumps=((events.mass_s, DUMP_FRACTION),),
    )
    if config.calibrated:
        from vehicle_mock.autopilot.response import calibrated_profile

        kwargs["mock_profile"] = calibrated_profile()
    kwargs.update(overrides)
    return simulate_setpoint(scenario, SETPOINT_NAME[spec.controller], **kwargs), events


def run_row(spec: RunSpec, config: RunConfig) -> dict[str, Any]:
    """The run's flat row: its key columns, the metrics, the wall time."""
    cpu_start = time.process_time()
    result, events = simulate_run(spec, config)
    row: dict[str, Any] = {
        "controller": spec.controller,
        "cell": spec.cell.key,
        "seed": spec.seed,
        "code_version": CODE_VERSION,
        "gains_hash": config.gains_hash(spec.controller),
        **spec.cell.as_dict(),
    }
    row.update(flat_metrics(result, events))
    # not part of the result: how long it took here (sizing the grid)
    row["wall_time_s"] = round(result.wall_time_s, 3)
    row["cpu_time_s"] = round(time.process_time() - cpu_start, 3)
    return row


def flat_metrics(result: Any, events: Any) -> dict[str, Any]:
    """The spray metrics of one SetpointResult as one flat dict (NaN where undefined)."""
    quality = result.metrics.get("spray_quality", {})
    nan = float("nan")

    def number(value: Any) -> float:
        return nan if value is None else float(value)

    out: dict[str, Any] = {
        "xte_rms_m": number(quality.get("xte_rms_m")),
        "xte_p95_m": number(quality.get("xte_p95_m")),
        "xte_fraction_over_limit": number(quality.get("xte_fraction_over_limit")),
        "height_err_p95_m": number(quality.get("height_error_p95_m")),
        "speed_err_p95_rel": number(quality.get("speed_error_p95_rel")),
    }
    recoveries = quality.get("recovery", [])
    for kind, times in events.by_type().items():
        found = [r for r in recoveries if any(abs(r["event_s"] - t) < 1e-6 for t in times)]
        peaks = [r["peak_error_m"] for r in found]
        # never back within 5 cm inside the window: counted as the whole window
        settle = [
            EVENT_WINDOW_S
            if r["time_to_within_tolerance_s"] is None
            else r["time_to_within_tolerance_s"]
            for r in found
        ]
        out[f"recovery_{kind}_peak_m"] = max(peaks) if peaks else nan
        out[f"recovery_{kind}_s"] = max(settle) if settle else nan
    out["tilt_rate_rms_radps"] = number(quality.get("tilt_rate_rms_radps"))
    out["thrust_std_n"] = number(quality.get("thrust_std"))
    saturated = quality.get("saturated_time_s")
    sim = result.sim_time_s
    out["saturated_fraction"] = nan if saturated is None or sim <= 0 else saturated / sim
    out["diverged"] = result.diverged is not None
    return {
        k: (round(v, 6) if isinstance(v, float) and math.isfinite(v) else v) for k, v in out.items()
    }


__all__ = [
    "ABLATIONS",
    "ALL_CONTROLLERS",
    "CONTROLLERS",
    "METRIC_COLUMNS",
    "Cell",
    "RunConfig",
    "run_row",
    "simulate_run",
]
