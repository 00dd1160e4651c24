"""QuadrotorPlant: a readable wrapper around the jitted core (vehicle_mock.plant.core).

World ENU, body FLU, ``q_body_to_enu`` = [w, x, y, z]. The body origin O is the dry
airframe's CoM (rotors in its x/y plane); ``position_enu_m`` is O's position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np
from numpy.typing import ArrayLike

from offboard.configuration import ConfigError
from offboard.frames import quat_normalize, quat_to_rotation_matrix

from . import core
from .vehicle_config import DischargeModel, RotorLayout, TankShape, VehicleParams, inertia_matrix


def _vec(values: ArrayLike, size: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.shape != (size,):
        raise ValueError(f"{name} must have {size} elements, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array!r}")
    return array


class PlantResetArguments(TypedDict, total=False):
    """Keyword arguments of :meth:`QuadrotorPlant.reset` (a state to start from)."""

    position_enu_m: ArrayLike
    velocity_enu_mps: ArrayLike
    q_body_to_enu: ArrayLike
    omega_body_flu_radps: ArrayLike
    liquid_mass_kg: float | None
    rotor_speed_radps: ArrayLike | None
    slosh_displacement_m: ArrayLike
    slosh_velocity_mps: ArrayLike
    t_s: float


@dataclass(frozen=True)
class ExternalLoads:
    """Scripted extra loads at the body origin, held over one ``step`` call."""

    force_world_n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque_body_nm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # body-frame force (the paper's slosh loads are given in the body frame)
    force_body_n: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "force_world_n", _vec(self.force_world_n, 3, "force_world_n"))
        object.__setattr__(self, "torque_body_nm", _vec(self.torque_body_nm, 3, "torque_body_nm"))
        object.__setattr__(self, "force_body_n", _vec(self.force_body_n, 3, "force_body_n"))


@dataclass(frozen=True)
class PlantState:
    t_s: float
    position_enu_m: np.ndarray
    velocity_enu_mps: np.ndarray
    acceleration_enu_mps2: np.ndarray
    q_body_to_enu: np.ndarray
    omega_body_flu_radps: np.ndarray
    rotor_speed_radps: np.ndarray
    liquid_mass_kg: float
    liquid_mass_rate_kgps: float
    total_mass_kg: float
    # total inertia (airframe + liquid, slosh mass where it is) about the body origin
    inertia_body_kgm2: np.ndarray
    fill_height_m: float
    liquid_volume_l: float
    pump_flow_lpm: float
    slosh_displacement_m: np.ndarray
    slosh_velocity_mps: np.ndarray
    # additions beyond the pinned interface
    center_of_mass_enu_m: np.ndarray
    angular_acceleration_body_radps2: np.ndarray
    dispensed_liquid_kg: float
    on_ground: bool


@dataclass(frozen=True)
class DisturbanceTruth:
    """What a perfect estimator would know, relative to a rigid vehicle of the same mass.

    slosh_*: the extra load of the moving slosh mass beyond a frozen liquid;
    wind_force_world_n: body drag in the relative air (still-air drag included);
    other_*: jet reaction, the paper's mass-rate terms (if enabled) and, in
    other_torque_body_nm, the torque of the liquid's CoM offset (eq. 10) under
    the specific force it feels (gravity less the airframe's acceleration).
    """

    slosh_force_world_n: np.ndarray
    slosh_torque_body_nm: np.ndarray
    wind_force_world_n: np.ndarray
    external_force_world_n: np.ndarray
    external_torque_body_nm: np.ndarray
    other_force_world_n: np.ndarray
    other_torque_body_nm: np.ndarray


@dataclass(frozen=True)
class SloshMode:
    """First lateral slosh mode at one fill level (for docs, tests and estimators)."""

    fill_height_m: float
    slosh_mass_kg: float
    frequency_x_radps: float
    frequency_y_radps: float
    pendulum_length_x_m: float
    pendulum_length_y_m: float
    height_above_floor_m: float
    damping_ratio: float


def rotor_positions_body_m(params: VehicleParams) -> np.ndarray:
    """(4, 2) rotor x/y in the body frame, PX4 motor order."""
    arm = params.rotors.arm_length_m
    if params.rotors.layout is RotorLayout.X:
        azimuths_deg = (-45.0, 135.0, 45.0, -135.0)
    else:
        azimuths_deg = (-90.0, 90.0, 0.0, 180.0)
    return np.array(
        [[arm * math.cos(math.radians(a)), arm * math.sin(math.radians(a))] for a in azimuths_deg]
    )


def mixer_matrix(params: VehicleParams) -> np.ndarray:
    """[T, tau_x, tau_y, tau_z] = mixer @ w^2 (FLU body)."""
    kf = params.rotors.thrust_coefficient_n_per_radps2
    km = params.rotors.drag_torque_coefficient_nm_per_radps2
    xy = rotor_positions_body_m(params)
    spins = np.asarray(params.rotors.spin_directions, dtype=float)
    return np.vstack([kf * np.ones(4), kf * xy[:, 1], -kf * xy[:, 0], -km * spins])


def pack_parameters(params: VehicleParams, fixed_base: bool = False) -> np.ndarray:
    """The flat parameter vector the core reads (layout: core.P_*)."""
    p = np.zeros(core.N_PARAM)
    air, rot, tank, dis, wind = (
        params.airframe,
        params.rotors,
        params.tank,
        params.discharge,
        params.wind,
    )
    p[core.P_MASS_DRY] = air.mass_kg
    p[core.P_INERTIA_DRY : core.P_INERTIA_DRY + 9] = inertia_matrix(air.inertia_kgm2).ravel()
    p[core.P_ROTOR_XY : core.P_ROTOR_XY + 8] = rotor_positions_body_m(params).ravel()
    p[core.P_SPIN : core.P_SPIN + 4] = rot.spin_directions
    p[core.P_KF] = rot.thrust_coefficient_n_per_radps2
    p[core.P_KM] = rot.drag_torque_coefficient_nm_per_radps2
    p[core.P_TAU_MOTOR] = rot.motor_time_constant_s
    p[core.P_ROTOR_INERTIA] = rot.rotor_inertia_kgm2
    p[core.P_W_MIN] = rot.min_speed_radps
    p[core.P_W_MAX] = rot.max_speed_radps
    p[core.P_GRAVITY] = params.gravity_mps2
    if tank.shape is TankShape.RECTANGULAR:
        p[core.P_TANK_SHAPE] = 0
        p[core.P_TANK_LX] = tank.length_m
        p[core.P_TANK_LY] = tank.width_m
    else:
        p[core.P_TANK_SHAPE] = 1
        p[core.P_TANK_LX] = tank.radius_m
        p[core.P_TANK_LY] = tank.radius_m
    p[core.P_TANK_H] = tank.height_m
    centre = np.asarray(tank.position_body_m, dtype=float)
    floor = centre - np.array([0.0, 0.0, 0.5 * tank.height_m])
    p[core.P_TANK_FLOOR : core.P_TANK_FLOOR + 3] = floor
    p[core.P_TANK_AREA] = tank.floor_area_m2
    p[core.P_DENSITY] = tank.liquid_density_kgpm3
    p[core.P_ZETA] = tank.slosh_damping_ratio
    p[core.P_SLOSH_ON] = 1.0 if tank.slosh_enabled else 0.0
    p[core.P_PUMP_TAU] = dis.pump_time_constant_s
    p[core.P_PUMP_MAX] = dis.pump_max_flow_lpm
    p[core.P_DISCHARGE] = {
        DischargeModel.PUMP: 0,
        DischargeModel.TORRICELLI: 1,
        DischargeModel.PAPER_EQ9: 2,
    }[dis.model]
    p[core.P_NOZZLE_AREA] = dis.nozzle_area_m2
    p[core.P_CD] = dis.discharge_coefficient
    p[core.P_KC] = dis.paper_kc_per_s
    nozzle = floor if dis.nozzle_position_body_m is None else dis.nozzle_position_body_m
    p[core.P_NOZZLE_POS : core.P_NOZZLE_POS + 3] = nozzle
    p[core.P_DRAG : core.P_DRAG + 3] = air.drag_coefficients_body_n_per_mps2
    p[core.P_FIXED_BASE] = 1.0 if fixed_base else 0.0
    p[core.P_GROUND] = 1.0 if (air.ground_contact and not fixed_base) else 0.0
    p[core.P_PAPER_MDOT] = 1.0 if params.paper_mass_rate_terms else 0.0
    p[core.P_JET] = 1.0 if dis.jet_reaction else 0.0
    p[core.P_WIND_STEADY : core.P_WIND_STEADY + 3] = wind.steady_enu_mps
    p[core.P_GUST_STD : core.P_GUST_STD + 3] = wind.gust_std_enu_mps
    p[core.P_GUST_TAU] = wind.gust_time_constant_s
    return p


def slosh_mode(params: VehicleParams, liquid_mass_kg: float) -> SloshMode:
    """The first slosh mode the plant uses at ``liquid_mass_kg``."""
    p = pack_parameters(params)
    geom = np.zeros(core.N_GEOM)
    core.liquid_geometry(float(liquid_mass_kg), p, geom)
    g = params.gravity_mps2
    wx, wy = geom[core.G_W_X], geom[core.G_W_Y]
    floor_z = p[core.P_TANK_FLOOR + 2]
    return SloshMode(
        fill_height_m=float(geom[core.G_FILL_H]),
        slosh_mass_kg=float(geom[core.G_M_SLOSH]),
        frequency_x_radps=float(wx),
        frequency_y_radps=float(wy),
        pendulum_length_x_m=float(g / wx**2) if wx > 0 else math.inf,
        pendulum_length_y_m=float(g / wy**2) if wy > 0 else math.inf,
        height_above_floor_m=float(geom[core.G_P0 + 2] - floor_z),
        damping_ratio=params.tank.slosh_damping_ratio,
    )


class Mixer:
    """Exact inverse of the rotor mixer with prioritised saturation."""

    def __init__(self, params: VehicleParams):
        self.matrix = mixer_matrix(params)
        # pseudo-inverse: the exact inverse unless k_m = 0 (no yaw authority)
        self.inverse = np.linalg.pinv(self.matrix)
        self._thrust_column = np.ascontiguousarray(self.inverse[:, 0])
        self._w2_min = params.rotors.min_speed_radps**2
        self._w2_max = params.rotors.max_speed_radps**2
        self._out = np.empty(4)

    def allocate(self, collective_thrust_n: float, torque_body_nm: ArrayLike) -> np.ndarray:
        thrust = float(collective_thrust_n)
        tx, ty, tz = np.asarray(torque_body_nm, dtype=float).tolist()
        if not (
            math.isfinite(thrust) and math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz)
        ):
            raise ValueError(f"non-finite allocation request T={thrust}, tau={torque_body_nm!r}")
        core.allocate_rotor_speeds(
            self.inverse,
            self._thrust_column,
            thrust,
            tx,
            ty,
            tz,
            self._w2_min,
            self._w2_max,
            self._out,
        )
        return self._out.copy()

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """What :func:`.core.allocate_rotor_speeds` takes besides the request: the
        inverse, its thrust column, the squared speed limits."""
        return self.inverse, self._thrust_column, self._w2_min, self._w2_max

    def wrench(self, rotor_speed_radps: ArrayLike) -> np.ndarray:
        """[T, tau_x, tau_y, tau_z] produced by rotor speeds (steady state)."""
        w = np.asarray(rotor_speed_radps, dtype=float)
        wrench: np.ndarray = self.matrix @ (w * w)
        return wrench


class QuadrotorPlant:
    """6-DOF quadrotor with a sloshing, draining tank; fixed-step RK4.

    ``fixed_base=True`` clamps the airframe in place (a test rig) while the liquid
    still sloshes and drains: the slosh mode then runs at its tank-fixed frequency.
    """

    def __init__(
        self,
        params: VehicleParams,
        physics_hz: float = 1000,
        seed: int = 0,
        fixed_base: bool = False,
    ) -> None:
        if not (physics_hz > 0 and math.isfinite(physics_hz)):
            raise ValueError(f"physics_hz must be > 0, got {physics_hz}")
        self.params = params
        self.physics_hz = physics_hz
        self.dt_s = 1.0 / physics_hz
        self.fixed_base = fixed_base
        self._p = pack_parameters(params, fixed_base=fixed_base)
        self._mixer = Mixer(params)
        self._rng = np.random.default_rng(seed)
        self._with_gust = any(s > 0 for s in params.wind.gust_std_enu_mps)
        self._no_normals = np.zeros((0, 3))
        self._normals = self._no_normals
        self._normals_used = 0
        self._x = np.zeros(core.N_STATE)
        self._u = np.zeros(core.N_INPUT)
        self._geom = np.zeros(core.N_GEOM)
        self._diag = np.zeros(core.N_DIAG)
        self._out = np.zeros(core.N_OUTPUT)
        self._litres_per_kg = 1000.0 / params.tank.liquid_density_kgpm3
        self._gust = np.zeros(3)
        self._t_s = 0.0
        self._steps = 0
        self._pump_cmd_lpm = 0.0
        self._state_cache: PlantState | None = None
        self._truth_cache: DisturbanceTruth | None = None
        self.reset()

    # --- set-up ---------------------------------------------------------------------
    def reset(
        self,
        position_enu_m: ArrayLike = (0.0, 0.0, 0.0),
        velocity_enu_mps: ArrayLike = (0.0, 0.0, 0.0),
        q_body_to_enu: ArrayLike = (1.0, 0.0, 0.0, 0.0),
        omega_body_flu_radps: ArrayLike = (0.0, 0.0, 0.0),
        liquid_mass_kg: float | None = None,
        rotor_speed_radps: ArrayLike | None = None,
        slosh_displacement_m: ArrayLike = (0.0, 0.0),
        slosh_velocity_mps: ArrayLike = (0.0, 0.0),
        t_s: float = 0.0,
    ) -> None:
        """Put the plant in a state (default: at rest on the origin, motors stopped, tank at
        its initial fill)."""
        x = np.zeros(core.N_STATE)
        x[core.S_POS : core.S_POS + 3] = _vec(position_enu_m, 3, "position_enu_m")
        x[core.S_VEL : core.S_VEL + 3] = _vec(velocity_enu_mps, 3, "velocity_enu_mps")
        x[core.S_QUAT : core.S_QUAT + 4] = quat_normalize(_vec(q_body_to_enu, 4, "q_body_to_enu"))
        x[core.S_OMEGA : core.S_OMEGA + 3] = _vec(omega_body_flu_radps, 3, "omega_body_flu_radps")
        if rotor_speed_radps is not None:
            x[core.S_ROTOR : core.S_ROTOR + 4] = _vec(rotor_speed_radps, 4, "rotor_speed_radps")
        x[core.S_SLOSH_D : core.S_SLOSH_D + 2] = _vec(slosh_displacement_m, 2, "slosh_displacement")
        x[core.S_SLOSH_V : core.S_SLOSH_V + 2] = _vec(slosh_velocity_mps, 2, "slosh_velocity_mps")
        self._x = x
        liquid = self.params.tank.initial_liquid_kg if liquid_mass_kg is None else liquid_mass_kg
        self.set_liquid_mass_kg(liquid)
        self._u[:] = 0.0
        self._u[core.U_WIND : core.U_WIND + 3] = self.params.wind.steady_enu_mps
        self._u[core.U_ROTOR_CMD : core.U_ROTOR_CMD + 4] = x[core.S_ROTOR : core.S_ROTOR + 4]
        self._pump_cmd_lpm = 0.0
        self._gust[:] = 0.0
        self._t_s = float(t_s)
        self._steps = 0
        self._refresh()

    def set_liquid_mass_kg(self, liquid_mass_kg: float) -> None:
        """Scripted liquid mass (e.g. the paper's 5 -> 3 -> 1 kg steps)."""
        kg = float(liquid_mass_kg)
        capacity = self.params.tank.capacity_kg
        if not math.isfinite(kg) or kg < 0 or kg > capacity * (1 + 1e-9):
            raise ConfigError(
                f"liquid_mass_kg: {kg} kg is outside 0..{capacity:.4g} kg "
                f"(tank.capacity_l = {self.params.tank.capacity_l} L)"
            )
        self._x[core.S_LIQUID] = kg
        self._refresh()

    def set_pump_flow_cmd_lpm(self, flow_lpm: float) -> None:
        """Pump flow command (0 = off); clamped to the pump's range.

        For the gravity laws (torricelli, paper_eq9) any positive command opens the
        valve and the law sets the flow.
        """
        flow = float(flow_lpm)
        if not math.isfinite(flow) or flow < 0:
            raise ValueError(f"pump flow command must be finite and >= 0, got {flow_lpm!r}")
        dis = self.params.discharge
        if flow > 0 and dis.nozzle_area_m2 <= 0:
            raise ConfigError(
                f"discharge.nozzle_area_m2: flow {flow} L/min commanded through a zero-area nozzle"
            )
        if dis.model is DischargeModel.PUMP:
            flow = min(flow, dis.pump_max_flow_lpm)
        self._pump_cmd_lpm = flow
        self._u[core.U_PUMP_CMD] = flow

    # --- stepping -------------------------------------------------------------------
    def step(
        self,
        duration_s: float,
        rotor_speed_cmd_radps: ArrayLike,
        loads: ExternalLoads | None = None,
    ) -> None:
        """Advance round(duration_s * physics_hz) RK4 steps holding the command."""
        if not math.isfinite(duration_s):
            raise ValueError(f"duration_s must be finite, got {duration_s}")
        n_steps = round(duration_s * self.physics_hz)
        if n_steps < 0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        u = self._u
        try:
            u[core.U_ROTOR_CMD : core.U_ROTOR_CMD + 4] = rotor_speed_cmd_radps
        except (ValueError, TypeError):
            raise ValueError(
                f"rotor_speed_cmd_radps must be 4 numbers, got {rotor_speed_cmd_radps!r}"
            ) from None
        # a sum of finite values is finite (inf - inf is nan): one check for all four
        if not math.isfinite(u[0] + u[1] + u[2] + u[3]):
            raise ValueError(f"rotor_speed_cmd_radps must be finite, got {rotor_speed_cmd_radps!r}")
        if loads is None:
            u[core.U_FORCE_WORLD : core.U_TORQUE_BODY + 3] = 0.0
        else:
            u[core.U_FORCE_WORLD : core.U_FORCE_WORLD + 3] = loads.force_world_n
            u[core.U_FORCE_BODY : core.U_FORCE_BODY + 3] = loads.force_body_n
            u[core.U_TORQUE_BODY : core.U_TORQUE_BODY + 3] = loads.torque_body_nm
        if n_steps == 0:
            self._refresh()
            return
        offset = 0
        normals = self._no_normals
        if self._with_gust:
            if self._normals_used + n_steps > self._normals.shape[0]:
                # drawn in blocks: the same stream for a seed whatever the chunking
                self._normals = self._rng.standard_normal((max(4096, n_steps), 3))
                self._normals_used = 0
            normals, offset = self._normals, self._normals_used
            self._normals_used += n_steps
        core.integrate(
            self._x,
            self._p,
            u,
            n_steps,
            self.dt_s,
            self._gust,
            normals,
            offset,
            self._geom,
            self._diag,
            self._out,
        )
        self._steps += n_steps
        x = self._x
        if not math.isfinite(float(x.sum())):
            raise FloatingPointError(
                f"plant state became non-finite by t = {self.t_s:.3f} s "
                f"(command {rotor_speed_cmd_radps!r}, loads {loads!r})"
            )
        self._state_cache = None
        self._truth_cache = None

    # --- the study's compiled rate ticks (vehicle_mock.study.rate_kernels) ----------------
    def steps_per(self, duration_s: float) -> int:
        """The physics steps :meth:`step` takes for ``duration_s``."""
        return round(duration_s * self.physics_hz)

    def gust_block(self, n_steps: int) -> tuple[np.ndarray, int, int]:
        """The gust normals the next steps draw from, their offset, and how many physics
        steps the block still holds (no gust: an empty block, any number of steps). A
        caller that steps the plant itself takes no more steps than that and reports
        them with :meth:`stepped`, so the random stream is the one :meth:`step` draws."""
        if not self._with_gust:
            return self._no_normals, 0, n_steps
        left = self._normals.shape[0] - self._normals_used
        return self._normals, self._normals_used, left

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The state, parameters, inputs, geometry, diagnostics, outputs and gust state
        the integrator works on in place (x, p, u, geom, diag, out, gust)."""
        return self._x, self._p, self._u, self._geom, self._diag, self._out, self._gust

    def stepped(self, n_steps: int) -> None:
        """``n_steps`` physics steps were taken on :meth:`kernel_arrays` (one integrate
        call per rate tick, as :meth:`step` would): time, gust draws and caches follow."""
        self._steps += n_steps
        if self._with_gust:
            self._normals_used += n_steps
        self._state_cache = None
        self._truth_cache = None

    def _refresh(self) -> None:
        core.evaluate(self._x, self._p, self._u, self._geom, self._diag, self._out)
        self._state_cache = None
        self._truth_cache = None

    # --- control helpers ------------------------------------------------------------
    def allocate(self, collective_thrust_n: float, torque_body_nm: ArrayLike) -> np.ndarray:
        """Rotor speed commands for a thrust and body torque (saturation: roll/pitch
        first, then thrust, then yaw)."""
        return self._mixer.allocate(collective_thrust_n, torque_body_nm)

    def warm_up(self) -> None:
        """Compile the JIT kernels (or load them from numba's cache) by stepping a scratch
        plant of the same vehicle: this plant's state, time and random streams stay as
        they are. A first compile takes seconds; call this before any deadline starts."""
        scratch = QuadrotorPlant(
            self.params, physics_hz=self.physics_hz, fixed_base=self.fixed_base
        )
        weight_n = scratch.state.total_mass_kg * self.params.gravity_mps2
        scratch.step(scratch.dt_s, scratch.allocate(weight_n, np.zeros(3)))

    def hover_rotor_speed_radps(self) -> float:
        """Equal rotor speed whose thrust carries the current total mass."""
        mass = self.params.airframe.mass_kg + self._x[core.S_LIQUID]
        kf_total = float(np.sum(self._mixer.matrix[0]))
        return math.sqrt(mass * self.params.gravity_mps2 / kf_total)

    @property
    def wind_enu_mps(self) -> np.ndarray:
        """The wind (steady + gust) the last physics step flew in."""
        return self._u[core.U_WIND : core.U_WIND + 3].copy()

    @property
    def mixer(self) -> Mixer:
        return self._mixer

    @property
    def t_s(self) -> float:
        return self._t_s + self._steps * self.dt_s

    def slosh_mode(self) -> SloshMode:
        return slosh_mode(self.params, self._x[core.S_LIQUID])

    # --- outputs --------------------------------------------------------------------
    def kinematics(self) -> np.ndarray:
        """Position, velocity (ENU), ``q_body_to_enu`` and body rates (FLU) now, as one
        13-vector (a copy, in that order): what an inner loop at the rate-loop rate reads,
        without building the whole :attr:`state`."""
        kinematics: np.ndarray = self._x[core.S_POS : core.S_OMEGA + 3].copy()
        return kinematics

    @property
    def state(self) -> PlantState:
        if self._state_cache is None:
            self._state_cache = self._make_state()
        return self._state_cache

    @property
    def truth(self) -> DisturbanceTruth:
        if self._truth_cache is None:
            self._truth_cache = self._make_truth()
        return self._truth_cache

    def _make_state(self) -> PlantState:
        x, g, d, o = self._x, self._geom, self._diag, self._out
        liquid = float(x[core.S_LIQUID])
        # PlantState(...) without the frozen dataclass's per-field object.__setattr__
        # (21 fields; the setpoint loop reads one per offboard tick)
        state: PlantState = object.__new__(PlantState)
        state.__dict__.update(
            t_s=self.t_s,
            position_enu_m=x[core.S_POS : core.S_POS + 3].copy(),
            velocity_enu_mps=x[core.S_VEL : core.S_VEL + 3].copy(),
            acceleration_enu_mps2=o[core.O_ACCEL_WORLD : core.O_ACCEL_WORLD + 3].copy(),
            q_body_to_enu=x[core.S_QUAT : core.S_QUAT + 4].copy(),
            omega_body_flu_radps=x[core.S_OMEGA : core.S_OMEGA + 3].copy(),
            rotor_speed_radps=x[core.S_ROTOR : core.S_ROTOR + 4].copy(),
            liquid_mass_kg=liquid,
            liquid_mass_rate_kgps=float(d[core.D_MDOT]),
            total_mass_kg=float(g[core.G_M_TOTAL]),
            inertia_body_kgm2=o[core.O_INERTIA : core.O_INERTIA + 9].reshape(3, 3).copy(),
            fill_height_m=float(g[core.G_FILL_H]),
            liquid_volume_l=liquid * self._litres_per_kg,
            pump_flow_lpm=float(d[core.D_OUTFLOW_LPM]),
            slosh_displacement_m=x[core.S_SLOSH_D : core.S_SLOSH_D + 2].copy(),
            slosh_velocity_mps=x[core.S_SLOSH_V : core.S_SLOSH_V + 2].copy(),
            center_of_mass_enu_m=o[core.O_COM_WORLD : core.O_COM_WORLD + 3].copy(),
            angular_acceleration_body_radps2=d[core.D_ALPHA : core.D_ALPHA + 3].copy(),
            dispensed_liquid_kg=float(x[core.S_DISPENSED]),
            on_ground=bool(d[core.D_HELD] > 0.5 and not self.fixed_base),
        )
        return state

    def _make_truth(self) -> DisturbanceTruth:
        x, g, d, u = self._x, self._geom, self._diag, self._u
        rot = quat_to_rotation_matrix(x[core.S_QUAT : core.S_QUAT + 4])
        grav_body = rot.T @ np.array([0.0, 0.0, -self.params.gravity_mps2])
        omega = x[core.S_OMEGA : core.S_OMEGA + 3]
        alpha = d[core.D_ALPHA : core.D_ALPHA + 3]
        accel_o = d[core.D_ACCEL_BODY : core.D_ACCEL_BODY + 3]
        m1 = g[core.G_M_SLOSH]
        disp = np.array([x[core.S_SLOSH_D], x[core.S_SLOSH_D + 1], 0.0])
        v_rel = np.array([x[core.S_SLOSH_V], x[core.S_SLOSH_V + 1], 0.0])
        a_rel = np.array([d[core.D_SLOSH_ACC], d[core.D_SLOSH_ACC + 1], 0.0])
        p0 = g[core.G_P0 : core.G_P0 + 3]
        particle = p0 + disp

        def point_accel(r: np.ndarray) -> np.ndarray:
            acceleration: np.ndarray = (
                accel_o + np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
            )
            return acceleration

        a_particle = point_accel(particle) + 2 * np.cross(omega, v_rel) + a_rel
        a_frozen = point_accel(p0)
        slosh_force_body = -m1 * (a_particle - a_frozen)
        slosh_torque_body = m1 * (
            np.cross(particle, grav_body - a_particle) - np.cross(p0, grav_body - a_frozen)
        )
        liquid = max(float(x[core.S_LIQUID]), 0.0)
        liquid_com = g[core.G_C_LIQUID : core.G_C_LIQUID + 3]
        # Eq. 10's gravity torque of the offset liquid, taken together with the
        # d'Alembert torque of that liquid accelerating with the airframe: what
        # the liquid feels is the specific force (g - a), so a tank on the
        # thrust axis adds no torque in any manoeuvre and none in free fall.
        liquid_offset_torque = np.cross(liquid * liquid_com, grav_body - accel_o)
        jet_body = d[core.D_JET_BODY : core.D_JET_BODY + 3]
        return DisturbanceTruth(
            slosh_force_world_n=rot @ slosh_force_body,
            slosh_torque_body_nm=slosh_torque_body,
            wind_force_world_n=rot @ d[core.D_DRAG_BODY : core.D_DRAG_BODY + 3],
            external_force_world_n=u[core.U_FORCE_WORLD : core.U_FORCE_WORLD + 3]
            + rot @ u[core.U_FORCE_BODY : core.U_FORCE_BODY + 3],
            external_torque_body_nm=u[core.U_TORQUE_BODY : core.U_TORQUE_BODY + 3].copy(),
            other_force_world_n=rot @ jet_body
            + d[core.D_PAPER_FORCE_WORLD : core.D_PAPER_FORCE_WORLD + 3],
            other_torque_body_nm=liquid_offset_torque
            + d[core.D_OTHER_TORQUE : core.D_OTHER_TORQUE + 3],
        )


def allocate(
    params: VehicleParams, collective_thrust_n: float, torque_body_nm: ArrayLike
) -> np.ndarray:
    """Module-level convenience: ``Mixer(params).allocate(...)``."""
    return Mixer(params).allocate(collective_thrust_n, torque_body_nm)
