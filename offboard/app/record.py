"""The flight record: ``flight.tlog``, ``flight.csv``, ``summary.json``, ``report.png``.

One folder per flight (``<record dir>/<UTC time>-<profile>/``). The tlog is
written by the MAVLink endpoint itself (every frame both ways); this module
writes one CSV row per control tick (state, reference, estimates, command,
timing), the JSON summary (profile, autopilot, events, tracking errors, loop
timing, estimator faults) and a PNG report.

The disk never sits between the controller and the wire: rows go into a
bounded queue that a writer thread streams to ``flight.csv`` during the flight.
A full queue drops rows (counted); a failing disk (full, read-only, gone)
stops the recording -- the flight goes on, the summary says "recording
stopped" and why. :meth:`FlightRecorder.check_writable` is the pre-arm check.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as dt
import enum
import importlib.util
import io
import json
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from offboard.estimation import MassEstimate
from offboard.profile import Profile

if TYPE_CHECKING:
    from offboard.app.results import FlightResult
    from offboard.app.session import Session

logger = logging.getLogger(__name__)

# rows waiting for the writer thread (100 Hz: ~40 s of a stalled disk)
ROW_QUEUE_SIZE = 4096
# the writer thread gathers this long's rows into one write (not woken per row)
BATCH_S = 0.1
FileOpener = Callable[[Path, str], IO[Any]]
# the summary is written as the flight goes, this often (wall seconds)
CHECKPOINT_S = 1.0
# the outcome a checkpoint summary carries (the flight was still going)
IN_FLIGHT = "in_flight"


def open_file(path: Path, mode: str) -> IO[Any]:
    return path.open(mode, newline="") if "b" not in mode else path.open(mode)


class RecordWriter:
    """Streams CSV rows to one file from a thread; degrades to "stopped" on any OSError."""

    def __init__(
        self,
        path: Path,
        header: tuple[str, ...],
        opener: FileOpener = open_file,
        queue_size: int = ROW_QUEUE_SIZE,
    ) -> None:
        self.path = path
        self.rows_written = 0
        self.rows_dropped = 0
        self.stopped_reason: str | None = None
        self._queue: queue.Queue[tuple[Any, ...] | Callable[[], None] | None] = queue.Queue(
            queue_size
        )
        self._handle: IO[Any] | None = None
        try:
            self._handle = opener(path, "w")
            csv.writer(self._handle).writerow(header)
            self._handle.flush()
        except OSError as exc:
            self._stop(f"cannot write {path.name}: {exc}")
        self._thread = threading.Thread(target=self._run, name="record-writer", daemon=True)
        self._thread.start()

    @property
    def healthy(self) -> bool:
        return self.stopped_reason is None

    def put(self, row: tuple[Any, ...]) -> None:
        """Never blocks: a row the writer cannot take is dropped and counted."""
        if self.stopped_reason is not None:
            self.rows_dropped += 1
            return
        try:
            self._queue.put_nowait(row)
        except queue.Full:
            self.rows_dropped += 1

    def _stop(self, reason: str) -> None:
        if self.stopped_reason is None:
            self.stopped_reason = reason
            logger.error("recording stopped: %s", reason)
        if self._handle is not None:
            with contextlib.suppress(OSError, ValueError):
                self._handle.close()
            self._handle = None

    def put_task(self, task: Callable[[], None]) -> None:
        """Run ``task`` on the writer thread after the rows queued before it (dropped,
        not waited for, when the queue is full: the next one comes)."""
        if self.stopped_reason is None:
            with contextlib.suppress(queue.Full):
                self._queue.put_nowait(task)

    def _run(self) -> None:
        while True:
            row = self._queue.get()
            if row is None:
                break
            if callable(row):
                row()
                continue
            batch = [row]
            time.sleep(BATCH_S)  # let the batch gather
            task = None
            while len(batch) < 1024:
                try:
                    more = self._queue.get_nowait()
                except queue.Empty:
                    break
                if more is None:
                    self._write(batch)
                    return
                if callable(more):
                    task = more
                    break
                batch.append(more)
            self._write(batch)
            if task is not None:
                task()

    def _write(self, batch: list[tuple[Any, ...]]) -> None:
        if self._handle is None:
            self.rows_dropped += len(batch)
            return
        try:
            buffer = io.StringIO()
            writer = csv.writer(buffer)
            for r in batch:
                writer.writerow(_fmt(v) for v in r)
            self._handle.write(buffer.getvalue())
            self._handle.flush()
            self.rows_written += len(batch)
        except (OSError, ValueError) as exc:
            self.rows_dropped += len(batch)
            self._stop(f"writing {self.path.name}: {exc}")

    def close(self, timeout_s: float = 5.0) -> None:
        """Finish what is queued (within ``timeout_s``) and close the file."""
        while True:
            try:
                self._queue.put(None, timeout=timeout_s)
                break
            except queue.Full:
                with contextlib.suppress(queue.Empty):
                    self._queue.get_nowait()
                    self.rows_dropped += 1
        self._thread.join(timeout_s)
        if self._handle is not None:
            with contextlib.suppress(OSError, ValueError):
                self._handle.close()
            self._handle = None


# report.png needs matplotlib, which a field install leaves out unless asked for
NO_PLOTS = (
    "report.png not drawn: matplotlib is not installed (pip install 'sprayer-offboard[plots]', "
    "or draw it elsewhere with offboard report DIR)"
)


def plotting_available() -> bool:
    try:
        return importlib.util.find_spec("matplotlib") is not None
    except (ImportError, ValueError):  # blocked, or a broken install
        return False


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
    "link_loss", "round_trip_ms",
)  # fmt: skip


class RecordUnavailable(OSError):
    """The record folder cannot be created or written: refuse before anything moves."""


class FlightRecorder:
    def __init__(
        self,
        root: str | Path,
        profile_name: str,
        stamp: str | None = None,
        *,
        opener: FileOpener = open_file,
    ) -> None:
        stamp = stamp or dt.datetime.now(dt.UTC).strftime("%Y%m%d-%H%M%S")
        if not _safe_component(profile_name):
            raise RecordUnavailable(f"profile name {profile_name!r} is not a safe folder name")
        base = Path(root) / f"{stamp}-{profile_name}"
        folder, n = base, 1
        while folder.exists():
            n += 1
            folder = base.with_name(f"{base.name}-{n}")
        try:
            folder.mkdir(parents=True)
        except OSError as exc:
            raise RecordUnavailable(f"record folder {folder}: {exc.strerror or exc}") from None
        self.folder = folder
        self.opener = opener
        self.rows: list[tuple[Any, ...]] = []
        self.events: list[dict[str, Any]] = []
        self.summary: dict[str, Any] = {}
        self.writer = RecordWriter(folder / "flight.csv", COLUMNS, opener)
        self.problems: list[str] = []  # what of the record could not be written
        self._checkpoint_s = -math.inf
        self._checkpoint_problem: str | None = None

    def checkpoint(self, now_s: float) -> None:
        """The summary as the flight goes (every :data:`CHECKPOINT_S`), so a companion
        that dies (power cut, SIGKILL) leaves one that reads back: outcome "in_flight",
        the events so far. Formed here, written by the writer thread (atomically)."""
        if now_s - self._checkpoint_s < CHECKPOINT_S:
            return
        self._checkpoint_s = now_s
        summary = {
            **self.summary,
            "outcome": IN_FLIGHT,
            "reason": "the companion stopped before it finished the record (power cut, kill)",
            "events": list(self.events),
            "record": {"rows_written": self.writer.rows_written, "checkpoint": True},
        }
        text = json.dumps(_jsonable(summary), indent=2)

        def write() -> None:
            self._write_summary(text)

        self.writer.put_task(write)

    def _write_summary(self, text: str) -> str | None:
        """``summary.json`` replaced whole (a kill mid-write leaves the previous one);
        the problem, if it could not be written."""
        final = self.folder / "summary.json"
        part = final.with_name("summary.json.part")
        try:
            with self.opener(part, "w") as handle:
                handle.write(text)
                handle.flush()
            os.replace(part, final)
        except (OSError, ValueError) as exc:
            if self._checkpoint_problem is None:
                self._checkpoint_problem = f"summary.json: {exc}"
                logger.error("summary checkpoint: %s", exc)
            return f"summary.json: {exc}"
        return None

    def check_writable(self) -> str | None:
        """Before arming: None if the record is being written, else why not."""
        return self.writer.stopped_reason

    @property
    def recording_stopped(self) -> str | None:
        return self.writer.stopped_reason

    @classmethod
    def load(cls, folder: str | Path) -> FlightRecorder:
        """A written record folder read back (``summary.json``, ``flight.csv``)."""
        recorder = cls.__new__(cls)
        recorder.folder = Path(folder)
        summary_path = recorder.folder / "summary.json"
        if summary_path.is_file():
            recorder.summary = json.loads(summary_path.read_text())
        elif (recorder.folder / "flight.csv").is_file():
            # the companion died before its first checkpoint: the rows still read back
            recorder.summary = {"outcome": "unknown", "reason": "no summary.json"}
        else:
            raise FileNotFoundError(f"{recorder.folder}: neither summary.json nor flight.csv")
        recorder.events = list(recorder.summary.get("events", []))
        recorder.rows = []
        csv_path = recorder.folder / "flight.csv"
        if csv_path.is_file():
            text = csv_path.read_text()
            if text and not text.endswith("\n"):
                text = text[: text.rfind("\n") + 1]  # a row cut short by a kill mid-write
            for line in csv.DictReader(io.StringIO(text, newline="")):
                recorder.rows.append(tuple(_parse(name, line.get(name, "")) for name in COLUMNS))
        return recorder

    def redraw(self, path: Path | None = None) -> Path | None:
        """Draw ``report.png`` again (None: no ticks recorded)."""
        if not self.rows:
            return None
        target = path or self.folder / "report.png"
        self._plot(target)
        if "field" in self.summary:
            self._field_outputs(png=True)
        return target

    @property
    def tlog_path(self) -> Path:
        return self.folder / "flight.tlog"

    def row(self, **values: Any) -> None:
        row = tuple(values.get(name, math.nan) for name in COLUMNS)
        self.rows.append(row)
        self.writer.put(row)

    def event(self, t_s: float, kind: str, text: str) -> None:
        self.events.append({"t_s": round(float(t_s), 3), "kind": kind, "text": text})

    def column(self, name: str) -> np.ndarray:
        index = COLUMNS.index(name)
        return np.array([r[index] for r in self.rows], dtype=object if name == "phase" else float)

    def finish(
        self,
        result: FlightResult,
        *,
        profile: Profile,
        connect: str,
        controller: str,
        clock: str,
        timing: dict[str, float],
        tank_final: MassEstimate,
        thrust_scale_n: float,
        session: Session | None,
        signals: list[str],
        png: bool,
    ) -> Path:
        """The flight's summary (what flew, how it ended, the link) and the record written;
        ``result`` gets the summary and what could not be written."""
        self.summary.update(
            {
                "profile": profile.name,
                # and on ours: the profile as flown (after --set), for a comparison
                "profile_values": profile.model_dump(mode="json"),
                "connect": connect,
                "controller": controller,
                "clock": clock,
                "outcome": result.outcome.value,
                "reason": result.reason,
                "timing": timing,
                "tracking": self.tracking_errors(),
            }
        )
        self.summary["tank_final"] = {
            k: (v.value if isinstance(v, enum.Enum) else v) for k, v in tank_final.__dict__.items()
        }
        self.summary["thrust_scale_n"] = thrust_scale_n
        if session is not None:
            link = session.link
            self.summary["link"] = {
                **session.endpoint.stats.as_dict(),
                "foreign_frames": link.foreign_frames,
                "other_system_frames": link.other_system_frames,
                "peer_changes": link.peer_changes,
                "peer_changes_refused": link.peer_changes_refused,
                "timesync_replies": link.quality.replies,
                "last_round_trip_ms": link.quality.last_round_trip_s * 1e3,
            }
            # what shaped the flight on the autopilot's side (failsafe, guided, sprayer)
            self.summary["autopilot_params"] = dict(sorted(link.params_answered.items()))
            tlog = getattr(session.endpoint, "tlog", None)
            if tlog is not None and getattr(tlog, "stopped_reason", None):
                self.problems.append(f"tlog stopped: {tlog.stopped_reason}")
        if signals:
            self.summary["signals"] = list(signals)
        folder = self.write(png=png)
        result.summary = self.summary
        result.record_problems = list(self.problems)
        for problem in self.problems:
            logger.error("flight record incomplete: %s", problem)
        return folder

    def write(self, png: bool = True) -> Path:
        """Close the CSV stream, then write the report and the summary; never raises OSError.

        What could not be written is in :attr:`problems` (and in the summary, if that
        itself could be written).
        """
        self.writer.close()
        if self.writer.stopped_reason is not None:
            self.problems.append(f"recording stopped: {self.writer.stopped_reason}")
        if self.writer.rows_dropped:
            self.problems.append(f"{self.writer.rows_dropped} CSV rows dropped")
        report = None
        if png and self.rows and not plotting_available():
            # a field install without the [plots] extra: the record is complete without it
            self.summary["report_skipped"] = NO_PLOTS
        elif png and self.rows:
            try:
                self._plot(self.folder / "report.png")
                report = "report.png"
            except Exception as exc:  # a full disk, a plotting failure: the rest still goes
                self.problems.append(f"report.png: {exc}")
        self._field_outputs(png)
        self.summary["events"] = self.events
        self.summary["files"] = {
            "tlog": "flight.tlog",
            "csv": "flight.csv" if self.writer.rows_written or self.writer.healthy else None,
            "report": report,
        }
        self.summary["record"] = {
            "rows_written": self.writer.rows_written,
            "rows_dropped": self.writer.rows_dropped,
            "problems": list(self.problems),
        }
        problem = self._write_summary(json.dumps(_jsonable(self.summary), indent=2))
        if problem is not None:
            self.problems.append(problem)
        return self.folder

    def _field_outputs(self, png: bool) -> None:
        """A field flight: the georeferenced track and the as-applied map."""
        if "field" not in self.summary or not self.rows:
            return
        from offboard.app.field_record import write_outputs

        try:
            figures = write_outputs(self.folder, self.summary, self.rows, COLUMNS, png=png)
        except Exception as exc:  # a full disk, a record from another version
            self.problems.append(f"as-applied map: {exc}")
            return
        if figures is not None:
            self.summary["as_applied"] = figures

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


def _parse(name: str, text: str) -> Any:
    if name in ("phase", "tank_fault"):
        return text
    try:
        return float(text) if text != "" else math.nan
    except ValueError:
        return math.nan


def _safe_component(name: str) -> bool:
    """A name usable as one path component on any file system we record to."""
    return (
        0 < len(name) <= 64
        and name not in (".", "..")
        and all(c.isalnum() or c in "-_." for c in name)
        and name.isascii()
    )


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
