"""The firmware campaign's pure parts: its grid, what a cell sets on the firmware, the
vehicle and the offboard profile, the row from a flight record, the summary.

The campaign (``benchmarks/firmware_campaign.py``, docs/campaign.md) flies the
in-process campaign's mission (``vehicle_mock.study.campaign.mission``) through
real PX4 v1.16 and ArduCopter 4.7 over the plant. A cell is the in-process
campaign's :class:`~vehicle_mock.study.campaign.grid.Cell` (inertia stays
nominal), realised on the firmware itself:

* fill: the plant's initial liquid, and offboard's ``tank.initial_volume_l``;
* wind: the plant's steady wind and gusts (``mission.wind_params``);
* attitude gain: the firmware's own parameters (:func:`attitude_params`);
* latency: the companion relay's delay each way, in vehicle time;
* mass bias: offboard's dry mass and liquid density scaled by 1 + bias, so its
  total-mass estimate is off by that factor.

No I/O here beyond reading the firmware parameter files and the base profiles.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import statistics
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from vehicle_mock.firmware.field_events import MIN_OFF_S
from vehicle_mock.firmware.launch import ARDUPILOT_PARAMS, PX4_PARAMS, read_params
from vehicle_mock.study.campaign.grid import Cell, RunSpec
from vehicle_mock.study.campaign.mission import (
    DUMP_FRACTION,
    DUMP_INTO_LINE_S,
    EVENT_WINDOW_S,
    GUST_HOLD_S,
    GUST_INTO_LINE_S,
    GUST_STD_PER_MPS,
    GUST_STEP_N,
    HEADING_RAD,
    field_config,
    wind_params,
)
from vehicle_mock.study.campaign.run import EVENT_TYPES, METRIC_COLUMNS, flat_metrics

REPO = Path(__file__).resolve().parents[3]
AUTOPILOTS = ("px4", "ardupilot")
# campaign name -> offboard's --controller
OFFBOARD_CONTROLLER = {
    "aipi_smc": "aipi_smc",
    "pid": "pid",
    "pid_dob": "pid_dob",
    "autopilot_own": "autopilot_cascade",
}
CONTROLLERS = tuple(OFFBOARD_CONTROLLER)
BASE_PROFILES = {
    "px4": REPO / "configs/firmware/px4-offboard.toml",
    "ardupilot": REPO / "configs/firmware/ardupilot-offboard.toml",
}
PARAM_FILES = {"px4": PX4_PARAMS, "ardupilot": ARDUPILOT_PARAMS}
# bump when the mission, the realisation of a cell or the metrics change: rows are redone
CODE_VERSION = "firmware-campaign/2"  # 2: the tank level over MQTT; mass_dump_seen_s

FILLS = (1.0, 0.5, 0.1)
WINDS_MPS = (0.0, 3.0, 6.0)
ATTITUDE_GAINS = (0.5, 1.0, 1.5)
LATENCIES_S = (0.01, 0.03, 0.05)
MASS_BIASES = (-0.2, 0.0, 0.2)
DEFAULT_MAX_ROUND_TRIP_S = 0.25  # offboard.profile.FailsafeConfig's
CAMPAIGN_MAX_ROUND_TRIP_S = 3.0
FULL_SEEDS = 3
QUICK_SEEDS = 1

# the firmwares' own values where the sprayer's parameter files leave them at default
FIRMWARE_DEFAULTS = {
    "px4": {"MC_ROLL_P": "6.5", "MC_PITCH_P": "6.5"},
    "ardupilot": {"ATC_ANG_RLL_P": "4.5", "ATC_ANG_PIT_P": "4.5"},
}
ANGLE_P = {"px4": ("MC_ROLL_P", "MC_PITCH_P"), "ardupilot": ("ATC_ANG_RLL_P", "ATC_ANG_PIT_P")}
RATE_GAINS = {
    "px4": tuple(f"MC_{axis}RATE_{k}" for axis in ("ROLL", "PITCH") for k in "PID"),
    "ardupilot": tuple(f"ATC_RAT_{axis}_{k}" for axis in ("RLL", "PIT") for k in "PID"),
}


def attitude_params(autopilot: str, gain: float) -> dict[str, str]:
    """The firmware parameters of a soft (< 1) or stiff (> 1) autopilot.

    The roll and pitch angle P gains are scaled by ``gain`` (as the in-process
    campaign scales its cascade's), the roll and pitch rate loop's P, I and D by
    ``sqrt(gain)``: the inner loop moves with the outer one, by less, so the rate loop
    keeps its margin to the slosh mode. ``gain`` 1: nothing set (the sprayer's files).
    """
    if autopilot not in PARAM_FILES:
        raise ValueError(f"unknown autopilot {autopilot!r}: {AUTOPILOTS}")
    if not (math.isfinite(gain) and 0.1 <= gain <= 5.0):
        raise ValueError(f"attitude gain must be within 0.1..5, got {gain!r}")
    if gain == 1.0:
        return {}
    base = {**FIRMWARE_DEFAULTS[autopilot], **read_params(PARAM_FILES[autopilot])}
    out: dict[str, str] = {}
    for name in ANGLE_P[autopilot]:
        out[name] = f"{float(base[name]) * gain:.6g}"
    for name in RATE_GAINS[autopilot]:
        out[name] = f"{float(base[name]) * math.sqrt(gain):.6g}"
    return out


def expand(
    fills: Sequence[float] = FILLS,
    winds_mps: Sequence[float] = WINDS_MPS,
    attitude_gains: Sequence[float] = ATTITUDE_GAINS,
    latencies_s: Sequence[float] = LATENCIES_S,
    mass_biases: Sequence[float] = MASS_BIASES,
) -> list[Cell]:
    cells = []
    for fill in fills:
        for wind in winds_mps:
            for gain in attitude_gains:
                for latency in latencies_s:
                    for bias in mass_biases:
                        cells.append(
                            Cell(
                                fill=fill,
                                mass_bias=bias,
                                attitude_gain=gain,
                                latency_s=latency,
                                wind_mps=wind,
                            )
                        )
    return cells


def full_grid() -> list[Cell]:
    """3 fills x 3 winds x 3 autopilot stiffnesses x 3 latencies x 3 mass biases =
    243 cells (for a cluster: with 3 seeds, 4 controllers and 2 firmwares 5832 runs)."""
    return expand()


def quick_grid() -> list[Cell]:
    """2 cells, sized from the measured run cost for 30 minutes of this 2-core machine:
    one run (boot, take-off, the field, landing) costs 18-60 s of CPU and, two at a
    time with the machine shared (load average 6-10), 150 s (PX4) to 235 s
    (ArduCopter: its EKF takes ~40 s of vehicle time to boot) of wall time, so
    2 firmwares x 4 controllers x 2 cells = 16 runs take ~26 minutes. The nominal full
    tank in still air, and the sluggish corner: 10 % in a 6 m/s gusty wind on a soft
    autopilot, a 50 ms link each way and the mass under-estimated by 20 %."""
    return [
        Cell(fill=1.0, wind_mps=0.0),
        Cell(fill=0.1, mass_bias=-0.2, attitude_gain=0.5, latency_s=0.05, wind_mps=6.0),
    ]


def vehicle_args(cell: Cell, seed: int) -> list[str]:
    """``python -m vehicle_mock.firmware.cli`` options that realise the cell's plant
    side: fill, wind and gusts, the field's events, the link's delay, the seed."""
    wind = wind_params(cell.wind_mps)
    steady = [f"{v:.6g}" for v in wind["steady_enu_mps"]]  # type: ignore[attr-defined]
    gust = GUST_STD_PER_MPS[0] * cell.wind_mps  # horizontal; the firmware CLI has no vertical
    return [
        "--fill",
        f"{cell.fill:g}",
        "--wind",
        *steady,
        "--gust",
        f"{gust:.6g}",
        *field_event_args(),
        "--latency",
        f"{cell.latency_s:g}",
        "--seed",
        str(seed),
    ]


@functools.cache
def line_offsets_s() -> tuple[float, float]:
    """The second and third lines' starts after the first's, on the campaign field."""
    from offboard.missions import SprayPass
    from vehicle_mock.study.campaign.mission import field_config
    from vehicle_mock.study.scenario_catalogue import pump_switch_times

    ons = pump_switch_times(SprayPass(field_config()))[0::2]
    return (ons[1] - ons[0], ons[2] - ons[0])


def gust_force_world_n(heading_rad: float = HEADING_RAD) -> tuple[float, float, float]:
    """The gust step's force: across the lines, to the left of the first one's heading."""
    return (-GUST_STEP_N * math.sin(heading_rad), GUST_STEP_N * math.cos(heading_rad), 0.0)


@dataclass(frozen=True)
class LineEvents:
    """Event times (s, on the clock of the samples they were found in)."""

    pump_s: tuple[float, ...]
    mass_s: float | None
    gust_s: float | None

    def by_type(self) -> dict[str, tuple[float, ...]]:
        return {
            "pump": self.pump_s,
            "mass": () if self.mass_s is None else (self.mass_s,),
            "gust": () if self.gust_s is None else (self.gust_s,),
        }

    @property
    def all_s(self) -> tuple[float, ...]:
        return tuple(sorted(t for times in self.by_type().values() for t in times))


def line_events(
    t_s: Sequence[float], pump_on: Sequence[bool], min_off_s: float = MIN_OFF_S
) -> LineEvents:
    """Pump switch times and the dump / gust times the plant plays, from samples."""
    t = np.asarray(t_s, dtype=float)
    on = np.asarray(pump_on, dtype=bool)
    switches: list[float] = []
    line_starts: list[float] = []
    last_off: float | None = None
    state = False
    for time_s, now in zip(t, on, strict=True):
        if now and not state:
            if last_off is None or time_s - last_off >= min_off_s:
                line_starts.append(float(time_s))
            switches.append(float(time_s))
        elif state and not now:
            switches.append(float(time_s))
            last_off = float(time_s)
        state = bool(now)
    mass = line_starts[1] + DUMP_INTO_LINE_S if len(line_starts) >= 2 else None
    gust = line_starts[2] + GUST_INTO_LINE_S if len(line_starts) >= 3 else None
    return LineEvents(tuple(switches), mass, gust)


def field_event_args() -> list[str]:
    """The firmware CLI's options for the campaign's dump and gust step (after the first
    line's pump start, at the reference's offsets: ``FieldEventScript``)."""
    second, third = line_offsets_s()
    force = gust_force_world_n()
    return [
        "--dump-at",
        f"{second + DUMP_INTO_LINE_S:.6g}",
        f"{DUMP_FRACTION:g}",
        "--gust-at",
        f"{third + GUST_INTO_LINE_S:.6g}",
        f"{GUST_HOLD_S:g}",
        *(f"{v:.6g}" for v in force),
    ]


def firmware_params(autopilot: str, cell: Cell) -> dict[str, str]:
    return attitude_params(autopilot, cell.attitude_gain)


def _absolute(value: str, base: Path) -> str:
    path = Path(value)
    return str(path if path.is_absolute() else (base.parent / path).resolve())


def offboard_profile(autopilot: str, controller: str, cell: Cell) -> dict[str, Any]:
    """The firmware profile with the campaign's field and the cell's offboard side (the
    dict of a TOML file; gain paths made absolute so it may be written anywhere)."""
    if controller not in OFFBOARD_CONTROLLER:
        raise ValueError(f"unknown controller {controller!r}: {CONTROLLERS}")
    base_path = BASE_PROFILES[autopilot]
    data = tomllib.loads(base_path.read_text())
    data["name"] = f"fwc-{autopilot}-{controller}"
    control = data.setdefault("control", {})
    control["controller"] = OFFBOARD_CONTROLLER[controller]
    gains = control.get("gains", {})
    control["gains"] = {k: _absolute(v, base_path) for k, v in gains.items()}
    if controller != "autopilot_own":
        # the controllers know their link's round trip, as in the in-process campaign
        control["link_delay_s"] = round(2.0 * cell.latency_s, 6)
    # The link-quality limits guard a radio link, which this is not: in lockstep on a
    # loaded machine PX4 answers TIMESYNC 0.5-1.5 s late on its own clock (docs/
    # firmware.md, issue 20 section 4), and that hand-back would judge the machine,
    # not the controller. The campaign allows CAMPAIGN_MAX_ROUND_TRIP_S plus the
    # relay's known delay; the telemetry, heartbeat and setpoint watchdogs stay.
    failsafe = data.setdefault("failsafe", {})
    limit = max(
        float(failsafe.get("max_round_trip_s", DEFAULT_MAX_ROUND_TRIP_S)),
        CAMPAIGN_MAX_ROUND_TRIP_S,
    )
    failsafe["max_round_trip_s"] = round(limit + 2.0 * cell.latency_s, 6)
    scale = 1.0 + cell.mass_bias
    vehicle = data.setdefault("vehicle", {})
    vehicle["dry_mass_kg"] = round(float(vehicle["dry_mass_kg"]) * scale, 6)
    tank = data.setdefault("tank", {})
    tank["density_kg_per_l"] = round(float(tank.get("density_kg_per_l", 1.0)) * scale, 6)
    tank["initial_volume_l"] = round(cell.fill * float(tank["capacity_l"]), 6)
    field = field_config().model_dump()
    field = {k: (list(v) if isinstance(v, tuple) else v) for k, v in field.items() if v is not None}
    data["mission"] = {"kind": "spray_pass", "relative_to_start": True, "spray_pass": field}
    return data


def profile_text(data: Mapping[str, Any]) -> str:
    from vehicle_mock.study.tomlio import dumps

    return dumps(dict(data), header="generated by the firmware campaign (one run)")


@dataclass(frozen=True)
class FirmwareRunConfig:
    """What every run of one firmware's campaign shares (picklable)."""

    autopilot: str
    speedup: float = 3.0
    code_version: str = CODE_VERSION

    def gains_hash(self, controller: str) -> str:
        """Hash of everything that sets the run besides its cell and seed: the firmware,
        its parameters, the base profile and the controller's gain file."""
        digest = hashlib.sha256(f"{self.code_version}|{self.autopilot}|{controller}".encode())
        digest.update(f"{self.speedup!r}".encode())
        digest.update(PARAM_FILES[self.autopilot].read_bytes())
        base = BASE_PROFILES[self.autopilot]
        digest.update(base.read_bytes())
        gains = tomllib.loads(base.read_text()).get("control", {}).get("gains", {})
        name = OFFBOARD_CONTROLLER[controller]
        if name in gains:
            digest.update(Path(_absolute(gains[name], base)).read_bytes())
        return digest.hexdigest()[:12]


# the metric columns in the order the in-process campaign's rows have them (flat_metrics)
METRIC_ORDER = (
    *METRIC_COLUMNS[:5],
    *(f"recovery_{e}_{x}" for e in EVENT_TYPES for x in ("peak_m", "s")),
    *METRIC_COLUMNS[-4:],
)
FIRMWARE_COLUMNS = (
    "autopilot",
    "completed",
    "outcome",
    "reason",
    "real_time_factor",
    "liquid_left_l",
    "plant_dump_s",
    "plant_gust_s",
    "mass_dump_seen_s",
)


def _floats(rows: Sequence[Mapping[str, str]], name: str) -> np.ndarray:
    out = np.full(len(rows), np.nan)
    for i, row in enumerate(rows):
        with contextlib.suppress(ValueError):
            out[i] = float(row.get(name) or "nan")
    return out


def record_metrics(rows: Sequence[Mapping[str, str]], *, completed: bool) -> dict[str, Any]:
    """The in-process campaign's metric columns from a flight record (flight.csv rows).

    Spray lines are the pump-on stretches (offboard's pump command) of the whole flight;
    the events are the reference's pump switches and the dump / gust times the plant
    plays from its line starts (:func:`.field_events.line_events`), as the in-process
    campaign takes them from its mission; effort is over the mission phase.
    """
    from offboard.missions.spray_quality import spray_quality, tilt_from_euler

    nan = float("nan")
    empty: dict[str, Any] = {m: nan for m in METRIC_COLUMNS}
    empty["diverged"] = not completed
    t = _floats(rows, "t_s")
    keep = np.isfinite(t)
    if keep.sum() < 2:
        return empty
    picked = [r for r, k in zip(rows, keep, strict=True) if k]
    t = t[keep]
    order = np.concatenate([[True], np.diff(t) > 0])  # strictly increasing samples
    picked = [r for r, k in zip(picked, order, strict=True) if k]
    t = t[order]
    if t.size < 2:
        return empty

    def cols(*names: str) -> np.ndarray:
        return np.column_stack([_floats(picked, n) for n in names])

    position = cols("x_m", "y_m", "z_m")
    ref = cols("x_ref_m", "y_ref_m", "z_ref_m")
    velocity = cols("vx_mps", "vy_mps", "vz_mps")
    velocity_ref = cols("vx_ref_mps", "vy_ref_mps", "vz_ref_mps")
    finite = np.all(np.isfinite(np.hstack([position, ref, velocity, velocity_ref])), axis=1)
    pump = np.nan_to_num(_floats(picked, "pump_cmd"), nan=0.0) > 0.0
    pump &= finite
    # the events on the mission's timeline: the reference's pump flag, as in process
    events = line_events(t, np.nan_to_num(_floats(picked, "pump_ref"), nan=0.0) > 0.0)
    phase = np.array([r.get("phase", "") for r in picked])
    mission = (phase == "mission") & finite
    tilt = tilt_from_euler(_floats(picked, "roll_rad"), _floats(picked, "pitch_rad"))
    flags = [str(r.get("saturated", "")).strip().lower() for r in picked]
    saturated = np.array([f in ("1", "1.0", "true") for f in flags])
    thrust = _floats(picked, "thrust_n")
    quality = spray_quality(
        t,
        np.where(finite[:, None], np.nan_to_num(position), 0.0),
        np.where(finite[:, None], np.nan_to_num(ref), 0.0),
        np.where(finite[:, None], np.nan_to_num(velocity), 0.0),
        np.where(finite[:, None], np.nan_to_num(velocity_ref), 0.0),
        pump,
        events_s=events.all_s,
        event_window_s=EVENT_WINDOW_S,
    )
    out = quality.as_dict()
    mission_s = 0.0
    if mission.sum() >= 2:
        tm = t[mission]
        effort = spray_quality(
            tm,
            position[mission],
            ref[mission],
            velocity[mission],
            velocity_ref[mission],
            np.zeros(tm.size, dtype=bool),
            tilt_rad=np.nan_to_num(tilt[mission]),
            # the autopilot's own position loop: offboard records no thrust of its own
            thrust=None if np.all(np.isnan(thrust[mission])) else np.nan_to_num(thrust[mission]),
            saturated=None if not any(flags) else saturated[mission],
        )
        out["tilt_rate_rms_radps"] = effort.tilt_rate_rms_radps
        out["thrust_std"] = effort.thrust_std
        out["saturated_time_s"] = effort.saturated_time_s
        mission_s = float(np.sum(np.diff(tm, append=tm[-1] + (tm[-1] - tm[-2]))))
    else:
        out["tilt_rate_rms_radps"] = out["thrust_std"] = out["saturated_time_s"] = None
    result = SimpleNamespace(
        metrics={"spray_quality": out},
        sim_time_s=mission_s,
        diverged=None if completed else "not completed",
    )
    return flat_metrics(result, events)


def build_row(
    spec: RunSpec,
    config: FirmwareRunConfig,
    metrics: Mapping[str, Any],
    flight: Mapping[str, Any],
) -> dict[str, Any]:
    """The table row: the in-process campaign's columns in its order, then the firmware's."""
    row: dict[str, Any] = {
        "controller": spec.controller,
        "cell": spec.cell.key,
        "seed": spec.seed,
        "code_version": config.code_version,
        "gains_hash": config.gains_hash(spec.controller),
        **spec.cell.as_dict(),
    }
    for name in METRIC_ORDER:
        row[name] = metrics.get(name, float("nan"))
    row["wall_time_s"] = round(float(flight.get("wall_s", float("nan"))), 3)
    row["cpu_time_s"] = round(float(flight.get("cpu_s", float("nan"))), 3)
    row["autopilot"] = config.autopilot
    row["completed"] = bool(flight.get("completed", False))
    outcome = flight.get("outcome")
    row["outcome"] = "none" if outcome is None else str(outcome)
    row["reason"] = _csv_text(flight.get("reason"))
    for name in (
        "real_time_factor",
        "liquid_left_l",
        "plant_dump_s",
        "plant_gust_s",
        "mass_dump_seen_s",
    ):
        value = flight.get(name)
        row[name] = float("nan") if value is None else round(float(value), 3)
    return row


def mass_dump_seen_s(
    rows: Sequence[Mapping[str, str]], fraction: float = DUMP_FRACTION
) -> float | None:
    """Seconds from the dump (on the record's timeline, :func:`line_events`) until the
    flight's liquid estimate has dropped by half the liquid dumped; None: no dump in
    the record, or the estimate never saw it."""
    t = _floats(rows, "t_s")
    estimate = _floats(rows, "liquid_mass_est_kg")
    pump = np.nan_to_num(_floats(rows, "pump_ref"), nan=0.0) > 0.0
    keep = np.isfinite(t) & np.isfinite(estimate)
    if keep.sum() < 2:
        return None
    t, estimate, pump = t[keep], estimate[keep], pump[keep]
    dump_s = line_events(t, pump).mass_s
    if dump_s is None:
        return None
    before = estimate[(t <= dump_s) & (t > dump_s - 0.5)]
    if before.size == 0:
        return None
    target = float(np.median(before)) * (1.0 - 0.5 * fraction)
    seen = t[(t > dump_s) & (estimate <= target)]
    return None if seen.size == 0 else round(float(seen[0] - dump_s), 3)


def _csv_text(value: Any) -> str:
    text = "" if value is None else str(value)
    return " ".join(text.replace(",", ";").split())[:160] or "-"


def summarise_firmware(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]
) -> dict[str, Any]:
    """One firmware's report: the in-process campaign's summary (median, worst cell of
    every metric...) with each controller's completed fraction beside it."""
    from vehicle_mock.study.campaign.report import summarise

    report = summarise(rows, controllers, resamples=500)
    for name, entry in report["controllers"].items():
        mine = [r for r in rows if r["controller"] == name]
        done = [bool(r["completed"]) for r in mine]
        entry["completed_fraction"] = round(sum(done) / len(done), 3) if done else None
        entry["completed_runs"] = sum(done)
        rtf = [float(r["real_time_factor"]) for r in mine if _finite(r.get("real_time_factor"))]
        entry["real_time_factor_median"] = round(statistics.median(rtf), 2) if rtf else None
        wall = [float(r["wall_time_s"]) for r in mine if _finite(r.get("wall_time_s"))]
        entry["wall_time_s_median"] = round(statistics.median(wall), 1) if wall else None
        failures: dict[str, int] = {}
        for r in mine:
            if not r["completed"]:
                why = f"{r.get('outcome')}: {r.get('reason')}"
                failures[why] = failures.get(why, 0) + 1
        entry["failures"] = failures
    return report


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def format_firmware_table(report: Mapping[str, Any]) -> str:
    """Per firmware and controller: runs, completed, XTE p95 median / worst, height."""
    head = (
        f"{'firmware':<10} {'controller':<14} {'runs':>4} {'done':>5} {'XTE p95 med':>11} "
        f"{'worst':>7} {'height p95 worst':>16} {'rtf':>5}"
    )
    lines = [head, "-" * len(head)]

    def fmt(value: Any, width: int, digits: int = 3) -> str:
        ok = isinstance(value, int | float) and math.isfinite(value)
        return f"{value:>{width}.{digits}f}" if ok else f"{'-':>{width}}"

    for autopilot in AUTOPILOTS:
        entry = report.get(autopilot)
        if not isinstance(entry, Mapping) or "controllers" not in entry:
            continue
        for name, c in entry["controllers"].items():
            lines.append(
                f"{autopilot:<10} {name:<14} {c['runs']:>4} {fmt(c['completed_fraction'], 5, 2)} "
                f"{fmt(c['xte_p95_m_median'], 11)} {fmt(c['xte_p95_m_worst'], 7)} "
                f"{fmt(c['height_err_p95_m_worst'], 16)} "
                f"{fmt(c.get('real_time_factor_median'), 5, 2)}"
            )
    return "\n".join(lines)
