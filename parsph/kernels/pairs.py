"""Pair kernels of the isothermal model (paper Eqs. 56-60).

kernel_id selects the smoothing function (see kernels/sph.py): 0 Lucy (Eq. 58),
1 Wendland C2; F(r) = f_prefactor c_w (1 - q)^2 [(1 - q) for Wendland] / rc^2.

Conventions: x_ij = x_i - x_j, v_ij = v_i - v_j, r = |x_ij|,
omega_ij = F(r) x_ij with F = -W'(r)/r >= 0 (Eqs. 13, 41).
Rows [0, n_owned) are owned; j may be a ghost row (read only). Each owned
pair appears once in the half list and its contributions go to both rows
(Newton's third law), so total momentum is conserved to round-off.
"""
import math

import numpy as np
from numba import njit

from .sph import f_prefactor, pair_f, w_of_q

# error_model="numpy": no zero-division checks in the hot loops (IEEE results are otherwise identical)


@njit(cache=True, error_model="numpy")
def compute_rates(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                  rc, cw, kernel_id, mass, visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric):
    """One fused pass: acceleration, continuity rate, SPH velocity gradient and pair virials.

    The reference form for any D; the 2D pass (pair_pass_2d) and compute_rates_3d are its fast
    copies for the step, and this one also serves the observables (the virials).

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
      virial_cons, virial_fric (D, D): sum over pairs of x_ij,a f_ij,b for the conservative
        (pressure + polymer) and the friction part of f_ij = m * (pair acceleration of i),
        owned pairs once, pairs with a ghost half (they appear from both sides) [M L^2 T^-2];
        divided by the volume they are the pair parts of the pressure tensor.
    """
    dim = x.shape[1]
    virial_cons[:, :] = 0.0
    virial_fric[:, :] = 0.0
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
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
            F = pair_f(r2, inv_rc, f0, kernel_id)
            vr = 0.0
            for a in range(dim):
                dv[a] = v[i, a] - v[j, a]
                vr += dv[a] * dx[a]
            rhoj = rho[j]
            mF = mass * F
            fvisc = mF / (rhoi * rhoj)
            fe = visc_ab * vr / r2
            owned_j = j < n_owned
            weight = mass if owned_j else 0.5 * mass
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
                f_cons = mF * s
                f_fric = -fvisc * (visc_a * dv[a] + fe * dx[a])
                f = f_cons + f_fric
                ai[a] += f
                if owned_j:
                    acc[j, a] -= f
                for c in range(dim):
                    virial_cons[c, a] += weight * dx[c] * f_cons
                    virial_fric[c, a] += weight * dx[c] * f_fric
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


@njit(cache=True, error_model="numpy")
def compute_density_sum(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho):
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
            w = mass * w_of_q(math.sqrt(r2) * inv_rc, cw, kernel_id)
            s += w
            if j < n_owned:
                rho[j] += w
        rho[i] += s


@njit(cache=True, error_model="numpy")
def compute_stress_rho2(rho, aux, n_rows, pressure_coef, pressure_const, polymer_coef, tau_mean, out):
    """out_i = Pi_i / rho_i^2 with Pi_i = (c_s^2 rho_i + C3) 1 - C4 (tau_i - tau_mean) (Eq. 60), isothermal.

    tau_i = aux[i, :D*D] = (1/K) sum_alpha f(Q_alpha) Q_alpha Q_alpha [L0^2] (Hookean K = 1: Q_i Q_i).
    pressure_coef = c_s^2 (= C5), pressure_const = C3 (osmotic kB T0 n0) minus any pressure offset,
    polymer_coef = C4; tau_mean (D*D): zeros, or the box mean of tau when the mean stress is taken
    out of the momentum equation (sph.subtract_mean_stress; pressure_const is then -c_s^2 <rho>).
    """
    dim = out.shape[1]
    for i in range(n_rows):
        inv2 = 1.0 / (rho[i] * rho[i])
        p = pressure_coef * rho[i] + pressure_const
        for a in range(dim):
            for b in range(dim):
                out[i, a, b] = -polymer_coef * (aux[i, a * dim + b] - tau_mean[a * dim + b]) * inv2
            out[i, a, a] += p * inv2


@njit(cache=True, error_model="numpy")
def compute_stress_rho2_full(rho, aux, n_rows, pressure_coef, ideal, pressure_offset, osmotic_coef, polymer_coef,
                             particle_density, out, theta, nhat, chem):
    """Per-row quantities of the full model (Eqs. 16, 46, 50) for rows [0, n_rows), owned and ghost.

    aux[i] = [tau (D*D) | theta | N^d | phi] as filled by the owner (state.py).
      theta_i = T_i/T0;  nhat_i = n_i^d/n0 = N_i^d rho_i (N^d in units of N0 = n0 m/rho0) when
      particle_density (Eq. 50), else 1 (Eq. 60, the paper's constant n0);
      P_i = c_s^2 rho_i theta_i^[ideal] - pressure_offset + C3 theta_i nhat_i  (solvent + osmotic, Eq. 16)
      out_i = Pi_i/rho_i^2,  Pi_i = P_i 1 - C4 nhat_i tau_i                      (Eq. 50 / Eq. 32 with N^d/K)
      chem_i = mu_i^d/(kB T_i) = ln nhat_i + phi_i                                (Eq. 46, up to a constant)
    pressure_coef = c_s^2 = R T0 [v0^2], osmotic_coef = C3, polymer_coef = C4 (0 and 0 for passive dumbbells).
    """
    dim = out.shape[1]
    d2 = dim * dim
    for i in range(n_rows):
        th = aux[i, d2]
        nh = aux[i, d2 + 1] * rho[i] if particle_density else 1.0
        theta[i] = th
        nhat[i] = nh
        chem[i] = math.log(nh) + aux[i, d2 + 2]
        inv2 = 1.0 / (rho[i] * rho[i])
        solvent = pressure_coef * rho[i] * th if ideal else pressure_coef * rho[i]
        p = solvent - pressure_offset + osmotic_coef * th * nh
        cn = polymer_coef * nh
        for a in range(dim):
            for b in range(dim):
                out[i, a, b] = -cn * aux[i, a * dim + b] * inv2
            out[i, a, a] += p * inv2


# --- the 2D step: compute_rates specialised to D = 2 -------------------------------------
# The same pair terms, faster (results equal to round-off):
# - the inputs of rows [0, n_rows) (owned + ghost) are packed into rows_in (>= n_rows, 8) =
#   [x, y, v_x, v_y, rho, S_xx, S_xy, S_yy] and the Newton's-third-law sums go to rows_out
#   (>= n_owned, 8): a neighbour costs one cache line to read and one to update;
# - the list entries within rc are first compacted without a branch (the cut-off test is
#   unpredictable once particles are disordered), then the pair terms run over them.
# Together about 30 % faster than the plain form at 4e4 particles (measured side by side).
# A step is pack_rows_2d + pair_pass_2d + finish_rates_2d (Simulation._rates_2d); a parallel
# step makes the first two in two parts, owned entries and then ghost entries, with bitwise
# the result of one pass.


@njit(cache=True, error_model="numpy")
def pack_rows_2d(x, v, rho, stress_rho2, r_begin, r_end, rows_in):
    """rows_in[r] = [x, y, v_x, v_y, rho, S_xx, S_xy, S_yy] of rows r in [r_begin, r_end)."""
    for r in range(r_begin, r_end):
        rows_in[r, 0] = x[r, 0]
        rows_in[r, 1] = x[r, 1]
        rows_in[r, 2] = v[r, 0]
        rows_in[r, 3] = v[r, 1]
        rows_in[r, 4] = rho[r]
        rows_in[r, 5] = stress_rho2[r, 0, 0]
        rows_in[r, 6] = stress_rho2[r, 0, 1]
        rows_in[r, 7] = stress_rho2[r, 1, 1]


@njit(cache=True, error_model="numpy")
def pair_pass_2d(P, O, S, nbr_rows, begin, end, n_owned, resume, rc, cw, kernel_id, mass, visc_a, visc_ab,
                 max_row_length):
    """The 2D pair terms of the list entries [begin[i], end[i]) of every owned row i.

    P: packed rows (pack_rows_2d) of every row the entries name. O[j]: the
    Newton's-third-law sums that other rows give owned row j; S[i]: row i's own
    running sums. resume = False zeroes both first; resume = True continues
    them. A row's sums run over its entries in list order whatever the split,
    and only owned neighbours (j < n_owned) write to O, so splitting every row
    into its owned entries and then its ghost entries (the list keeps them in
    that order) gives bitwise the result of one pass: the parallel step computes
    the owned part while the halo is still in flight.
    Columns of O and S: [a_x, a_y, drho/dt, sum F dx_a dv_b (00, 01, 10, 11)].
    """
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    if not resume:
        for i in range(n_owned):
            for c in range(8):
                O[i, c] = 0.0
                S[i, c] = 0.0
    # scratch for the entries of one row that lie within rc
    near_row = np.empty(max_row_length, np.int64)
    near_dx0 = np.empty(max_row_length)
    near_dx1 = np.empty(max_row_length)
    near_r2 = np.empty(max_row_length)
    for i in range(n_owned):
        if begin[i] == end[i]:
            continue
        xi0 = P[i, 0]
        xi1 = P[i, 1]
        m = 0
        for k in range(begin[i], end[i]):
            j = nbr_rows[k]
            dx0 = xi0 - P[j, 0]
            dx1 = xi1 - P[j, 1]
            r2 = dx0 * dx0 + dx1 * dx1
            near_row[m] = j
            near_dx0[m] = dx0
            near_dx1[m] = dx1
            near_r2[m] = r2
            m += 1 if (r2 < rc2 and r2 > 0.0) else 0  # branch-free compaction
        vi0 = P[i, 2]
        vi1 = P[i, 3]
        rhoi = P[i, 4]
        inv_rhoi = 1.0 / rhoi
        sxx = P[i, 5]
        sxy = P[i, 6]
        syy = P[i, 7]
        a0 = S[i, 0]
        a1 = S[i, 1]
        dri = S[i, 2]
        g00 = S[i, 3]
        g01 = S[i, 4]
        g10 = S[i, 5]
        g11 = S[i, 6]
        for q in range(m):
            j = near_row[q]
            dx0 = near_dx0[q]
            dx1 = near_dx1[q]
            r2 = near_r2[q]
            F = pair_f(r2, inv_rc, f0, kernel_id)
            dv0 = vi0 - P[j, 2]
            dv1 = vi1 - P[j, 3]
            vr = dv0 * dx0 + dv1 * dx1
            rhoj = P[j, 4]
            inv_rhoj = 1.0 / rhoj
            mF = mass * F
            cv = mF * inv_rhoi * inv_rhoj
            fe = visc_ab * vr / r2
            txx = sxx + P[j, 5]
            txy = sxy + P[j, 6]
            tyy = syy + P[j, 7]
            f0x = mF * (txx * dx0 + txy * dx1) - cv * (visc_a * dv0 + fe * dx0)
            f1y = mF * (txy * dx0 + tyy * dx1) - cv * (visc_a * dv1 + fe * dx1)
            t = mF * vr
            h00 = F * dx0 * dv0
            h01 = F * dx0 * dv1
            h10 = F * dx1 * dv0
            h11 = F * dx1 * dv1
            a0 += f0x
            a1 += f1y
            dri -= t * rhoi * inv_rhoj
            g00 += h00
            g01 += h01
            g10 += h10
            g11 += h11
            if j < n_owned:
                O[j, 0] -= f0x
                O[j, 1] -= f1y
                O[j, 2] -= t * rhoj * inv_rhoi
                O[j, 3] += h00
                O[j, 4] += h01
                O[j, 5] += h10
                O[j, 6] += h11
        S[i, 0] = a0
        S[i, 1] = a1
        S[i, 2] = dri
        S[i, 3] = g00
        S[i, 4] = g01
        S[i, 5] = g10
        S[i, 6] = g11


@njit(cache=True, error_model="numpy")
def finish_rates_2d(O, S, rho, mass, n_owned, acc, drhodt, gradv):
    """acc, drho/dt and grad v of the owned rows from the pair sums of pair_pass_2d (O + S)."""
    for i in range(n_owned):
        d_inv = mass / rho[i]
        acc[i, 0] = O[i, 0] + S[i, 0]
        acc[i, 1] = O[i, 1] + S[i, 1]
        drhodt[i] = O[i, 2] + S[i, 2]
        gradv[i, 0, 0] = (O[i, 3] + S[i, 3]) * d_inv
        gradv[i, 0, 1] = (O[i, 4] + S[i, 4]) * d_inv
        gradv[i, 1, 0] = (O[i, 5] + S[i, 5]) * d_inv
        gradv[i, 1, 1] = (O[i, 6] + S[i, 6]) * d_inv


@njit(cache=True, error_model="numpy")
def compute_rates_3d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                     rc, cw, kernel_id, mass, visc_a, visc_ab, acc, drhodt, gradv):
    """compute_rates specialised to D = 3 with scalar locals."""
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        drhodt[i] = 0.0
        for a in range(3):
            acc[i, a] = 0.0
            for b in range(3):
                gradv[i, a, b] = 0.0
    g = np.zeros((3, 3))  # gradient sums of row i (allocated once)
    for i in range(n_owned):
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        vi0 = v[i, 0]
        vi1 = v[i, 1]
        vi2 = v[i, 2]
        rhoi = rho[i]
        inv_rhoi = 1.0 / rhoi
        sxx = stress_rho2[i, 0, 0]
        sxy = stress_rho2[i, 0, 1]
        sxz = stress_rho2[i, 0, 2]
        syy = stress_rho2[i, 1, 1]
        syz = stress_rho2[i, 1, 2]
        szz = stress_rho2[i, 2, 2]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        dri = 0.0
        g[:, :] = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            dx0 = xi0 - x[j, 0]
            dx1 = xi1 - x[j, 1]
            dx2 = xi2 - x[j, 2]
            r2 = dx0 * dx0 + dx1 * dx1 + dx2 * dx2
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            dv0 = vi0 - v[j, 0]
            dv1 = vi1 - v[j, 1]
            dv2 = vi2 - v[j, 2]
            vr = dv0 * dx0 + dv1 * dx1 + dv2 * dx2
            rhoj = rho[j]
            inv_rhoj = 1.0 / rhoj
            mF = mass * F
            cv = mF * inv_rhoi * inv_rhoj
            fe = visc_ab * vr / r2
            txx = sxx + stress_rho2[j, 0, 0]
            txy = sxy + stress_rho2[j, 0, 1]
            txz = sxz + stress_rho2[j, 0, 2]
            tyy = syy + stress_rho2[j, 1, 1]
            tyz = syz + stress_rho2[j, 1, 2]
            tzz = szz + stress_rho2[j, 2, 2]
            f0x = mF * (txx * dx0 + txy * dx1 + txz * dx2) - cv * (visc_a * dv0 + fe * dx0)
            f1y = mF * (txy * dx0 + tyy * dx1 + tyz * dx2) - cv * (visc_a * dv1 + fe * dx1)
            f2z = mF * (txz * dx0 + tyz * dx1 + tzz * dx2) - cv * (visc_a * dv2 + fe * dx2)
            t = mF * vr
            a0 += f0x
            a1 += f1y
            a2 += f2z
            dri -= t * rhoi * inv_rhoj
            owned_j = j < n_owned
            if owned_j:
                acc[j, 0] -= f0x
                acc[j, 1] -= f1y
                acc[j, 2] -= f2z
                drhodt[j] -= t * rhoj * inv_rhoi
            Fd0 = F * dx0
            Fd1 = F * dx1
            Fd2 = F * dx2
            g[0, 0] += Fd0 * dv0
            g[0, 1] += Fd0 * dv1
            g[0, 2] += Fd0 * dv2
            g[1, 0] += Fd1 * dv0
            g[1, 1] += Fd1 * dv1
            g[1, 2] += Fd1 * dv2
            g[2, 0] += Fd2 * dv0
            g[2, 1] += Fd2 * dv1
            g[2, 2] += Fd2 * dv2
            if owned_j:
                gradv[j, 0, 0] += Fd0 * dv0
                gradv[j, 0, 1] += Fd0 * dv1
                gradv[j, 0, 2] += Fd0 * dv2
                gradv[j, 1, 0] += Fd1 * dv0
                gradv[j, 1, 1] += Fd1 * dv1
                gradv[j, 1, 2] += Fd1 * dv2
                gradv[j, 2, 0] += Fd2 * dv0
                gradv[j, 2, 1] += Fd2 * dv1
                gradv[j, 2, 2] += Fd2 * dv2
        acc[i, 0] += a0
        acc[i, 1] += a1
        acc[i, 2] += a2
        drhodt[i] += dri
        for a in range(3):
            for b in range(3):
                gradv[i, a, b] += g[a, b]
    for i in range(n_owned):
        d_inv = mass / rho[i]
        for a in range(3):
            for b in range(3):
                gradv[i, a, b] *= d_inv


@njit(cache=True, error_model="numpy")
def compute_concentration_gradient(x, rho, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """grad C_i = sum_j V_j grad W(r_ij) = -sum_j (m/rho_j) F_ij x_ij for owned rows [L^-1].

    C_i = sum_j V_j W_ij is 1 for an ideal arrangement; its gradient points to
    where particles crowd (used by particle shifting).
    """
    dim = x.shape[1]
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        for a in range(dim):
            out[i, a] = 0.0
    for i in range(n_owned):
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                d = x[i, a] - x[j, a]
                r2 += d * d
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            vj = mass / rho[j]
            vi = mass / rho[i]
            for a in range(dim):
                d = x[i, a] - x[j, a]
                out[i, a] -= vj * F * d
                if j < n_owned:
                    out[j, a] += vi * F * d


# --- gather kernels (deterministic mode) ------------------------------------------------
# Over a full list whose rows are sorted by gid (cells.build_full_list_sorted +
# cells.sort_rows_by_gid): each owned row i sums only its own pair terms, in list
# order, and writes nothing to other rows. The result of row i then depends only on
# the ordered values of its neighbours, the same on any number of ranks and for any
# storage order. Each pair is evaluated from both sides (twice the pair work of the
# half list); the momentum pair term is written so that the term of (j, i) is the
# exact negative of that of (i, j): differences x_i - x_j, v_i - v_j, sums S_i + S_j,
# products symmetric in i and j (1/rho_i * 1/rho_j).


@njit(cache=True, error_model="numpy")
def compute_rates_gather(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                         rc, cw, kernel_id, mass, visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric):
    """compute_rates in gather form over a full list: the same physics, inputs and outputs.

    acc[i], drhodt[i], gradv[i] accumulate only the terms of row i, in list order:
      acc[i]    = sum_j f_ij,  f_ij = m F (S_i + S_j).x_ij - m F (1/rho_i)(1/rho_j) [a v_ij + a b (e.v_ij) e]
                  with f_ji = -f_ij exactly (bitwise), so total momentum is conserved to round-off;
      drhodt[i] = -rho_i sum_j (m F v_ij.x_ij) (1/rho_j);
      gradv[i]  = (m/rho_i) sum_j F x_ij (x) v_ij.
    virial_cons, virial_fric: every listed pair (i, j) within rc with weight 0.5 m (each
    pair is seen from both sides, on this or another rank); summed over rows in storage
    order, so (unlike the per-row rates) they are equal to round-off, not bitwise,
    across decompositions. Pass virial_cons and virial_fric of shape (0, 0) to skip them
    (the step: they cost ~25 % of the kernel); acc, drhodt, gradv are the same either way.
    D = 2 and D = 3 run specialised paths with scalar locals (bit-identical to the generic one).
    """
    if x.shape[1] == 2:
        _rates_gather_2d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                         visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric)
    elif x.shape[1] == 3:
        _rates_gather_3d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                         visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric)
    else:
        _rates_gather_nd(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                         visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric)


@njit(cache=True, error_model="numpy")
def _rates_gather_nd(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                     rc, cw, kernel_id, mass, visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric):
    """compute_rates_gather for any D (the reference form; _rates_gather_2d is its fast copy)."""
    dim = x.shape[1]
    with_virials = virial_cons.shape[0] > 0 and virial_fric.shape[0] > 0
    if with_virials:
        virial_cons[:, :] = 0.0
        virial_fric[:, :] = 0.0
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    half_m = 0.5 * mass
    dx = np.empty(dim)
    dv = np.empty(dim)
    ai = np.empty(dim)
    gi = np.empty((dim, dim))
    vc = np.empty((dim, dim))
    vf = np.empty((dim, dim))
    for i in range(n_owned):
        inv_rhoi = 1.0 / rho[i]
        for a in range(dim):
            ai[a] = 0.0
            for b in range(dim):
                gi[a, b] = 0.0
                vc[a, b] = 0.0
                vf[a, b] = 0.0
        dri = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                dx[a] = x[i, a] - x[j, a]
                r2 += dx[a] * dx[a]
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            vr = 0.0
            for a in range(dim):
                dv[a] = v[i, a] - v[j, a]
                vr += dv[a] * dx[a]
            inv_rhoj = 1.0 / rho[j]
            mF = mass * F
            cv = mF * (inv_rhoi * inv_rhoj)
            fe = visc_ab * vr / r2
            dri += mF * vr * inv_rhoj
            for a in range(dim):
                s = 0.0
                for b in range(dim):
                    s += (stress_rho2[i, a, b] + stress_rho2[j, a, b]) * dx[b]
                    gi[a, b] += F * dx[a] * dv[b]
                f_cons = mF * s
                f_fric = -(cv * (visc_a * dv[a] + fe * dx[a]))
                ai[a] += f_cons + f_fric
                if with_virials:
                    for c in range(dim):
                        vc[c, a] += dx[c] * f_cons
                        vf[c, a] += dx[c] * f_fric
        drhodt[i] = -(rho[i] * dri)
        d_inv = mass * inv_rhoi
        for a in range(dim):
            acc[i, a] = ai[a]
            for b in range(dim):
                gradv[i, a, b] = gi[a, b] * d_inv
                if with_virials:
                    virial_cons[a, b] += half_m * vc[a, b]
                    virial_fric[a, b] += half_m * vf[a, b]


@njit(cache=True, error_model="numpy")
def _rates_gather_2d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                     rc, cw, kernel_id, mass, visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric):
    """compute_rates_gather for D = 2: scalar locals; the entries within rc are first
    compacted without a branch (as in pair_pass_2d), then the pair terms run over them.
    The same arithmetic in the same order as _rates_gather_nd: bit-identical results.
    The body is inlined twice with a constant flag, so the step (no virials) does not
    pay for them (they cost ~25 % of the kernel, measured)."""
    if virial_cons.shape[0] > 0 and virial_fric.shape[0] > 0:
        _rates_gather_2d_body(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                              visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric, True)
    else:
        _rates_gather_2d_body(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                              visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric, False)


@njit(inline="always", error_model="numpy")
def _rates_gather_2d_body(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                          visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric, with_virials):
    if with_virials:
        virial_cons[:, :] = 0.0
        virial_fric[:, :] = 0.0
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    half_m = 0.5 * mass
    longest = 0
    for i in range(n_owned):
        m = nbr_start[i + 1] - nbr_start[i]
        if m > longest:
            longest = m
    near_row = np.empty(longest, np.int64)
    near_dx0 = np.empty(longest)
    near_dx1 = np.empty(longest)
    near_r2 = np.empty(longest)
    for i in range(n_owned):
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        m = 0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            dx0 = xi0 - x[j, 0]
            dx1 = xi1 - x[j, 1]
            r2 = dx0 * dx0 + dx1 * dx1
            near_row[m] = j
            near_dx0[m] = dx0
            near_dx1[m] = dx1
            near_r2[m] = r2
            m += 1 if (r2 < rc2 and r2 > 0.0) else 0  # branch-free compaction, list order kept
        vi0 = v[i, 0]
        vi1 = v[i, 1]
        inv_rhoi = 1.0 / rho[i]
        sxx = stress_rho2[i, 0, 0]
        sxy = stress_rho2[i, 0, 1]
        syx = stress_rho2[i, 1, 0]
        syy = stress_rho2[i, 1, 1]
        a0 = 0.0
        a1 = 0.0
        dri = 0.0
        g00 = 0.0
        g01 = 0.0
        g10 = 0.0
        g11 = 0.0
        c00 = 0.0
        c01 = 0.0
        c10 = 0.0
        c11 = 0.0
        e00 = 0.0
        e01 = 0.0
        e10 = 0.0
        e11 = 0.0
        for q in range(m):
            j = near_row[q]
            dx0 = near_dx0[q]
            dx1 = near_dx1[q]
            r2 = near_r2[q]
            F = pair_f(r2, inv_rc, f0, kernel_id)
            dv0 = vi0 - v[j, 0]
            dv1 = vi1 - v[j, 1]
            vr = dv0 * dx0 + dv1 * dx1
            inv_rhoj = 1.0 / rho[j]
            mF = mass * F
            cv = mF * (inv_rhoi * inv_rhoj)
            fe = visc_ab * vr / r2
            txx = sxx + stress_rho2[j, 0, 0]
            txy = sxy + stress_rho2[j, 0, 1]
            tyx = syx + stress_rho2[j, 1, 0]
            tyy = syy + stress_rho2[j, 1, 1]
            fc0 = mF * (txx * dx0 + txy * dx1)
            fc1 = mF * (tyx * dx0 + tyy * dx1)
            ff0 = -(cv * (visc_a * dv0 + fe * dx0))
            ff1 = -(cv * (visc_a * dv1 + fe * dx1))
            a0 += fc0 + ff0
            a1 += fc1 + ff1
            dri += mF * vr * inv_rhoj
            Fd0 = F * dx0
            Fd1 = F * dx1
            g00 += Fd0 * dv0
            g01 += Fd0 * dv1
            g10 += Fd1 * dv0
            g11 += Fd1 * dv1
            if with_virials:
                c00 += dx0 * fc0
                c01 += dx0 * fc1
                c10 += dx1 * fc0
                c11 += dx1 * fc1
                e00 += dx0 * ff0
                e01 += dx0 * ff1
                e10 += dx1 * ff0
                e11 += dx1 * ff1
        acc[i, 0] = a0
        acc[i, 1] = a1
        drhodt[i] = -(rho[i] * dri)
        d_inv = mass * inv_rhoi
        gradv[i, 0, 0] = g00 * d_inv
        gradv[i, 0, 1] = g01 * d_inv
        gradv[i, 1, 0] = g10 * d_inv
        gradv[i, 1, 1] = g11 * d_inv
        if with_virials:
            virial_cons[0, 0] += half_m * c00
            virial_cons[0, 1] += half_m * c01
            virial_cons[1, 0] += half_m * c10
            virial_cons[1, 1] += half_m * c11
            virial_fric[0, 0] += half_m * e00
            virial_fric[0, 1] += half_m * e01
            virial_fric[1, 0] += half_m * e10
            virial_fric[1, 1] += half_m * e11


@njit(cache=True, error_model="numpy")
def _rates_gather_3d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                     rc, cw, kernel_id, mass, visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric):
    """compute_rates_gather for D = 3 with scalar locals (as compute_rates_3d), the same
    arithmetic in the same order as _rates_gather_nd: bit-identical results."""
    if virial_cons.shape[0] > 0 and virial_fric.shape[0] > 0:
        _rates_gather_3d_body(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                              visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric, True)
    else:
        _rates_gather_3d_body(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                              visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric, False)


@njit(inline="always", error_model="numpy")
def _rates_gather_3d_body(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass,
                          visc_a, visc_ab, acc, drhodt, gradv, virial_cons, virial_fric, with_virials):
    if with_virials:
        virial_cons[:, :] = 0.0
        virial_fric[:, :] = 0.0
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    half_m = 0.5 * mass
    vc = np.zeros((3, 3))  # virial sums of row i (conservative, friction)
    vf = np.zeros((3, 3))
    for i in range(n_owned):
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        vi0 = v[i, 0]
        vi1 = v[i, 1]
        vi2 = v[i, 2]
        inv_rhoi = 1.0 / rho[i]
        s00 = stress_rho2[i, 0, 0]
        s01 = stress_rho2[i, 0, 1]
        s02 = stress_rho2[i, 0, 2]
        s10 = stress_rho2[i, 1, 0]
        s11 = stress_rho2[i, 1, 1]
        s12 = stress_rho2[i, 1, 2]
        s20 = stress_rho2[i, 2, 0]
        s21 = stress_rho2[i, 2, 1]
        s22 = stress_rho2[i, 2, 2]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        dri = 0.0
        g00 = 0.0
        g01 = 0.0
        g02 = 0.0
        g10 = 0.0
        g11 = 0.0
        g12 = 0.0
        g20 = 0.0
        g21 = 0.0
        g22 = 0.0
        if with_virials:
            vc[:, :] = 0.0
            vf[:, :] = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            dx0 = xi0 - x[j, 0]
            dx1 = xi1 - x[j, 1]
            dx2 = xi2 - x[j, 2]
            r2 = dx0 * dx0 + dx1 * dx1 + dx2 * dx2
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            dv0 = vi0 - v[j, 0]
            dv1 = vi1 - v[j, 1]
            dv2 = vi2 - v[j, 2]
            vr = dv0 * dx0 + dv1 * dx1 + dv2 * dx2
            inv_rhoj = 1.0 / rho[j]
            mF = mass * F
            cv = mF * (inv_rhoi * inv_rhoj)
            fe = visc_ab * vr / r2
            dri += mF * vr * inv_rhoj
            fc0 = mF * ((s00 + stress_rho2[j, 0, 0]) * dx0 + (s01 + stress_rho2[j, 0, 1]) * dx1
                        + (s02 + stress_rho2[j, 0, 2]) * dx2)
            fc1 = mF * ((s10 + stress_rho2[j, 1, 0]) * dx0 + (s11 + stress_rho2[j, 1, 1]) * dx1
                        + (s12 + stress_rho2[j, 1, 2]) * dx2)
            fc2 = mF * ((s20 + stress_rho2[j, 2, 0]) * dx0 + (s21 + stress_rho2[j, 2, 1]) * dx1
                        + (s22 + stress_rho2[j, 2, 2]) * dx2)
            ff0 = -(cv * (visc_a * dv0 + fe * dx0))
            ff1 = -(cv * (visc_a * dv1 + fe * dx1))
            ff2 = -(cv * (visc_a * dv2 + fe * dx2))
            a0 += fc0 + ff0
            a1 += fc1 + ff1
            a2 += fc2 + ff2
            Fd0 = F * dx0
            Fd1 = F * dx1
            Fd2 = F * dx2
            g00 += Fd0 * dv0
            g01 += Fd0 * dv1
            g02 += Fd0 * dv2
            g10 += Fd1 * dv0
            g11 += Fd1 * dv1
            g12 += Fd1 * dv2
            g20 += Fd2 * dv0
            g21 += Fd2 * dv1
            g22 += Fd2 * dv2
            if with_virials:
                vc[0, 0] += dx0 * fc0
                vc[0, 1] += dx0 * fc1
                vc[0, 2] += dx0 * fc2
                vc[1, 0] += dx1 * fc0
                vc[1, 1] += dx1 * fc1
                vc[1, 2] += dx1 * fc2
                vc[2, 0] += dx2 * fc0
                vc[2, 1] += dx2 * fc1
                vc[2, 2] += dx2 * fc2
                vf[0, 0] += dx0 * ff0
                vf[0, 1] += dx0 * ff1
                vf[0, 2] += dx0 * ff2
                vf[1, 0] += dx1 * ff0
                vf[1, 1] += dx1 * ff1
                vf[1, 2] += dx1 * ff2
                vf[2, 0] += dx2 * ff0
                vf[2, 1] += dx2 * ff1
                vf[2, 2] += dx2 * ff2
        acc[i, 0] = a0
        acc[i, 1] = a1
        acc[i, 2] = a2
        drhodt[i] = -(rho[i] * dri)
        d_inv = mass * inv_rhoi
        gradv[i, 0, 0] = g00 * d_inv
        gradv[i, 0, 1] = g01 * d_inv
        gradv[i, 0, 2] = g02 * d_inv
        gradv[i, 1, 0] = g10 * d_inv
        gradv[i, 1, 1] = g11 * d_inv
        gradv[i, 1, 2] = g12 * d_inv
        gradv[i, 2, 0] = g20 * d_inv
        gradv[i, 2, 1] = g21 * d_inv
        gradv[i, 2, 2] = g22 * d_inv
        if with_virials:
            for c in range(3):
                for a in range(3):
                    virial_cons[c, a] += half_m * vc[c, a]
                    virial_fric[c, a] += half_m * vf[c, a]


@njit(cache=True, error_model="numpy")
def compute_density_sum_gather(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho):
    """compute_density_sum in gather form: rho_i = m W(0) + sum_j m W(r_ij), self term first,
    then the full list of row i in order; only rho[i] of owned rows is written."""
    dim = x.shape[1]
    rc2 = rc * rc
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        s = mass * cw
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                d = x[i, a] - x[j, a]
                r2 += d * d
            if r2 >= rc2:
                continue
            s += mass * w_of_q(math.sqrt(r2) * inv_rc, cw, kernel_id)
        rho[i] = s


@njit(cache=True, error_model="numpy")
def compute_concentration_gradient_gather(x, rho, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """compute_concentration_gradient in gather form over a full list:
    out[i] = -sum_j (m/rho_j) F_ij x_ij, the terms of row i in list order [L^-1]."""
    dim = x.shape[1]
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        for a in range(dim):
            out[i, a] = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                d = x[i, a] - x[j, a]
                r2 += d * d
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            vjF = mass / rho[j] * F
            for a in range(dim):
                out[i, a] -= vjF * (x[i, a] - x[j, a])


@njit(cache=True, error_model="numpy")
def pack_laplacian_rows(x, rho, field, columns, n_rows, rows):
    """rows[i] = (x_i, 1/rho_i, field_i[columns]) for i < n_rows: one cache line per neighbour in
    the Laplacian pass instead of three arrays, and no division in it."""
    dim = x.shape[1]
    for i in range(n_rows):
        for a in range(dim):
            rows[i, a] = x[i, a]
        rows[i, dim] = 1.0 / rho[i]
        for c in range(columns.shape[0]):
            rows[i, dim + 1 + c] = field[i, columns[c]]


@njit(cache=True, error_model="numpy")
def compute_field_laplacian_2d3(rows, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """compute_field_laplacian for dim = 2 and three fields (a symmetric 2 x 2 tensor), with the
    row's sums in scalars: the same terms in the same order, so bitwise the same result."""
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        out[i, 0] = 0.0
        out[i, 1] = 0.0
        out[i, 2] = 0.0
    for i in range(n_owned):
        xi = rows[i, 0]
        yi = rows[i, 1]
        inv_rhoi = rows[i, 2]
        fi0 = rows[i, 3]
        fi1 = rows[i, 4]
        fi2 = rows[i, 5]
        s0 = out[i, 0]
        s1 = out[i, 1]
        s2 = out[i, 2]
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            dx = xi - rows[j, 0]
            dy = yi - rows[j, 1]
            r2 = dx * dx + dy * dy
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = 2.0 * mass * pair_f(r2, inv_rc, f0, kernel_id)
            wi = F * rows[j, 2]
            d0 = rows[j, 3] - fi0
            d1 = rows[j, 4] - fi1
            d2 = rows[j, 5] - fi2
            s0 += wi * d0
            s1 += wi * d1
            s2 += wi * d2
            if j < n_owned:
                wj = F * inv_rhoi
                out[j, 0] -= wj * d0
                out[j, 1] -= wj * d1
                out[j, 2] -= wj * d2
        out[i, 0] = s0
        out[i, 1] = s1
        out[i, 2] = s2


@njit(cache=True, error_model="numpy")
def compute_field_laplacian(rows, dim, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """Brookshaw's SPH Laplacian of the fields packed in rows (pack_laplacian_rows: x, 1/rho, f), owned rows,
    half list: out[i, c] = 2 sum_j (m/rho_j) F_ij (f_j,c - f_i,c)   [field L^-2].

    Each owned pair once, added to both rows; the weights m F/(rho_i rho_j) are symmetric, so the
    volume-weighted total sum_i (m/rho_i) out_i is zero (a conserved quantity stays conserved).
    """
    n_comp = rows.shape[1] - dim - 1
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        for c in range(n_comp):
            out[i, c] = 0.0
    for i in range(n_owned):
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                d = rows[i, a] - rows[j, a]
                r2 += d * d
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = 2.0 * mass * pair_f(r2, inv_rc, f0, kernel_id)
            wi = F * rows[j, dim]
            wj = F * rows[i, dim]
            owned_j = j < n_owned
            for c in range(n_comp):
                diff = rows[j, dim + 1 + c] - rows[i, dim + 1 + c]
                out[i, c] += wi * diff
                if owned_j:
                    out[j, c] -= wj * diff


@njit(cache=True, error_model="numpy")
def compute_field_laplacian_gather(rows, dim, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """compute_field_laplacian in gather form over a full list: the terms of row i in list order."""
    n_comp = rows.shape[1] - dim - 1
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    for i in range(n_owned):
        for c in range(n_comp):
            out[i, c] = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = 0.0
            for a in range(dim):
                d = rows[i, a] - rows[j, a]
                r2 += d * d
            if r2 >= rc2 or r2 == 0.0:
                continue
            wi = 2.0 * mass * pair_f(r2, inv_rc, f0, kernel_id) * rows[j, dim]
            for c in range(n_comp):
                out[i, c] += wi * (rows[j, dim + 1 + c] - rows[i, dim + 1 + c])
