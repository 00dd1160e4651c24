"""Flight profiles: everything one flight needs, validated before anything moves.

A profile is one TOML file (``configs/sim-px4.toml`` ...). Every section is a
:class:`~offboard.configuration.StrictModel`, so an unknown key or a bad value
is a :class:`~offboard.configuration.ConfigError` naming file and field, which
the CLI prints on one line (exit code 2).

Every number is finite and bounded (no ``inf`` can switch a failsafe off), and
the profile name is safe as a folder name (it names the record folder).
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import urlparse

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from offboard.configuration import (
    ConfigError,
    StrictModel,
    format_validation_error,
    load_config,
    resolve_config_path,
)
from offboard.connection_url import parse_connection_url
from offboard.estimation import HoverThrustConfig, TankEstimatorConfig
from offboard.estimation.slosh_mode import TankGeometry
from offboard.frames import GRAVITY_MPS2
from offboard.missions import SprayPassConfig
from offboard.missions.fields.coverage import FieldMission

HandBackAction = Literal["hold", "land", "return"]
# a profile name is the record folder's suffix: one plain path component
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


class SigningConfig(StrictModel):
    """MAVLink 2 message signing (the key is shared with the autopilot)."""

    enabled: bool = False
    # file holding the 32-byte key as 64 hex characters (never the key in the profile)
    key_file: Path | None = None
    link_id: int = Field(0, ge=0, le=255)
    accept_unsigned: bool = False

    @model_validator(mode="after")
    def _key_when_enabled(self) -> SigningConfig:
        if self.enabled and self.key_file is None:
            raise ValueError("key_file is required when signing is enabled")
        return self


class ConnectionConfig(StrictModel):
    url: str = "udp:127.0.0.1:14550"  # --connect overrides
    # a companion computer shares the autopilot's system id, MAV_COMP_ID_ONBOARD_COMPUTER
    source_system: int = Field(1, ge=1, le=255)
    source_component: int = Field(191, ge=1, le=255)
    target_system: int | None = Field(None, ge=1, le=255)  # None: the first autopilot heard
    connect_timeout_s: float = Field(20.0, gt=0.0, le=300.0)
    heartbeat_lost_s: float = Field(3.0, gt=0.0, le=10.0)
    command_timeout_s: float = Field(1.0, gt=0.0, le=10.0)
    command_retries: int = Field(3, ge=1, le=10)
    signing: SigningConfig = SigningConfig()
    # STATUSTEXT / NAMED_VALUE_FLOAT also go straight to this ground station (udpout:...);
    # they always go to the autopilot, which forwards them to its own GCS links
    ground_station_url: str | None = None
    ground_station_rate_hz: float = Field(4.0, ge=0.0, le=20.0)  # NAMED_VALUE_FLOAT

    @field_validator("url")
    @classmethod
    def _url(cls, url: str) -> str:
        parse_connection_url(url)  # ValueError names what is wrong
        return url


class AutopilotConfig(StrictModel):
    expect: Literal["any", "px4", "ardupilot"] = "any"
    # PX4 accepts OFFBOARD only after the setpoint stream has run for about 1 s
    offboard_prestream_s: float = Field(1.5, ge=1.1, le=10.0)
    # ArduPilot: thrust is a climb rate unless GUID_OPTIONS bit 3 is set
    guid_options_policy: Literal["refuse", "set_bit3"] = "refuse"
    telemetry_rate_hz: float = Field(100.0, gt=0.0, le=500.0)  # requested position/attitude rate
    # ask the autopilot to stop the high-rate streams this process never reads
    # (offboard.autopilot.drivers.UNUSED_STREAMS): PX4's onboard link sends about 460
    # frames per second, of which the flight reads about 190, and each costs a parse
    stop_unused_streams: bool = False
    # read the autopilot's own loss-of-offboard parameters and refuse if they are unsafe
    check_failsafe_params: bool = True
    # waiting for heartbeat, the estimator's local position, GPS, pre-arm and the tank before
    # arming: covers a firmware booting at the same moment (ArduCopter SITL: ~40 s to a position)
    ready_timeout_s: float = Field(90.0, gt=0.0, le=600.0)
    # ArduPilot: what the autopilot does by itself when this process dies - its GCS
    # failsafe keyed to our HEARTBEAT (offboard/autopilot/companion_failsafe.py). Checked
    # before flight: refused unless configured, or set where this allows it (simulators)
    set_companion_failsafe: bool = False
    companion_loss_action: HandBackAction = "hold"  # FS_GCS_ENABLE 7 Brake / 5 Land / 1 RTL
    companion_loss_timeout_s: float = Field(1.0, ge=0.5, le=5.0)  # FS_GCS_TIMEOUT at most
    # a mode change the autopilot rejects for the moment (firmware still booting, estimator
    # not settled) is asked again, with the stream running, for this long
    engage_patience_s: float = Field(10.0, gt=0.0, le=120.0)
    # before take-off a telemetry or heartbeat gap restarts the pre-stream; one that lasts
    # this long ends the attempt (a first boot compiles and loads for seconds)
    ground_stall_patience_s: float = Field(10.0, gt=0.0, le=120.0)


class GainFiles(StrictModel):
    """TOML gain file per controller (configs/gains/<vehicle>/); None: library defaults."""

    aipi_smc: Path | None = None
    pid: Path | None = None
    pid_dob: Path | None = None


class SloshShapingConfig(StrictModel):
    """Tuning of the fill-scheduled slosh stage (offboard/control/shaping.py)."""

    # damping of the notch's poles: its width (-3 dB band about 2 notch_width w wide);
    # narrow, since it sits inside the position loop (0.5 cost cross-track accuracy)
    notch_width: float = Field(0.15, gt=0.0, le=2.0)
    # damping of its zeros: the gain at the slosh frequency is notch_depth / notch_width
    notch_depth: float = Field(0.01, ge=0.0, le=2.0)
    # the mode's damping ratio the ZV shaper is designed for (baffled tank ~0.03)
    slosh_damping_ratio: float = Field(0.03, ge=0.0, lt=1.0)
    # below this fraction of the tank's capacity the stage passes everything through
    min_fill_fraction: float = Field(0.03, ge=0.0, lt=1.0)

    @model_validator(mode="after")
    def _a_notch(self) -> SloshShapingConfig:
        if self.notch_depth >= self.notch_width:
            raise ValueError("notch_depth must be below notch_width (else it is no notch)")
        return self


class ControlConfig(StrictModel):
    rate_hz: float = Field(100.0, ge=10.0, le=500.0)
    # autopilot_cascade: no control here, the autopilot's position controller flies the
    # reference (SET_POSITION_TARGET_LOCAL_NED) - the baseline a user has without us
    controller: Literal["aipi_smc", "pid", "pid_dob", "autopilot_cascade"] = "aipi_smc"
    gains: GainFiles = GainFiles()
    # fill-scheduled slosh stage for every controller: "notch" on the commanded force,
    # "zv" (zero-vibration input shaper) on the reference; needs [tank.geometry]
    shaper: Literal["off", "notch", "zv"] = "off"
    shaping: SloshShapingConfig = SloshShapingConfig()
    clock: Literal["wall", "vehicle"] = "wall"  # --clock overrides
    # SCHED_FIFO priority of the process (1..99; 0 = normal scheduling). On a companion
    # computer shared with other work this is what keeps the period p99 near nominal.
    realtime_priority: int = Field(0, ge=0, le=99)
    # the autopilot's attitude lag (docs/control.md "Through the attitude lag"): off
    # sends the attitude as today; fixed leads it by attitude_time_constant_s +
    # attitude_delay_s; identified fits both online (the values below are its prior)
    attitude_lag: Literal["off", "fixed", "identified"] = "off"
    attitude_time_constant_s: float = Field(0.15, ge=0.02, le=1.0)
    attitude_delay_s: float = Field(0.0, ge=0.0, le=0.2)
    # what the lead differentiates: the whole desired attitude (filtered derivative; it
    # leads the feedback too) or only the reference (its jerk, feed-forward)
    attitude_lead_source: Literal["command", "reference"] = "command"
    attitude_lead_max_deg: float = Field(10.0, gt=0.0, le=30.0)
    # first-order filter on that derivative (and on the jerk of the rate feed-forward)
    attitude_lead_filter_s: float = Field(0.2, ge=0.01, le=1.0)
    # body-rate feed-forward from the reference's jerk, sent in SET_ATTITUDE_TARGET
    # (ArduPilot adds it to its attitude loop; PX4 uses only the yaw rate)
    rate_feedforward: bool = False
    # the link's round trip (telemetry + command leg, s) the tick accounts for
    # (docs/control.md "Through the link's delay"): 0 flies as without it; "measured"
    # takes the TIMESYNC round trip the flight measures. link_delay_mode "align" only
    # hands the observers the command that produced the state received; "predict" also
    # propagates that state over the commands still in flight (Smith predictor)
    link_delay_s: Annotated[float, Field(ge=0.0, le=0.5)] | Literal["measured"] = 0.0
    link_delay_mode: Literal["align", "predict"] = "predict"
    # first-order filter on the predictor's residual acceleration (0: none)
    link_delay_residual_filter_s: float = Field(0.5, ge=0.0, le=10.0)


class VehicleConfig(StrictModel):
    """Thrust model of the airframe; the tank section adds the liquid."""

    dry_mass_kg: float = Field(gt=0.0, le=500.0)  # airframe, battery, empty tank
    max_thrust_n: float = Field(gt=0.0, le=20_000.0)  # collective thrust at normalised thrust 1
    learn_thrust: bool = True  # HoverThrustEstimator on (PX4 does not learn in offboard)
    thrust_learning: HoverThrustConfig | None = None  # None: defaults around max_thrust_n

    def thrust_config(self) -> HoverThrustConfig:
        if self.thrust_learning is not None:
            return self.thrust_learning
        return HoverThrustConfig(max_thrust_n=self.max_thrust_n)

    @model_validator(mode="after")
    def _can_hover(self) -> VehicleConfig:
        if self.max_thrust_n <= self.dry_mass_kg * GRAVITY_MPS2:
            raise ValueError("max_thrust_n cannot lift dry_mass_kg")
        return self


class MqttConfig(StrictModel):
    """Tank level over MQTT: JSON ``{"liquid_volume_l": 8.2, "t": 1712.5}``."""

    broker_url: str = "mqtt://127.0.0.1:1883"  # mqtt:// or mqtts://
    topic: str = "sprayer/tank"
    username: str | None = None
    # the password comes from this environment variable, never from the file
    password_env: str | None = None
    client_id: str = "sprayer-offboard"
    qos: int = Field(1, ge=0, le=2)
    volume_key: str = "liquid_volume_l"
    time_key: str = "t"
    keepalive_s: int = Field(10, ge=2, le=600)

    @model_validator(mode="after")
    def _scheme(self) -> MqttConfig:
        if not self.broker_url.startswith(("mqtt://", "mqtts://")):
            raise ValueError("broker_url must start with mqtt:// or mqtts://")
        parsed = urlparse(self.broker_url)
        try:
            port = parsed.port
        except ValueError:
            raise ValueError(f"broker_url: port is not a number in {self.broker_url!r}") from None
        if not parsed.hostname:
            raise ValueError(f"broker_url: no host in {self.broker_url!r}")
        if port is not None and not 1 <= port <= 65535:
            raise ValueError(f"broker_url: port {port} out of 1..65535")
        for name in ("topic", "client_id", "volume_key", "time_key"):
            value = getattr(self, name)
            if not value or not value.isprintable() or len(value) > 128:
                raise ValueError(f"{name} must be 1..128 printable characters")
        if any(c in self.topic for c in "#+"):
            raise ValueError("topic must be one topic, without wildcards")
        return self


class TankEstimatorTuning(StrictModel):
    """Sensor and model tuning of the tank estimator (see offboard.estimation.liquid_mass)."""

    pump_time_constant_s: float = Field(0.3, gt=0.0)
    level_noise_l: float = Field(0.25, gt=0.0)
    stale_after_s: float = Field(3.0, gt=0.0)
    stuck_window_s: float = Field(5.0, gt=0.0)
    stuck_min_expected_change_l: float = Field(0.3, gt=0.0)
    jump_gate_sigma: float = Field(5.0, gt=1.0)


class TankConfig(StrictModel):
    source: Literal["fuel_status", "battery", "mqtt", "none"] = "fuel_status"
    capacity_l: float = Field(16.0, gt=0.0, le=1000.0)
    density_kg_per_l: float = Field(1.0, gt=0.0, le=2.0)
    initial_volume_l: float | None = Field(None, ge=0.0)  # None: first reading (model: full)
    # commanded flow while spraying (PX4); ArduPilot's own SPRAY_* parameters set its
    # flow from ground speed, which the model follows when they can be read
    pump_flow_lpm: float = Field(4.0, ge=0.0, le=30.0)
    pump_max_flow_lpm: float = Field(10.0, gt=0.0, le=100.0)
    fuel_status_id: int = Field(0, ge=0, le=255)  # FUEL_STATUS.id of the spray tank
    battery_id: int = Field(1, ge=0, le=255)  # BATTERY_STATUS.id of ArduPilot's fuel monitor
    # the pump actuator: PX4 MAV_CMD_DO_SET_ACTUATOR index (1..6); ArduPilot uses DO_SPRAYER
    px4_actuator_index: int = Field(1, ge=1, le=6)
    # how the actuator value maps to the pump: PX4 maps -1..1 onto the output's
    # min..max ("minus_one_to_one", -1 = off); some setups (the mock) use 0..1
    px4_actuator_range: Literal["minus_one_to_one", "zero_to_one"] = "minus_one_to_one"
    # the mass the controller flies while no tank reading has come (or with source
    # "none"): model_only drains the model from initial_volume_l (None: full) with the
    # pump command; fixed holds initial_volume_l (None: empty), a vehicle without a tank
    mass_without_reading: Literal["model_only", "fixed"] = "model_only"
    reading_timeout_s: float = Field(5.0, gt=0.0, le=120.0)  # first reading, before arming
    mqtt: MqttConfig | None = None
    estimator: TankEstimatorTuning = TankEstimatorTuning()
    # the tank's floor shape, for the slosh model (control.shaper); None: not known
    geometry: TankGeometry | None = None

    @model_validator(mode="after")
    def _mqtt_needs_broker(self) -> TankConfig:
        if self.source == "mqtt" and self.mqtt is None:
            raise ValueError("source = 'mqtt' needs a [tank.mqtt] table")
        if self.initial_volume_l is not None and self.initial_volume_l > self.capacity_l:
            raise ValueError("initial_volume_l must not exceed capacity_l")
        return self

    def estimator_config(self, dry_mass_kg: float) -> TankEstimatorConfig:
        return TankEstimatorConfig(
            capacity_l=self.capacity_l,
            density_kg_per_l=self.density_kg_per_l,
            dry_mass_kg=dry_mass_kg,
            initial_volume_l=self.initial_volume_l,
            pump_max_flow_lpm=self.pump_max_flow_lpm,
            **self.estimator.model_dump(),
        )


class HoverMission(StrictModel):
    position_enu_m: tuple[float, float, float] = (0.0, 0.0, 2.5)
    yaw_rad: float = 0.0
    duration_s: float = Field(10.0, gt=0.0)
    pump_on: bool = False


class PaperMission(StrictModel):
    duration_s: float = Field(30.0, gt=0.0, le=120.0)


class CsvMission(StrictModel):
    path: Path
    default_yaw_rad: float = 0.0


class MissionConfig(StrictModel):
    # field: the coverage of a field drawn in a file (mission.field = "path.kml" or a
    # [mission.field] table), placed by its coordinates, not relative to the start
    kind: Literal["hover", "paper", "spray_pass", "csv", "field"] = "spray_pass"
    # reference coordinates are relative to where the vehicle stands when we take over
    relative_to_start: bool = True
    climb_speed_mps: float = Field(1.0, gt=0.0, le=5.0)  # to the mission start, if above ground
    land_speed_mps: float = Field(0.7, gt=0.0, le=3.0)
    hover: HoverMission = HoverMission()
    paper: PaperMission = PaperMission()
    spray_pass: SprayPassConfig = SprayPassConfig()
    csv: CsvMission | None = None
    field: FieldMission | None = None

    @field_validator("field", mode="before")
    @classmethod
    def _field_path(cls, value: Any) -> Any:
        # mission.field = "path.kml" is short for [mission.field] path = "path.kml"
        return {"path": value} if isinstance(value, str | Path) else value

    @model_validator(mode="after")
    def _csv_needs_path(self) -> MissionConfig:
        if self.kind == "csv" and self.csv is None:
            raise ValueError("kind = 'csv' needs a [mission.csv] table with a path")
        if self.kind == "field" and self.field is None:
            raise ValueError(
                "kind = 'field' needs mission.field = \"<file>.kml\" (or .geojson, .plan)"
            )
        if self.field is not None and self.kind != "field":
            raise ValueError(f"field: set, but kind is {self.kind!r}; set kind = 'field'")
        if (
            self.kind == "field"
            and self.relative_to_start
            and "relative_to_start" in self.model_fields_set
        ):
            raise ValueError(
                "relative_to_start: a field is placed by its coordinates; leave it unset or false"
            )
        return self


class LimitsConfig(StrictModel):
    max_tilt_deg: float = Field(30.0, gt=0.0, le=60.0)
    min_thrust_norm: float = Field(0.05, ge=0.0, lt=1.0)  # in flight: keeps the motors spinning
    max_thrust_norm: float = Field(0.9, gt=0.0, le=1.0)
    max_speed_mps: float = Field(
        10.0, gt=0.0, le=50.0
    )  # a faster state is implausible -> hand back
    # slew limit of the attitude setpoint between ticks: keeps steps out of the inner loop
    max_attitude_rate_dps: float = Field(200.0, gt=0.0, le=1000.0)

    @property
    def max_tilt_rad(self) -> float:
        return math.radians(self.max_tilt_deg)

    @model_validator(mode="after")
    def _thrust_order(self) -> LimitsConfig:
        if self.min_thrust_norm >= self.max_thrust_norm:
            raise ValueError("min_thrust_norm must be below max_thrust_norm")
        return self


class GeofenceConfig(StrictModel):
    enabled: bool = True
    # around the start point: horizontal radius and height band
    max_radius_m: float = Field(100.0, gt=0.0, le=5000.0)
    max_altitude_m: float = Field(30.0, gt=0.0, le=500.0)
    min_altitude_m: float = Field(-1.0, ge=-100.0, le=0.0)  # below the start (sensor noise)


class FailsafeConfig(StrictModel):
    """What the companion hands the vehicle back to, per event."""

    on_telemetry_lost: HandBackAction = "land"
    on_geofence: HandBackAction = "return"
    on_control_fault: HandBackAction = "land"  # non-finite control, out-of-limit setpoint
    on_interrupt: HandBackAction = "hold"  # Ctrl-C / SIGTERM
    on_heartbeat_lost: HandBackAction = "land"
    on_tank_fault: Literal["warn", "land", "hold"] = "warn"  # the model carries the mass
    telemetry_timeout_s: float = Field(0.3, gt=0.0, le=2.0)
    # the setpoint stream never pauses longer than this (autopilots give up after ~1 s)
    setpoint_watchdog_s: float = Field(0.25, gt=0.0, le=0.8)
    # link quality: frames missing from the vehicle's sequence over 2 s, and the TIMESYNC
    # round trip; beyond either limit for link_degraded_s in the air -> on_link_degraded
    max_link_loss: float = Field(0.2, gt=0.0, le=0.9)
    max_round_trip_s: float = Field(0.25, gt=0.0, le=5.0)
    link_degraded_s: float = Field(1.0, gt=0.0, le=10.0)
    on_link_degraded: HandBackAction = "land"
    # the vehicle itself fails (offboard/app/vehicle_faults.py): what the flight hands
    # the vehicle back with while still in our mode; once the autopilot has taken over
    # for its own reason nothing is sent to it
    on_vehicle_navigation: HandBackAction = "land"  # GPS lost, EKF / position invalid
    on_battery_low: HandBackAction = "return"
    on_battery_critical: HandBackAction = "land"
    on_rc_lost: HandBackAction = "return"
    on_autopilot_fence: HandBackAction = "return"
    on_motor_failure: HandBackAction = "land"  # and a failsafe of no stated reason
    # an estimator reset mid-flight (EKF reset, GPS switch): the local position steps by
    # more than position_jump_m beyond what the velocity explains between two samples.
    # reanchor: the flight goes on in the frame it had (the step is taken out of the
    # position, the reference stays where it was over the ground); hold / land: hand back
    on_position_reset: Literal["reanchor", "hold", "land"] = "reanchor"
    position_jump_m: float = Field(1.0, gt=0.0, le=100.0)
    # the flight envelope, judged on the vehicle's measured state (not our setpoint,
    # which the setpoint guard already bounds): beyond any limit for its time, the
    # flight is handed back with on_control_fault and ends "control_fault".
    # The vehicle's tilt from level; None: limits.max_tilt_deg + 15 degrees
    max_vehicle_tilt_deg: float | None = Field(None, gt=0.0, le=90.0)
    vehicle_tilt_s: float = Field(0.05, ge=0.0, le=5.0)
    # the measured thrust axis against the one of the attitude setpoint we sent (the
    # autopilot lags it by ~0.2 s; a sustained error means it does not follow)
    max_attitude_error_deg: float = Field(30.0, gt=0.0, le=180.0)
    attitude_error_s: float = Field(1.0, gt=0.0, le=10.0)
    # the distance from the reference position (3-D)
    max_tracking_error_m: float = Field(5.0, gt=0.0, le=1000.0)
    tracking_error_s: float = Field(1.0, gt=0.0, le=10.0)


# who arms and who takes off: a field profile states both (FlightConfig's defaults
# are the simulators')
FLIGHT_ROLES = ("arming", "takeoff")


class FlightConfig(StrictModel):
    # offboard: this process arms; pilot: wait for the pilot to arm (field)
    arming: Literal["offboard", "pilot"] = "offboard"
    # offboard: we fly the climb from the ground; airborne: the pilot has taken off
    takeoff: Literal["offboard", "airborne"] = "offboard"
    # offboard: descend with our controller and disarm on touchdown; land/hold/return: hand back
    landing: Literal["offboard", "land", "hold", "return"] = "offboard"
    arm_timeout_s: float = Field(60.0, gt=0.0, le=3600.0)
    touchdown_speed_mps: float = Field(0.25, gt=0.0, le=3.0)
    touchdown_hold_s: float = Field(1.0, gt=0.0, le=30.0)


# MAV_CMD_USER_1: the ground station's engage (param1 = 1) / abort (param1 = 0),
# sent to our system and component (QGroundControl's MAVLink Actions can)
PILOT_COMMAND = 31010


class EngageConfig(StrictModel):
    """Who starts offboard's take-over and who aborts it (docs/field-guide.md section 3).

    ``none``: the flight starts when the checks pass (the bench). ``rc``: the pilot's
    switch on ``rc_channel`` (RC_CHANNELS): it must be seen off (<= ``rc_abort_pwm``)
    before on (>= ``rc_engage_pwm``) engages, so a switch left on never engages by
    itself (a restart comes back idle); moved to off it aborts. ``gcs``: the ground
    station's MAV_CMD_USER_1 to our component (param1 1 engage, 0 abort).
    ``rc_or_gcs``: either engages, either aborts."""

    source: Literal["none", "rc", "gcs", "rc_or_gcs"] = "none"
    rc_channel: int = Field(7, ge=1, le=18)
    rc_engage_pwm: int = Field(1800, ge=1000, le=2200)
    rc_abort_pwm: int = Field(1300, ge=800, le=2000)
    # engaged by the switch: RC_CHANNELS silent this long aborts (the switch is unknown)
    rc_timeout_s: float = Field(1.0, gt=0.0, le=10.0)
    # waiting for the pilot: give up after this long (None: until stopped)
    wait_s: float | None = Field(None, gt=0.0, le=86_400.0)
    on_abort: HandBackAction = "hold"

    @property
    def uses_rc(self) -> bool:
        return self.source in ("rc", "rc_or_gcs")

    @property
    def uses_gcs(self) -> bool:
        return self.source in ("gcs", "rc_or_gcs")

    @model_validator(mode="after")
    def _thresholds(self) -> EngageConfig:
        if self.rc_abort_pwm >= self.rc_engage_pwm:
            raise ValueError(
                "engage.rc_abort_pwm: must be below engage.rc_engage_pwm "
                f"({self.rc_abort_pwm} >= {self.rc_engage_pwm}); the gap between is hysteresis"
            )
        return self


class PreflightConfig(StrictModel):
    # checks by name (as the dry run prints them: "tank", "GPS", "SPRAY", ...) whose
    # failure a field profile flies with; a check that refuses on every profile (an
    # unsafe failsafe parameter, GUID_OPTIONS) is never waived
    waive: tuple[str, ...] = ()

    @field_validator("waive")
    @classmethod
    def _names(cls, names: tuple[str, ...]) -> tuple[str, ...]:
        for name in names:
            if not name or not name.isprintable() or len(name) > 64:
                raise ValueError("each waived check is its name, 1..64 printable characters")
        return names


class RecordConfig(StrictModel):
    dir: Path = Path("records")
    tlog: bool = True
    png: bool = True
    console: bool = True  # live one-line status


class ExcitationConfig(StrictModel):
    """Roll / pitch steps and doublets added to the attitude the law sends, to identify
    the autopilot's attitude loop (offboard/control/excitation.py;
    benchmarks/attitude_calibration.py). Flown only while the mission runs."""

    # mission times (s) at which one program (every axis, 5 x hold_s each) starts
    starts_s: list[Annotated[float, Field(ge=0.0)]] = Field(min_length=1)
    amplitude_deg: float = Field(3.0, gt=0.0, le=10.0)
    hold_s: float = Field(0.8, ge=0.1, le=5.0)
    axes: list[Literal["roll", "pitch"]] = Field(default=["roll", "pitch"], min_length=1)

    @model_validator(mode="after")
    def _programs_apart(self) -> ExcitationConfig:
        length = 5.0 * self.hold_s * len(self.axes)
        starts = sorted(self.starts_s)
        if any(b - a < length for a, b in itertools.pairwise(starts)):
            raise ValueError(f"starts_s: programs {length:g} s long overlap")
        return self


class Profile(StrictModel):
    name: str = "unnamed"
    # field: a real vehicle - flight roles stated, every failed pre-flight check refuses
    # unless waived, arming or taking off from here needs the CLI's confirmation
    kind: Literal["simulation", "field"] = "simulation"
    connection: ConnectionConfig = ConnectionConfig()
    autopilot: AutopilotConfig = AutopilotConfig()
    control: ControlConfig = ControlConfig()
    vehicle: VehicleConfig
    tank: TankConfig = TankConfig()
    mission: MissionConfig = MissionConfig()
    limits: LimitsConfig = LimitsConfig()
    geofence: GeofenceConfig = GeofenceConfig()
    failsafe: FailsafeConfig = FailsafeConfig()
    flight: FlightConfig = FlightConfig()
    engage: EngageConfig = EngageConfig()
    preflight: PreflightConfig = PreflightConfig()
    record: RecordConfig = RecordConfig()
    # attitude excitation for identification (None: never); not on a field profile
    excitation: ExcitationConfig | None = None

    @property
    def is_field(self) -> bool:
        return self.kind == "field"

    @property
    def offboard_flight_roles(self) -> list[str]:
        """``flight.arming`` / ``flight.takeoff`` where this process is the one that does it."""
        return [
            f"flight.{role} = 'offboard'"
            for role in FLIGHT_ROLES
            if getattr(self.flight, role) == "offboard"
        ]

    @field_validator("name")
    @classmethod
    def _safe_name(cls, name: str) -> str:
        if not SAFE_NAME.fullmatch(name):
            raise ValueError(
                "name must be 1..64 letters, digits, '.', '_' or '-' (it names the record folder)"
            )
        return name

    @model_validator(mode="after")
    def _field_states_its_roles(self) -> Profile:
        if self.name.startswith("field-") and not self.is_field:
            raise ValueError(f"kind: a profile named {self.name!r} must say kind = 'field'")
        if self.is_field and self.excitation is not None:
            raise ValueError("excitation: identification flights are for simulation profiles")
        if not self.is_field:
            return self
        unstated = [
            f"flight.{role}" for role in FLIGHT_ROLES if role not in self.flight.model_fields_set
        ]
        if unstated:
            raise ValueError(
                f"{' and '.join(unstated)}: a field profile states who arms and who takes off "
                "(arming = 'pilot' or 'offboard', takeoff = 'airborne' or 'offboard'); "
                "no default does it for a real vehicle"
            )
        return self

    @property
    def max_vehicle_tilt_rad(self) -> float:
        """The vehicle's measured tilt beyond which the flight is handed back."""
        limit = self.failsafe.max_vehicle_tilt_deg
        if limit is None:
            limit = min(self.limits.max_tilt_deg + 15.0, 90.0)
        return math.radians(limit)

    @model_validator(mode="after")
    def _tilt_limit_above_setpoints(self) -> Profile:
        limit = self.failsafe.max_vehicle_tilt_deg
        if limit is not None and limit <= self.limits.max_tilt_deg:
            raise ValueError(
                f"failsafe.max_vehicle_tilt_deg ({limit:g}) must exceed limits.max_tilt_deg "
                f"({self.limits.max_tilt_deg:g}): the setpoints themselves reach that tilt"
            )
        return self

    @model_validator(mode="after")
    def _finite(self) -> Profile:
        where = _non_finite(self, "")
        if where is not None:
            raise ValueError(f"{where}: must be a finite number")
        return self

    @model_validator(mode="after")
    def _consistent(self) -> Profile:
        if self.failsafe.setpoint_watchdog_s * self.control.rate_hz < 2.0:
            raise ValueError("failsafe.setpoint_watchdog_s must cover at least two control periods")
        if self.control.shaper != "off" and self.tank.geometry is None:
            raise ValueError(
                f"control.shaper = {self.control.shaper!r} needs the tank's shape: add a "
                "[tank.geometry] table (shape, length_m and width_m, or radius_m)"
            )
        return self


def _non_finite(value: Any, path: str) -> str | None:
    """The dotted path of the first NaN / infinite number inside ``value``, if any."""
    if isinstance(value, bool):
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else (path or "<value>")
    if isinstance(value, BaseModel):
        for name in type(value).model_fields:
            found = _non_finite(getattr(value, name), f"{path}.{name}" if path else name)
            if found is not None:
                return found
        return None
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            found = _non_finite(item, f"{path}[{i}]")
            if found is not None:
                return found
        return None
    if hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            found = _non_finite(getattr(value, name), f"{path}.{name}")
            if found is not None:
                return found
    return None


def load_profile(path: str | Path) -> Profile:
    """Load and validate a profile; relative paths inside it resolve against its folder.

    Every failure is a :class:`ConfigError` (one line naming the file and field).
    """
    try:
        return _load_profile(path)
    except ConfigError:
        raise
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except (ValueError, TypeError, OSError, RecursionError) as exc:
        raise ConfigError(f"{path}: {type(exc).__name__}: {exc}") from None


def _load_profile(path: str | Path) -> Profile:
    resolved = resolve_config_path(path, search_dir="configs")
    profile = load_config(Profile, resolved)
    base = resolved.parent
    updates: dict[str, Any] = {}
    gains = {
        name: _resolve_near(base, path)
        for name, path in profile.control.gains.model_dump().items()
        if path is not None
    }
    if gains:
        files = profile.control.gains.model_copy(update=gains)
        updates["control"] = profile.control.model_copy(update={"gains": files})
    if profile.mission.csv is not None and not profile.mission.csv.path.is_absolute():
        csv = profile.mission.csv.model_copy(
            update={"path": _resolve_near(base, profile.mission.csv.path)}
        )
        updates["mission"] = profile.mission.model_copy(update={"csv": csv})
    field = profile.mission.field
    if field is not None and not field.path.is_absolute():
        placed = field.model_copy(update={"path": _resolve_near(base, field.path)})
        mission = updates.get("mission", profile.mission)
        updates["mission"] = mission.model_copy(update={"field": placed})
    if profile.connection.signing.key_file is not None:
        key = _resolve_near(base, profile.connection.signing.key_file)
        signing = profile.connection.signing.model_copy(update={"key_file": key})
        updates["connection"] = profile.connection.model_copy(update={"signing": signing})
    if updates:
        profile = profile.model_copy(update=updates)
    for name, path in profile.control.gains.model_dump().items():
        if path is not None and not Path(path).is_file():
            raise ConfigError(f"{resolved}: control.gains.{name}: no such file {path}")
    return profile


def _resolve_near(base: Path, path: Path) -> Path:
    """A path as written if it exists from the working directory, else next to the profile."""
    if path.exists():
        return path
    return base / path


def apply_overrides(profile: Profile, assignments: list[str]) -> Profile:
    """``profile`` with ``section.field[.field]=VALUE`` assignments (``--set``) applied.

    VALUE is a TOML value (``20``, ``"hold"``, ``true``); a bare word is a string.
    The result is validated as a whole, so a wrong key or value is a
    :class:`ConfigError` naming the field, exactly as in a profile file.
    """
    if not assignments:
        return profile
    data = profile.model_dump(mode="python")
    for assignment in assignments:
        key, sep, text = assignment.partition("=")
        path = [part.strip() for part in key.split(".")]
        if not sep or len(path) < 2 or not all(path):
            raise ConfigError(f"--set {assignment!r}: expected section.field=value")
        node = data
        for part in path[:-1]:
            child = node.get(part) if isinstance(node, dict) else None
            if child is None and isinstance(node, dict) and part not in node:
                raise ConfigError(f"--set {key}: no section {part!r}")
            if child is None:
                child = node[part] = {}  # an optional table the profile left out
            if not isinstance(child, dict):
                raise ConfigError(f"--set {key}: {part!r} is a value, not a table")
            node = child
        node[path[-1]] = _toml_value(text.strip())
    try:
        return Profile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, "--set")) from None


def _toml_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string
