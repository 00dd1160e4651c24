"""Liquid mass of the spray tank from level readings fused with a pump model.

Pure: no I/O, no clocks. The caller advances the model with :meth:`predict`
(time step and the commanded pump flow) and feeds level readings with
:meth:`update_level`; :attr:`TankMassEstimator.estimate` is what the
controller uses every tick (``M = M_dry + m_l``, ``Mdot = dm_l/dt``, the
paper's eq. 15-17).

Model (per predict step ``dt``):

* pump: first-order response to the command, ``df/dt = (f_cmd - f)/tau``, and
  no flow once the tank is (estimated) empty, as a real pump runs dry;
* tank: ``dV/dt = -f (1 + s) / 60`` (L/min -> L/s) where ``s`` is an unknown
  relative flow error (nozzle wear, viscosity, a pump that is not quite the
  datasheet) that the filter learns while it pumps.

The Kalman filter state is ``[V_l, s]``; the model is linear in both for a
known modelled flow ``f``. A level sensor on a sloshing tank is noisy, so the
measurement noise is large and the model carries the estimate between
readings. Readings that are non-finite or outside the tank, that jump far
outside the innovation gate, or that stay frozen while the model says the
level must have moved, are rejected; so is everything once the readings stop
arriving (stale). The estimate then runs on the model alone and says so in
``fault`` (healthy is False), which the app turns into a warning.

A vehicle without a tank (or whose tank never reports, when the profile says
so) flies a *fixed* mass instead: :meth:`TankMassEstimator.fix_volume` pins the
liquid at one volume; the pump model no longer drains it and readings are
ignored, so the controller never flies a tank that is not there.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from pydantic import Field, model_validator

from offboard.configuration import StrictModel

LPM_TO_LPS = 1.0 / 60.0


class TankLevelSource(enum.StrEnum):
    """Where a level reading came from (for records and messages)."""

    FUEL_STATUS = "fuel_status"  # MAVLink FUEL_STATUS (PX4 fuel_tank_status), ml
    BATTERY = "battery"  # ArduPilot fuel-level battery monitor, current_consumed ml
    MQTT = "mqtt"  # a JSON payload on a broker topic
    TEST = "test"


class TankFault(enum.StrEnum):
    NONE = "none"
    NO_DATA = "no_data"  # no reading accepted yet (model from the configured start volume)
    STALE = "stale"  # readings stopped arriving
    STUCK = "stuck"  # the reading does not move while the pump drains the tank
    JUMP = "jump"  # reading far from the model (outside the innovation gate)
    OUT_OF_RANGE = "out_of_range"  # non-finite, negative or above capacity


class TankEstimatorConfig(StrictModel):
    """Tank, pump and sensor parameters of :class:`TankMassEstimator`."""

    capacity_l: float = Field(16.0, gt=0.0)
    density_kg_per_l: float = Field(1.0, gt=0.0, le=2.0)
    dry_mass_kg: float = Field(20.0, gt=0.0)  # airframe + battery + empty tank
    # None: start from the first accepted reading (the model alone assumes full)
    initial_volume_l: float | None = Field(None, ge=0.0)
    pump_time_constant_s: float = Field(0.3, gt=0.0)
    pump_max_flow_lpm: float = Field(10.0, gt=0.0)
    # measurement noise of one level reading (slosh makes this large)
    level_noise_l: float = Field(0.25, gt=0.0)
    # model uncertainty: volume random walk and relative-flow-error random walk
    volume_process_noise_l_per_sqrt_s: float = Field(0.01, ge=0.0)
    flow_scale_process_noise_per_sqrt_s: float = Field(0.003, ge=0.0)
    initial_volume_sigma_l: float = Field(0.5, gt=0.0)
    initial_flow_scale_sigma: float = Field(0.15, ge=0.0)
    flow_scale_limit: float = Field(0.5, gt=0.0, lt=1.0)  # |s| clamp
    # fault detection
    stale_after_s: float = Field(3.0, gt=0.0)
    stuck_window_s: float = Field(5.0, gt=0.0)
    stuck_min_expected_change_l: float = Field(0.3, gt=0.0)
    stuck_resolution_l: float = Field(1e-3, gt=0.0)  # readings closer than this are "the same"
    jump_gate_sigma: float = Field(5.0, gt=1.0)
    jump_min_l: float = Field(1.0, ge=0.0)  # never call a difference below this a jump
    range_margin_l: float = Field(0.5, ge=0.0)
    # consecutive rejected-but-mutually-consistent readings after which the filter
    # believes the sensor again (a refill, or a wrong start volume)
    jump_reanchor_count: int = Field(10, ge=2)

    @model_validator(mode="after")
    def _initial_fits(self) -> TankEstimatorConfig:
        if self.initial_volume_l is not None and self.initial_volume_l > self.capacity_l:
            raise ValueError("initial_volume_l must not exceed capacity_l")
        return self


@dataclass(frozen=True)
class MassEstimate:
    """What the controller needs: liquid mass, its rate and the total mass."""

    liquid_mass_kg: float
    liquid_mass_rate_kgps: float  # dm/dt, negative while spraying
    total_mass_kg: float
    healthy: bool
    fault: TankFault
    liquid_volume_l: float
    liquid_volume_sigma_l: float
    pump_flow_lpm: float  # modelled pump flow (including the learned flow error)
    flow_scale: float  # learned relative flow error s
    readings_accepted: int
    readings_rejected: int
    tank_capacity_l: float = math.nan  # NaN: not known (no fill fraction)

    @property
    def fill_fraction(self) -> float | None:
        """Liquid over tank capacity (0 empty .. 1 full); None where either is unknown."""
        capacity = self.tank_capacity_l
        if not (math.isfinite(self.liquid_volume_l) and math.isfinite(capacity) and capacity > 0):
            return None
        return min(max(self.liquid_volume_l / capacity, 0.0), 1.0)


class TankMassEstimator:
    """Kalman filter on ``[volume_l, flow_scale]`` with a first-order pump model."""

    def __init__(self, cfg: TankEstimatorConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self, liquid_volume_l: float | None = None) -> None:
        cfg = self.cfg
        start = liquid_volume_l
        if start is None:
            start = cfg.initial_volume_l if cfg.initial_volume_l is not None else cfg.capacity_l
        self._anchor_on_first = liquid_volume_l is None and cfg.initial_volume_l is None
        self._fixed = False
        self._x = np.array([float(start), 0.0])
        self._p = np.diag([cfg.initial_volume_sigma_l**2, cfg.initial_flow_scale_sigma**2])
        self._flow_model_lpm = 0.0
        self._t_s = 0.0
        self._last_reading_t_s: float | None = None
        self._age_since_accept_s = math.inf
        self._age_since_reading_s = math.inf
        self._model_drained_l = 0.0  # cumulative modelled outflow, for stuck detection
        self._fault = TankFault.NO_DATA
        self._accepted = 0
        self._rejected = 0
        # stuck detection: the value seen and the model's volume when it was first seen
        self._frozen_value: float | None = None
        self._frozen_since_t_s = 0.0
        self._frozen_model_drained_l = 0.0
        self._frozen_flow_scale = 0.0
        self._frozen_flow_scale_var = cfg.initial_flow_scale_sigma**2
        self._stuck = False
        # jump re-anchoring
        self._rejected_run: list[float] = []

    # --- model --------------------------------------------------------------------------

    def predict(self, dt_s: float, pump_flow_cmd_lpm: float) -> None:
        """Advance the pump and tank model by ``dt_s`` with the commanded flow."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        cfg = self.cfg
        if self._fixed:
            self._t_s += dt_s
            return
        command = pump_flow_cmd_lpm if math.isfinite(pump_flow_cmd_lpm) else 0.0
        command = min(max(command, 0.0), cfg.pump_max_flow_lpm)
        if self._x[0] <= 0.0:
            command = 0.0  # dry: the pump moves air
        alpha = 1.0 - math.exp(-dt_s / cfg.pump_time_constant_s)
        self._flow_model_lpm += alpha * (command - self._flow_model_lpm)
        if self._x[0] <= 0.0:
            self._flow_model_lpm = 0.0
        drain_l = self._flow_model_lpm * LPM_TO_LPS * dt_s  # modelled litres out this step
        # x' = F x - [drain, 0], P' = F P F^T + Q with F = [[1, -drain], [0, 1]], in
        # floats (numpy's per-call overhead is most of the cost on 2 x 2 matrices)
        x0, x1 = self._x.tolist()
        (p00, p01), (p10, p11) = self._p.tolist()
        self._model_drained_l += drain_l * (1.0 + x1)
        self._x[0] = (x0 - drain_l * x1) - drain_l  # in place: no new array a tick
        a00, a01 = p00 - drain_l * p10, p01 - drain_l * p11  # the first row of F P
        self._p = np.array(
            [
                [
                    (a00 - drain_l * a01) + cfg.volume_process_noise_l_per_sqrt_s**2 * dt_s,
                    a01,
                ],
                [p10 - drain_l * p11, p11 + cfg.flow_scale_process_noise_per_sqrt_s**2 * dt_s],
            ]
        )
        self._clamp()
        self._t_s += dt_s
        self._age_since_accept_s += dt_s
        self._age_since_reading_s += dt_s
        # stale: nothing arrives any more (a rejected reading keeps its own fault)
        if self._accepted and self._age_since_reading_s > cfg.stale_after_s:
            self._fault = TankFault.STALE

    def fix_volume(self, liquid_volume_l: float) -> None:
        """From now on the liquid is ``liquid_volume_l``: no drain, no readings."""
        value = float(liquid_volume_l)
        if not (math.isfinite(value) and 0.0 <= value <= self.cfg.capacity_l):
            raise ValueError(f"fixed volume must be within 0..capacity, got {value!r}")
        self._fixed = True
        self._anchor_on_first = False
        self._x = np.array([value, 0.0])
        self._p = np.zeros((2, 2))
        self._flow_model_lpm = 0.0
        self._fault = TankFault.NONE

    @property
    def fixed(self) -> bool:
        return self._fixed

    # --- measurements -------------------------------------------------------------------

    def update_level(
        self, t_s: float, liquid_volume_l: float, source: TankLevelSource | str = "test"
    ) -> bool:
        """Fuse one level reading; returns True if it was accepted.

        ``t_s`` only orders readings (a repeated or older stamp is ignored); all
        timing decisions use the time advanced by :meth:`predict`, so the
        reading's clock need not match the caller's.
        """
        del source  # kept in the signature for the caller's records
        if self._fixed:
            return False
        cfg = self.cfg
        if self._last_reading_t_s is not None and t_s <= self._last_reading_t_s:
            return False
        self._last_reading_t_s = t_s
        self._age_since_reading_s = 0.0
        value = float(liquid_volume_l)
        if not (
            math.isfinite(value)
            and -cfg.range_margin_l <= value <= cfg.capacity_l + cfg.range_margin_l
        ):
            return self._reject(TankFault.OUT_OF_RANGE)
        if self._check_stuck(value):
            return self._reject(TankFault.STUCK)
        if self._anchor_on_first:
            self._anchor_on_first = False
            self._x[0] = min(max(value, 0.0), cfg.capacity_l)
            self._p[0, 0] = cfg.level_noise_l**2
            return self._accept()
        h = np.array([1.0, 0.0])
        innovation = value - float(self._x[0])
        s_var = float(h @ self._p @ h) + cfg.level_noise_l**2
        gate = max(cfg.jump_min_l, cfg.jump_gate_sigma * math.sqrt(s_var))
        if abs(innovation) > gate:
            if self._reanchor(value):
                return self._accept()
            return self._reject(TankFault.JUMP)
        self._rejected_run.clear()
        gain = (self._p @ h) / s_var
        self._x = self._x + gain * innovation
        self._p = (np.eye(2) - np.outer(gain, h)) @ self._p
        self._p = 0.5 * (self._p + self._p.T)
        self._clamp()
        return self._accept()

    def _check_stuck(self, value: float) -> bool:
        cfg = self.cfg
        if self._frozen_value is None or abs(value - self._frozen_value) > cfg.stuck_resolution_l:
            self._frozen_value = value
            self._frozen_since_t_s = self._t_s
            self._frozen_model_drained_l = self._model_drained_l
            self._frozen_flow_scale = float(self._x[1])
            self._frozen_flow_scale_var = float(self._p[1, 1])
            self._stuck = False
            return False
        frozen_for_s = self._t_s - self._frozen_since_t_s
        model_moved_l = self._model_drained_l - self._frozen_model_drained_l
        if (
            not self._stuck
            and frozen_for_s >= cfg.stuck_window_s
            and model_moved_l >= cfg.stuck_min_expected_change_l
        ):
            self._stuck = True
            # the frozen readings have been pulling the estimate back since the freeze
            # began: restart from the last genuine value minus what the model drained since
            self._x[0] = min(max(value - model_moved_l, 0.0), cfg.capacity_l)
            self._p[0, 0] = max(self._p[0, 0], cfg.level_noise_l**2)
            # ... and have taught the flow scale that the pump moves nothing (the more
            # readings a second, the more): back to what it was when the freeze began
            self._x[1] = self._frozen_flow_scale
            self._p[1, 1] = max(self._p[1, 1], self._frozen_flow_scale_var)
            self._p[0, 1] = self._p[1, 0] = 0.0
        return self._stuck

    def _reanchor(self, value: float) -> bool:
        """Believe the sensor after a run of rejected readings that agree with each other."""
        cfg = self.cfg
        self._rejected_run.append(value)
        if len(self._rejected_run) < cfg.jump_reanchor_count:
            return False
        run = np.array(self._rejected_run[-cfg.jump_reanchor_count :])
        # consistent: spread within the sensor noise plus what the model drains meanwhile
        if float(np.ptp(run)) > 4.0 * cfg.level_noise_l + cfg.stuck_min_expected_change_l:
            return False
        self._x[0] = min(max(float(run[-1]), 0.0), cfg.capacity_l)
        self._p[0, 0] = cfg.level_noise_l**2
        self._rejected_run.clear()
        return True

    def _accept(self) -> bool:
        self._accepted += 1
        self._age_since_accept_s = 0.0
        self._fault = TankFault.NONE
        return True

    def _reject(self, fault: TankFault) -> bool:
        self._rejected += 1
        self._fault = fault
        return False

    def _clamp(self) -> None:
        cfg = self.cfg
        self._x[0] = min(max(float(self._x[0]), 0.0), cfg.capacity_l)
        limit = cfg.flow_scale_limit
        self._x[1] = min(max(float(self._x[1]), -limit), limit)

    # --- output -------------------------------------------------------------------------

    @property
    def fault(self) -> TankFault:
        return self._fault

    @property
    def estimate(self) -> MassEstimate:
        cfg = self.cfg
        volume_l = float(self._x[0])
        flow_lpm = self._flow_model_lpm * (1.0 + float(self._x[1])) if volume_l > 0.0 else 0.0
        liquid_mass_kg = volume_l * cfg.density_kg_per_l
        return MassEstimate(
            liquid_mass_kg=liquid_mass_kg,
            liquid_mass_rate_kgps=-flow_lpm * LPM_TO_LPS * cfg.density_kg_per_l,
            total_mass_kg=cfg.dry_mass_kg + liquid_mass_kg,
            healthy=self._fault is TankFault.NONE,
            fault=self._fault,
            liquid_volume_l=volume_l,
            liquid_volume_sigma_l=math.sqrt(max(float(self._p[0, 0]), 0.0)),
            pump_flow_lpm=flow_lpm,
            flow_scale=float(self._x[1]),
            readings_accepted=self._accepted,
            readings_rejected=self._rejected,
            tank_capacity_l=cfg.capacity_l,
        )
