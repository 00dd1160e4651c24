"""The mock's configuration: a vehicle profile (``configs/mock/<vehicle>.toml``).

A profile names the plant's vehicle file and sets what a SITL user would set
around it: simulation rates, sensor noise and delay, home position, battery,
per-personality boot timing and parameter defaults, and the links.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from offboard.configuration import ConfigError, StrictModel, load_config, resolve_config_path

REPO_ROOT = Path(__file__).resolve().parent.parent


class SimSettings(StrictModel):
    """Simulation rates.

    * ``physics_hz``: the plant's fixed RK4 step.
    * ``rate_loop_hz``: the autopilot's control loop (rate, attitude and position
      loops all run on each of its ticks; PX4 runs its rate loop at the gyro rate,
      400 Hz and up, so the default 500 Hz is on the fast side of real).
    * ``tick_s``: the real-time (and ``--speedup``) tick: a setpoint that arrives is
      applied at the next tick, and it is the finest telemetry period
      (SET_MESSAGE_INTERVAL can ask for up to 1 / ``tick_s``).
    * ``lockstep_period_s``: the lockstep control period: in ``--lockstep``
      the mock advances this much on each setpoint and publishes then.
    """

    physics_hz: int = Field(default=1000, ge=100, le=20000)
    rate_loop_hz: int = Field(default=500, ge=50, le=2000)
    # >= 1 ms: time_boot_ms has millisecond resolution, finer telemetry would repeat stamps
    tick_s: float = Field(default=0.002, ge=0.001, le=0.1)
    lockstep_period_s: float = Field(default=0.01, gt=0.0, le=0.1)
    seed: int = 0

    @model_validator(mode="before")
    @classmethod
    def _old_control_period(cls, data: object) -> object:
        # profiles written before tick_s existed: control_period_s was the lockstep period
        if isinstance(data, dict) and "control_period_s" in data:
            data = dict(data)
            old = data.pop("control_period_s")
            if "lockstep_period_s" in data and data["lockstep_period_s"] != old:
                raise ValueError(
                    "control_period_s (old name of lockstep_period_s) disagrees with "
                    "lockstep_period_s; set only lockstep_period_s"
                )
            data["lockstep_period_s"] = old
        return data

    @model_validator(mode="after")
    def _commensurate(self) -> SimSettings:
        if self.physics_hz % self.rate_loop_hz:
            raise ValueError("rate_loop_hz must divide physics_hz (whole physics steps per tick)")
        if not _whole(self.tick_s * self.rate_loop_hz):
            raise ValueError(
                f"tick_s ({self.tick_s}) must be a whole number >= 1 of rate-loop ticks "
                f"(1 / rate_loop_hz = {1.0 / self.rate_loop_hz:g} s)"
            )
        if not _whole(self.lockstep_period_s / self.tick_s):
            raise ValueError(
                f"lockstep_period_s ({self.lockstep_period_s}) must be a whole number >= 1 "
                f"of ticks (tick_s = {self.tick_s})"
            )
        return self

    @property
    def ticks_per_lockstep_period(self) -> int:
        return round(self.lockstep_period_s / self.tick_s)


def _whole(ratio: float) -> bool:
    return abs(ratio - round(ratio)) <= 1e-9 * max(1.0, abs(ratio)) and round(ratio) >= 1


class SensorSettings(StrictModel):
    """Noise (1 sigma) and delay on what the autopilot estimates and reports."""

    position_noise_m: float = Field(default=0.005, ge=0.0)
    velocity_noise_mps: float = Field(default=0.01, ge=0.0)
    attitude_noise_rad: float = Field(default=0.001, ge=0.0)
    gyro_noise_radps: float = Field(default=0.003, ge=0.0)
    # reported telemetry lags the truth by this much (the estimator's output delay)
    report_delay_s: float = Field(default=0.0, ge=0.0, le=0.5)


class HomeSettings(StrictModel):
    # PX4 SITL's default home (Zurich)
    latitude_deg: float = Field(default=47.397742, ge=-90.0, le=90.0)
    longitude_deg: float = Field(default=8.545594, ge=-180.0, le=180.0)
    altitude_amsl_m: float = 488.0
    # the vehicle's heading at boot, degrees clockwise from north (SITL boots facing north)
    heading_deg: float = Field(default=0.0, ge=-360.0, le=360.0)


class BatterySettings(StrictModel):
    """Propulsion battery: a simple linear-OCV pack with internal resistance."""

    cells: int = Field(default=12, ge=1, le=24)
    capacity_mah: float = Field(default=22000.0, gt=0.0)
    cell_full_v: float = Field(default=4.2, gt=0.0)
    cell_empty_v: float = Field(default=3.5, gt=0.0)
    internal_resistance_ohm: float = Field(default=0.02, ge=0.0)
    # electrical power per unit of ideal induced power (1/figure of merit/efficiency)
    power_factor: float = Field(default=1.8, ge=1.0)
    # total rotor disk area for the induced-power estimate
    rotor_disk_area_m2: float = Field(default=1.0, gt=0.0)
    idle_current_a: float = Field(default=1.5, ge=0.0)


class AttitudeResponseSettings(StrictModel):
    """How the mock's attitude loop answers a setpoint (vehicle_mock/autopilot/response.py)."""

    setpoint_delay_s: float = Field(default=0.0, ge=0.0, le=0.3)
    torque_lag_s: float = Field(default=0.0, ge=0.0, le=0.3)
    torque_authority: float = Field(default=1.0, ge=0.2, le=5.0)
    attitude_p_scale: float = Field(default=1.0, ge=0.2, le=5.0)


class Px4Settings(StrictModel):
    prearm_delay_s: float = Field(default=3.0, ge=0.0)
    # how the attitude loop answers a setpoint beyond the cascade (neutral: as before;
    # vehicle_mock/autopilot/response.py, the firmware's fit in FIRMWARE_RESPONSE)
    attitude_response: AttitudeResponseSettings = AttitudeResponseSettings()
    # the setpoint stream must have run this long (at >= 2 Hz) before OFFBOARD is accepted
    offboard_stream_min_s: float = Field(default=1.0, ge=0.0)
    params: dict[str, float] = Field(default_factory=dict)


class ArduPilotSettings(StrictModel):
    prearm_delay_s: float = Field(default=5.0, ge=0.0)
    attitude_response: AttitudeResponseSettings = AttitudeResponseSettings()
    # LOCAL_POSITION_NED appears once the EKF uses GPS (~40 s in real SITL)
    ekf_gps_delay_s: float = Field(default=5.0, ge=0.0)
    # real ArduPilot does not send FUEL_STATUS; the tank is a battery monitor
    send_fuel_status: bool = False
    params: dict[str, float] = Field(default_factory=dict)


class LinkSettings(StrictModel):
    url: str
    # PX4 MAVLink instance mode: "onboard" (API port, high rates) or "normal" (GCS)
    mode: Literal["normal", "onboard"] = "normal"
    # MAVLink routing: what another system sends on a forwarding link (a companion's
    # STATUSTEXT, NAMED_VALUE_FLOAT, HEARTBEAT) goes out on the other forwarding links,
    # as PX4's ``mavlink start -f`` instances and ArduPilot's routing do; messages
    # addressed to the vehicle alone stay here
    forward: bool = False


class MockProfile(StrictModel):
    name: str = "vehicle"
    # the plant's vehicle file, relative to the repository root or absolute
    vehicle: str = "configs/vehicles/sprayer-30kg.toml"
    sim: SimSettings = SimSettings()
    sensors: SensorSettings = SensorSettings()
    home: HomeSettings = HomeSettings()
    battery: BatterySettings = BatterySettings()
    px4: Px4Settings = Px4Settings()
    ardupilot: ArduPilotSettings = ArduPilotSettings()
    # a SITL vehicle boots standing on the ground, whatever the plant file says
    # (the paper's vehicle is simulated in free space)
    ground_contact: bool = True
    # empty: the SITL-like defaults for the personality and instance
    links: list[LinkSettings] = Field(default_factory=list)

    def vehicle_path(self, profile_dir: Path | None = None) -> Path:
        path = Path(self.vehicle)
        if path.is_absolute():
            return path
        for base in ([profile_dir] if profile_dir else []) + [REPO_ROOT, Path.cwd()]:
            if (base / path).is_file():
                return base / path
        raise ConfigError(f"vehicle file {self.vehicle!r} not found (relative to {REPO_ROOT})")


def load_profile(path: str | Path) -> tuple[MockProfile, Path]:
    """Load ``configs/mock/<vehicle>`` (``.toml`` optional); returns the profile and its path."""
    resolved = resolve_config_path(path, REPO_ROOT / "configs" / "mock")
    return load_config(MockProfile, resolved), resolved
