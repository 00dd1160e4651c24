"""Sensor models a flight controller's drivers would report, from the plant's state.

Pure (numpy, a seeded generator, no I/O). Outputs are in the frames the
firmware's simulator interfaces use: IMU and magnetometer in body FRD,
positions and velocities in NED (``ned_from_enu``) or geodetic.
Noise and bias figures are those of a Pixhawk-class board (ICM-4xxxx IMU,
IST8310 / RM3100 magnetometer, MS5611 / ICP-201xx barometer, u-blox M8/M9 GPS),
vibration included, rounded to one significant figure.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from offboard.frames import GRAVITY_MPS2, quat_to_rotation_matrix
from vehicle_mock.geodesy import EARTH_RADIUS_M

if TYPE_CHECKING:
    from vehicle_mock.plant import PlantState


@dataclass(frozen=True)
class Home:
    """The geodetic point the plant's ENU origin (the take-off spot, on the ground) sits on."""

    lat_deg: float = 47.397742  # PX4's default SITL home (Zurich)
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0
    # Earth field at home: roughly WMM-2025 at the default home
    mag_strength_gauss: float = 0.48
    mag_declination_deg: float = 3.0
    mag_inclination_deg: float = 63.5

    def geodetic(self, position_enu_m: np.ndarray) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt AMSL m) of an ENU point (flat earth: fields of km)."""
        east, north, up = (float(v) for v in position_enu_m)
        lat = self.lat_deg + math.degrees(north / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(
            east / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg)))
        )
        return lat, lon, self.alt_amsl_m + up

    def mag_field_ned_gauss(self) -> np.ndarray:
        inc, dec = math.radians(self.mag_inclination_deg), math.radians(self.mag_declination_deg)
        horizontal = self.mag_strength_gauss * math.cos(inc)
        return np.array(
            [
                horizontal * math.cos(dec),
                horizontal * math.sin(dec),
                self.mag_strength_gauss * math.sin(inc),
            ]
        )


@dataclass(frozen=True)
class NoiseFigures:
    """One-sigma figures; ``*_per_sample`` at the rate the sample is drawn."""

    gyro_noise_radps: float = 0.004
    gyro_bias_radps: float = 0.003  # turn-on bias, per axis
    accel_noise_mps2: float = 0.06
    accel_bias_mps2: float = 0.05
    mag_noise_gauss: float = 0.003
    baro_noise_m: float = 0.08
    gps_horizontal_noise_m: float = 0.05  # white, on top of the slow wander
    gps_vertical_noise_m: float = 0.1
    gps_wander_m: float = 0.2  # Gauss-Markov position error, stationary sigma
    gps_wander_time_constant_s: float = 60.0
    gps_velocity_noise_mps: float = 0.03
    gps_delay_s: float = 0.1


def ned_from_enu(vector: np.ndarray) -> np.ndarray:
    return np.array([vector[1], vector[0], -vector[2]])


def frd_from_flu(vector: np.ndarray) -> np.ndarray:
    return np.array([vector[0], -vector[1], -vector[2]])


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    """International standard atmosphere, troposphere."""
    return float(1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588)


def isa_temperature_degc(alt_amsl_m: float) -> float:
    return 15.0 - 0.0065 * alt_amsl_m


# a skid gear stopping a 2 m/s touchdown within ~40 ms; far above any flight manoeuvre
GEAR_DECELERATION_MPS2 = 5.0 * GRAVITY_MPS2


@dataclass(frozen=True)
class ImuSample:
    accel_frd_mps2: np.ndarray  # specific force
    gyro_frd_radps: np.ndarray


@dataclass(frozen=True)
class GpsFix:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    velocity_ned_mps: np.ndarray
    eph_m: float
    epv_m: float
    satellites: int = 16


class SensorSuite:
    """Sensor readings from plant states; one generator, so a seed gives one run."""

    def __init__(
        self, home: Home | None = None, noise: NoiseFigures | None = None, seed: int = 0
    ) -> None:
        self.home = home or Home()
        self.noise = noise or NoiseFigures()
        self._rng = np.random.default_rng(seed)
        n = self.noise
        self._gyro_bias = self._rng.normal(0.0, n.gyro_bias_radps, 3)
        self._accel_bias = self._rng.normal(0.0, n.accel_bias_mps2, 3)
        self._mag_ned = self.home.mag_field_ned_gauss()
        # a receiver that has just got its fix: the slow error builds up from zero
        self._gps_wander = np.zeros(3)
        self._gps_queue: deque[tuple[float, GpsFix]] = deque()
        self._last_gps_t: float | None = None
        self._last_imu: tuple[float, np.ndarray] | None = None
        self._gear_carry_mps = np.zeros(3)  # velocity change the landing gear still owes

    def imu(self, state: PlantState) -> ImuSample:
        """Specific force and body rates of the airframe at its CoM (where the IMU sits).

        The acceleration is the mean over the interval since the previous sample (the
        change of velocity), as an IMU's integrating front end reports it: a touchdown,
        which the plant resolves within one step, then shows as the jolt it is instead of
        vanishing between two samples (an estimator would carry the descent on).
        """
        rotation = quat_to_rotation_matrix(state.q_body_to_enu)  # body FLU -> ENU
        t = float(state.t_s)
        acceleration = np.asarray(state.acceleration_enu_mps2, dtype=float)
        if self._last_imu is not None:
            t0, v0 = self._last_imu
            if t - t0 > 1e-9:
                acceleration = self._through_the_gear(
                    (state.velocity_enu_mps - v0) + self._gear_carry_mps, t - t0
                )
        self._last_imu = (t, np.array(state.velocity_enu_mps, dtype=float))
        specific_enu = acceleration + np.array([0.0, 0.0, GRAVITY_MPS2])
        accel = frd_from_flu(rotation.T @ specific_enu)
        gyro = frd_from_flu(state.omega_body_flu_radps)
        n = self.noise
        accel = accel + self._accel_bias + self._rng.normal(0.0, n.accel_noise_mps2, 3)
        gyro = gyro + self._gyro_bias + self._rng.normal(0.0, n.gyro_noise_radps, 3)
        return ImuSample(accel, gyro)

    def _through_the_gear(self, delta_v_enu: np.ndarray, dt_s: float) -> np.ndarray:
        """The plant stops a touchdown within one step, a real landing gear over tens of
        milliseconds: beyond :data:`GEAR_DECELERATION_MPS2` the velocity change is carried
        into the next samples, so the integral an estimator takes is kept and no single
        sample is a 50 g spike (which an IMU would clip and an estimator distrust)."""
        reach = GEAR_DECELERATION_MPS2 * dt_s
        size = float(np.linalg.norm(delta_v_enu))
        if size <= reach:
            self._gear_carry_mps = np.zeros(3)
            whole: np.ndarray = delta_v_enu / dt_s
            return whole
        passed = delta_v_enu * (reach / size)
        self._gear_carry_mps = delta_v_enu - passed
        carried: np.ndarray = passed / dt_s
        return carried

    def mag_frd_gauss(self, state: PlantState) -> np.ndarray:
        rotation = quat_to_rotation_matrix(state.q_body_to_enu)
        field_enu = np.array([self._mag_ned[1], self._mag_ned[0], -self._mag_ned[2]])
        field = frd_from_flu(rotation.T @ field_enu)
        measured: np.ndarray = field + self._rng.normal(0.0, self.noise.mag_noise_gauss, 3)
        return measured

    def baro(self, state: PlantState) -> tuple[float, float, float]:
        """(abs pressure hPa, pressure altitude m, temperature degC)."""
        alt = self.home.alt_amsl_m + float(state.position_enu_m[2])
        alt_measured = alt + float(self._rng.normal(0.0, self.noise.baro_noise_m))
        return (
            isa_pressure_hpa(alt_measured),
            alt_measured,
            isa_temperature_degc(alt),
        )

    def gps(self, state: PlantState) -> GpsFix | None:
        """The fix measured now; it is reported ``gps_delay_s`` later (None until then)."""
        n = self.noise
        t = float(state.t_s)
        dt = 0.0 if self._last_gps_t is None else max(t - self._last_gps_t, 0.0)
        self._last_gps_t = t
        if dt > 0:
            decay = math.exp(-dt / n.gps_wander_time_constant_s)
            drive = n.gps_wander_m * math.sqrt(1.0 - decay * decay)
            self._gps_wander = decay * self._gps_wander + self._rng.normal(0.0, drive, 3) * (
                np.array([1.0, 1.0, 1.5])
            )
        white = self._rng.normal(0.0, 1.0, 3) * np.array(
            [n.gps_horizontal_noise_m, n.gps_horizontal_noise_m, n.gps_vertical_noise_m]
        )
        measured_enu = state.position_enu_m + self._gps_wander + white
        lat, lon, alt = self.home.geodetic(measured_enu)
        velocity = ned_from_enu(state.velocity_enu_mps) + self._rng.normal(
            0.0, n.gps_velocity_noise_mps, 3
        )
        fix = GpsFix(lat, lon, alt, velocity, eph_m=0.6, epv_m=1.0)
        self._gps_queue.append((t, fix))
        out = None
        while self._gps_queue and self._gps_queue[0][0] <= t - n.gps_delay_s + 1e-9:
            out = self._gps_queue.popleft()[1]
        return out
