"""Pair kernels of the full (non-isothermal, diffusing) model: paper Eqs. 42-43, 50, 53 (PHYSICS.md 3).

On top of the isothermal rates of pairs.py (momentum, continuity, SPH velocity gradient,
with the same formulas) they give the rate of the internal energy E_i (Eq. 43) and of the
dumbbell number N_i^d (Eq. 53 as corrected in PHYSICS.md 3).

Reduced units (PHYSICS.md 2): length L0, time lambda_H, mass m_s, velocity v0 = L0/lambda_H,
density rho0 (so rho0 = 1), temperature T0. Per-row inputs, for ALL rows (owned + ghost):
  theta[i] = T_i/T0                 reduced temperature                    [1]
  nhat[i]  = n_i^d/n0               reduced dumbbell number density        [1]
  chem[i]  = mu_i^d/(kB T_i)        reduced chemical potential (Eq. 46)     [1]
Coefficients:
  conductivity = kappa T0           [m_s v0^2 L0^(2-D) / lambda_H]: with it, -2 kappa sum_j
                 F_ij/(d_i d_j) (T_i - T_j) of Eq. 43 reads
                 -2 conductivity sum_j m^2 F/(rho_i rho_j) (theta_i - theta_j)
  diffusivity  = D = kB T0/zeta     [L0^2/lambda_H] (Eq. 54 with its missing kB; or the D_p parameter)
Outputs (owned rows):
  dEdt[i]  rate of E_i, the internal energy of particle i        [m_s v0^2 / lambda_H]
  dNdt[i]  rate of nu_i = N_i^d/N0, N0 = n0 m/rho0 the dumbbell number of a particle at
           uniform density                                        [1/lambda_H]

Conventions as pairs.py: x_ij = x_i - x_j, v_ij = v_i - v_j, r^2 = |x_ij|^2, pairs with
r^2 >= rc^2 or r^2 == 0 skipped, F = -W'(r)/r >= 0, m = mass of every particle,
stress_rho2[i] = Pi_i/rho_i^2 (D x D, symmetric), d_i = rho_i/m.

Continuous-time identities (periodic box without shear, every pair seen from both sides,
symmetric stress): sum_i [m v_i . acc_i + dEdt_i] = 0 (the reversible work cancels the
conservative power, the viscous heating the friction loss); sum_i dNdt_i = 0 (antisymmetric
flux); with v = 0, sum_i dEdt_i = 0 (antisymmetric conduction).
Continuum limits (uniform rho, tests/test_full_pairs.py): theta = 1 + eps cos kx, v = 0 gives
(rho/m) dEdt -> -conductivity k^2 R(k) eps cos kx (the SPH Laplacian, R from
sph.kernel_factors); nhat = 1 + eps cos kx, chem = ln nhat, theta = 1 gives
(rho/rho0) dNdt -> -D k^2 R(k) eps cos kx (the SPH diffusion of n^d).
"""
import numpy as np
from numba import njit

from .sph import f_prefactor, pair_f

# error_model="numpy": no zero-division checks in the hot loops (IEEE results are otherwise identical)


@njit(cache=True, error_model="numpy")
def compute_rates_full(x, v, rho, stress_rho2, theta, nhat, chem, n_owned, nbr_start, nbr_rows,
                       rc, cw, kernel_id, mass, visc_a, visc_ab, conductivity, diffusivity,
                       acc, drhodt, gradv, dEdt, dNdt):
    """Rates of the full model over a half list (the reference form for any D).

    Each owned pair appears once and its terms go to both rows; a pair with a ghost j is
    listed in the row of the owned i only, and only row i is written (on one rank the
    mirror pair (j, image of i) is listed in row j, so every pair is counted from both
    sides; under MPI the rank of j computes it).

    x, v         [L0], [v0]          positions and (predicted) velocities, all rows
    rho          [rho0]              densities, all rows
    stress_rho2  (n, D, D) [v0^2/rho0]  Pi_i/rho_i^2, symmetric, all rows
    theta, nhat, chem  (n,) [1]      T/T0, n^d/n0, mu^d/(kB T), all rows
    rc [L0], cw [L0^-D], kernel_id (sph.KERNEL_IDS), mass m [m_s]
    visc_a, visc_ab                  friction coefficients a and a*b (PHYSICS.md 4) [m_s/(L0^(D-2) lambda_H)]
    conductivity = kappa T0, diffusivity = D: see the module docstring (0 skips the term)
    Outputs, owned rows only:
      acc, drhodt, gradv: the formulas of pairs.compute_rates [v0/lambda_H], [rho0/lambda_H], [1/lambda_H]
      dEdt[i] = -m rho_i S_i : gradv_i                                   (reversible work, Eq. 43)
                + (1/2) sum_j m^2 F/(rho_i rho_j) [a |v_ij|^2 + a b (x_ij.v_ij)^2/r^2]   (viscous heating)
                - 2 conductivity sum_j m^2 F/(rho_i rho_j) (theta_i - theta_j)         (conduction)
                [m_s v0^2/lambda_H]
      dNdt[i] = -diffusivity m sum_j F/(rho_i rho_j) (theta_i nhat_i + theta_j nhat_j) (chem_i - chem_j)
                [1/lambda_H]
    """
    dim = x.shape[1]
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    with_conduction = conductivity != 0.0
    with_diffusion = diffusivity != 0.0
    two_kappa_m = 2.0 * conductivity * mass
    half_m = 0.5 * mass
    for i in range(n_owned):
        for a in range(dim):
            acc[i, a] = 0.0
            for b in range(dim):
                gradv[i, a, b] = 0.0
        drhodt[i] = 0.0
        dEdt[i] = 0.0
        dNdt[i] = 0.0
    dx = np.empty(dim)
    dv = np.empty(dim)
    ai = np.empty(dim)
    gi = np.empty((dim, dim))
    for i in range(n_owned):
        rhoi = rho[i]
        thi = theta[i]
        tni = theta[i] * nhat[i]
        chi = chem[i]
        for a in range(dim):
            ai[a] = 0.0
            for b in range(dim):
                gi[a, b] = 0.0
        drhoi = 0.0
        ei = 0.0
        ni = 0.0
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
            v2 = 0.0
            for a in range(dim):
                dv[a] = v[i, a] - v[j, a]
                vr += dv[a] * dx[a]
                v2 += dv[a] * dv[a]
            rhoj = rho[j]
            mF = mass * F
            fvisc = mF / (rhoi * rhoj)  # m F/(rho_i rho_j)
            fe = visc_ab * vr / r2
            owned_j = j < n_owned
            # continuity, momentum, velocity gradient: the arithmetic of pairs.compute_rates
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
                f = mF * s + -fvisc * (visc_a * dv[a] + fe * dx[a])
                ai[a] += f
                if owned_j:
                    acc[j, a] -= f
            # viscous heating: half of the pair's friction loss m fvisc [a v^2 + a b (e.v)^2] to each row
            heat = half_m * fvisc * (visc_a * v2 + fe * vr)
            ei += heat
            if owned_j:
                dEdt[j] += heat
            if with_conduction:
                q = two_kappa_m * fvisc * (thi - theta[j])
                ei -= q
                if owned_j:
                    dEdt[j] += q
            if with_diffusion:
                flux = diffusivity * (F / (rhoi * rhoj)) * (tni + theta[j] * nhat[j]) * (chi - chem[j])
                ni -= flux
                if owned_j:
                    dNdt[j] += flux
        drhodt[i] += drhoi
        dEdt[i] += ei
        dNdt[i] += ni
        for a in range(dim):
            acc[i, a] += ai[a]
            for b in range(dim):
                gradv[i, a, b] += gi[a, b]
    for i in range(n_owned):
        d_inv = mass / rho[i]
        w = 0.0  # S_i : gradv_i
        for a in range(dim):
            for b in range(dim):
                gradv[i, a, b] *= d_inv
                w += stress_rho2[i, a, b] * gradv[i, a, b]
        dEdt[i] -= mass * rho[i] * w
        dNdt[i] *= mass


@njit(cache=True, error_model="numpy")
def compute_rates_full_gather(x, v, rho, stress_rho2, theta, nhat, chem, n_owned, nbr_start, nbr_rows,
                              rc, cw, kernel_id, mass, visc_a, visc_ab, conductivity, diffusivity,
                              acc, drhodt, gradv, dEdt, dNdt):
    """compute_rates_full in gather form (deterministic mode): the same inputs, outputs and physics.

    Over a full list whose rows are sorted by gid (cells.build_full_list_sorted +
    cells.sort_rows_by_gid): each owned row i sums only its own pair terms, in list order,
    and writes only its own outputs, so its result depends only on the ordered values of
    its neighbours (the same for any storage order and on any number of ranks).
    acc, drhodt, gradv are bit-identical to pairs.compute_rates_gather (the arithmetic of
    pairs._rates_gather_nd). The pair terms of (j, i) are bitwise the negatives
    (momentum, conduction, diffusion) or copies (viscous heating) of those of (i, j):
    differences x_i - x_j, v_i - v_j, theta_i - theta_j, chem_i - chem_j, sums S_i + S_j,
    theta_i nhat_i + theta_j nhat_j, and (1/rho_i)(1/rho_j), |v_ij|^2, x_ij.v_ij symmetric.
    Units and formulas: compute_rates_full.
    """
    dim = x.shape[1]
    rc2 = rc * rc
    f0 = f_prefactor(kernel_id) * cw / rc2
    inv_rc = 1.0 / rc
    with_conduction = conductivity != 0.0
    with_diffusion = diffusivity != 0.0
    two_kappa_m = 2.0 * conductivity * mass
    half_m = 0.5 * mass
    dx = np.empty(dim)
    dv = np.empty(dim)
    ai = np.empty(dim)
    gi = np.empty((dim, dim))
    for i in range(n_owned):
        inv_rhoi = 1.0 / rho[i]
        thi = theta[i]
        tni = theta[i] * nhat[i]
        chi = chem[i]
        for a in range(dim):
            ai[a] = 0.0
            for b in range(dim):
                gi[a, b] = 0.0
        dri = 0.0
        ei = 0.0
        ni = 0.0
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
            v2 = 0.0
            for a in range(dim):
                dv[a] = v[i, a] - v[j, a]
                vr += dv[a] * dx[a]
                v2 += dv[a] * dv[a]
            inv_rhoj = 1.0 / rho[j]
            mF = mass * F
            cv = mF * (inv_rhoi * inv_rhoj)  # m F/(rho_i rho_j), symmetric bitwise
            fe = visc_ab * vr / r2
            # continuity, momentum, velocity gradient: the arithmetic of pairs._rates_gather_nd
            dri += mF * vr * inv_rhoj
            for a in range(dim):
                s = 0.0
                for b in range(dim):
                    s += (stress_rho2[i, a, b] + stress_rho2[j, a, b]) * dx[b]
                    gi[a, b] += F * dx[a] * dv[b]
                f_cons = mF * s
                f_fric = -(cv * (visc_a * dv[a] + fe * dx[a]))
                ai[a] += f_cons + f_fric
            ei += half_m * cv * (visc_a * v2 + fe * vr)
            if with_conduction:
                ei -= two_kappa_m * cv * (thi - theta[j])
            if with_diffusion:
                ni -= diffusivity * (F * (inv_rhoi * inv_rhoj)) * (tni + theta[j] * nhat[j]) * (chi - chem[j])
        drhodt[i] = -(rho[i] * dri)
        d_inv = mass * inv_rhoi
        w = 0.0  # S_i : gradv_i
        for a in range(dim):
            acc[i, a] = ai[a]
            for b in range(dim):
                gradv[i, a, b] = gi[a, b] * d_inv
                w += stress_rho2[i, a, b] * gradv[i, a, b]
        dEdt[i] = ei - mass * rho[i] * w
        dNdt[i] = mass * ni
