"""JIT-compiled physics core: flat float64 arrays in, flat arrays out.

This module is the ONE place that defines the layouts of the state vector
(``S_*``), the parameter vector (``P_*``), the per-step liquid geometry
(``G_*``), the held inputs (``U_*``) and the diagnostics (``D_*``). The Python
wrapper (:mod:`vehicle_mock.plant.plant`) only reads and writes through these
names. Frames: world ENU, body FLU; quaternion ``[w, x, y, z]`` body -> ENU.
Equations and their sources: docs/model.md.

The vehicle is a rigid body (dry airframe + the non-sloshing part of the liquid)
whose origin O is the dry CoM, plus one slosh point mass that moves in the body
x/y plane at the first-mode height. Their equations of motion are solved together
(8 unknowns: O's body-frame acceleration, the angular acceleration and the slosh
accelerations; the slosh rows are eliminated into a symmetric positive-definite
6x6 system solved by Cholesky), so momentum is exchanged exactly both ways.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- state vector -----------------------------------------------------------------
S_POS = 0  # position of O, ENU [m] (3)
S_VEL = 3  # velocity of O, ENU [m/s] (3)
S_QUAT = 6  # q_body_to_enu [w, x, y, z] (4)
S_OMEGA = 10  # body rates, FLU [rad/s] (3)
S_ROTOR = 13  # rotor speeds [rad/s] (4)
S_SLOSH_D = 17  # slosh mass displacement in body x/y [m] (2)
S_SLOSH_V = 19  # its velocity relative to the tank [m/s] (2)
S_LIQUID = 21  # liquid mass [kg]
S_PUMP = 22  # pump delivery state [L/min] (before the dry-running cut)
S_DISPENSED = 23  # liquid that has left through the nozzle [kg] (bookkeeping)
N_STATE = 24

# --- parameter vector ---------------------------------------------------------------
P_MASS_DRY = 0
P_INERTIA_DRY = 1  # 9, row-major, about O
P_ROTOR_XY = 10  # 8: x0, y0, x1, y1, ...
P_SPIN = 18  # 4: +1 CCW, -1 CW
P_KF = 22
P_KM = 23
P_TAU_MOTOR = 24
P_W_MIN = 25
P_W_MAX = 26
P_GRAVITY = 27
P_TANK_SHAPE = 28  # 0 rectangular, 1 cylindrical
P_TANK_LX = 29  # length (rect) or radius (cyl)
P_TANK_LY = 30  # width (rect) or radius (cyl)
P_TANK_H = 31
P_TANK_FLOOR = 32  # 3: centre of the tank floor, body
P_DENSITY = 35
P_ZETA = 36
P_PUMP_TAU = 37
P_PUMP_MAX = 38
P_DISCHARGE = 39  # 0 pump, 1 torricelli, 2 paper eq. 9
P_NOZZLE_AREA = 40
P_CD = 41
P_KC = 42
P_NOZZLE_POS = 43  # 3
P_DRAG = 46  # 3
P_FIXED_BASE = 49
P_GROUND = 50
P_PAPER_MDOT = 51
P_JET = 52
P_WIND_STEADY = 53  # 3
P_GUST_STD = 56  # 3
P_GUST_TAU = 59
P_TANK_AREA = 60
P_ROTOR_INERTIA = 61  # J_r of one rotor about its axis [kg m^2]
P_SLOSH_ON = 62  # 0: the whole liquid moves with the tank (frozen)
N_PARAM = 63

# --- liquid geometry, evaluated once per physics step from the liquid mass ----------
G_FILL_H = 0
G_M_SLOSH = 1
G_W_X = 2  # first-mode natural frequency along body x [rad/s]
G_W_Y = 3
G_P0 = 4  # 3: slosh mass neutral position, body
G_S_RIGID = 7  # 3: first moment (mass * position) of the rigid part about O
G_I_RIGID = 10  # 9: inertia of the rigid part about O
G_M_TOTAL = 19
G_C_LIQUID = 20  # 3: static liquid CoM (frozen liquid), body
G_DIDM = 23  # 9: d(own inertia of frozen liquid about its CoM)/d(mass)
G_WALL_X = 32  # allowed |slosh displacement| along x [m]
G_WALL_Y = 33
N_GEOM = 34

# --- inputs held over one step -----------------------------------------------------
U_ROTOR_CMD = 0  # 4
U_FORCE_WORLD = 4  # 3, applied at O
U_FORCE_BODY = 7  # 3, applied at O
U_TORQUE_BODY = 10  # 3
U_WIND = 13  # 3, current wind ENU (steady + gust), set per physics step
U_PUMP_CMD = 16  # L/min (> 0 also opens the valve of the gravity laws)
N_INPUT = 17

# --- diagnostics of one derivative evaluation --------------------------------------
D_ACCEL_BODY = 0  # 3: acceleration of O, body
D_ALPHA = 3  # 3
D_SLOSH_ACC = 6  # 2: slosh acceleration relative to the tank
D_MDOT = 8  # liquid mass rate [kg/s]
D_OUTFLOW_LPM = 9
D_DRAG_BODY = 10  # 3
D_JET_BODY = 13  # 3
D_PAPER_FORCE_WORLD = 16  # 3
D_OTHER_TORQUE = 19  # 3: jet torque + paper mass-rate torques
D_HELD = 22  # 1 if the body was held (fixed base / resting on the ground)
N_DIAG = 23

# --- reported outputs, derived after each step -------------------------------------
O_ACCEL_WORLD = 0  # 3: acceleration of O, ENU
O_COM_WORLD = 3  # 3: composite CoM (airframe + liquid, slosh mass where it is), ENU
O_INERTIA = 6  # 9: total inertia about O, body
N_OUTPUT = 15

BESSEL_ROOT_1 = 1.8412  # first root of J1'(x): first antisymmetric mode of a cylinder
DRY_RUN_KG_PER_KGPM3 = 1e-5  # pump loses prime below 0.01 L of liquid
SLOSH_MIN_MASS_KG = 1e-6
SLOSH_RELAX_S = 0.05  # massless slosh coordinate relaxes to neutral with this time scale


@njit(cache=True)
def _mode_along(
    length_or_radius: float, shape: int, h: float, g: float
) -> tuple[float, float, float, float]:
    """First lateral mode along one axis: (wavenumber k, omega^2, m1/m, h1/h)."""
    # rectangular: k_1 = pi / L ; cylinder: k_1 = 1.841 / R
    k = math.pi / length_or_radius if shape == 0 else BESSEL_ROOT_1 / length_or_radius
    kh = k * h
    omega2 = g * k * math.tanh(kh)
    ratio = math.tanh(kh) / kh if kh > 1e-9 else 1.0
    if shape == 0:
        # Graham-Rodriguez: m1/m = 8 tanh(pi h/L) / (pi^3 h/L)
        mass_fraction = 8.0 * ratio / (math.pi * math.pi)
    else:
        # Abramson (NASA SP-106): m1/m = 2 tanh(xi h/R) / (xi (xi^2-1) h/R)
        mass_fraction = 2.0 * ratio / (BESSEL_ROOT_1 * BESSEL_ROOT_1 - 1.0)
    # height of the slosh mass above the floor (Housner, without base pressure moment):
    # h1 = h - tanh(k h / 2) / k  (-> h/2 for shallow fills, -> h - 1/k for deep ones)
    half = 0.5 * kh
    h1 = h - (math.tanh(half) / k if half > 1e-9 else 0.5 * h)
    return k, omega2, mass_fraction, h1


@njit(cache=True)
def liquid_geometry(liquid_kg: float, p: np.ndarray, geom: np.ndarray) -> None:
    """Fill height, slosh mode and rigid-part mass properties for a liquid mass."""
    m_l = max(liquid_kg, 0.0)
    g = p[P_GRAVITY]
    shape = int(p[P_TANK_SHAPE])
    lx = p[P_TANK_LX]
    ly = p[P_TANK_LY]
    h = m_l / (p[P_DENSITY] * p[P_TANK_AREA])
    geom[G_FILL_H] = h
    if h > 1e-9:
        _, w2x, fx, h1x = _mode_along(lx, shape, h, g)
        _, w2y, fy, h1y = _mode_along(ly, shape, h, g)
    else:
        w2x = 0.0
        w2y = 0.0
        fx = 0.0
        fy = 0.0
        h1x = 0.0
        h1y = 0.0
    # one isotropic slosh particle: exact for square and cylindrical tanks, the mean of
    # the two axes' modal masses for an oblong rectangle (frequencies stay per axis)
    m1 = 0.5 * (fx + fy) * m_l if p[P_SLOSH_ON] > 0.5 else 0.0
    h1 = 0.5 * (h1x + h1y)
    geom[G_M_SLOSH] = m1
    geom[G_W_X] = math.sqrt(w2x)
    geom[G_W_Y] = math.sqrt(w2y)
    fx0 = p[P_TANK_FLOOR]
    fy0 = p[P_TANK_FLOOR + 1]
    fz0 = p[P_TANK_FLOOR + 2]
    p0x = fx0
    p0y = fy0
    p0z = fz0 + h1
    geom[G_P0] = p0x
    geom[G_P0 + 1] = p0y
    geom[G_P0 + 2] = p0z
    cx = fx0
    cy = fy0
    cz = fz0 + 0.5 * h
    geom[G_C_LIQUID] = cx
    geom[G_C_LIQUID + 1] = cy
    geom[G_C_LIQUID + 2] = cz
    # rigid part = dry airframe (CoM at O) + liquid minus the slosh particle
    geom[G_S_RIGID] = m_l * cx - m1 * p0x
    geom[G_S_RIGID + 1] = m_l * cy - m1 * p0y
    geom[G_S_RIGID + 2] = m_l * cz - m1 * p0z
    geom[G_M_TOTAL] = p[P_MASS_DRY] + m_l
    # frozen-liquid own inertia about its CoM, per unit mass
    if shape == 0:
        ixx = (ly * ly + h * h) / 12.0
        iyy = (lx * lx + h * h) / 12.0
        izz = (lx * lx + ly * ly) / 12.0
    else:
        ixx = (3.0 * lx * lx + h * h) / 12.0
        iyy = ixx
        izz = 0.5 * lx * lx
    c = (cx, cy, cz)
    q = (p0x, p0y, p0z)
    c2 = cx * cx + cy * cy + cz * cz
    q2 = p0x * p0x + p0y * p0y + p0z * p0z
    own = (ixx, iyy, izz)
    for i in range(3):
        for j in range(3):
            delta = 1.0 if i == j else 0.0
            frozen = m_l * (own[i] * delta + c2 * delta - c[i] * c[j])
            particle = m1 * (q2 * delta - q[i] * q[j])
            geom[G_I_RIGID + 3 * i + j] = p[P_INERTIA_DRY + 3 * i + j] + frozen - particle
    # d(own inertia)/dm at fixed geometry: the own inertia depends on h = m / (rho A)
    dh_dm = 1.0 / (p[P_DENSITY] * p[P_TANK_AREA])
    for i in range(9):
        geom[G_DIDM + i] = 0.0
    if shape == 0:
        geom[G_DIDM + 0] = ixx + m_l * (2.0 * h * dh_dm) / 12.0
        geom[G_DIDM + 4] = iyy + m_l * (2.0 * h * dh_dm) / 12.0
    else:
        geom[G_DIDM + 0] = ixx + m_l * (2.0 * h * dh_dm) / 12.0
        geom[G_DIDM + 4] = geom[G_DIDM + 0]
    geom[G_DIDM + 8] = izz
    geom[G_WALL_X] = 0.5 * lx if shape == 0 else lx
    geom[G_WALL_Y] = 0.5 * ly if shape == 0 else ly


@njit(cache=True)
def _outflow_m3ps(x: np.ndarray, p: np.ndarray, u: np.ndarray) -> float:
    m_l = max(x[S_LIQUID], 0.0)
    model = int(p[P_DISCHARGE])
    valve_open = u[U_PUMP_CMD] > 0.0
    if model == 0:
        # pump delivery, cut smoothly as it runs dry near empty
        dry_kg = DRY_RUN_KG_PER_KGPM3 * p[P_DENSITY]
        prime = min(1.0, m_l / dry_kg)
        return max(x[S_PUMP], 0.0) * prime / 60000.0
    if not valve_open:
        return 0.0
    h = m_l / (p[P_DENSITY] * p[P_TANK_AREA])
    if model == 1:
        return float(p[P_CD] * p[P_NOZZLE_AREA] * math.sqrt(2.0 * p[P_GRAVITY] * h))
    # eq. 9: mdot = -k_c rho S_n h  ->  Q = k_c S_n h
    return float(p[P_KC] * p[P_NOZZLE_AREA] * h)


@njit(cache=True)
def _cholesky_solve_6(a: np.ndarray, out: np.ndarray) -> None:
    """Solve K y = b for a symmetric positive-definite 6x6 K given by its lower
    triangle in a[:6, :6] and b in a[:6, 6] (overwrites the lower triangle)."""
    n = 6
    for j in range(n):
        acc = a[j, j]
        for k in range(j):
            acc -= a[j, k] * a[j, k]
        d = math.sqrt(acc)
        a[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            acc = a[i, j]
            for k in range(j):
                acc -= a[i, k] * a[j, k]
            a[i, j] = acc * inv
    # forward: L z = b
    for i in range(n):
        acc = a[i, n]
        for k in range(i):
            acc -= a[i, k] * out[k]
        out[i] = acc / a[i, i]
    # back: L' y = z
    for i in range(n - 1, -1, -1):
        acc = out[i]
        for k in range(i + 1, n):
            acc -= a[k, i] * out[k]
        out[i] = acc / a[i, i]


@njit(cache=True)
def derivative(
    x: np.ndarray,
    p: np.ndarray,
    geom: np.ndarray,
    u: np.ndarray,
    held: bool,
    xdot: np.ndarray,
    diag: np.ndarray,
    work: np.ndarray,
    sol: np.ndarray,
) -> None:
    """State derivative (eq. 2-3, 9-12 in the consistent reading; docs/model.md)."""
    qw = x[S_QUAT]
    qx = x[S_QUAT + 1]
    qy = x[S_QUAT + 2]
    qz = x[S_QUAT + 3]
    # R = rotation body -> ENU
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    wx = x[S_OMEGA]
    wy = x[S_OMEGA + 1]
    wz = x[S_OMEGA + 2]
    g = p[P_GRAVITY]
    # gravity in body: R^T [0, 0, -g]
    gbx = -g * r20
    gby = -g * r21
    gbz = -g * r22

    # rotors: thrust along +z body, torques from arm x thrust and drag reaction
    kf = p[P_KF]
    km = p[P_KM]
    thrust = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    w_min = p[P_W_MIN]
    w_max = p[P_W_MAX]
    inv_tau_m = 1.0 / p[P_TAU_MOTOR]
    rotor_momentum = 0.0  # sum of s_i w_i (rotor angular momentum / J_r along +z body)
    rotor_momentum_rate = 0.0
    for i in range(4):
        w = x[S_ROTOR + i]
        f = kf * w * w
        thrust += f
        tx += p[P_ROTOR_XY + 2 * i + 1] * f
        ty -= p[P_ROTOR_XY + 2 * i] * f
        # a CCW rotor (+1) is dragged clockwise by the air; the motor reacts on the body
        tz -= p[P_SPIN + i] * km * w * w
        # a command of 0 (or below) stops the motor (disarmed); an armed motor idles
        # at min_speed at least
        cmd = u[U_ROTOR_CMD + i]
        cmd = 0.0 if cmd <= 0.0 else min(max(cmd, w_min), w_max)
        w_dot = (cmd - w) * inv_tau_m
        xdot[S_ROTOR + i] = w_dot
        rotor_momentum += p[P_SPIN + i] * w
        rotor_momentum_rate += p[P_SPIN + i] * w_dot
    # rotor inertia: spin-up reaction -J_r sum(s_i w_dot_i) e_z and gyroscopic -w x h_r
    j_r = p[P_ROTOR_INERTIA]
    h_r = j_r * rotor_momentum
    tx -= wy * h_r
    ty += wx * h_r
    tz -= j_r * rotor_momentum_rate

    # discharge (eq. 9 / pump / orifice)
    q_m3ps = _outflow_m3ps(x, p, u)
    mdot = -p[P_DENSITY] * q_m3ps
    xdot[S_LIQUID] = mdot
    xdot[S_DISPENSED] = -mdot
    if int(p[P_DISCHARGE]) == 0:
        cmd_lpm = min(max(u[U_PUMP_CMD], 0.0), p[P_PUMP_MAX])
        xdot[S_PUMP] = (cmd_lpm - x[S_PUMP]) / p[P_PUMP_TAU]
    else:
        xdot[S_PUMP] = 0.0
    diag[D_MDOT] = mdot
    diag[D_OUTFLOW_LPM] = q_m3ps * 60000.0

    # body-frame forces at O
    vx = x[S_VEL] - u[U_WIND]
    vy = x[S_VEL + 1] - u[U_WIND + 1]
    vz = x[S_VEL + 2] - u[U_WIND + 2]
    vbx = r00 * vx + r10 * vy + r20 * vz
    vby = r01 * vx + r11 * vy + r21 * vz
    vbz = r02 * vx + r12 * vy + r22 * vz
    dbx = -p[P_DRAG] * abs(vbx) * vbx
    dby = -p[P_DRAG + 1] * abs(vby) * vby
    dbz = -p[P_DRAG + 2] * abs(vbz) * vbz
    diag[D_DRAG_BODY] = dbx
    diag[D_DRAG_BODY + 1] = dby
    diag[D_DRAG_BODY + 2] = dbz
    jet = 0.0
    if p[P_JET] > 0.5 and p[P_NOZZLE_AREA] > 0.0:
        # jet leaves along -z body at Q / A; its reaction pushes the vehicle up
        jet = p[P_DENSITY] * q_m3ps * q_m3ps / p[P_NOZZLE_AREA]
    diag[D_JET_BODY] = 0.0
    diag[D_JET_BODY + 1] = 0.0
    diag[D_JET_BODY + 2] = jet
    npx = p[P_NOZZLE_POS]
    npy = p[P_NOZZLE_POS + 1]
    # torque of the jet: nozzle_pos x [0, 0, jet]
    otx = npy * jet
    oty = -npx * jet
    otz = 0.0
    fwx = u[U_FORCE_WORLD]
    fwy = u[U_FORCE_WORLD + 1]
    fwz = u[U_FORCE_WORLD + 2]
    pfx = 0.0
    pfy = 0.0
    pfz = 0.0
    if p[P_PAPER_MDOT] > 0.5:
        # eq. 3: -(mdot) V ; eq. 11: -mdot (r'r E - r r') w - Idot_ol w
        pfx = -mdot * x[S_VEL]
        pfy = -mdot * x[S_VEL + 1]
        pfz = -mdot * x[S_VEL + 2]
        cx = geom[G_C_LIQUID]
        cy = geom[G_C_LIQUID + 1]
        cz = geom[G_C_LIQUID + 2]
        c2 = cx * cx + cy * cy + cz * cz
        cw = cx * wx + cy * wy + cz * wz
        otx -= mdot * (c2 * wx - cx * cw)
        oty -= mdot * (c2 * wy - cy * cw)
        otz -= mdot * (c2 * wz - cz * cw)
        for i in range(3):
            idot_w = mdot * (
                geom[G_DIDM + 3 * i] * wx
                + geom[G_DIDM + 3 * i + 1] * wy
                + geom[G_DIDM + 3 * i + 2] * wz
            )
            if i == 0:
                otx -= idot_w
            elif i == 1:
                oty -= idot_w
            else:
                otz -= idot_w
    diag[D_PAPER_FORCE_WORLD] = pfx
    diag[D_PAPER_FORCE_WORLD + 1] = pfy
    diag[D_PAPER_FORCE_WORLD + 2] = pfz
    diag[D_OTHER_TORQUE] = otx
    diag[D_OTHER_TORQUE + 1] = oty
    diag[D_OTHER_TORQUE + 2] = otz
    wfx = fwx + pfx
    wfy = fwy + pfy
    wfz = fwz + pfz
    fbx = dbx + u[U_FORCE_BODY] + r00 * wfx + r10 * wfy + r20 * wfz
    fby = dby + u[U_FORCE_BODY + 1] + r01 * wfx + r11 * wfy + r21 * wfz
    fbz = thrust + jet + dbz + u[U_FORCE_BODY + 2] + r02 * wfx + r12 * wfy + r22 * wfz
    taux = tx + u[U_TORQUE_BODY] + otx
    tauy = ty + u[U_TORQUE_BODY + 1] + oty
    tauz = tz + u[U_TORQUE_BODY + 2] + otz

    # slosh particle: position p = p0 + [dx, dy, 0], relative velocity [sx, sy, 0]
    m1 = geom[G_M_SLOSH]
    dx = x[S_SLOSH_D]
    dy = x[S_SLOSH_D + 1]
    sx = x[S_SLOSH_V]
    sy = x[S_SLOSH_V + 1]
    px = geom[G_P0] + dx
    py = geom[G_P0 + 1] + dy
    pz = geom[G_P0 + 2]
    omx = geom[G_W_X]
    omy = geom[G_W_Y]
    zeta = p[P_ZETA]
    # total first moment S and inertia J about O with the particle where it is now
    s_x = geom[G_S_RIGID] + m1 * px
    s_y = geom[G_S_RIGID + 1] + m1 * py
    s_z = geom[G_S_RIGID + 2] + m1 * pz
    p2 = px * px + py * py + pz * pz
    j00 = geom[G_I_RIGID + 0] + m1 * (p2 - px * px)
    j01 = geom[G_I_RIGID + 1] - m1 * px * py
    j02 = geom[G_I_RIGID + 2] - m1 * px * pz
    j11 = geom[G_I_RIGID + 4] + m1 * (p2 - py * py)
    j12 = geom[G_I_RIGID + 5] - m1 * py * pz
    j22 = geom[G_I_RIGID + 8] + m1 * (p2 - pz * pz)
    m_tot = geom[G_M_TOTAL]
    # Coriolis acceleration of the particle: 2 w x v_rel  (v_rel = [sx, sy, 0])
    cor_x = 2.0 * (-wz * sy)
    cor_y = 2.0 * (wz * sx)
    cor_z = 2.0 * (wx * sy - wy * sx)
    # centripetal of the particle: w x (w x p)
    wp = wx * px + wy * py + wz * pz
    w2 = wx * wx + wy * wy + wz * wz
    cen_x = wx * wp - px * w2
    cen_y = wy * wp - py * w2
    # slosh right-hand sides (per unit slosh mass): specific force minus spring and damper
    slosh_rhs_x = gbx - omx * omx * dx - 2.0 * zeta * omx * sx - cen_x - cor_x
    slosh_rhs_y = gby - omy * omy * dy - 2.0 * zeta * omy * sy - cen_y - cor_y

    if held:
        for i in range(6):
            sol[i] = 0.0
        diag[D_HELD] = 1.0
    else:
        diag[D_HELD] = 0.0
        # Unknowns y = [A (body accel of O), alpha]; the slosh rows
        #   dd_x = r_x - c_x . y,  dd_y = r_y - c_y . y
        # (c_x = [1, 0, 0, 0, pz, -py], c_y = [0, 1, 0, -pz, 0, px]: E^T (A + alpha x p))
        # are substituted into the vehicle rows, whose dd columns are m1 c_x, m1 c_y.
        # That leaves (K - m1 c_x c_x' - m1 c_y c_y') y = b - m1 (c_x r_x + c_y r_y)
        # with K the symmetric positive-definite rigid-body mass matrix about O:
        #   translation  M A - [S]x alpha       = F + M g - w x (w x S) - m1 cor
        #   rotation     [S]x A + J alpha       = tau + S x g - w x (J w) - m1 p x cor
        ws = wx * s_x + wy * s_y + wz * s_z
        jw_x = j00 * wx + j01 * wy + j02 * wz
        jw_y = j01 * wx + j11 * wy + j12 * wz
        jw_z = j02 * wx + j12 * wy + j22 * wz
        work[0, 0] = m_tot - m1
        work[1, 1] = m_tot - m1
        work[2, 2] = m_tot
        work[1, 0] = 0.0
        work[2, 0] = 0.0
        work[2, 1] = 0.0
        # lower triangle of -[S]x / [S]x blocks, minus the slosh rank-2 update
        work[3, 0] = 0.0
        work[3, 1] = -s_z + m1 * pz
        work[3, 2] = s_y
        work[4, 0] = s_z - m1 * pz
        work[4, 1] = 0.0
        work[4, 2] = -s_x
        work[5, 0] = -s_y + m1 * py
        work[5, 1] = s_x - m1 * px
        work[5, 2] = 0.0
        work[3, 3] = j00 - m1 * pz * pz
        work[4, 3] = j01
        work[4, 4] = j11 - m1 * pz * pz
        work[5, 3] = j02 + m1 * pz * px
        work[5, 4] = j12 + m1 * py * pz
        work[5, 5] = j22 - m1 * (py * py + px * px)
        mrx = m1 * slosh_rhs_x
        mry = m1 * slosh_rhs_y
        work[0, 6] = fbx + m_tot * gbx - (wx * ws - s_x * w2) - m1 * cor_x - mrx
        work[1, 6] = fby + m_tot * gby - (wy * ws - s_y * w2) - m1 * cor_y - mry
        work[2, 6] = fbz + m_tot * gbz - (wz * ws - s_z * w2) - m1 * cor_z
        work[3, 6] = (
            taux + (s_y * gbz - s_z * gby) - (wy * jw_z - wz * jw_y)
            - m1 * (py * cor_z - pz * cor_y) + mry * pz
        )  # fmt: skip
        work[4, 6] = (
            tauy + (s_z * gbx - s_x * gbz) - (wz * jw_x - wx * jw_z)
            - m1 * (pz * cor_x - px * cor_z) - mrx * pz
        )  # fmt: skip
        work[5, 6] = (
            tauz + (s_x * gby - s_y * gbx) - (wx * jw_y - wy * jw_x)
            - m1 * (px * cor_y - py * cor_x) + mrx * py - mry * px
        )  # fmt: skip
        _cholesky_solve_6(work, sol)
    if m1 >= SLOSH_MIN_MASS_KG:
        # dd = r - c . y
        sol[6] = slosh_rhs_x - (sol[0] + pz * sol[4] - py * sol[5])
        sol[7] = slosh_rhs_y - (sol[1] - pz * sol[3] + px * sol[5])
    else:
        # a massless slosh coordinate: relax to neutral, decoupled
        sol[6] = -dx / SLOSH_RELAX_S**2 - 2.0 * sx / SLOSH_RELAX_S
        sol[7] = -dy / SLOSH_RELAX_S**2 - 2.0 * sy / SLOSH_RELAX_S

    ax = sol[0]
    ay = sol[1]
    az = sol[2]
    xdot[S_POS] = x[S_VEL]
    xdot[S_POS + 1] = x[S_VEL + 1]
    xdot[S_POS + 2] = x[S_VEL + 2]
    xdot[S_VEL] = r00 * ax + r01 * ay + r02 * az
    xdot[S_VEL + 1] = r10 * ax + r11 * ay + r12 * az
    xdot[S_VEL + 2] = r20 * ax + r21 * ay + r22 * az
    # q_dot = 0.5 q (x) [0, w]
    xdot[S_QUAT] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    xdot[S_QUAT + 1] = 0.5 * (qw * wx + qy * wz - qz * wy)
    xdot[S_QUAT + 2] = 0.5 * (qw * wy - qx * wz + qz * wx)
    xdot[S_QUAT + 3] = 0.5 * (qw * wz + qx * wy - qy * wx)
    xdot[S_OMEGA] = sol[3]
    xdot[S_OMEGA + 1] = sol[4]
    xdot[S_OMEGA + 2] = sol[5]
    xdot[S_SLOSH_D] = sx
    xdot[S_SLOSH_D + 1] = sy
    xdot[S_SLOSH_V] = sol[6]
    xdot[S_SLOSH_V + 1] = sol[7]
    for i in range(3):
        diag[D_ACCEL_BODY + i] = sol[i]
        diag[D_ALPHA + i] = sol[3 + i]
    diag[D_SLOSH_ACC] = sol[6]
    diag[D_SLOSH_ACC + 1] = sol[7]


@njit(cache=True)
def _held_now(x: np.ndarray, p: np.ndarray, geom: np.ndarray) -> bool:
    """Fixed base, or resting on the ground with less thrust than weight."""
    if p[P_FIXED_BASE] > 0.5:
        return True
    if p[P_GROUND] < 0.5 or x[S_POS + 2] > 1e-9 or x[S_VEL + 2] > 0.0:
        return False
    thrust = 0.0
    for i in range(4):
        thrust += p[P_KF] * x[S_ROTOR + i] ** 2
    qx = x[S_QUAT + 1]
    qy = x[S_QUAT + 2]
    r22 = 1 - 2 * (qx * qx + qy * qy)
    return bool(thrust * r22 <= geom[G_M_TOTAL] * p[P_GRAVITY])


@njit(cache=True)
def _post_step(x: np.ndarray, p: np.ndarray, geom: np.ndarray) -> None:
    norm = 0.0
    for i in range(4):
        norm += x[S_QUAT + i] ** 2
    norm = math.sqrt(norm)
    for i in range(4):
        x[S_QUAT + i] /= norm
    for i in range(4):
        x[S_ROTOR + i] = min(max(x[S_ROTOR + i], 0.0), p[P_W_MAX])
    if x[S_LIQUID] < 0.0:
        x[S_DISPENSED] += x[S_LIQUID]
        x[S_LIQUID] = 0.0
    # the slosh particle stays inside the tank: an inelastic wall
    for i in range(2):
        wall = geom[G_WALL_X + i]
        if x[S_SLOSH_D + i] > wall:
            x[S_SLOSH_D + i] = wall
            x[S_SLOSH_V + i] = min(x[S_SLOSH_V + i], 0.0)
        elif x[S_SLOSH_D + i] < -wall:
            x[S_SLOSH_D + i] = -wall
            x[S_SLOSH_V + i] = max(x[S_SLOSH_V + i], 0.0)
    if p[P_GROUND] > 0.5 and x[S_POS + 2] < 0.0:
        # touchdown: stop on the ground, kill body motion (no bounce, no tipping)
        x[S_POS + 2] = 0.0
        for i in range(3):
            x[S_VEL + i] = 0.0
            x[S_OMEGA + i] = 0.0


@njit(cache=True)
def integrate(
    x: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    n_steps: int,
    dt_s: float,
    gust_state: np.ndarray,
    gust_normals: np.ndarray,
    normals_offset: int,
    geom: np.ndarray,
    diag: np.ndarray,
    out: np.ndarray,
) -> None:
    """Advance ``x`` in place by ``n_steps`` fixed RK4 steps, inputs held, then
    evaluate the outputs at the new state (as :func:`evaluate`).

    Gust noise: rows ``normals_offset ..`` of ``gust_normals`` (standard normals),
    one row per physics step; no gust when fewer rows are given.
    """
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    xs = np.empty(N_STATE)
    work = np.empty((6, 7))
    sol = np.empty(8)
    gust_decay = math.exp(-dt_s / p[P_GUST_TAU])
    gust_gain = math.sqrt(max(0.0, 1.0 - gust_decay * gust_decay))
    with_gust = gust_normals.shape[0] - normals_offset >= n_steps
    half = 0.5 * dt_s
    for step in range(n_steps):
        if with_gust:
            for i in range(3):
                gust_state[i] = (
                    gust_decay * gust_state[i]
                    + gust_gain * p[P_GUST_STD + i] * gust_normals[normals_offset + step, i]
                )
        for i in range(3):
            u[U_WIND + i] = p[P_WIND_STEADY + i] + gust_state[i]
        liquid_geometry(x[S_LIQUID], p, geom)
        held = _held_now(x, p, geom)
        derivative(x, p, geom, u, held, k1, diag, work, sol)
        for i in range(N_STATE):
            xs[i] = x[i] + half * k1[i]
        derivative(xs, p, geom, u, held, k2, diag, work, sol)
        for i in range(N_STATE):
            xs[i] = x[i] + half * k2[i]
        derivative(xs, p, geom, u, held, k3, diag, work, sol)
        for i in range(N_STATE):
            xs[i] = x[i] + dt_s * k3[i]
        derivative(xs, p, geom, u, held, k4, diag, work, sol)
        for i in range(N_STATE):
            x[i] += dt_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        _post_step(x, p, geom)
    evaluate(x, p, u, geom, diag, out)


@njit(cache=True)
def evaluate(
    x: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    geom: np.ndarray,
    diag: np.ndarray,
    out: np.ndarray,
) -> None:
    """One derivative evaluation at ``x`` for the reported outputs and truth."""
    xdot = np.empty(N_STATE)
    work = np.empty((6, 7))
    sol = np.empty(8)
    liquid_geometry(x[S_LIQUID], p, geom)
    held = _held_now(x, p, geom)
    derivative(x, p, geom, u, held, xdot, diag, work, sol)
    for i in range(3):
        out[O_ACCEL_WORLD + i] = xdot[S_VEL + i]
    m1 = geom[G_M_SLOSH]
    part = np.empty(3)
    part[0] = geom[G_P0] + x[S_SLOSH_D]
    part[1] = geom[G_P0 + 1] + x[S_SLOSH_D + 1]
    part[2] = geom[G_P0 + 2]
    p2 = part[0] ** 2 + part[1] ** 2 + part[2] ** 2
    for i in range(3):
        for j in range(3):
            delta = p2 if i == j else 0.0
            out[O_INERTIA + 3 * i + j] = geom[G_I_RIGID + 3 * i + j] + m1 * (
                delta - part[i] * part[j]
            )
    qw = x[S_QUAT]
    qx = x[S_QUAT + 1]
    qy = x[S_QUAT + 2]
    qz = x[S_QUAT + 3]
    inv_m = 1.0 / geom[G_M_TOTAL]
    cx = (geom[G_S_RIGID] + m1 * part[0]) * inv_m
    cy = (geom[G_S_RIGID + 1] + m1 * part[1]) * inv_m
    cz = (geom[G_S_RIGID + 2] + m1 * part[2]) * inv_m
    out[O_COM_WORLD] = x[S_POS] + (
        (1 - 2 * (qy * qy + qz * qz)) * cx + 2 * (qx * qy - qw * qz) * cy
        + 2 * (qx * qz + qw * qy) * cz
    )  # fmt: skip
    out[O_COM_WORLD + 1] = x[S_POS + 1] + (
        2 * (qx * qy + qw * qz) * cx + (1 - 2 * (qx * qx + qz * qz)) * cy
        + 2 * (qy * qz - qw * qx) * cz
    )  # fmt: skip
    out[O_COM_WORLD + 2] = x[S_POS + 2] + (
        2 * (qx * qz - qw * qy) * cx + 2 * (qy * qz + qw * qx) * cy
        + (1 - 2 * (qx * qx + qy * qy)) * cz
    )  # fmt: skip


@njit(cache=True)
def allocate_rotor_speeds(
    mixer_inverse: np.ndarray,
    thrust_per_rotor_coeffs: np.ndarray,
    collective_thrust_n: float,
    torque_x: float,
    torque_y: float,
    torque_z: float,
    w2_min: float,
    w2_max: float,
    out: np.ndarray,
) -> None:
    """Mixer inverse with saturation: roll/pitch first, then thrust, then yaw.

    ``mixer_inverse`` (4x4) maps [T, tau_x, tau_y, tau_z] to squared rotor speeds;
    ``thrust_per_rotor_coeffs`` is its first column (w^2 per newton of thrust).
    """
    rp = np.empty(4)
    yw = np.empty(4)
    for i in range(4):
        rp[i] = mixer_inverse[i, 1] * torque_x + mixer_inverse[i, 2] * torque_y
        yw[i] = mixer_inverse[i, 3] * torque_z
    span = w2_max - w2_min
    rp_max = rp.max()
    rp_min = rp.min()
    t_col = thrust_per_rotor_coeffs
    if rp_max - rp_min > span:
        # even roll/pitch alone do not fit: scale them down, centre them in the range
        scale = span / (rp_max - rp_min)
        for i in range(4):
            rp[i] *= scale
    # thrust range that keeps roll/pitch inside the limits
    t_lo = -1e300
    t_hi = 1e300
    for i in range(4):
        lo = (w2_min - rp[i]) / t_col[i]
        hi = (w2_max - rp[i]) / t_col[i]
        t_lo = max(t_lo, lo)
        t_hi = min(t_hi, hi)
    # no feasible thrust (roll/pitch were scaled to span the range): take the middle
    thrust = 0.5 * (t_lo + t_hi) if t_lo > t_hi else min(max(collective_thrust_n, t_lo), t_hi)
    base = np.empty(4)
    for i in range(4):
        base[i] = rp[i] + t_col[i] * thrust
    # largest yaw fraction that still fits
    yaw_scale = 1.0
    for i in range(4):
        if yw[i] > 0.0:
            room = w2_max - base[i]
            if yw[i] * yaw_scale > room:
                yaw_scale = max(0.0, room / yw[i])
        elif yw[i] < 0.0:
            room = base[i] - w2_min
            if -yw[i] * yaw_scale > room:
                yaw_scale = max(0.0, room / -yw[i])
    for i in range(4):
        w2 = min(max(base[i] + yaw_scale * yw[i], w2_min), w2_max)
        out[i] = math.sqrt(w2)
