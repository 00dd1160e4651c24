"""The attitude calibration's flight: one excitation, flown on the firmware and on the mock.

The mission (``EXCITATION_CSV``): hover 14 s at 3 m, accelerate along +x to 4 m/s,
cruise 12 s, stop. The offboard profile's ``[excitation]`` starts one program of
roll and pitch steps and doublets in the hover (``HOVER_START_S``) and one in the
cruise (``CRUISE_START_S``), mission time. The firmware flies it through
``vehicle_mock.firmware.harness.fly_once`` (the relay logs each attitude setpoint as
it reaches the firmware, the bridge the plant's truth); the mock flies it here,
in-process, through the field's FlightTick and the personality's inner loops on the
same plant. Both reduce to the same :class:`~.attitude_id.Segment` lists and the
same identification.
"""

from __future__ import annotations

import csv
import math
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from offboard.control.excitation import ExcitationProgram
from vehicle_mock.study.attitude_id import Segment, program_starts, segments_of

REPO = Path(__file__).resolve().parents[2]
FIRMWARE_PROFILES = {
    "px4": REPO / "configs/firmware/px4-offboard-short.toml",
    "ardupilot": REPO / "configs/firmware/ardupilot-offboard-short.toml",
}
ALTITUDE_M = 3.0
CRUISE_MPS = 4.0
HOVER_START_S = 3.0
CRUISE_START_S = 20.5
PROGRAM = ExcitationProgram((HOVER_START_S, CRUISE_START_S), math.radians(3.0), 0.8)
# the firmware tier's short flight: the hover program alone, 12 s of mission
SHORT_HOVER_S = 12.0
ARDUCOPTER_GUIDED_NOGPS = 20
FILLS = {"full": 1.0, "half": 0.5, "empty": 0.02}


def excitation_csv(short: bool = False) -> str:
    """Timed setpoints: hover, accelerate (smoothly, 4 s), cruise at 4 m/s, stop
    (``short``: the hover alone)."""
    rows = ["t,x,y,z,pump"]
    z = ALTITUDE_M
    if short:
        rows += [f"{t:.1f},0,0,{z:.2f},0" for t in (0.0, SHORT_HOVER_S)]
        return "\n".join(rows) + "\n"
    t_acc, t_cruise_end, t_end = 14.0, 30.0, 37.0
    for t in np.arange(0.0, t_end + 1e-9, 0.5):
        if t <= t_acc:
            x = 0.0
        elif t <= t_acc + 4.0:  # v ramps 0 -> 4 m/s over 4 s: x = a t^2 / 2, a = 1
            x = 0.5 * (t - t_acc) ** 2
        elif t <= t_cruise_end:
            x = 8.0 + CRUISE_MPS * (t - t_acc - 4.0)
        elif t <= t_cruise_end + 4.0:
            s = t - t_cruise_end
            x = 8.0 + CRUISE_MPS * (t_cruise_end - t_acc - 4.0) + CRUISE_MPS * s - 0.5 * s * s
        else:
            x = 8.0 + CRUISE_MPS * (t_cruise_end - t_acc - 4.0) + 8.0
        rows.append(f"{t:.2f},{x:.4f},0,{z:.2f},0")
    return "\n".join(rows) + "\n"


def excitation_profile_toml(
    autopilot: str, csv_path: Path, controller: str = "pid", short: bool = False
) -> str:
    """The firmware's short profile with the excitation mission and program (gain paths
    made absolute, so the file may live anywhere); ``short``: the hover program only."""
    base = FIRMWARE_PROFILES[autopilot]
    data = tomllib.loads(base.read_text())
    gains = data["control"].get("gains", {})
    data["control"]["gains"] = {k: str((base.parent / v).resolve()) for k, v in gains.items()}
    data["control"]["controller"] = controller
    data["name"] = f"calibration-{autopilot}"
    data["mission"] = {
        "kind": "csv",
        "relative_to_start": True,
        "csv": {"path": str(csv_path)},
    }
    data["excitation"] = {
        "starts_s": list(PROGRAM.starts_s[:1] if short else PROGRAM.starts_s),
        "amplitude_deg": math.degrees(PROGRAM.amplitude_rad),
        "hold_s": PROGRAM.hold_s,
        "axes": list(PROGRAM.axes),
    }
    from vehicle_mock.study.tomlio import dumps

    return dumps(data)


def firmware_parameters(autopilot: str) -> dict[str, float]:
    """The parameters the firmware flies this airframe with (its parameter file, as the
    firmware launcher reads it)."""
    from vehicle_mock.firmware.launch import ARDUPILOT_PARAMS, PX4_PARAMS, read_params

    path = PX4_PARAMS if autopilot == "px4" else ARDUPILOT_PARAMS
    return {name: float(value) for name, value in read_params(path).items()}


def windows(starts_plant_s: list[float]) -> dict[str, list[tuple[str, float, float]]]:
    """Per flight condition ("hover", "cruise"): the (axis, start, end) windows of its
    program, in plant time, from where the programs were seen to start."""
    per_axis = PROGRAM.duration_s / len(PROGRAM.axes)
    out: dict[str, list[tuple[str, float, float]]] = {}
    for name, start in zip(("hover", "cruise"), starts_plant_s, strict=False):
        out[name] = [
            (axis, start + i * per_axis, start + (i + 1) * per_axis)
            for i, axis in enumerate(PROGRAM.axes)
        ]
    return out


def condition_segments(
    t_cmd: np.ndarray, q_cmd: np.ndarray, t_truth: np.ndarray, q_truth: np.ndarray
) -> dict[str, list[Segment]]:
    """The excitation found in a flight's commanded roll, cut into segments."""
    from vehicle_mock.study.attitude_id import roll_pitch

    roll_cmd, _ = roll_pitch(q_cmd)
    starts = program_starts(t_cmd, roll_cmd, PROGRAM.amplitude_rad, PROGRAM.duration_s)
    return {
        name: segments_of(t_cmd, q_cmd, t_truth, q_truth, wins)
        for name, wins in windows(starts).items()
    }


def read_firmware_flight(
    attitude_csv: Path, truth_csv: Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, q) of the setpoints as the firmware got them, and of the plant's truth."""
    cmd = _read_columns(attitude_csv, ("t_s", "qw", "qx", "qy", "qz"))
    truth = _read_columns(truth_csv, ("t_s", "qw", "qx", "qy", "qz"))
    return cmd[:, 0], cmd[:, 1:5], truth[:, 0], truth[:, 1:5]


def _read_columns(path: Path, names: tuple[str, ...]) -> np.ndarray:
    with open(path, newline="") as handle:
        rows = [[float(r[n]) for n in names] for r in csv.DictReader(handle)]
    data = np.array(rows, dtype=float).reshape(-1, len(names))
    order = np.argsort(data[:, 0], kind="stable")
    return data[order]


def mock_flight(
    autopilot: str,
    fill: float,
    profile_path: Path,
    csv_path: Path,
    configure: Callable[[Any], None] | None = None,
    mock_profile: Any = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str | None]:
    """The excitation flown on the mock personality over the plant, in-process:
    (t, q commanded), (t, q flown), and why it ended early (None: it did not)."""
    from offboard.missions.csv_reference import CsvReference
    from offboard.profile import load_profile
    from vehicle_mock.plant import load_vehicle
    from vehicle_mock.study.scenario import InitialState, Scenario
    from vehicle_mock.study.setpoint_loop import SetpointTick, simulate_setpoint

    params = load_vehicle(REPO / "configs/vehicles/sprayer-30kg.toml")
    liquid_kg = fill * params.tank.capacity_l * params.tank.liquid_density_kgpm3 / 1000.0
    reference = CsvReference(csv_path)
    start = tuple(float(v) for v in reference.sample(0.0).position_enu_m)
    scenario = Scenario(
        name=f"attitude-calibration-{autopilot}",
        description="roll / pitch steps and doublets in hover and at 4 m/s",
        vehicle=params,
        reference=reference,
        duration_s=reference.duration_s,
        initial_state=InitialState(position_enu_m=start, liquid_mass_kg=liquid_kg),  # type: ignore[arg-type]
        control_hz=100.0,
        seed=seed,
    )
    profile = load_profile(profile_path)
    commands: list[tuple[float, np.ndarray]] = []

    def on_tick(tick: SetpointTick) -> None:
        if tick.command is not None:
            commands.append((tick.t_s, tick.command.q_body_to_enu.copy()))

    def engage(vehicle: Any) -> None:
        if configure is not None:
            configure(vehicle)
        if autopilot == "ardupilot":  # takes attitude targets in GUIDED_NOGPS only
            vehicle.set_mode(ARDUCOPTER_GUIDED_NOGPS)
            vehicle.arm(force=True)

    result = simulate_setpoint(
        scenario,
        profile.control.controller,
        profile=profile,
        personality=autopilot,  # type: ignore[arg-type]
        on_tick=on_tick,
        configure_autopilot=engage,
        mock_profile=mock_profile,
    )
    t_cmd = np.array([c[0] for c in commands])
    q_cmd = np.array([c[1] for c in commands]).reshape(-1, 4)
    trace = result.trace
    return t_cmd, q_cmd, trace.t_s, trace.q_body_to_enu, result.diverged


def parameter_configurer(values: dict[str, float]) -> Callable[[Any], None]:
    """A ``configure_autopilot`` hook setting every value the personality knows (the
    firmware's file also holds parameters the mock does not model)."""

    def configure(autopilot: Any) -> None:
        params = autopilot.params
        for name, value in values.items():
            if name in params:
                params.set(name, value, persist=False)

    return configure


# --- the spray pass of benchmarks/firmware_loop.py, on the mock ----------------------

SPRAY_PROFILES = {
    "px4": REPO / "configs/firmware/px4-offboard.toml",
    "ardupilot": REPO / "configs/firmware/ardupilot-offboard.toml",
}
# benchmarks/firmware_loop.py's weather: 2.2 m/s steady across the lines, 0.5 m/s gusts
SPRAY_WIND_ENU_MPS = (2.0, 1.0, 0.0)
SPRAY_GUST_STD_MPS = 0.5
ARDUCOPTER_GUIDED = 4


def spray_errors(
    position_enu_m: np.ndarray,
    position_ref_enu_m: np.ndarray,
    velocity_ref_enu_mps: np.ndarray,
    pump_on: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Cross-track and height errors while the pump is on and the reference runs along a
    line (>= 0.5 m/s), as ``benchmarks/firmware_loop.py`` reads a flight record."""
    v = velocity_ref_enu_mps[:, :2]
    speed = np.hypot(v[:, 0], v[:, 1])
    keep = pump_on.astype(bool) & (speed >= 0.5)
    along = v[keep] / speed[keep, None]
    d = position_enu_m[keep, :2] - position_ref_enu_m[keep, :2]
    xte = np.abs(d[:, 0] * along[:, 1] - d[:, 1] * along[:, 0])
    height = np.abs(position_enu_m[keep, 2] - position_ref_enu_m[keep, 2])
    return xte, height


def spray_pass_mock(
    autopilot: str, controller: str, mock_profile: Any = None, seed: int = 0
) -> dict[str, Any]:
    """firmware_loop's spray pass flown in-process on the mock personality: XTE and
    height p95 while spraying (the plant's truth), completed or why not."""
    import dataclasses

    from offboard.profile import load_profile
    from vehicle_mock.study.scenario_catalogue import _with_wind, spray_pass_scenario
    from vehicle_mock.study.setpoint_loop import simulate_setpoint

    profile = load_profile(SPRAY_PROFILES[autopilot])
    scenario = spray_pass_scenario(profile.mission.spray_pass, seed=seed, windy=False)
    gusts = (SPRAY_GUST_STD_MPS, SPRAY_GUST_STD_MPS, 0.0)
    vehicle = _with_wind(scenario.vehicle, SPRAY_WIND_ENU_MPS, gusts, 2.0)
    scenario = dataclasses.replace(
        scenario, vehicle=vehicle, pump_flow_lpm=profile.tank.pump_flow_lpm
    )
    own = controller == "autopilot_cascade"

    def engage(vehicle: Any) -> None:
        if autopilot == "ardupilot":  # position targets in GUIDED, attitude in GUIDED_NOGPS
            vehicle.set_mode(ARDUCOPTER_GUIDED if own else ARDUCOPTER_GUIDED_NOGPS)
            vehicle.arm(force=True)

    cpu = time.process_time()
    result = simulate_setpoint(
        scenario,
        controller,
        profile=profile,
        personality=autopilot,  # type: ignore[arg-type]
        configure_autopilot=engage,
        mock_profile=mock_profile,
    )
    tr = result.trace
    xte, height = spray_errors(
        tr.position_enu_m, tr.position_ref_enu_m, tr.velocity_ref_enu_mps, tr.pump_on
    )

    def p95(values: np.ndarray) -> float | None:
        return None if values.size == 0 else round(float(np.percentile(values, 95)), 3)

    return {
        "completed": result.diverged is None,
        "diverged": result.diverged,
        "xte_p95_m": p95(xte),
        "height_err_p95_m": p95(height),
        "spray_samples": int(xte.size),
        "seed": seed,
        "cpu_s": round(time.process_time() - cpu, 2),
    }
