"""Pair kernels of the isothermal model (paper Eqs. 56-60).

Conventions: x_ij = x_i - x_j, v_ij = v_i - v_j, r = |x_ij|,
omega_ij = F(r) x_ij with F = -W'(r)/r >= 0 (Eqs. 13, 41).
Rows [0, n_owned) are owned; j may be a ghost row (read only). Each owned
pair appears once in the half list and its contributions go to both rows
(Newton's third law), so total momentum is conserved to round-off.
"""
import math

import numpy as np
from numba import njit


@njit(cache=True)
def compute_rates(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                  rc, cw, mass, visc_a, visc_ab, acc, drhodt, gradv):
    """One fused pass: acceleration, continuity rate and SPH velocity gradient.

    x, v         [L], [L/T]    positions and (predicted) velocities, all rows
    rho          [M L^-D]      densities, all rows
    stress_rho2  (n, D, D)     Pi_i / rho_i^2, the pressure tensor of Eq. 57 over rho^2
    mass         [M]           particle mass m
    visc_a, visc_ab            friction coefficients a and a*b of PHYSICS.md sec. 4
    Outputs, owned rows only:
      acc[i]    = sum_j m (S_i + S_j).omega_ij
                  - sum_j m F/(rho_i rho_j) [a v_ij + a b (e.v_ij) e]          [L T^-2]
      drhodt[i] = -rho_i sum_j (m/rho_j) v_ij.omega_ij                         [M L^-D T^-1]
      gradv[i]  = (m/rho_i) sum_j omega_ij (x) v_ij = SPH grad v, (a,b) = d_a v_b  [T^-1]
    """
    dim = x.shape[1]
    rc2 = rc * rc
    f0 = 12.0 * cw / rc2
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        for a in range(dim):
            acc[i, a] = 0.0
            for b in range(dim):
                gradv[i, a, b] = 0.0
        drhodt[i] = 0.0
    dx = np.empty(dim)
    dv = np.empty(dim)
    ai = np.empty(dim)
    gi = np.empty((dim, dim))
    for i in range(n_owned):
        rhoi = rho[i]
        for a in range(dim):
            ai[a] = 0.0
            for b in range(dim):
                gi[a, b] = 0.0
        drhoi = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                dx[a] = x[i, a] - x[j, a]
                r2 += dx[a] * dx[a]
            if r2 >= rc2 or r2 == 0.0:
                continue
            omq = 1.0 - math.sqrt(r2) * inv_rc
            F = f0 * omq * omq
            vr = 0.0
            for a in range(dim):
                dv[a] = v[i, a] - v[j, a]
                vr += dv[a] * dx[a]
            rhoj = rho[j]
            mF = mass * F
            fvisc = mF / (rhoi * rhoj)
            fe = visc_ab * vr / r2
            owned_j = j < n_owned
            drhoi -= mF * vr * rhoi / rhoj
            if owned_j:
                drhodt[j] -= mF * vr * rhoj / rhoi
            for a in range(dim):
                s = 0.0
                for b in range(dim):
                    s += (stress_rho2[i, a, b] + stress_rho2[j, a, b]) * dx[b]
                    g = F * dx[a] * dv[b]
                    gi[a, b] += g
                    if owned_j:
                        gradv[j, a, b] += g
                f = mF * s - fvisc * (visc_a * dv[a] + fe * dx[a])
                ai[a] += f
                if owned_j:
                    acc[j, a] -= f
        drhodt[i] += drhoi
        for a in range(dim):
            acc[i, a] += ai[a]
            for b in range(dim):
                gradv[i, a, b] += gi[a, b]
    for i in range(n_owned):
        d_inv = mass / rho[i]
        for a in range(dim):
            for b in range(dim):
                gradv[i, a, b] *= d_inv


@njit(cache=True)
def compute_density_sum(x, n_owned, nbr_start, nbr_rows, rc, cw, mass, rho):
    """Summation density (Eq. 1): rho_i = m (W(0) + sum_j W(r_ij)) for owned rows."""
    dim = x.shape[1]
    rc2 = rc * rc
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        rho[i] = mass * cw
    for i in range(n_owned):
        s = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                d = x[i, a] - x[j, a]
                r2 += d * d
            if r2 >= rc2:
                continue
            q = math.sqrt(r2) * inv_rc
            omq = 1.0 - q
            w = mass * cw * (1.0 + 3.0 * q) * omq * omq * omq
            s += w
            if j < n_owned:
                rho[j] += w
        rho[i] += s


@njit(cache=True)
def compute_stress_rho2(rho, Q, n_rows, pressure_coef, pressure_const, polymer_coef, out):
    """out_i = Pi_i / rho_i^2 with Pi_i = (c_s^2 rho_i + C3) 1 - C4 Q_i Q_i (Eq. 60).

    pressure_coef = c_s^2 (= C5), pressure_const = C3 (osmotic kB T0 n0),
    polymer_coef = C4.
    """
    dim = Q.shape[1]
    for i in range(n_rows):
        inv2 = 1.0 / (rho[i] * rho[i])
        p = pressure_coef * rho[i] + pressure_const
        for a in range(dim):
            for b in range(dim):
                out[i, a, b] = -polymer_coef * Q[i, a] * Q[i, b] * inv2
            out[i, a, a] += p * inv2
