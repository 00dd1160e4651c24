"""One real-firmware vehicle: the firmware process, its bridge to the plant, a monitor.

``FirmwareVehicle.run()`` blocks (the bridge is the lockstep loop, on the
calling thread) until ``stop()``, the duration, or the firmware exits.
"""

from __future__ import annotations

import logging
import threading
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.configuration import ConfigError
from vehicle_mock.plant import load_vehicle

from .airframe import FirmwareAirframe
from .companion import CompanionGate, MavlinkRelay
from .launch import REPO_ROOT, FirmwareProcess, start_arducopter, start_px4
from .locate import Firmware
from .monitor import ReadinessMonitor
from .sensors import Home

if TYPE_CHECKING:
    from .ardupilot_bridge import ArduPilotJsonBridge
    from .level_sensor import LevelSensorModel, TankLevelSensor
    from .px4_bridge import Px4HilBridge

logger = logging.getLogger(__name__)

TANK_BATTERY_SCRIPT = REPO_ROOT / "configs/firmware/ardupilot-tank-battery.lua"


@dataclass(frozen=True)
class VehicleSettings:
    """What the firmware flies: the vehicle file, home, seed, wind override."""

    vehicle_path: Path
    home: Home
    seed: int = 0
    wind_enu_mps: tuple[float, float, float] | None = None
    gust_std_mps: float | None = None
    fill: float | None = None  # initial liquid, fraction of the tank (None: the file's)
    # scripted dump and gust step after the first pump start (field_events.py):
    # (dump after s, dump fraction, gust after s, gust hold s, gust force world N xyz)
    field_events: tuple[float, float, float, float, tuple[float, float, float]] | None = None
    latency_s: float = 0.0  # companion link delay each way, vehicle time
    # the tank level sensor publishes to this broker (mqtt://host:port; None: no sensor)
    tank_mqtt_url: str | None = None
    # ArduCopter: the level sensor feeds a Lua tank battery monitor (BATT2, BATTERY_STATUS
    # id 1) through SCR_USER1 (configs/firmware/ardupilot-tank-battery.lua)
    tank_battery: bool = False


def settings_from_mock_profile(profile: str | Path, seed: int | None = None) -> VehicleSettings:
    """Read the vehicle file, home and seed of a ``configs/mock/<vehicle>`` profile."""
    path = Path(profile)
    if not path.suffix:
        path = path.with_suffix(".toml")
    if not path.is_absolute() and not path.exists():
        path = REPO_ROOT / path
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"--profile: cannot read {path}: {exc}") from None
    vehicle = data.get("vehicle")
    if not isinstance(vehicle, str):
        raise ConfigError(f"{path}: vehicle: expected a path to configs/vehicles/<name>.toml")
    vehicle_path = Path(vehicle)
    if not vehicle_path.is_absolute():
        vehicle_path = REPO_ROOT / vehicle_path
    home_table = data.get("home", {})
    home = Home(
        lat_deg=float(home_table.get("latitude_deg", Home.lat_deg)),
        lon_deg=float(home_table.get("longitude_deg", Home.lon_deg)),
        alt_amsl_m=float(home_table.get("altitude_amsl_m", Home.alt_amsl_m)),
    )
    profile_seed = int(data.get("sim", {}).get("seed", 0))
    return VehicleSettings(vehicle_path, home, profile_seed if seed is None else seed)


def make_airframe(settings: VehicleSettings) -> FirmwareAirframe:
    params = load_vehicle(settings.vehicle_path)
    if settings.wind_enu_mps is not None or settings.gust_std_mps is not None:
        wind = params.wind.model_copy(
            update={
                k: v
                for k, v in (
                    ("steady_enu_mps", settings.wind_enu_mps),
                    (
                        "gust_std_enu_mps",
                        None
                        if settings.gust_std_mps is None
                        else (settings.gust_std_mps, settings.gust_std_mps, 0.0),
                    ),
                )
                if v is not None
            }
        )
        params = params.model_copy(update={"wind": wind})
    from .field_events import FieldEventScript

    return FirmwareAirframe(
        params,
        seed=settings.seed,
        home=settings.home,
        fill=settings.fill,
        events=None if settings.field_events is None else FieldEventScript(*settings.field_events),
    )


def px4_offboard_port(instance: int) -> int:
    """Where PX4's onboard (API) link sends: 14540 + I, all at 14549 from instance 10 up."""
    return 14549 if instance > 9 else 14540 + instance


def companion_port(autopilot: str, instance: int) -> int:
    """Where the companion listens (the relay's far side): PX4 14640 + I, ArduPilot 14550."""
    return 14640 + instance if autopilot == "px4" else 14550


class FirmwareVehicle:
    """Firmware + bridge + readiness monitor for one autopilot."""

    def __init__(
        self,
        autopilot: str,
        firmware: Firmware,
        settings: VehicleSettings,
        instance: int,
        speedup: float | None = None,
        extra_params: dict[str, str] | None = None,
        workdir: Path | None = None,
        on_ready: Callable[[str], None] | None = None,
    ) -> None:
        self.autopilot = autopilot
        self.firmware = firmware
        self.instance = instance
        self.speedup = speedup
        self.extra_params = extra_params or {}
        self.workdir = workdir
        self.on_ready = on_ready
        self.airframe = make_airframe(settings)
        self.latency_s = settings.latency_s
        self.tank_sensor: TankLevelSensor | None = None
        if settings.tank_mqtt_url is not None:
            from .level_sensor import LevelSensorModel, MqttLevelPublisher, TankLevelSensor

            self.tank_sensor = TankLevelSensor(
                LevelSensorModel(seed=settings.seed + 7),
                MqttLevelPublisher(settings.tank_mqtt_url),
            )
        self.tank_battery: LevelSensorModel | None = None
        if settings.tank_battery:
            if autopilot != "ardupilot":
                raise ConfigError("--tank-battery: only ArduCopter has a scripting monitor")
            from .level_sensor import LevelSensorModel

            self.tank_battery = LevelSensorModel(seed=settings.seed + 11)
            capacity_l = self.airframe.params.tank.capacity_l
            self.extra_params = {
                "SCR_ENABLE": "1",
                "BATT2_MONITOR": "29",  # Scripting
                "BATT2_CAPACITY": f"{capacity_l * 1000:g}",  # "mAh": ml
                "SCR_USER1": f"{self.airframe.plant.state.liquid_volume_l:g}",
                "SCR_USER2": f"{capacity_l:g}",
                # a tank at 1.0 V is no low battery: no voltage limits, no failsafe
                "BATT2_ARM_VOLT": "0",
                "BATT2_LOW_VOLT": "0",
                "BATT2_CRT_VOLT": "0",
                "BATT2_FS_LOW_ACT": "0",
                "BATT2_FS_CRT_ACT": "0",
                **self.extra_params,
            }
        self.tank_battery_sets = 0
        if self.tank_sensor is not None or self.tank_battery is not None:
            self.airframe.on_step = self._on_step
        self.process: FirmwareProcess | None = None
        self.monitor: ReadinessMonitor | None = None
        self.bridge: Px4HilBridge | ArduPilotJsonBridge | None = None
        self.gate = CompanionGate()
        self.relay: MavlinkRelay | None = None
        self._ready_thread: threading.Thread | None = None
        self._fine_trace = False

    @property
    def offboard_url(self) -> str:
        """The ``offboard --connect`` URL of this vehicle."""
        return f"udp:127.0.0.1:{companion_port(self.autopilot, self.instance)}"

    @property
    def _ardupilot_relay_port(self) -> int:
        return 14740 + self.instance

    @property
    def _monitor_port(self) -> int:
        return 14550 if self.autopilot == "px4" else 14560 + self.instance

    def start(self) -> None:
        sim_time = lambda: self.airframe.plant.t_s  # noqa: E731 - the monitor's clock
        self.monitor = ReadinessMonitor(
            f"udpin:127.0.0.1:{self._monitor_port}", self.autopilot, sim_time=sim_time
        )
        bridge: Px4HilBridge | ArduPilotJsonBridge
        if self.autopilot == "px4":
            from .px4_bridge import Px4BridgeSettings, Px4HilBridge

            bridge = Px4HilBridge(
                self.airframe, Px4BridgeSettings(instance=self.instance, speedup=self.speedup)
            )
            bridge.listen()
            self.bridge = bridge
            self.relay = MavlinkRelay(
                px4_offboard_port(self.instance),
                companion_port("px4", self.instance),
                self.gate,
                firmware_port=14580 + self.instance,
                latency_s=self.latency_s,
            )
            self.process = start_px4(
                self.firmware, self.instance, extra_params=self.extra_params, workdir=self.workdir
            )
        else:
            from .ardupilot_bridge import ArduPilotBridgeSettings, ArduPilotJsonBridge

            bridge = ArduPilotJsonBridge(
                self.airframe,
                ArduPilotBridgeSettings(instance=self.instance, speedup=self.speedup),
            )
            bridge.listen()
            self.bridge = bridge
            self.relay = MavlinkRelay(
                self._ardupilot_relay_port,
                companion_port("ardupilot", self.instance),
                self.gate,
                latency_s=self.latency_s,
            )
            extra_path = None
            if self.extra_params:
                extra_path = self._extra_params_file()
            self.process = start_arducopter(
                self.firmware,
                self.instance,
                [
                    f"udpclient:127.0.0.1:{self._ardupilot_relay_port}",
                    f"udpclient:127.0.0.1:{self._monitor_port}",
                ],
                # the bridge paces the run; ArduPilot itself must never wait on the wall clock
                speedup=100.0,
                workdir=self.workdir,
                extra_params_path=extra_path,
                scripts=[TANK_BATTERY_SCRIPT] if self.tank_battery is not None else None,
            )
        bridge.gate = self.gate
        self.relay.start()
        self.monitor.start()
        self._ready_thread = threading.Thread(target=self._announce, daemon=True)
        self._ready_thread.start()

    def _on_step(self, t_s: float, volume_l: float) -> None:
        """After each plant step: the tank level sensors sample the liquid."""
        if self.tank_sensor is not None:
            self.tank_sensor.on_step(t_s, volume_l)
        if self.tank_battery is not None:
            reading = self.tank_battery.sample(t_s, volume_l)
            monitor = self.monitor
            # the monitor's link is SERIAL1; once it is ready its thread reads no more
            if reading is not None and monitor is not None and monitor.ready:
                monitor.set_param("SCR_USER1", reading)
                self.tank_battery_sets += 1

    def _extra_params_file(self) -> Path:
        """The extra parameters as a defaults file, loaded after the sprayer's."""
        import tempfile

        folder = self.workdir or Path(tempfile.mkdtemp(prefix="arducopter-params-"))
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "extra.parm"
        path.write_text("".join(f"{k} {v}\n" for k, v in self.extra_params.items()))
        return path

    def _announce(self) -> None:
        assert self.monitor is not None
        started = time.monotonic()
        next_note = started + 30.0
        while self.process is not None and self.process.running():
            if time.monotonic() > next_note and self.on_ready is not None:
                next_note += 30.0
                texts = list(dict.fromkeys(reversed(self.monitor.report.texts)))[:4]
                self.on_ready(
                    f"firmware not ready at sim {self.airframe.plant.t_s:.1f} s "
                    f"({self.monitor.report.summary()}, pre-arm "
                    f"{'ok' if self.monitor.report.prearm_ok else 'failing'}); "
                    f"latest messages: {' | '.join(texts) or 'none'}"
                )
            if self.monitor.wait_ready(0.5):
                if self.bridge is not None:
                    self.bridge.mark_ready()
                message = (
                    f"firmware ready at sim {self.airframe.plant.t_s:.1f} s: "
                    f"{self.monitor.report.summary()}; offboard --connect {self.offboard_url}"
                )
                if self.on_ready is not None:
                    self.on_ready(message)
                return

    def keep_attitude_setpoints(self) -> None:
        """Log every attitude setpoint the firmware is sent, and the truth at every step
        (the attitude calibration identifies the attitude loop from both)."""
        self._fine_trace = True
        if self.relay is not None:
            self.relay.attitude_log = []

    def run(self, duration_s: float | None = None, trace: bool = False) -> None:
        assert self.bridge is not None
        if trace:
            self.bridge.trace = []
            if self._fine_trace:
                self.bridge.trace_every = 1
        self.bridge.run(duration_s=duration_s)

    def write_attitude_setpoints(self, path: Path) -> None:
        """The attitude setpoints as they reached the firmware: plant time, ENU/FLU."""
        from offboard.frames import quat_ned_frd_to_enu_flu

        relay = self.relay
        log = [] if relay is None or relay.attitude_log is None else relay.attitude_log
        lines = ["t_s,qw,qx,qy,qz,thrust"]
        for t, qw, qx, qy, qz, thrust in log:
            q = quat_ned_frd_to_enu_flu(np.array([qw, qx, qy, qz]))
            lines.append(",".join(f"{v:.6g}" for v in (t, *q.tolist(), thrust)))
        path.write_text("\n".join(lines) + "\n")

    def write_trace(self, path: Path) -> None:
        """Ground truth of the run as CSV (FirmwareAirframe.TRUTH_COLUMNS)."""
        rows: list[list[float]] = (
            [] if self.bridge is None or self.bridge.trace is None else self.bridge.trace
        )
        lines = [",".join(FirmwareAirframe.TRUTH_COLUMNS)]
        lines += [",".join(f"{v:.5g}" for v in row) for row in rows]
        path.write_text("\n".join(lines) + "\n")

    def stop(self) -> None:
        if self.bridge is not None:
            self.bridge.stop()

    def close(self) -> None:
        if self.tank_sensor is not None:
            self.tank_sensor.close()
        if self.relay is not None:
            self.relay.stop()
        if self.monitor is not None:
            self.monitor.stop()
        if self.process is not None:
            self.process.stop()
        if self.bridge is not None:
            self.bridge.close()

    def stats(self) -> dict[str, Any]:
        """Run statistics, JSON-clean (None where a figure does not exist)."""
        return {k: _finite_or_none(v) for k, v in self._stats().items()}

    def _stats(self) -> dict[str, Any]:
        bridge = self.bridge
        state = self.airframe.plant.state
        return {
            "autopilot": self.autopilot,
            "sim_time_s": float(state.t_s),
            "real_time_factor": None if bridge is None else bridge.real_time_factor(),
            "real_time_factor_flight": None if bridge is None else bridge.real_time_factor("armed"),
            "boot_real_time_factor": None if bridge is None else _boot_rtf(bridge),
            "steps": None if bridge is None else bridge.steps,
            "actuator_timeouts": None if bridge is None else bridge.actuator_timeouts,
            "position_enu_m": np.round(state.position_enu_m, 3).tolist(),
            "liquid_volume_l": float(state.liquid_volume_l),
            "boot": None if self.monitor is None else self.monitor.report.summary(),
            "companion_setpoints": self.gate.setpoints,
            "field_events": [[round(t, 3), text] for t, text in self.airframe.event_log],
            "latency_s": self.latency_s,
            "extra_params": dict(self.extra_params),
            "companion_waits": self.gate.waits,
            "companion_echoes": self.gate.echoed,
            "tank_sensor": None if self.tank_sensor is None else self.tank_sensor.stats(),
            "tank_battery_sets": self.tank_battery_sets if self.tank_battery else None,
        }


def _boot_rtf(bridge: Px4HilBridge | ArduPilotJsonBridge) -> float | None:
    mark = bridge.marks.get("ready")
    if mark is None or bridge.wall_started is None:
        return None
    wall = mark[1] - bridge.wall_started
    return mark[0] / wall if wall > 0 else None


def _finite_or_none(value: object) -> object:
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
