"""Compiled AIPI-SMC step (numba). One call integrates the internal states over the
last interval (explicit Euler on the derivatives stored by the previous call; the
observer's ``Lambda (z - zeta)`` relaxation integrated exactly) and evaluates eq. 43.

Layout (n = 2p state rows, p channels, h hidden units):
``params`` : one :data:`KERNEL_PARAMETERS` record (a structured array of length 1):
             the scalar gains, the switches and the output limits, by name
``realised_thrust``: this call integrates the last force as realised along the
             measured thrust axis (eq. 14) rather than as commanded
``theta_cap``: (p, p) bound on |Theta_hat| entries
``phys``   : [M, Mdot, Ix, Iy, Iz, Ixdot, Iydot, Izdot, fill] (fill: liquid fraction
             0..1 for the normalised NN inputs, NaN when unknown)
``pvec``   : (8, p) rows iota, k_s, Gamma_p, integral zone (0: always integrate), and
             the scales of the normalised NN inputs (position error, rate error, rate)
             and of e_z in the Theta law
``v_in``   : (h, n) on the paper's state xi, or (h, 3p + 2) on the normalised inputs
             [z_pos / scale, z_rate / scale, rate / scale, 2 fill - 1, 1], each clipped
             to [-1, 1]
``vstate`` : (10, n) rows zeta, s_int, z0, z_int, d_zeta_rest, d_s_int, z_prev,
              saturated (first p entries, 1.0 where the output was clamped or the
              applied input fell short of it), filtered switching term (first p),
              Theta held (first p entries, 1.0 where the applied input of the last
              interval missed the command: no Theta growth from this step's error)
``w``      : (2, h, p) W_hat and its derivative
``theta``  : (2, p, p) Theta_hat and its derivative
``rhat``   : (2, p) R_hat (entry 0 only when not per channel) and its derivative
``diag``   : (10, max(n, 3p + 2)) rows D_hat, S, and (first p entries) W^T phi, Xi2 D_hat, u_s, u_o,
              the adaptation drive (Xi1^T S, or S_rate with physical units), e_z and the
              switching term (N / N m); row 9 the NN's input vector
Returns 0 on success, 1 for a non-finite input, 2 for a non-finite result.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# The kernel's scalar parameters by name (one record; a structured array costs one
# argument at the call, as the flat array it replaces did).
KERNEL_PARAMETERS = np.dtype(
    [
        ("pi_s0", np.float64),  # s0: adaptive PI gain scale (eq. 35)
        ("pi_s1", np.float64),  # s1: Theta leakage towards Theta_0
        ("nn_leakage", np.float64),  # n1 (eq. 30, leakage sign)
        ("switching_rate", np.float64),  # alpha_o (eq. 29)
        ("switching_leakage", np.float64),  # lambda_b (eq. 29)
        ("integral_limit", np.float64),  # clamp of int z
        ("gravity_mps2", np.float64),
        ("switching_filter_s", np.float64),  # Remark 4.3 low-pass (0: none)
        ("feedforward_known_dynamics", np.bool_),
        ("nominal_mass_scaled", np.bool_),
        ("switching_per_channel", np.bool_),
        ("structured_sliding_damping", np.bool_),
        ("pi_adaptation_per_channel", np.bool_),
        # NN on the normalised, bounded inputs (else on the paper's state xi)
        ("nn_normalised", np.bool_),
        # adaptation driven by S_rate (m/s, rad/s) and the NN / switching outputs in
        # acceleration units times g^-1 (else by Xi1^T S, outputs in N / N m)
        ("physical_adaptation", np.bool_),
        # ablation: each adaptive part on or off (off: output 0, its state frozen)
        ("use_nn", np.bool_),
        ("use_switching", np.bool_),
        ("adaptive_pi", np.bool_),
        # output limits: force through the tilt/thrust envelope, torque per axis
        ("force_limited", np.bool_),
        ("thrust_min_n", np.float64),
        ("thrust_max_n", np.float64),
        ("tan_tilt_max", np.float64),
        ("torque_limited", np.bool_),
        ("torque_max_x_nm", np.float64),
        ("torque_max_y_nm", np.float64),
        ("torque_max_z_nm", np.float64),
    ],
    align=True,
)


@njit(cache=True)
def aipi_smc_step(
    dt: float,
    first: bool,
    realised_thrust: bool,
    xi: np.ndarray,
    xi_ref: np.ndarray,
    accel_ref: np.ndarray,
    phys: np.ndarray,
    params: np.ndarray,
    v_in: np.ndarray,
    lam: np.ndarray,
    pvec: np.ndarray,
    ks_matrix: np.ndarray,
    r1: np.ndarray,
    r2: np.ndarray,
    k1: np.ndarray,
    gamma_n: np.ndarray,
    theta0: np.ndarray,
    theta_cap: np.ndarray,
    vstate: np.ndarray,
    w: np.ndarray,
    theta: np.ndarray,
    rhat: np.ndarray,
    u_out: np.ndarray,
    diag: np.ndarray,
) -> int:
    n = xi.shape[0]
    p = n // 2
    h = v_in.shape[0]
    for i in range(n):
        if not (math.isfinite(xi[i]) and math.isfinite(xi_ref[i])):
            return 1
    for i in range(p):
        if not math.isfinite(accel_ref[i]):
            return 1
    for i in range(8):
        if not math.isfinite(phys[i]):
            return 1
    if not (math.isfinite(dt) and dt > 0.0):
        return 1

    par = params[0]
    s0 = par.pi_s0
    s1 = par.pi_s1
    n1 = par.nn_leakage
    alpha_o = par.switching_rate
    lambda_b = par.switching_leakage
    integral_limit = par.integral_limit
    gravity = par.gravity_mps2
    feedforward = par.feedforward_known_dynamics
    mass_scaled = par.nominal_mass_scaled
    per_channel = par.switching_per_channel
    structured_ks = par.structured_sliding_damping
    realised_thrust = realised_thrust and p == 6
    adaptation_per_channel = par.pi_adaptation_per_channel
    switching_filter_s = par.switching_filter_s
    nn_normalised = par.nn_normalised
    physical = par.physical_adaptation
    use_nn = par.use_nn
    use_switching = par.use_switching
    adaptive_pi = par.adaptive_pi

    mass = phys[0]
    mass_rate = phys[1]

    # g^-1 per channel and the known drift f(xi) - reference acceleration (F_z rate rows)
    ginv = np.empty(p)
    fz = np.empty(p)
    for i in range(p):
        if i < 3:
            ginv[i] = mass
            fz[i] = -(mass_rate / mass) * xi[2 * i + 1]
            if i == 2:
                fz[i] -= gravity
        else:
            ginv[i] = phys[2 + i - 3]
    if p == 6:
        ix, iy, iz = phys[2], phys[3], phys[4]
        rp, rt, ry = xi[7], xi[9], xi[11]
        fz[3] = -(phys[5] / ix) * rp + rt * ry * (iy - iz) / ix
        fz[4] = -(phys[6] / iy) * rt + rp * ry * (iz - ix) / iy
        fz[5] = -(phys[7] / iz) * ry + rp * rt * (ix - iy) / iz
    for i in range(p):
        fz[i] -= accel_ref[i]

    z = np.empty(n)
    for i in range(n):
        z[i] = xi[i] - xi_ref[i]

    zeta = vstate[0]
    s_int = vstate[1]
    z0 = vstate[2]
    z_int = vstate[3]
    d_zeta = vstate[4]
    d_sint = vstate[5]
    z_prev = vstate[6]
    saturated = vstate[7]
    switching_filtered = vstate[8]
    theta_held = vstate[9]

    any_saturated = False
    for i in range(p):
        if saturated[i] > 0.5:
            any_saturated = True
    if first:
        for i in range(n):
            zeta[i] = z[i]
            z0[i] = z[i]
            s_int[i] = 0.0
            z_int[i] = 0.0
            switching_filtered[i] = 0.0
    else:
        if realised_thrust:
            # The force of the last interval was realised as thrust |u| along the body z
            # axis (eq. 14 with the measured attitude), not as the commanded vector.
            cr, sr = math.cos(xi[6]), math.sin(xi[6])
            cp, sp = math.cos(xi[8]), math.sin(xi[8])
            cy, sy = math.cos(xi[10]), math.sin(xi[10])
            thrust = math.sqrt(u_out[0] * u_out[0] + u_out[1] * u_out[1] + u_out[2] * u_out[2])
            realised = (
                (cy * sp * cr + sy * sr) * thrust,
                (sy * sp * cr - cy * sr) * thrust,
                cp * cr * thrust,
            )
            for i in range(3):
                correction = (realised[i] - u_out[i]) / mass
                d_zeta[2 * i + 1] += correction
                d_sint[2 * i + 1] += correction
        for i in range(n):
            # zeta_dot = rest + Lambda (z - zeta) with rest and z held: exact solution
            target = z_prev[i] + d_zeta[i] / lam[i]
            zeta[i] = target + (zeta[i] - target) * math.exp(-lam[i] * dt)
            s_int[i] += dt * d_sint[i]
            # conditional integration: hold int z of a channel whose output is clamped,
            # and (integral zone) while its position error is large (a reference step)
            zone = pvec[3, i // 2]
            inside = zone <= 0.0 or abs(z_prev[2 * (i // 2)]) < zone
            if saturated[i // 2] < 0.5 and inside:
                zi = z_int[i] + dt * z_prev[i]
                z_int[i] = min(max(zi, -integral_limit), integral_limit)
        for j in range(h):
            for i in range(p):
                # no learning from a surface that a saturated input could not act on
                step = w[1, j, i]
                if saturated[i] > 0.5 and step * w[0, j, i] > 0.0:
                    step = 0.0
                w[0, j, i] += dt * step
        for i in range(p):
            # anti-windup of eq. 29: R_hat does not grow while the input it scales is
            # clamped (the shared R_hat: while any channel is); leakage still acts
            held = saturated[i] > 0.5 or (not per_channel and any_saturated)
            growth_r = rhat[1, i]
            if held and growth_r > 0.0:
                growth_r = 0.0
            r = rhat[0, i] + dt * growth_r
            rhat[0, i] = r if r > 0.0 else 0.0
            for k in range(p):
                t = theta[0, i, k] + dt * theta[1, i, k]
                cap = theta_cap[i, k]
                theta[0, i, k] = min(max(t, -cap), cap)

    # Disturbance observer (eq. 22, corrected): D_hat = Lambda (z - zeta)
    d_hat = diag[0]
    for i in range(n):
        d_hat[i] = lam[i] * (z[i] - zeta[i])
    # NN identifier (eq. 20): phi_j = 2 / (1 + exp(-V_j x)) - 1 = tanh(V_j x / 2), x the
    # paper's state xi or the normalised inputs (errors, rates, fill; no positions)
    m = v_in.shape[1]
    if nn_normalised:
        x_nn = np.empty(m)
        for i in range(p):
            x_nn[i] = min(max(z[2 * i] / pvec[4, i], -1.0), 1.0)
            x_nn[p + i] = min(max(z[2 * i + 1] / pvec[5, i], -1.0), 1.0)
            x_nn[2 * p + i] = min(max(xi[2 * i + 1] / pvec[6, i], -1.0), 1.0)
        fill = phys[8]
        x_nn[3 * p] = min(max(2.0 * fill - 1.0, -1.0), 1.0) if math.isfinite(fill) else 0.0
        x_nn[3 * p + 1] = 1.0
    else:
        x_nn = xi
    phi = np.empty(h)
    for j in range(h):
        acc = 0.0
        for i in range(m):
            acc += v_in[j, i] * x_nn[i]
        phi[j] = math.tanh(0.5 * acc)
    nn = np.zeros(p)
    if use_nn:
        for i in range(p):
            acc = 0.0
            for j in range(h):
                acc += w[0, j, i] * phi[j]
            # physical units: W^T phi is an acceleration, g^-1 makes it a force
            nn[i] = acc * ginv[i] if physical else acc
    # Integral sliding surface (eq. 25, Pi = H = I)
    surface = diag[1]
    for i in range(n):
        surface[i] = z[i] - z0[i] - s_int[i]
    # Xi1^T S (Xi1 = B g) and Xi2 D_hat (Xi2 = pinv(Xi1) = g^-1 B^T)
    s_proj = np.empty(p)
    dist_force = np.empty(p)
    s_abs_sum = 0.0
    for i in range(p):
        # the adaptation drive: Xi1^T S as printed, or S_rate itself (physical units)
        s_proj[i] = surface[2 * i + 1] if physical else surface[2 * i + 1] / ginv[i]
        dist_force[i] = d_hat[2 * i + 1] * ginv[i]
        s_abs_sum += abs(s_proj[i])
    # Sliding-mode part (eq. 26) with the boundary layer of Remark 4.3
    u_s = np.empty(p)
    no_filter = first or switching_filter_s <= 0.0
    blend = 1.0 if no_filter else 1.0 - math.exp(-dt / switching_filter_s)
    for i in range(p):
        sgn = (2.0 / math.pi) * math.atan(s_proj[i] / pvec[0, i])
        r = rhat[0, i] if per_channel else rhat[0, 0]
        if physical:
            r *= ginv[i]  # R_hat is an acceleration: the force it stands for
        if not use_switching:
            r = 0.0
        # Remark 4.3: optional first-order low-pass on the switching term, so that it
        # does not ask for more bandwidth than the actuators have
        switching_filtered[i] += blend * (r * sgn - switching_filtered[i])
        if structured_ks:
            damping = pvec[1, i] * ginv[i] * surface[2 * i + 1]
        else:
            damping = 0.0
            for k in range(n):
                damping += ks_matrix[i, k] * surface[k]
        u_s[i] = -nn[i] - switching_filtered[i] - dist_force[i] - damping
    # Adaptive PI nominal (eq. 35-39): u_o = -s0 Theta e_z (+ known dynamics)
    e_z = np.empty(p)
    for i in range(p):
        acc = 0.0
        for k in range(n):
            acc += r1[i, k] * z[k] + r2[i, k] * z_int[k]
        e_z[i] = acc
    u_o = np.empty(p)
    for i in range(p):
        acc = 0.0
        for k in range(p):
            acc += theta[0, i, k] * e_z[k]
        fb = -s0 * acc
        if mass_scaled:
            fb *= ginv[i]
        u_o[i] = fb - ginv[i] * fz[i] if feedforward else fb
    # Total (eq. 43), then the limits of what the vehicle can produce
    for i in range(p):
        u_out[i] = u_s[i] + u_o[i]
        if not math.isfinite(u_out[i]):
            return 2
        saturated[i] = 0.0
    if par.force_limited:
        # vertical first, then the horizontal magnitude (as force_to_attitude_thrust)
        thrust_max = par.thrust_max_n
        vertical = min(max(u_out[2], max(par.thrust_min_n, 1e-6)), thrust_max)
        if vertical != u_out[2]:
            saturated[2] = 1.0
            u_out[2] = vertical
        horizontal = math.sqrt(u_out[0] * u_out[0] + u_out[1] * u_out[1])
        h_max = min(
            vertical * par.tan_tilt_max,
            math.sqrt(max(thrust_max * thrust_max - vertical * vertical, 0.0)),
        )
        if horizontal > h_max:
            scale = h_max / horizontal
            u_out[0] *= scale
            u_out[1] *= scale
            saturated[0] = 1.0
            saturated[1] = 1.0
    if par.torque_limited and p == 6:
        bounds = (par.torque_max_x_nm, par.torque_max_y_nm, par.torque_max_z_nm)
        for i in range(3, 6):
            bound = bounds[i - 3]
            clamped = min(max(u_out[i], -bound), bound)
            if clamped != u_out[i]:
                saturated[i] = 1.0
                u_out[i] = clamped

    # Derivatives for the next interval (the input u is held over it)
    for i in range(p):
        d_zeta[2 * i] = z[2 * i + 1]
        d_zeta[2 * i + 1] = fz[i] + (u_out[i] + nn[i]) / ginv[i]
        d_sint[2 * i] = z[2 * i + 1]
        # the nominal part actually applied (= u_o unless a limit bit): anti-windup
        d_sint[2 * i + 1] = fz[i] + (u_out[i] - u_s[i]) / ginv[i]
    for i in range(n):
        z_prev[i] = z[i]
    for j in range(h):
        for i in range(p):
            w[1, j, i] = gamma_n[j] * (phi[j] * s_proj[i] - n1 * w[0, j, i]) if use_nn else 0.0
    # e_z in the Theta law relative to its scale (1: as printed)
    e_scaled_sq = 0.0
    for i in range(p):
        e_scaled = e_z[i] / pvec[7, i]
        e_scaled_sq += e_scaled * e_scaled
    for i in range(p):
        if not use_switching:
            rhat[1, i] = 0.0
        elif per_channel:
            rhat[1, i] = alpha_o * (abs(s_proj[i]) - lambda_b * rhat[0, i])
        else:
            rhat[1, i] = alpha_o * (s_abs_sum - lambda_b * rhat[0, 0]) if i == 0 else 0.0
        # no gain growth on a clamped channel (it cannot use more gain), nor from an
        # error the applied input did not produce (the attitude loop behind the command)
        stopped = saturated[i] > 0.5 or theta_held[i] > 0.5
        theta_held[i] = 0.0
        growth = 0.0 if stopped else s0 * e_scaled_sq
        if adaptation_per_channel and not stopped:
            e_scaled = e_z[i] / pvec[7, i]
            growth = s0 * e_scaled * e_scaled
        for k in range(p):
            if adaptive_pi:
                leak = s1 * (theta[0, i, k] - theta0[i, k])
                theta[1, i, k] = pvec[2, i] * (growth * k1[i, k] - leak)
            else:
                theta[1, i, k] = 0.0

    for i in range(p):
        diag[2, i] = nn[i]
        diag[3, i] = dist_force[i]
        diag[4, i] = u_s[i]
        diag[5, i] = u_o[i]
        diag[6, i] = s_proj[i]
        diag[7, i] = e_z[i]
        diag[8, i] = switching_filtered[i]
    for i in range(m):
        diag[9, i] = x_nn[i]
    return 0
