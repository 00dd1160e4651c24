"""PNG figures in the spirit of the paper's figs. 3-12 (matplotlib, Agg backend).

One set per run (tracking per axis, attitude, 3-D path, estimates vs truth, control
inputs, adaptive gains, mass) and one comparison set per scenario (IAE bar chart like
fig. 12, overlaid tracking of every controller).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from vehicle_mock.study.trace import SUBSYSTEMS, Trace

_AXES = ("x", "y", "z")
_ANGLES = ("roll", "pitch", "yaw")


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_tracking(trace: Trace, title: str, path: Path) -> Path:
    """Position per axis against the reference (paper figs. 3-4)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, _AXES, strict=True)):
        ax.plot(trace.t_s, trace.position_ref_enu_m[:, i], "k--", lw=1.2, label="reference")
        ax.plot(trace.t_s, trace.position_enu_m[:, i], lw=1.2, label="vehicle")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title(f"{title}: position tracking")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_attitude(trace: Trace, title: str, path: Path) -> Path:
    """Roll, pitch, yaw against their commands, and the Euler rates (figs. 5, 8)."""
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    for i, name in enumerate(_ANGLES):
        ax = axes[i, 0]
        ax.plot(trace.t_s, np.degrees(trace.euler_ref_rad[:, i]), "k--", lw=1, label="command")
        ax.plot(trace.t_s, np.degrees(trace.euler_rad[:, i]), lw=1, label="vehicle")
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(alpha=0.3)
        ax = axes[i, 1]
        ax.plot(trace.t_s, np.degrees(trace.xi_ref[:, 7 + 2 * i]), "k--", lw=1)
        ax.plot(trace.t_s, np.degrees(trace.xi[:, 7 + 2 * i]), lw=1)
        ax.set_ylabel(f"d{name}/dt [deg/s]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best")
    axes[0, 0].set_title(f"{title}: attitude")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_path_3d(trace: Trace, title: str, path: Path) -> Path:
    """3-D path against the reference (fig. 6), spraying stretches highlighted."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ref, pos = trace.position_ref_enu_m, trace.position_enu_m
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="reference")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], lw=1.2, label="vehicle")
    if trace.pump_on.any():
        sprayed = np.where(trace.pump_on, pos[:, 2], np.nan)
        ax.plot(pos[:, 0], pos[:, 1], sprayed, "g", lw=2.5, alpha=0.6, label="pump on")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(loc="best")
    ax.set_title(f"{title}: 3-D path")
    return _save(fig, path)


def plot_estimates(trace: Trace, title: str, path: Path) -> Path | None:
    """Every disturbance estimate against the plant's truth (fig. 7)."""
    pairs = [(n, e) for n, e in trace.estimates.items() if n in trace.truth]
    if not pairs:
        return None
    fig, axes = plt.subplots(len(pairs), 3, figsize=(12, 2.6 * len(pairs)), squeeze=False)
    for row, (name, estimate) in enumerate(pairs):
        truth = trace.truth[name]
        sampled = np.all(np.isfinite(truth), axis=1)  # truth is recorded decimated
        for col in range(3):
            ax = axes[row, col]
            ax.plot(trace.t_s, estimate[:, col], lw=1, alpha=0.8, label="estimate")
            ax.plot(trace.t_s[sampled], truth[sampled, col], "k", lw=1, label="truth")
            ax.set_title(f"{name}[{col}]", fontsize=9)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{title}: estimates vs truth")
    return _save(fig, path)


def plot_controls(trace: Trace, title: str, path: Path) -> Path:
    """Collective thrust and body torques (fig. 10)."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(trace.t_s, trace.thrust_cmd_n, lw=1, label="thrust command")
    axes[0].plot(trace.t_s, trace.total_mass_true_kg * 9.80665, "k--", lw=1, label="M g (true)")
    axes[0].set_ylabel("T [N]")
    axes[0].legend(loc="best")
    for i, name in enumerate(("tau_x", "tau_y", "tau_z")):
        axes[i + 1].plot(trace.t_s, trace.torque_cmd_body_nm[:, i], lw=1)
        axes[i + 1].set_ylabel(f"{name} [N m]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{title}: control inputs")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_adaptive(trace: Trace, title: str, path: Path) -> Path | None:
    """Adaptive gains and sliding surfaces from the controller's diagnostics (figs. 9, 11)."""
    series = {n: v for n, v in trace.diagnostics.items() if np.isfinite(v).any()}
    if not series:
        return None
    fig, axes = plt.subplots(
        len(series), 1, figsize=(8, 2.2 * len(series)), sharex=True, squeeze=False
    )
    for ax, (name, values) in zip(axes[:, 0], series.items(), strict=True):
        flat = values.reshape(len(values), -1)
        for col in range(min(flat.shape[1], 12)):
            ax.plot(trace.t_s, flat[:, col], lw=0.9)
        ax.set_ylabel(name, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(f"{title}: adaptive parameters")
    axes[-1, 0].set_xlabel("t [s]")
    return _save(fig, path)


def plot_mass(trace: Trace, title: str, path: Path) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].plot(trace.t_s, trace.liquid_mass_true_kg, "k", lw=1, label="truth")
    axes[0].plot(trace.t_s, trace.liquid_mass_est_kg, lw=1, label="estimate (controller)")
    axes[0].set_ylabel("liquid [kg]")
    axes[0].legend(loc="best")
    axes[1].plot(trace.t_s, trace.pump_flow_lpm, lw=1)
    axes[1].set_ylabel("pump [L/min]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{title}: liquid mass")
    return _save(fig, path)


def plot_run(trace: Trace, title: str, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [
        plot_tracking(trace, title, out_dir / "tracking.png"),
        plot_attitude(trace, title, out_dir / "attitude.png"),
        plot_path_3d(trace, title, out_dir / "path_3d.png"),
        plot_estimates(trace, title, out_dir / "estimates.png"),
        plot_controls(trace, title, out_dir / "controls.png"),
        plot_adaptive(trace, title, out_dir / "adaptive.png"),
        plot_mass(trace, title, out_dir / "mass.png"),
    ]
    return [p for p in paths if p is not None]


def plot_iae_comparison(iae: dict[str, dict[str, float]], title: str, path: Path) -> Path:
    """Grouped bars of IAE per subsystem and controller (fig. 12)."""
    names = list(iae)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(SUBSYSTEMS))
    for k, name in enumerate(names):
        values = [iae[name][s] for s in SUBSYSTEMS]
        ax.bar(x + (k - (len(names) - 1) / 2) * width, values, width, label=name)
    ax.set_xticks(x, SUBSYSTEMS)
    ax.set_ylabel("IAE")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="best")
    ax.set_title(f"{title}: IAE per subsystem")
    return _save(fig, path)


def plot_tracking_comparison(traces: dict[str, Trace], title: str, path: Path) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    first = next(iter(traces.values()))
    for i, (ax, name) in enumerate(zip(axes, _AXES, strict=True)):
        ax.plot(first.t_s, first.position_ref_enu_m[:, i], "k--", lw=1.2, label="reference")
        for label, trace in traces.items():
            ax.plot(trace.t_s, trace.position_enu_m[:, i], lw=1, label=label)
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(f"{title}: tracking, all controllers")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)
