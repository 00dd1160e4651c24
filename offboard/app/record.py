"""The flight record: ``flight.tlog``, ``flight.csv``, ``summary.json``, ``report.png``.

One folder per flight (``<record dir>/<UTC time>-<profile>/``). The tlog is
written by the MAVLink endpoint itself (every frame both ways); this module
writes one CSV row per control tick (state, reference, estimates, command,
timing), the JSON summary (profile, autopilot, events, tracking errors, loop
timing, estimator faults) and a PNG report.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.step import Command
from offboard.autopilot import VehicleState
from offboard.estimation import MassEstimate
from offboard.frames import euler_from_quat
from offboard.missions import ReferenceSample

COLUMNS = (
    "t_s",  # flight time (since arming), vehicle clock in lockstep, else wall
    "vehicle_time_s",
    "phase",
    "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
    "roll_rad", "pitch_rad", "yaw_rad",
    "x_ref_m", "y_ref_m", "z_ref_m", "vx_ref_mps", "vy_ref_mps", "vz_ref_mps", "yaw_ref_rad",
    "pump_ref", "pump_cmd",
    "liquid_mass_est_kg", "liquid_mass_rate_est_kgps", "total_mass_est_kg",
    "tank_reported_l", "tank_est_l", "tank_fault",
    "force_x_n", "force_y_n", "force_z_n", "thrust_n", "thrust_norm",
    "q_sp_w", "q_sp_x", "q_sp_y", "q_sp_z", "saturated",
    "thrust_scale_n", "period_ms", "state_age_ms", "compute_ms",
)  # fmt: skip


class FlightRecorder:
    def __init__(self, root: str | Path, profile_name: str, stamp: str | None = None) -> None:
        stamp = stamp or dt.datetime.now(dt.UTC).strftime("%Y%m%d-%H%M%S")
        base = Path(root) / f"{stamp}-{profile_name}"
        folder, n = base, 1
        while folder.exists():
            n += 1
            folder = base.with_name(f"{base.name}-{n}")
        folder.mkdir(parents=True)
        self.folder = folder
        self.rows: list[tuple[Any, ...]] = []
        self.events: list[dict[str, Any]] = []
        self.summary: dict[str, Any] = {}

    @property
    def tlog_path(self) -> Path:
        return self.folder / "flight.tlog"

    def row(self, **values: Any) -> None:
        self.rows.append(tuple(values.get(name, math.nan) for name in COLUMNS))

    def event(self, t_s: float, kind: str, text: str) -> None:
        self.events.append({"t_s": round(float(t_s), 3), "kind": kind, "text": text})

    def column(self, name: str) -> np.ndarray:
        index = COLUMNS.index(name)
        return np.array([r[index] for r in self.rows], dtype=object if name == "phase" else float)

    def write(self, png: bool = True) -> Path:
        with (self.folder / "flight.csv").open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(COLUMNS)
            for r in self.rows:
                writer.writerow(_fmt(v) for v in r)
        self.summary["events"] = self.events
        self.summary["files"] = {
            "tlog": "flight.tlog",
            "csv": "flight.csv",
            "report": "report.png" if png and self.rows else None,
        }
        (self.folder / "summary.json").write_text(json.dumps(_jsonable(self.summary), indent=2))
        if png and self.rows:
            self._plot(self.folder / "report.png")
        return self.folder

    def tracking_errors(self, phases: tuple[str, ...] = ("mission",)) -> dict[str, float]:
        """IAE per axis (m s), RMS and max 3-D position error over the given phases."""
        if not self.rows:
            return {}
        phase = self.column("phase")
        mask = np.isin(phase, phases)
        if not np.any(mask):
            return {}
        t = self.column("t_s")[mask]
        err = np.stack(
            [self.column(f"{a}_m")[mask] - self.column(f"{a}_ref_m")[mask] for a in "xyz"], axis=1
        )
        dt_s = np.diff(t, prepend=t[0])
        norm = np.linalg.norm(err, axis=1)
        return {
            "iae_x": float(np.sum(np.abs(err[:, 0]) * dt_s)),
            "iae_y": float(np.sum(np.abs(err[:, 1]) * dt_s)),
            "iae_z": float(np.sum(np.abs(err[:, 2]) * dt_s)),
            "rms_pos_m": float(np.sqrt(np.mean(norm**2))),
            "max_pos_m": float(np.max(norm)),
            "duration_s": float(t[-1] - t[0]),
        }

    def _plot(self, path: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = self.column("t_s")
        fig, axes = plt.subplots(2, 2, figsize=(13, 9))
        ax = axes[0, 0]
        ax.plot(self.column("x_ref_m"), self.column("y_ref_m"), "k--", lw=1, label="reference")
        ax.plot(self.column("x_m"), self.column("y_m"), "C0", lw=1.2, label="flown")
        ax.set_xlabel("east x [m]")
        ax.set_ylabel("north y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title("track (ENU)")
        ax.legend()
        ax = axes[0, 1]
        for axis, colour in zip("xyz", ("C0", "C1", "C2"), strict=True):
            ax.plot(
                t,
                self.column(f"{axis}_m") - self.column(f"{axis}_ref_m"),
                colour,
                label=f"e_{axis}",
            )
        ax.set_xlabel("t [s]")
        ax.set_ylabel("position error [m]")
        ax.set_title("tracking error")
        ax.legend()
        ax.grid(alpha=0.3)
        ax = axes[1, 0]
        ax.plot(t, self.column("tank_est_l"), "C0", label="estimate [L]")
        ax.plot(t, self.column("tank_reported_l"), "C1.", ms=2, label="reported tank level [L]")
        ax.plot(
            t,
            self.column("pump_cmd") * np.nanmax([1.0, *self.column("tank_est_l")]) * 0.1,
            "C2",
            lw=0.8,
            label="pump on",
        )
        ax.set_xlabel("t [s]")
        ax.set_ylabel("liquid [L]")
        ax.set_title("mass estimate vs reported tank level")
        ax.legend()
        ax.grid(alpha=0.3)
        ax = axes[1, 1]
        period = self.column("period_ms")
        ax.plot(t, period, "C0", lw=0.6, label="loop period [ms]")
        ax.plot(t, self.column("state_age_ms"), "C1", lw=0.6, label="state age [ms]")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("ms")
        timing = self.summary.get("timing", {})
        ax.set_title(
            f"loop timing: p50 {timing.get('period_ms_p50', math.nan):.2f} ms, "
            f"p99 {timing.get('period_ms_p99', math.nan):.2f} ms"
        )
        ax.legend()
        ax.grid(alpha=0.3)
        fig.suptitle(f"{self.folder.name}")
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.floating | float):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, Path):
        return str(value)
    return value


def tick_row(
    flight_t: float,
    phase: str,
    state: VehicleState,
    ref: ReferenceSample | None,
    mass: MassEstimate,
    command: Command | None,
    pump_on: bool,
    tank_reported_l: float,
    thrust_scale_n: float,
    period_s: float | None,
    state_age_s: float,
) -> dict[str, Any]:
    """One CSV row (all but ``compute_ms``) of the tick's state, reference and command."""
    roll, pitch, yaw = euler_from_quat(state.q_body_to_enu)
    values: dict[str, Any] = {
        "t_s": flight_t,
        "vehicle_time_s": state.vehicle_time_s,
        "phase": phase,
        "x_m": state.position_enu_m[0],
        "y_m": state.position_enu_m[1],
        "z_m": state.position_enu_m[2],
        "vx_mps": state.velocity_enu_mps[0],
        "vy_mps": state.velocity_enu_mps[1],
        "vz_mps": state.velocity_enu_mps[2],
        "roll_rad": roll,
        "pitch_rad": pitch,
        "yaw_rad": yaw,
        "pump_cmd": float(pump_on),
        "liquid_mass_est_kg": mass.liquid_mass_kg,
        "liquid_mass_rate_est_kgps": mass.liquid_mass_rate_kgps,
        "total_mass_est_kg": mass.total_mass_kg,
        "tank_reported_l": tank_reported_l,
        "tank_est_l": mass.liquid_volume_l,
        "tank_fault": mass.fault.value,
        "thrust_scale_n": thrust_scale_n,
        "period_ms": math.nan if period_s is None else period_s * 1e3,
        "state_age_ms": state_age_s * 1e3,
    }
    if ref is not None:
        values.update(
            x_ref_m=ref.position_enu_m[0],
            y_ref_m=ref.position_enu_m[1],
            z_ref_m=ref.position_enu_m[2],
            vx_ref_mps=ref.velocity_enu_mps[0],
            vy_ref_mps=ref.velocity_enu_mps[1],
            vz_ref_mps=ref.velocity_enu_mps[2],
            yaw_ref_rad=ref.yaw_rad,
            pump_ref=float(ref.pump_on),
        )
    if command is not None:
        values.update(
            force_x_n=command.force_world_n[0],
            force_y_n=command.force_world_n[1],
            force_z_n=command.force_world_n[2],
            thrust_n=command.thrust_n,
            thrust_norm=command.thrust_norm,
            q_sp_w=command.q_body_to_enu[0],
            q_sp_x=command.q_body_to_enu[1],
            q_sp_y=command.q_body_to_enu[2],
            q_sp_z=command.q_body_to_enu[3],
            saturated=float(command.saturated),
        )
    return values
