"""Pair kernels: every SPH pair term of the model, written once, and the neighbour loops that sum them.

Isothermal model (paper Eqs. 56-60) and the full model (Eqs. 42-43, 50, 53 as corrected in
docs/physics.md#eqs-53-55-the-diffusion-of-dumbbells):
momentum (pressure + polymer stress, friction), continuity, SPH velocity gradient, and optionally the
pair virials, the internal energy (reversible work, viscous heating, conduction) and the dumbbell number
(diffusive flux); besides, the summation density (Eq. 1), the concentration gradient (particle shifting)
and Brookshaw's Laplacian (conformation diffusion).

kernel_id selects the smoothing function (see kernels/sph.py): 0 Lucy (Eq. 58), 1 Wendland C2;
F(r) = f_prefactor c_w (1 - q)^2 [(1 - q) for Wendland] / rc^2.

Conventions: x_ij = x_i - x_j, v_ij = v_i - v_j, r^2 = |x_ij|^2, pairs with r^2 >= rc^2 or r^2 == 0
skipped, omega_ij = F(r) x_ij with F = -W'(r)/r >= 0 (Eqs. 13, 41), m the mass of every particle,
stress_rho2[i] = Pi_i/rho_i^2 (D x D). Rows [0, n_owned) are owned; j may be a ghost row (read only).

Layout of this module
- Pair terms: one small scalar function per term (inline="always"; scalars only, so inlining costs
  nothing): momentum_pair, continuity_pair, gradient_pair, heating_pair, conduction_pair,
  number_flux_pair, virial_pair, density_pair, gradc_pair, laplacian_pair, with the row terms
  continuity_row, volume_of and reversible_work. They live in this file with the loops that inline
  them: numba's disk cache is keyed by the file of the cached function, so a term kept elsewhere
  could be edited without recompiling the loops (stale caches in the next process).
- Rounding forms. The 1/(rho_i rho_j) factors have always been rounded in one of three ways, kept so
  that every result is bitwise what it was (form, a compile-time constant of each loop):
    MUL     x (1/rho_i)(1/rho_j), left to right: the half-list loops of the step (D = 2, 3);
    DIV     x/(rho_i rho_j): the half-list loop for any D (the reference form and the full model);
    GATHER  x ((1/rho_i)(1/rho_j)): the gather loops; symmetric in i and j bit for bit, so the term of
            (j, i) is the exact negative (or copy) of that of (i, j).
- Rate loops, each written once (momentum, continuity, velocity gradient; the optional terms are
  compile-time flags: an optional output passed as None is not computed, numba removes its branches and
  compiles, and caches, one specialisation per combination):
    half list   pair_pass_2d (packed rows, D = 2: pack_rows_2d; finish_row_2d; virials),
                compute_rates_3d (D = 3; virials),
                compute_rates (any D; virials, energy, dumbbell number);
    full list   compute_rates_gather (-> _rates_gather_2d, _rates_gather_3d, _rates_gather_nd, bitwise
                the same; virials, energy, dumbbell number).
- Other passes: compute_density_sum(_gather), compute_concentration_gradient(_gather),
  compute_field_laplacian(_2d3, _gather); per-row inputs: compute_stress_rho2(_full).

Half list: each owned pair appears once and its terms go to both rows (Newton's third law, so total
momentum is conserved to round-off); a pair with a ghost j is listed in the row of the owned i only, and
only row i is written (on one rank the mirror pair (j, image of i) is listed in row j, so every pair is
counted from both sides; under MPI the rank of j computes it). Owned neighbours j of row i come after i
(the list lists owned j > i), so row i's sums from other rows are complete when row i starts.
Gather (deterministic mode): over a full list whose rows are sorted by gid (cells.build_full_list_sorted +
cells.sort_rows_by_gid) each owned row i sums only its own pair terms, in list order, and writes only its
own outputs: its result depends only on the ordered values of its neighbours, the same for any storage
order and on any number of ranks (twice the pair work of the half list).
"""
import math

import numpy as np
from numba import njit

from .sph import f_prefactor, pair_f, w_of_q

# error_model="numpy": no zero-division checks in the hot loops (IEEE results are otherwise identical)

MUL, DIV, GATHER = 0, 1, 2  # rounding forms (module docstring)
VECTOR_PAD = 8  # the vectorised loops of pair_pass_2d and _density_sum_2d run over whole multiples of 8
# entries (the AVX-512 width in doubles), without the scalar remainder: 2 % of the pass, measured


# --- pair terms ---------------------------------------------------------------------------

@njit(inline="always")
def over_rho_pair(value, rhoi, rhoj, inv_rhoi, inv_rhoj, form):
    """value/(rho_i rho_j) in the rounding of `form` (MUL, DIV, GATHER)."""
    if form == DIV:
        return value / (rhoi * rhoj)
    if form == MUL:
        return value * inv_rhoi * inv_rhoj
    return value * (inv_rhoi * inv_rhoj)


@njit(inline="always")
def friction_e(visc_ab, vr, r2):
    """a b (x_ij.v_ij)/r^2: the factor of the central friction a b (e.v_ij) e times r
    (docs/physics.md#friction-in-d-dimensions)."""
    return visc_ab * vr / r2


@njit(inline="always")
def momentum_pair(mF, sdx, cv, visc_a, fe, dv, dx):
    """Component a of the Eq. 56 pair acceleration of i [L T^-2] as (conservative, friction):

      conservative  m F [(S_i + S_j).x_ij]_a          (pressure and polymer stress, S = Pi/rho^2)
      friction      -m F/(rho_i rho_j) [a v_ij + a b (e.v_ij) e]_a
    sdx = [(S_i + S_j).x_ij]_a, cv = m F/(rho_i rho_j) (over_rho_pair), fe = friction_e, dv, dx the
    a-components of v_ij, x_ij. Row j gets minus the sum (the arguments are antisymmetric or symmetric).
    """
    return mF * sdx, -(cv * (visc_a * dv + fe * dx))


@njit(inline="always")
def continuity_pair(t, rho_a, rho_b, inv_rho_b, form):
    """The pair's term of drho_a/dt [M L^-D T^-1] with t = m F v_ab.x_ab (the same for (a, b) and (b, a)):

      half forms   -rho_a (m/rho_b) F v_ab.x_ab   (row b gets continuity_pair(t, rho_b, rho_a, ...))
      GATHER       (m/rho_b) F v_ab.x_ab, the row sum then taken times -rho_a once (continuity_row).
    """
    if form == DIV:
        return -(t * rho_a / rho_b)
    if form == MUL:
        return -(t * rho_a * inv_rho_b)
    return t * inv_rho_b


@njit(inline="always")
def continuity_row(rho_i, pair_sum):
    """GATHER: drho_i/dt = -rho_i sum_j (m/rho_j) F v_ij.x_ij from the row's continuity_pair sum."""
    return -(rho_i * pair_sum)


@njit(inline="always")
def gradient_pair(F, dx_a, dv_b):
    """F x_ij,a v_ij,b: the pair's term of (rho_i/m) grad v_i, (a, b) = d_a v_b (the same for (j, i))."""
    return F * dx_a * dv_b


@njit(inline="always")
def volume_of(mass, rho_i, inv_rho_i, form):
    """m/rho_i, the particle volume d_i^-1 that turns the gradient sums into grad v."""
    if form == GATHER:
        return mass * inv_rho_i
    return mass / rho_i


@njit(inline="always")
def heating_pair(half_m, cv, visc_a, v2, fe, vr):
    """Viscous heating of Eq. 43 given to each of the two rows [M L^2 T^-3]: half of the pair's friction
    loss, (1/2) m^2 F/(rho_i rho_j) [a |v_ij|^2 + a b (x_ij.v_ij)^2/r^2]; cv = m F/(rho_i rho_j)."""
    return half_m * cv * (visc_a * v2 + fe * vr)


@njit(inline="always")
def conduction_pair(two_kappa_m, cv, theta_a, theta_b):
    """Heat row a loses to row b by conduction (Eq. 43) [M L^2 T^-3]: 2 kappa T0 m^2 F/(rho_a rho_b)
    (theta_a - theta_b), two_kappa_m = 2 conductivity m; row b gains it."""
    return two_kappa_m * cv * (theta_a - theta_b)


@njit(inline="always")
def reversible_work(stress_rho2, gradv, i, mass, rho_i):
    """m rho_i S_i : grad v_i, the reversible work of Eq. 43 (taken off row i's pair sums of dE_i/dt)."""
    dim = gradv.shape[1]
    w = 0.0
    for a in range(dim):
        for b in range(dim):
            w += stress_rho2[i, a, b] * gradv[i, a, b]
    return mass * rho_i * w


@njit(inline="always")
def number_flux_pair(diffusivity, Fr, tn_a, tn_b, chem_a, chem_b):
    """Dumbbell-number flux from row a to row b (Eq. 53, docs/physics.md#dumbbell-number-diffusion), in units
    of m [1/T]:
    D F/(rho_a rho_b) (theta_a nhat_a + theta_b nhat_b) (chem_a - chem_b), Fr = F/(rho_a rho_b)
    (over_rho_pair), tn = theta nhat, chem = mu^d/(kB T); row a loses it, row b gains it."""
    return diffusivity * Fr * (tn_a + tn_b) * (chem_a - chem_b)


@njit(inline="always")
def virial_pair(wdx_c, f_a):
    """x_ij,c f_ij,a with any weight folded into wdx_c: the pair's part of the virial sum_pairs x (x) f."""
    return wdx_c * f_a


@njit(inline="always")
def density_pair(mass, r2, inv_rc, cw, kernel_id):
    """m W(r_ij), the pair's term of the summation density (Eq. 1) [M L^-D]."""
    return mass * w_of_q(math.sqrt(r2) * inv_rc, cw, kernel_id)


@njit(inline="always")
def gradc_pair(mass, rho_b, F, d_a):
    """(m/rho_b) F x_ab,a: the pair's term of -grad C_a [L^-1] (C_a = sum_b V_b W_ab)."""
    return mass / rho_b * F * d_a


@njit(inline="always")
def laplacian_pair(mass, F, inv_rho_b, f_b, f_a):
    """2 (m/rho_b) F (f_b - f_a): the pair's term of Brookshaw's Laplacian of f at a [f L^-2]."""
    return 2.0 * mass * F * inv_rho_b * (f_b - f_a)


# --- loop helpers (inlined): what every loop computes alike, outside the pair terms -----------

@njit(inline="always")
def kernel_constants(rc, cw, kernel_id):
    """(rc^2, f0, 1/rc): the cut-off test and the constants of sph.pair_f."""
    rc2 = rc * rc
    return rc2, f_prefactor(kernel_id) * cw / rc2, 1.0 / rc


@njit(inline="always")
def separation(x, i, j, dim, dx):
    """dx = x_i - x_j (into dx); returns |dx|^2 (the loops over any D)."""
    r2 = 0.0
    for a in range(dim):
        dx[a] = x[i, a] - x[j, a]
        r2 += dx[a] * dx[a]
    return r2


@njit(inline="always")
def velocity_difference(v, i, j, dim, dx, dv, with_v2):
    """dv = v_i - v_j (into dv); returns (v_ij . x_ij, |v_ij|^2 or 0 when not with_v2)."""
    vr = 0.0
    v2 = 0.0
    for a in range(dim):
        dv[a] = v[i, a] - v[j, a]
        vr += dv[a] * dx[a]
        if with_v2:
            v2 += dv[a] * dv[a]
    return vr, v2


@njit(inline="always")
def zero_row(ai, gi, dim):
    """The running sums of a row (acceleration, velocity gradient) back to zero."""
    for a in range(dim):
        ai[a] = 0.0
        for b in range(dim):
            gi[a, b] = 0.0


@njit(inline="always")
def distance2(x, i, j, dim):
    """|x_i - x_j|^2 over the first dim columns of x."""
    r2 = 0.0
    for a in range(dim):
        d = x[i, a] - x[j, a]
        r2 += d * d
    return r2


@njit(inline="always")
def compact_row_2d(X, entries, i, rc2, keep_self, near_row, near_r2, near_dx0=None, near_dx1=None, near_dv0=None,
                   near_dv1=None):
    """The entries (a row's slice of the list) of row i within rc, in list order, into the near_* scratch,
    without a branch (the cut-off test is unpredictable once particles are disordered); returns their
    number. X[:, 0:2] = (x, y), and X[:, 2:4] = (v_x, v_y) when near_dv0/near_dv1 are given (the packed rows
    of pack_rows_2d: v_ij on the same cache line as x_j). keep_self: r^2 = 0 counts too (the summation
    density), else 0 < r^2 < rc^2 (the pair terms). An output given as None is not written (numba prunes
    it). Rows are taken unsigned: no negative-index wraparound code (18 % of the density loop)."""
    xi0 = X[i, 0]
    xi1 = X[i, 1]
    vi0 = vi1 = 0.0
    if near_dv0 is not None:  # read once: the scratch stores could alias X, so the loop would reload them
        vi0 = X[i, 2]
        vi1 = X[i, 3]
    m = 0
    for k in range(entries.shape[0]):
        j = np.uint32(entries[k])
        dx0 = xi0 - X[j, 0]
        dx1 = xi1 - X[j, 1]
        r2 = dx0 * dx0 + dx1 * dx1
        near_row[m] = j
        near_r2[m] = r2
        if near_dx0 is not None:
            near_dx0[m] = dx0
            near_dx1[m] = dx1
        if near_dv0 is not None:
            near_dv0[m] = vi0 - X[j, 2]
            near_dv1[m] = vi1 - X[j, 3]
        m += 1 if (r2 < rc2 and (keep_self or r2 > 0.0)) else 0
    return m


@njit(inline="always")
def pair_coefficients(F, r2, vr, rhoi, rhoj, inv_rhoi, inv_rhoj, mass, visc_ab, form):
    """(m F, cv = m F/(rho_i rho_j), fe = friction_e) of a pair within rc, in the rounding of `form`.
    (F = sph.pair_f comes first in the loops: its square root then overlaps the velocity loads, 2 %
    of the 2D pass, measured.)"""
    mF = mass * F
    return mF, over_rho_pair(mF, rhoi, rhoj, inv_rhoi, inv_rhoj, form), friction_e(visc_ab, vr, r2)


@njit(inline="always")
def model_constants(conductivity, diffusivity, mass):
    """(conduction on, diffusion on, 2 conductivity m, m/2) for the full model's terms."""
    return conductivity != 0.0, diffusivity != 0.0, 2.0 * conductivity * mass, 0.5 * mass


@njit(inline="always")
def model_row(theta, nhat, chem, i, dEdt, dNdt):
    """(theta_i, theta_i nhat_i, chem_i) as far as the computed terms need them (dEdt, dNdt not None)."""
    thi = 1.0
    tni = 1.0
    chi = 0.0
    if dEdt is not None:
        thi = theta[i]
    if dNdt is not None:
        tni = theta[i] * nhat[i]
        chi = chem[i]
    return thi, tni, chi


@njit(inline="always")
def add_pair_virials(row, w, fc, ff):
    """row[0, c, a] += w_c fc_a, row[1, c, a] += w_c ff_a: one pair's virials (w = x_ij, any weight folded in;
    tuples of D scalars) into the row sums."""
    for c in range(len(w)):
        for a in range(len(w)):
            row[0, c, a] += virial_pair(w[c], fc[a])
            row[1, c, a] += virial_pair(w[c], ff[a])


@njit(inline="always")
def flush_virials(virials, row, weight):
    """virials += weight * row, then row = 0 (a row's virial sums into the totals)."""
    for s in range(2):
        for c in range(row.shape[1]):
            for a in range(row.shape[2]):
                virials[s, c, a] += weight * row[s, c, a]
                row[s, c, a] = 0.0


# --- per-row inputs of the rate loops -----------------------------------------------------

@njit(cache=True, error_model="numpy")
def compute_stress_rho2(rho, aux, n_rows, pressure_coef, pressure_const, polymer_coef, tau_mean, out):
    """out_i = Pi_i / rho_i^2 with Pi_i = (c_s^2 rho_i + C3) 1 - C4 (tau_i - tau_mean) (Eq. 60), isothermal.

    tau_i = aux[i, :D*D] = (1/K) sum_alpha f(Q_alpha) Q_alpha Q_alpha [L0^2] (Hookean K = 1: Q_i Q_i).
    pressure_coef = c_s^2 (= C5), pressure_const = C3 (osmotic kB T0 n0) minus any pressure offset,
    polymer_coef = C4; tau_mean (D*D): zeros, or the box mean of tau when the mean stress is taken
    out of the momentum equation (sph.subtract_mean_stress; pressure_const is then -c_s^2 <rho>).
    """
    if out.shape[1] == 2:  # the loops over D unrolled (6x faster at 4e4 rows, measured; the same operations)
        _stress_rho2_rows(rho, aux, n_rows, pressure_coef, pressure_const, polymer_coef, tau_mean, out, 2)
    else:
        _stress_rho2_rows(rho, aux, n_rows, pressure_coef, pressure_const, polymer_coef, tau_mean, out, out.shape[1])


@njit(inline="always")
def _stress_rho2_rows(rho, aux, n_rows, pressure_coef, pressure_const, polymer_coef, tau_mean, out, dim):
    """compute_stress_rho2's loop, inlined with dim a constant where it is one."""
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


# --- rate loops: common arguments and outputs ---------------------------------------------
# Inputs (all rows, owned + ghost): x [L], v [L/T] (predicted velocities), rho [M L^-D],
# stress_rho2 (n, D, D) Pi_i/rho_i^2; rc [L], cw [L^-D], kernel_id, mass m [M], visc_a, visc_ab the
# friction coefficients a and a*b (docs/physics.md#friction-in-d-dimensions).
# Outputs, owned rows only:
#   acc[i]    = sum_j m (S_i + S_j).omega_ij - sum_j m F/(rho_i rho_j) [a v_ij + a b (e.v_ij) e]   [L T^-2]
#   drhodt[i] = -rho_i sum_j (m/rho_j) v_ij.omega_ij                                              [M L^-D T^-1]
#   gradv[i]  = (m/rho_i) sum_j omega_ij (x) v_ij = SPH grad v, (a, b) = d_a v_b                  [T^-1]
# Optional (None: not computed):
#   virials (2, D, D): [0] sum over pairs of x_ij,c f_ij,a for the conservative (pressure + polymer) and
#     [1] the friction part of f_ij = m * (pair acceleration of i), owned pairs once, pairs with a ghost
#     half (they appear from both sides) [M L^2 T^-2]; over the volume: the pair parts of the pressure
#     tensor. The virials are plain sums over the rows: equal to round-off (not bitwise) across
#     decompositions and loops.
#   Full model (compute_rates, compute_rates_gather), with per-row inputs theta = T/T0, nhat = n^d/n0,
#   chem = mu^d/(kB T) of all rows (compute_stress_rho2_full), conductivity = kappa T0, diffusivity = D:
#   dEdt[i] = -m rho_i S_i : gradv_i                                                (reversible work, Eq. 43)
#             + (1/2) sum_j m^2 F/(rho_i rho_j) [a |v_ij|^2 + a b (x_ij.v_ij)^2/r^2]   (viscous heating)
#             - 2 conductivity sum_j m^2 F/(rho_i rho_j) (theta_i - theta_j)         (conduction)
#             [M L^2 T^-3] (needs theta; conductivity 0 skips conduction)
#   dNdt[i] = -diffusivity m sum_j F/(rho_i rho_j) (theta_i nhat_i + theta_j nhat_j) (chem_i - chem_j)
#             [1/T] (rate of N^d/N0; needs theta, nhat, chem; diffusivity 0 gives 0)
# Continuous-time identities (periodic box without shear, every pair seen from both sides, symmetric
# stress; tests/test_full_pairs.py): sum_i [m v_i . acc_i + dEdt_i] = 0, sum_i dNdt_i = 0, and with v = 0,
# sum_i dEdt_i = 0.


# --- half list, D = 2: the step of the paper's model ----------------------------------------
# - the inputs of rows [0, n_rows) (owned + ghost) are packed into rows_in (>= n_rows, 9) =
#   [x, y, v_x, v_y, rho, S_xx, S_xy, S_yy, 1/rho] and the Newton's-third-law sums go to rows_out
#   (>= n_owned, 8): a neighbour costs about one cache line to read and one to update; 1/rho once
#   per row instead of once per pair (the same division of the same operand: the same value;
#   0.7-3.5 % faster than 8 columns and a division per pair on an AVX2 host, 3 % slower on an
#   AVX-512 host, measured); with the Laplacian's field rows of 12;
# - the list entries within rc are first compacted without a branch (the cut-off test is
#   unpredictable once particles are disordered), with x_ij, r^2 and v_ij, then the pair terms run
#   over them.
# Together about 30 % faster than the plain form at 4e4 particles (measured side by side); the square
# root of F and the division of friction_e, computed in a vectorised loop over the compacted row
# before the sums, another 20 % (bitwise the same values: the same IEEE operations per pair).
# A step is pack_rows_2d + pair_pass_2d, which finishes the rows (Rates._rates_2d); a parallel
# step makes the first two in two parts, owned entries and then ghost entries, with bitwise
# the result of one pass. The stress is taken as symmetric (S_yx = S_xy).


@njit(cache=True, error_model="numpy")
def pack_rows_2d(x, v, rho, stress_rho2, r_begin, r_end, rows_in, field=None):
    """rows_in[r] = [x, y, v_x, v_y, rho, S_xx, S_xy, S_yy, 1/rho] of rows r in [r_begin, r_end) (1/rho once
    per row, not per pair: the same value, one division per row); with field (rows, 4), the symmetric 2 x 2
    tensor field[r] = [f_xx, f_xy, f_yx, f_yy] (aux: the stress tensor the conformation carries) too, as
    columns 9-11 = [f_xx, f_xy, f_yy] (rows_in >= 12 columns): the inputs of the Laplacian that
    pair_pass_2d sums with the rates."""
    if rows_in.shape[1] < (12 if field is not None else 9):
        raise ValueError("pack_rows_2d: rows_in has too few columns")
    for r in range(r_begin, r_end):
        rows_in[r, 8] = 1.0 / rho[r]
        if field is not None:
            rows_in[r, 9] = field[r, 0]
            rows_in[r, 10] = field[r, 1]
            rows_in[r, 11] = field[r, 3]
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
                 max_row_length, virials=None, lap=None, continuity=True, lap_weight=None, acc=None, drhodt=None,
                 gradv=None, row_end=None):
    """The 2D pair terms of the list entries [begin[i], end[i]) of every owned row i (MUL form).

    P: packed rows (pack_rows_2d) of every row the entries name. O[j]: the
    Newton's-third-law sums that other rows give owned row j (as many rows as P: a ghost row j collects
    its share too, never zeroed and never read, so that the loop writes without a branch); S[i]: row i's own
    running sums where a later part continues them. resume = False zeroes O (and virials) first;
    resume = True continues. A row's sums run over its entries in list order whatever the split,
    and an owned row's O is written only through owned entries, so splitting every row
    into its owned entries and then its ghost entries (the list keeps them in
    that order) gives bitwise the result of one pass: the parallel step computes
    the owned part while the halo is still in flight.
    Columns of O and S: [a_x, a_y, drho/dt, sum F dx_a dv_b (00, 01, 10, 11)].
    virials (2, 2, 2) or None: the pair virials (module notes), summed per row and part.
    lap (>= n_owned, 3) or None: Brookshaw's Laplacian of the field in P's columns 9-11 (pack_rows_2d),
    out[i, c] = 2 sum_j (m/rho_j) F_ij (f_j,c - f_i,c), bitwise compute_field_laplacian_2d3 on the same
    x, rho and field: the same pairs (0 < r^2 < rc^2), the same F, 1/rho_j and terms, and the same order
    (row i starts from what rows < i gave it, all of it through owned entries, hence complete in the
    first part, then adds its own entries in list order).
    continuity None: drho/dt is not summed (the summation density; column 2 of O and S stays 0).
    lap_weight (rows,) or None: a factor of each neighbour's term of the Laplacian (0 leaves a solid row out:
    no flux through a wall); None: all 1.
    acc, drhodt, gradv or None: each row is finished as its entries end, into these (finish_row_2d: acc =
    O + own sums, drho/dt likewise, grad v = (O + own sums) m/rho), and S is then not written for it: row i's
    O is complete when row i starts, because only the owned entries of rows < i write it. Give them to both
    parts of a split or to neither. row_end (the first part of a split): where each row's entries end; a row
    whose entries end in this part (end[i] == row_end[i]: no ghost entries) is finished in it, the others
    leave their sums in S for the ghost part, which finishes them and passes over the rows it has no entries
    of. None: every row ends in this part. Finishing in the pass saves a pass over O and S (1-2.5 ms of a
    4e4 step, measured), also in the overlapped step, where most rows have no ghost entries.
    """
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    if lap is not None and O.shape[1] < 11:
        raise ValueError("pair_pass_2d: with lap, O needs 11 columns")
    if O.shape[0] < P.shape[0]:  # every row an entry names, ghosts too (they are written, never read)
        raise ValueError("pair_pass_2d: O needs a row for every row of P")
    if not resume:
        for i in range(n_owned):
            for c in range(8):
                O[i, c] = 0.0
        if virials is not None:
            virials[:, :, :] = 0.0
        if lap is not None:
            for i in range(n_owned):
                O[i, 8] = 0.0
                O[i, 9] = 0.0
                O[i, 10] = 0.0
    # scratch for the entries of one row that lie within rc, padded to whole vectors (the vectorised
    # loop runs over whole vectors: its lanes beyond the row's entries compute unused values)
    width = max_row_length + VECTOR_PAD
    near_row = np.zeros(width, np.uint32)
    near_dx0 = np.zeros(width)
    near_dx1 = np.zeros(width)
    near_r2 = np.ones(width)
    near_dv0 = np.zeros(width)
    near_dv1 = np.zeros(width)
    near_F = np.empty(width)
    near_vr = np.empty(width)
    near_fe = np.empty(width)
    vrow = np.zeros((2, 2, 2))  # virial sums of row i: conservative, friction
    for i in range(n_owned):
        finish = acc is not None and (row_end is None or end[i] == row_end[i])
        if begin[i] == end[i]:  # no entries in this part: the ghost part has nothing to add
            if not resume:
                if lap is not None:  # what the other rows gave row i is its Laplacian so far
                    lap[i, 0] = O[i, 8]
                    lap[i, 1] = O[i, 9]
                    lap[i, 2] = O[i, 10]
                if finish:
                    finish_row_2d(O, i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, P[i, 4], mass, acc, drhodt, gradv)
                else:
                    store_sums_2d(S, i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            continue
        m = compact_row_2d(P, nbr_rows[begin[i]:end[i]], i, rc2, False, near_row, near_r2, near_dx0, near_dx1,
                           near_dv0, near_dv1)
        # the square roots and divisions of the row's pairs (F, friction_e) in a loop over contiguous
        # scratch, which vectorises: the same operations on the same operands, so the same values
        for q in range((m + VECTOR_PAD - 1) & -VECTOR_PAD):
            r2 = near_r2[q]
            vr = near_dv0[q] * near_dx0[q] + near_dv1[q] * near_dx1[q]
            near_F[q] = pair_f(r2, inv_rc, f0, kernel_id)
            near_vr[q] = vr
            near_fe[q] = friction_e(visc_ab, vr, r2)
        rhoi = P[i, 4]
        inv_rhoi = P[i, 8]  # (pack_rows_2d)
        sxx = P[i, 5]
        sxy = P[i, 6]
        syy = P[i, 7]
        a0, a1, dri, g00, g01, g10, g11 = own_sums_2d(S, i, resume)
        fi0 = fi1 = fi2 = l0 = l1 = l2 = 0.0
        if lap is not None:
            fi0 = P[i, 9]
            fi1 = P[i, 10]
            fi2 = P[i, 11]
            if resume:  # row i's Laplacian so far (the first part wrote it)
                l0 = lap[i, 0]
                l1 = lap[i, 1]
                l2 = lap[i, 2]
            else:  # what the other rows gave it: all of it, through owned entries of rows < i
                l0 = O[i, 8]
                l1 = O[i, 9]
                l2 = O[i, 10]
        for q in range(m):
            j = near_row[q]
            dx0 = near_dx0[q]
            dx1 = near_dx1[q]
            F = near_F[q]
            dv0 = near_dv0[q]
            dv1 = near_dv1[q]
            vr = near_vr[q]
            fe = near_fe[q]
            rhoj = P[j, 4]
            inv_rhoj = P[j, 8]
            mF = mass * F  # pair_coefficients, with fe from the vectorised loop
            cv = over_rho_pair(mF, rhoi, rhoj, inv_rhoi, inv_rhoj, MUL)
            txx = sxx + P[j, 5]
            txy = sxy + P[j, 6]
            tyy = syy + P[j, 7]
            fc0, ff0 = momentum_pair(mF, txx * dx0 + txy * dx1, cv, visc_a, fe, dv0, dx0)
            fc1, ff1 = momentum_pair(mF, txy * dx0 + tyy * dx1, cv, visc_a, fe, dv1, dx1)
            f0x = fc0 + ff0
            f1y = fc1 + ff1
            t = mF * vr
            h00 = gradient_pair(F, dx0, dv0)
            h01 = gradient_pair(F, dx0, dv1)
            h10 = gradient_pair(F, dx1, dv0)
            h11 = gradient_pair(F, dx1, dv1)
            a0 += f0x
            a1 += f1y
            if continuity is not None:
                dri += continuity_pair(t, rhoi, rhoj, inv_rhoj, MUL)
            g00 += h00
            g01 += h01
            g10 += h10
            g11 += h11
            # row j's share, also for a ghost j: its rows of O are never read, and writing them without
            # a branch is 1-4 % of the pass faster (measured)
            O[j, 0] -= f0x
            O[j, 1] -= f1y
            if continuity is not None:
                O[j, 2] += continuity_pair(t, rhoj, rhoi, inv_rhoi, MUL)
            O[j, 3] += h00
            O[j, 4] += h01
            O[j, 5] += h10
            O[j, 6] += h11
            if virials is not None:
                h = 1.0 if j < n_owned else 0.5  # a pair with a ghost counts half (exact scaling)
                add_pair_virials(vrow, (h * dx0, h * dx1), (fc0, fc1), (ff0, ff1))
            if lap is not None:
                fj0 = P[j, 9]
                fj1 = P[j, 10]
                fj2 = P[j, 11]
                wj = inv_rhoj
                if lap_weight is not None:
                    wj = inv_rhoj * lap_weight[j]
                l0 += laplacian_pair(mass, F, wj, fj0, fi0)
                l1 += laplacian_pair(mass, F, wj, fj1, fi1)
                l2 += laplacian_pair(mass, F, wj, fj2, fi2)
                # in the row of j's other sums (one cache line less per pair); ghosts as above
                O[j, 8] -= laplacian_pair(mass, F, inv_rhoi, fj0, fi0)
                O[j, 9] -= laplacian_pair(mass, F, inv_rhoi, fj1, fi1)
                O[j, 10] -= laplacian_pair(mass, F, inv_rhoi, fj2, fi2)
        if lap is not None:
            lap[i, 0] = l0
            lap[i, 1] = l1
            lap[i, 2] = l2
        if finish:
            finish_row_2d(O, i, a0, a1, dri, g00, g01, g10, g11, rhoi, mass, acc, drhodt, gradv)
        else:
            store_sums_2d(S, i, a0, a1, dri, g00, g01, g10, g11)
        if virials is not None:
            flush_virials(virials, vrow, mass)


@njit(inline="always")
def own_sums_2d(S, i, from_s):
    """Row i's running sums (a_x, a_y, drho/dt, the four gradient sums) where a part starts: S[i, 0:7] when
    from_s (the ghost part continues what the owned part left), else zeros."""
    if from_s:
        return S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5], S[i, 6]
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(inline="always")
def store_sums_2d(S, i, a0, a1, dri, g00, g01, g10, g11):
    """S[i, 0:7] = row i's running sums, for the part that continues them."""
    S[i, 0] = a0
    S[i, 1] = a1
    S[i, 2] = dri
    S[i, 3] = g00
    S[i, 4] = g01
    S[i, 5] = g10
    S[i, 6] = g11


@njit(inline="always")
def finish_row_2d(O, i, a0, a1, dri, g00, g01, g10, g11, rho_i, mass, acc, drhodt, gradv):
    """acc, drho/dt and grad v of owned row i: what the other rows gave it (O[i]) plus its own sums."""
    d_inv = volume_of(mass, rho_i, 0.0, MUL)
    acc[i, 0] = O[i, 0] + a0
    acc[i, 1] = O[i, 1] + a1
    drhodt[i] = O[i, 2] + dri
    gradv[i, 0, 0] = (O[i, 3] + g00) * d_inv
    gradv[i, 0, 1] = (O[i, 4] + g01) * d_inv
    gradv[i, 1, 0] = (O[i, 5] + g10) * d_inv
    gradv[i, 1, 1] = (O[i, 6] + g11) * d_inv


# --- half list, D = 3 ------------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def compute_rates_3d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows,
                     rc, cw, kernel_id, mass, visc_a, visc_ab, acc, drhodt, gradv, virials=None):
    """The half-list rates for D = 3 with scalar locals (MUL form; the stress taken as symmetric).
    virials (2, 3, 3) or None (module notes)."""
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    if virials is not None:
        virials[:, :, :] = 0.0
    for i in range(n_owned):
        drhodt[i] = 0.0
        for a in range(3):
            acc[i, a] = 0.0
            for b in range(3):
                gradv[i, a, b] = 0.0
    g = np.zeros((3, 3))  # gradient sums of row i (allocated once)
    vrow = np.zeros((2, 3, 3))  # virial sums of row i: conservative, friction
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
            mF, cv, fe = pair_coefficients(F, r2, vr, rhoi, rhoj, inv_rhoi, inv_rhoj, mass, visc_ab, MUL)
            txx = sxx + stress_rho2[j, 0, 0]
            txy = sxy + stress_rho2[j, 0, 1]
            txz = sxz + stress_rho2[j, 0, 2]
            tyy = syy + stress_rho2[j, 1, 1]
            tyz = syz + stress_rho2[j, 1, 2]
            tzz = szz + stress_rho2[j, 2, 2]
            fc0, ff0 = momentum_pair(mF, txx * dx0 + txy * dx1 + txz * dx2, cv, visc_a, fe, dv0, dx0)
            fc1, ff1 = momentum_pair(mF, txy * dx0 + tyy * dx1 + tyz * dx2, cv, visc_a, fe, dv1, dx1)
            fc2, ff2 = momentum_pair(mF, txz * dx0 + tyz * dx1 + tzz * dx2, cv, visc_a, fe, dv2, dx2)
            f0x = fc0 + ff0
            f1y = fc1 + ff1
            f2z = fc2 + ff2
            t = mF * vr
            a0 += f0x
            a1 += f1y
            a2 += f2z
            dri += continuity_pair(t, rhoi, rhoj, inv_rhoj, MUL)
            owned_j = j < n_owned
            if owned_j:
                acc[j, 0] -= f0x
                acc[j, 1] -= f1y
                acc[j, 2] -= f2z
                drhodt[j] += continuity_pair(t, rhoj, rhoi, inv_rhoi, MUL)
            h00 = gradient_pair(F, dx0, dv0)
            h01 = gradient_pair(F, dx0, dv1)
            h02 = gradient_pair(F, dx0, dv2)
            h10 = gradient_pair(F, dx1, dv0)
            h11 = gradient_pair(F, dx1, dv1)
            h12 = gradient_pair(F, dx1, dv2)
            h20 = gradient_pair(F, dx2, dv0)
            h21 = gradient_pair(F, dx2, dv1)
            h22 = gradient_pair(F, dx2, dv2)
            g[0, 0] += h00
            g[0, 1] += h01
            g[0, 2] += h02
            g[1, 0] += h10
            g[1, 1] += h11
            g[1, 2] += h12
            g[2, 0] += h20
            g[2, 1] += h21
            g[2, 2] += h22
            if owned_j:
                gradv[j, 0, 0] += h00
                gradv[j, 0, 1] += h01
                gradv[j, 0, 2] += h02
                gradv[j, 1, 0] += h10
                gradv[j, 1, 1] += h11
                gradv[j, 1, 2] += h12
                gradv[j, 2, 0] += h20
                gradv[j, 2, 1] += h21
                gradv[j, 2, 2] += h22
            if virials is not None:
                h = 1.0 if owned_j else 0.5  # a pair with a ghost counts half (exact scaling)
                add_pair_virials(vrow, (h * dx0, h * dx1, h * dx2), (fc0, fc1, fc2), (ff0, ff1, ff2))
        acc[i, 0] += a0
        acc[i, 1] += a1
        acc[i, 2] += a2
        drhodt[i] += dri
        for a in range(3):
            for b in range(3):
                gradv[i, a, b] += g[a, b]
        if virials is not None:
            flush_virials(virials, vrow, mass)
    for i in range(n_owned):
        d_inv = volume_of(mass, rho[i], 0.0, MUL)
        for a in range(3):
            for b in range(3):
                gradv[i, a, b] *= d_inv


# --- half list, any D: the reference form (DIV), and the full model ---------------------------

@njit(cache=True, error_model="numpy")
def compute_rates(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                  visc_ab, acc, drhodt, gradv, virials=None, theta=None, nhat=None, chem=None, conductivity=0.0,
                  diffusivity=0.0, dEdt=None, dNdt=None):
    """One fused half-list pass for any D (DIV form, the full stress tensor): acceleration, continuity
    rate, SPH velocity gradient, and the optional virials, dE/dt and dN^d/dt (module notes).

    The reference form of pair_pass_2d and compute_rates_3d (equal to round-off) and the half-list
    pass of the full model. The virials go straight to the totals, pair by pair, weighted m (owned
    pair) or m/2 (pair with a ghost).
    """
    dim = x.shape[1]
    if virials is not None:
        virials[:, :, :] = 0.0
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    with_conduction, with_diffusion, two_kappa_m, half_m = model_constants(conductivity, diffusivity, mass)
    for i in range(n_owned):
        for a in range(dim):
            acc[i, a] = 0.0
            for b in range(dim):
                gradv[i, a, b] = 0.0
        drhodt[i] = 0.0
        if dEdt is not None:
            dEdt[i] = 0.0
        if dNdt is not None:
            dNdt[i] = 0.0
    dx = np.empty(dim)
    dv = np.empty(dim)
    ai = np.empty(dim)
    gi = np.empty((dim, dim))
    for i in range(n_owned):
        rhoi = rho[i]
        thi, tni, chi = model_row(theta, nhat, chem, i, dEdt, dNdt)
        zero_row(ai, gi, dim)
        drhoi = 0.0
        ei = 0.0
        ni = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = separation(x, i, j, dim, dx)
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            vr, v2 = velocity_difference(v, i, j, dim, dx, dv, dEdt is not None)
            rhoj = rho[j]
            mF, cv, fe = pair_coefficients(F, r2, vr, rhoi, rhoj, 0.0, 0.0, mass, visc_ab, DIV)
            owned_j = j < n_owned
            t = mF * vr
            drhoi += continuity_pair(t, rhoi, rhoj, 0.0, DIV)
            if owned_j:
                drhodt[j] += continuity_pair(t, rhoj, rhoi, 0.0, DIV)
            for a in range(dim):
                s = 0.0
                for b in range(dim):
                    s += (stress_rho2[i, a, b] + stress_rho2[j, a, b]) * dx[b]
                    h = gradient_pair(F, dx[a], dv[b])
                    gi[a, b] += h
                    if owned_j:
                        gradv[j, a, b] += h
                fc, ff = momentum_pair(mF, s, cv, visc_a, fe, dv[a], dx[a])
                f = fc + ff
                ai[a] += f
                if owned_j:
                    acc[j, a] -= f
                if virials is not None:
                    weight = mass if owned_j else half_m
                    for c in range(dim):
                        virials[0, c, a] += virial_pair(weight * dx[c], fc)
                        virials[1, c, a] += virial_pair(weight * dx[c], ff)
            if dEdt is not None:
                heat = heating_pair(half_m, cv, visc_a, v2, fe, vr)
                ei += heat
                if owned_j:
                    dEdt[j] += heat
                if with_conduction:
                    qc = conduction_pair(two_kappa_m, cv, thi, theta[j])
                    ei -= qc
                    if owned_j:
                        dEdt[j] += qc
            if dNdt is not None:
                if with_diffusion:
                    Fr = over_rho_pair(F, rhoi, rhoj, 0.0, 0.0, DIV)
                    flux = number_flux_pair(diffusivity, Fr, tni, theta[j] * nhat[j], chi, chem[j])
                    ni -= flux
                    if owned_j:
                        dNdt[j] += flux
        drhodt[i] += drhoi
        if dEdt is not None:
            dEdt[i] += ei
        if dNdt is not None:
            dNdt[i] += ni
        for a in range(dim):
            acc[i, a] += ai[a]
            for b in range(dim):
                gradv[i, a, b] += gi[a, b]
    for i in range(n_owned):
        d_inv = volume_of(mass, rho[i], 0.0, DIV)
        for a in range(dim):
            for b in range(dim):
                gradv[i, a, b] *= d_inv
        if dEdt is not None:
            dEdt[i] -= reversible_work(stress_rho2, gradv, i, mass, rho[i])
        if dNdt is not None:
            dNdt[i] *= mass


# --- gather loops (deterministic mode) --------------------------------------------------------
# The momentum pair term of (j, i) is the exact negative of that of (i, j): differences x_i - x_j,
# v_i - v_j, sums S_i + S_j, products symmetric in i and j (GATHER form); conduction and diffusion
# are likewise exact negatives, the viscous heating an exact copy. The three loops do the same
# arithmetic in the same order: bit-identical results (the virials, summed over rows, to round-off).


@njit(cache=True, error_model="numpy")
def compute_rates_gather(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                         visc_ab, acc, drhodt, gradv, virials=None, theta=None, nhat=None, chem=None,
                         conductivity=0.0, diffusivity=0.0, dEdt=None, dNdt=None):
    """The rates in gather form over a full list: the arguments, outputs and physics of compute_rates.

    acc[i], drhodt[i], gradv[i] (dEdt[i], dNdt[i]) accumulate only the terms of row i, in list order:
      acc[i]    = sum_j f_ij,  f_ij = m F (S_i + S_j).x_ij - m F (1/rho_i)(1/rho_j) [a v_ij + a b (e.v_ij) e]
                  with f_ji = -f_ij exactly (bitwise), so total momentum is conserved to round-off;
      drhodt[i] = -rho_i sum_j (m F v_ij.x_ij) (1/rho_j);
      gradv[i]  = (m/rho_i) sum_j F x_ij (x) v_ij.
    virials: every listed pair (i, j) within rc with weight m/2 (each pair is seen from both sides,
    on this or another rank); summed over rows in storage order, so (unlike the per-row rates) they
    are equal to round-off, not bitwise, across decompositions; None skips them (the step: they cost
    ~25 % of the kernel); acc, drhodt, gradv are the same either way.
    D = 2 and D = 3 run specialised loops with scalar locals (bit-identical to the generic one).
    """
    if x.shape[1] == 2:
        _rates_gather_2d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                         visc_ab, acc, drhodt, gradv, virials, theta, nhat, chem, conductivity, diffusivity, dEdt,
                         dNdt)
    elif x.shape[1] == 3:
        _rates_gather_3d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                         visc_ab, acc, drhodt, gradv, virials, theta, nhat, chem, conductivity, diffusivity, dEdt,
                         dNdt)
    else:
        _rates_gather_nd(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                         visc_ab, acc, drhodt, gradv, virials, theta, nhat, chem, conductivity, diffusivity, dEdt,
                         dNdt)


@njit(cache=True, error_model="numpy")
def _rates_gather_nd(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                     visc_ab, acc, drhodt, gradv, virials=None, theta=None, nhat=None, chem=None, conductivity=0.0,
                     diffusivity=0.0, dEdt=None, dNdt=None):
    """compute_rates_gather for any D (the reference form; _rates_gather_2d, _3d are its fast copies)."""
    dim = x.shape[1]
    if virials is not None:
        virials[:, :, :] = 0.0
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    with_conduction, with_diffusion, two_kappa_m, half_m = model_constants(conductivity, diffusivity, mass)
    dx = np.empty(dim)
    dv = np.empty(dim)
    ai = np.empty(dim)
    gi = np.empty((dim, dim))
    vrow = np.zeros((2, dim, dim))  # virial sums of row i: conservative, friction
    for i in range(n_owned):
        rhoi = rho[i]
        inv_rhoi = 1.0 / rhoi
        thi, tni, chi = model_row(theta, nhat, chem, i, dEdt, dNdt)
        zero_row(ai, gi, dim)
        dri = 0.0
        ei = 0.0
        ni = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = separation(x, i, j, dim, dx)
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            vr, v2 = velocity_difference(v, i, j, dim, dx, dv, dEdt is not None)
            rhoj = rho[j]
            inv_rhoj = 1.0 / rhoj
            mF, cv, fe = pair_coefficients(F, r2, vr, rhoi, rhoj, inv_rhoi, inv_rhoj, mass, visc_ab, GATHER)
            dri += continuity_pair(mF * vr, rhoi, rhoj, inv_rhoj, GATHER)
            for a in range(dim):
                s = 0.0
                for b in range(dim):
                    s += (stress_rho2[i, a, b] + stress_rho2[j, a, b]) * dx[b]
                    gi[a, b] += gradient_pair(F, dx[a], dv[b])
                fc, ff = momentum_pair(mF, s, cv, visc_a, fe, dv[a], dx[a])
                ai[a] += fc + ff
                if virials is not None:
                    for c in range(dim):
                        vrow[0, c, a] += virial_pair(dx[c], fc)
                        vrow[1, c, a] += virial_pair(dx[c], ff)
            if dEdt is not None:
                ei += heating_pair(half_m, cv, visc_a, v2, fe, vr)
                if with_conduction:
                    ei -= conduction_pair(two_kappa_m, cv, thi, theta[j])
            if dNdt is not None:
                if with_diffusion:
                    Fr = over_rho_pair(F, rhoi, rhoj, inv_rhoi, inv_rhoj, GATHER)
                    ni -= number_flux_pair(diffusivity, Fr, tni, theta[j] * nhat[j], chi, chem[j])
        drhodt[i] = continuity_row(rhoi, dri)
        d_inv = volume_of(mass, rhoi, inv_rhoi, GATHER)
        for a in range(dim):
            acc[i, a] = ai[a]
            for b in range(dim):
                gradv[i, a, b] = gi[a, b] * d_inv
        if virials is not None:
            flush_virials(virials, vrow, half_m)
        if dEdt is not None:
            dEdt[i] = ei - reversible_work(stress_rho2, gradv, i, mass, rhoi)
        if dNdt is not None:
            dNdt[i] = mass * ni


@njit(cache=True, error_model="numpy")
def _rates_gather_2d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                     visc_ab, acc, drhodt, gradv, virials=None, theta=None, nhat=None, chem=None, conductivity=0.0,
                     diffusivity=0.0, dEdt=None, dNdt=None):
    """compute_rates_gather for D = 2: scalar locals; the entries within rc are first compacted without
    a branch (as in pair_pass_2d), then the pair terms run over them. The arithmetic and order of
    _rates_gather_nd: bit-identical results."""
    if virials is not None:
        virials[:, :, :] = 0.0
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    with_conduction, with_diffusion, two_kappa_m, half_m = model_constants(conductivity, diffusivity, mass)
    longest = 0
    for i in range(n_owned):
        m = nbr_start[i + 1] - nbr_start[i]
        if m > longest:
            longest = m
    near_row = np.empty(longest, np.int64)
    near_dx0 = np.empty(longest)
    near_dx1 = np.empty(longest)
    near_r2 = np.empty(longest)
    vrow = np.zeros((2, 2, 2))  # virial sums of row i: conservative, friction
    for i in range(n_owned):
        m = compact_row_2d(x, nbr_rows[nbr_start[i]:nbr_start[i + 1]], i, rc2, False, near_row, near_r2, near_dx0,
                           near_dx1)
        vi0 = v[i, 0]
        vi1 = v[i, 1]
        rhoi = rho[i]
        inv_rhoi = 1.0 / rhoi
        sxx = stress_rho2[i, 0, 0]
        sxy = stress_rho2[i, 0, 1]
        syx = stress_rho2[i, 1, 0]
        syy = stress_rho2[i, 1, 1]
        thi, tni, chi = model_row(theta, nhat, chem, i, dEdt, dNdt)
        a0 = 0.0
        a1 = 0.0
        dri = 0.0
        g00 = 0.0
        g01 = 0.0
        g10 = 0.0
        g11 = 0.0
        ei = 0.0
        ni = 0.0
        for q in range(m):
            j = near_row[q]
            dx0 = near_dx0[q]
            dx1 = near_dx1[q]
            r2 = near_r2[q]
            F = pair_f(r2, inv_rc, f0, kernel_id)
            dv0 = vi0 - v[j, 0]
            dv1 = vi1 - v[j, 1]
            vr = dv0 * dx0 + dv1 * dx1
            rhoj = rho[j]
            inv_rhoj = 1.0 / rhoj
            mF, cv, fe = pair_coefficients(F, r2, vr, rhoi, rhoj, inv_rhoi, inv_rhoj, mass, visc_ab, GATHER)
            txx = sxx + stress_rho2[j, 0, 0]
            txy = sxy + stress_rho2[j, 0, 1]
            tyx = syx + stress_rho2[j, 1, 0]
            tyy = syy + stress_rho2[j, 1, 1]
            fc0, ff0 = momentum_pair(mF, txx * dx0 + txy * dx1, cv, visc_a, fe, dv0, dx0)
            fc1, ff1 = momentum_pair(mF, tyx * dx0 + tyy * dx1, cv, visc_a, fe, dv1, dx1)
            a0 += fc0 + ff0
            a1 += fc1 + ff1
            dri += continuity_pair(mF * vr, rhoi, rhoj, inv_rhoj, GATHER)
            g00 += gradient_pair(F, dx0, dv0)
            g01 += gradient_pair(F, dx0, dv1)
            g10 += gradient_pair(F, dx1, dv0)
            g11 += gradient_pair(F, dx1, dv1)
            if virials is not None:
                add_pair_virials(vrow, (dx0, dx1), (fc0, fc1), (ff0, ff1))
            if dEdt is not None:
                ei += heating_pair(half_m, cv, visc_a, dv0 * dv0 + dv1 * dv1, fe, vr)
                if with_conduction:
                    ei -= conduction_pair(two_kappa_m, cv, thi, theta[j])
            if dNdt is not None:
                if with_diffusion:
                    Fr = over_rho_pair(F, rhoi, rhoj, inv_rhoi, inv_rhoj, GATHER)
                    ni -= number_flux_pair(diffusivity, Fr, tni, theta[j] * nhat[j], chi, chem[j])
        acc[i, 0] = a0
        acc[i, 1] = a1
        drhodt[i] = continuity_row(rhoi, dri)
        d_inv = volume_of(mass, rhoi, inv_rhoi, GATHER)
        gradv[i, 0, 0] = g00 * d_inv
        gradv[i, 0, 1] = g01 * d_inv
        gradv[i, 1, 0] = g10 * d_inv
        gradv[i, 1, 1] = g11 * d_inv
        if virials is not None:
            flush_virials(virials, vrow, half_m)
        if dEdt is not None:
            dEdt[i] = ei - reversible_work(stress_rho2, gradv, i, mass, rhoi)
        if dNdt is not None:
            dNdt[i] = mass * ni


@njit(cache=True, error_model="numpy")
def _rates_gather_3d(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                     visc_ab, acc, drhodt, gradv, virials=None, theta=None, nhat=None, chem=None, conductivity=0.0,
                     diffusivity=0.0, dEdt=None, dNdt=None):
    """compute_rates_gather for D = 3 with scalar locals, the arithmetic and order of
    _rates_gather_nd: bit-identical results."""
    if virials is not None:
        virials[:, :, :] = 0.0
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    with_conduction, with_diffusion, two_kappa_m, half_m = model_constants(conductivity, diffusivity, mass)
    vrow = np.zeros((2, 3, 3))  # virial sums of row i: conservative, friction
    for i in range(n_owned):
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        vi0 = v[i, 0]
        vi1 = v[i, 1]
        vi2 = v[i, 2]
        rhoi = rho[i]
        inv_rhoi = 1.0 / rhoi
        s00 = stress_rho2[i, 0, 0]
        s01 = stress_rho2[i, 0, 1]
        s02 = stress_rho2[i, 0, 2]
        s10 = stress_rho2[i, 1, 0]
        s11 = stress_rho2[i, 1, 1]
        s12 = stress_rho2[i, 1, 2]
        s20 = stress_rho2[i, 2, 0]
        s21 = stress_rho2[i, 2, 1]
        s22 = stress_rho2[i, 2, 2]
        thi, tni, chi = model_row(theta, nhat, chem, i, dEdt, dNdt)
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
        ei = 0.0
        ni = 0.0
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
            mF, cv, fe = pair_coefficients(F, r2, vr, rhoi, rhoj, inv_rhoi, inv_rhoj, mass, visc_ab, GATHER)
            dri += continuity_pair(mF * vr, rhoi, rhoj, inv_rhoj, GATHER)
            fc0, ff0 = momentum_pair(mF, (s00 + stress_rho2[j, 0, 0]) * dx0 + (s01 + stress_rho2[j, 0, 1]) * dx1
                                     + (s02 + stress_rho2[j, 0, 2]) * dx2, cv, visc_a, fe, dv0, dx0)
            fc1, ff1 = momentum_pair(mF, (s10 + stress_rho2[j, 1, 0]) * dx0 + (s11 + stress_rho2[j, 1, 1]) * dx1
                                     + (s12 + stress_rho2[j, 1, 2]) * dx2, cv, visc_a, fe, dv1, dx1)
            fc2, ff2 = momentum_pair(mF, (s20 + stress_rho2[j, 2, 0]) * dx0 + (s21 + stress_rho2[j, 2, 1]) * dx1
                                     + (s22 + stress_rho2[j, 2, 2]) * dx2, cv, visc_a, fe, dv2, dx2)
            a0 += fc0 + ff0
            a1 += fc1 + ff1
            a2 += fc2 + ff2
            g00 += gradient_pair(F, dx0, dv0)
            g01 += gradient_pair(F, dx0, dv1)
            g02 += gradient_pair(F, dx0, dv2)
            g10 += gradient_pair(F, dx1, dv0)
            g11 += gradient_pair(F, dx1, dv1)
            g12 += gradient_pair(F, dx1, dv2)
            g20 += gradient_pair(F, dx2, dv0)
            g21 += gradient_pair(F, dx2, dv1)
            g22 += gradient_pair(F, dx2, dv2)
            if virials is not None:
                add_pair_virials(vrow, (dx0, dx1, dx2), (fc0, fc1, fc2), (ff0, ff1, ff2))
            if dEdt is not None:
                ei += heating_pair(half_m, cv, visc_a, dv0 * dv0 + dv1 * dv1 + dv2 * dv2, fe, vr)
                if with_conduction:
                    ei -= conduction_pair(two_kappa_m, cv, thi, theta[j])
            if dNdt is not None:
                if with_diffusion:
                    Fr = over_rho_pair(F, rhoi, rhoj, inv_rhoi, inv_rhoj, GATHER)
                    ni -= number_flux_pair(diffusivity, Fr, tni, theta[j] * nhat[j], chi, chem[j])
        acc[i, 0] = a0
        acc[i, 1] = a1
        acc[i, 2] = a2
        drhodt[i] = continuity_row(rhoi, dri)
        d_inv = volume_of(mass, rhoi, inv_rhoi, GATHER)
        gradv[i, 0, 0] = g00 * d_inv
        gradv[i, 0, 1] = g01 * d_inv
        gradv[i, 0, 2] = g02 * d_inv
        gradv[i, 1, 0] = g10 * d_inv
        gradv[i, 1, 1] = g11 * d_inv
        gradv[i, 1, 2] = g12 * d_inv
        gradv[i, 2, 0] = g20 * d_inv
        gradv[i, 2, 1] = g21 * d_inv
        gradv[i, 2, 2] = g22 * d_inv
        if virials is not None:
            flush_virials(virials, vrow, half_m)
        if dEdt is not None:
            dEdt[i] = ei - reversible_work(stress_rho2, gradv, i, mass, rhoi)
        if dNdt is not None:
            dNdt[i] = mass * ni


# --- summation density (Eq. 1) ------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def compute_density_sum(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho, near_rows=None,
                        near_mid=None, near_end=None):
    """Summation density (Eq. 1), half list: rho_i = m (W(0) + sum_j W(r_ij)) for owned rows.

    near_rows, near_mid, near_end (D = 2 only; None: not written): the entries of each owned row i within
    rc (r^2 < rc^2), in list order, at near_rows[nbr_start[i]:near_end[i]] (the same slots as the list),
    its owned entries first, up to near_mid[i] (the list keeps a row's owned neighbours before its
    ghosts): a list that pair_pass_2d reads in place of nbr_rows at the same x, with the same pairs in
    the same order (it drops r^2 = 0 itself), without compacting the entries beyond rc again."""
    if x.shape[1] == 2:
        _density_sum_2d(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho, near_rows, near_mid, near_end)
    else:
        _density_sum_nd(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho)


@njit(cache=True, error_model="numpy")
def _density_sum_nd(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho):
    """compute_density_sum for any D: the plain loop (the reference order of _density_sum_2d)."""
    dim = x.shape[1]
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    for i in range(n_owned):
        rho[i] = mass * cw
    for i in range(n_owned):
        s = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = distance2(x, i, j, dim)
            if r2 >= rc2:
                continue
            w = density_pair(mass, r2, inv_rc, cw, kernel_id)
            s += w
            if j < n_owned:
                rho[j] += w
        rho[i] += s


@njit(cache=True, error_model="numpy")
def _density_sum_2d(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho, near_rows=None, near_mid=None,
                    near_end=None):
    """compute_density_sum for D = 2, bitwise the same sums in the same order: each row's entries
    within rc are compacted first without a branch (the cut-off test is unpredictable), their
    m W(r) then computed in a loop that vectorises (the square roots), then summed in list order.
    1.6x faster than the plain loop at 4e4 particles (measured). With near_rows (compute_density_sum)
    the compacted rows are kept, at no cost: compacted into near_rows in place of a scratch."""
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    longest = 0
    for i in range(n_owned):
        rho[i] = mass * cw
        longest = max(longest, nbr_start[i + 1] - nbr_start[i])
    near_row = np.empty(longest, np.uint32)
    near_r2 = np.ones(longest + VECTOR_PAD)  # the W loop runs over whole vectors (pair_pass_2d)
    near_w = np.empty(longest + VECTOR_PAD)
    for i in range(n_owned):
        lo = nbr_start[i]
        rows = near_row if near_rows is None else near_rows[lo:nbr_start[i + 1]]
        m = compact_row_2d(x, nbr_rows[lo:nbr_start[i + 1]], i, rc2, True, rows, near_r2)
        for q in range((m + VECTOR_PAD - 1) & -VECTOR_PAD):
            near_w[q] = density_pair(mass, near_r2[q], inv_rc, cw, kernel_id)
        s = 0.0
        n_near_owned = 0
        for q in range(m):
            w = near_w[q]
            s += w
            j = rows[q]
            if j < n_owned:
                rho[j] += w
                n_near_owned += 1
        rho[i] += s
        if near_rows is not None:
            near_mid[i] = lo + n_near_owned
            near_end[i] = lo + m


@njit(cache=True, error_model="numpy")
def compute_density_sum_gather(x, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, rho):
    """compute_density_sum in gather form: rho_i = m W(0) + sum_j m W(r_ij), self term first,
    then the full list of row i in order; only rho[i] of owned rows is written."""
    dim = x.shape[1]
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    for i in range(n_owned):
        s = mass * cw
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = distance2(x, i, j, dim)
            if r2 >= rc2:
                continue
            s += density_pair(mass, r2, inv_rc, cw, kernel_id)
        rho[i] = s


# --- concentration gradient (particle shifting) ----------------------------------------------

@njit(cache=True, error_model="numpy")
def compute_concentration_gradient(x, rho, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """grad C_i = sum_j V_j grad W(r_ij) = -sum_j (m/rho_j) F_ij x_ij for owned rows [L^-1], half list.

    C_i = sum_j V_j W_ij is 1 for an ideal arrangement; its gradient points to
    where particles crowd (used by particle shifting).
    """
    dim = x.shape[1]
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    for i in range(n_owned):
        for a in range(dim):
            out[i, a] = 0.0
    for i in range(n_owned):
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = distance2(x, i, j, dim)
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            for a in range(dim):
                d = x[i, a] - x[j, a]
                out[i, a] -= gradc_pair(mass, rho[j], F, d)
                if j < n_owned:
                    out[j, a] += gradc_pair(mass, rho[i], F, d)


@njit(cache=True, error_model="numpy")
def compute_concentration_gradient_gather(x, rho, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """compute_concentration_gradient in gather form over a full list:
    out[i] = -sum_j (m/rho_j) F_ij x_ij, the terms of row i in list order [L^-1]."""
    dim = x.shape[1]
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    for i in range(n_owned):
        for a in range(dim):
            out[i, a] = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = distance2(x, i, j, dim)
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            for a in range(dim):
                out[i, a] -= gradc_pair(mass, rho[j], F, x[i, a] - x[j, a])


# --- Brookshaw's Laplacian (conformation diffusion) --------------------------------------------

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
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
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
            F = pair_f(r2, inv_rc, f0, kernel_id)
            inv_rhoj = rows[j, 2]
            fj0 = rows[j, 3]
            fj1 = rows[j, 4]
            fj2 = rows[j, 5]
            s0 += laplacian_pair(mass, F, inv_rhoj, fj0, fi0)
            s1 += laplacian_pair(mass, F, inv_rhoj, fj1, fi1)
            s2 += laplacian_pair(mass, F, inv_rhoj, fj2, fi2)
            if j < n_owned:
                out[j, 0] -= laplacian_pair(mass, F, inv_rhoi, fj0, fi0)
                out[j, 1] -= laplacian_pair(mass, F, inv_rhoi, fj1, fi1)
                out[j, 2] -= laplacian_pair(mass, F, inv_rhoi, fj2, fi2)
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
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    for i in range(n_owned):
        for c in range(n_comp):
            out[i, c] = 0.0
    for i in range(n_owned):
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = distance2(rows, i, j, dim)
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            owned_j = j < n_owned
            for c in range(n_comp):
                fj = rows[j, dim + 1 + c]
                fi = rows[i, dim + 1 + c]
                out[i, c] += laplacian_pair(mass, F, rows[j, dim], fj, fi)
                if owned_j:
                    out[j, c] -= laplacian_pair(mass, F, rows[i, dim], fj, fi)


@njit(cache=True, error_model="numpy")
def compute_field_laplacian_gather(rows, dim, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, out):
    """compute_field_laplacian in gather form over a full list: the terms of row i in list order."""
    n_comp = rows.shape[1] - dim - 1
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    for i in range(n_owned):
        for c in range(n_comp):
            out[i, c] = 0.0
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            r2 = distance2(rows, i, j, dim)
            if r2 >= rc2 or r2 == 0.0:
                continue
            F = pair_f(r2, inv_rc, f0, kernel_id)
            for c in range(n_comp):
                out[i, c] += laplacian_pair(mass, F, rows[j, dim], rows[j, dim + 1 + c], rows[i, dim + 1 + c])


# --- solid boundary particles (walls) -------------------------------------------------------

# damping of the slopes of the stress fit, relative to sum_f W rc^2 (a solid row far in the wall sees one or
# two rows of fluid: its slope normal to them is undetermined, and the damped fit falls back to the mean)
STRESS_FIT_DAMPING = 1e-3


@njit(cache=True, error_model="numpy")
def extrapolate_solid_rows(x, v, rho, aux, s_begin, s_end, list_start, list_rows, wall_velocity, surface, gravity, rc,
                           cw, kernel_id, mass, inv_c2, rho_alone, n_tensor, min_distance, theta_column=-1,
                           wall_temperature=None):
    """The fields that solid rows s in [s_begin, s_end) carry for the fluid's pair terms, extrapolated from
    their fluid neighbours f (entries list_start[s - s_begin] ... of list_rows) with the kernel weights
    W_sf = W(r_sf) (after Adami, Hu & Adams, J. Comput. Phys. 231, 7057, 2012):
      v_s   = U_s + (vbar - U_s) phi_s/phibar,  vbar = sum_f v_f W_sf / sum_f W_sf, phibar = sum_f phi_f W_sf /
              sum_f W_sf, with phi the signed distance from the body's surface (> 0 in the fluid): the line
              through U_s at the surface and the fluid's mean velocity at its mean distance, continued into
              the wall (no slip and no penetration, exact for a velocity linear in the distance; Adami's
              2 U_s - vbar is the case phi_s = -phibar, first order: measured 1 % slip in Oldroyd-B Poiseuille
              flow at 40 x 40); phibar is taken at least min_distance (half a lattice spacing: on a lattice
              it is never less), because a fluid particle that slid close to a curved surface would
              otherwise multiply vbar without bound in the deep solid rows, and with it the friction (a
              fast oscillation that grew to 3e4 times the body force next to a cylinder, measured);
      rho_s = [sum_f rho_f W_sf + g_s . sum_f rho_f x_sf W_sf / c^2] / sum_f W_sf
                                                                the pressure P = c^2 rho + const extrapolated,
                                                                with the hydrostatic part of the body force g_s;
      aux_s[:n_tensor] = a, the value at x_s of the linear fit a + b.(x - x_s) of the polymer stress
                         that minimises sum_f W_sf (aux_f - a - b.x_fs)^2 + damping |b|^2 (a stress that
                         varies linearly across the wall, as in channel flow, is continued exactly; the
                         plain mean would leave the wall's stress at the fluid's mean, measured 1.7 %
                         too fast in Oldroyd-B Poiseuille flow at 40 x 40);
      aux_s[theta_column] (the energy equation's temperature, when theta_column >= 0), replacing the fit:
              a body at temperature T_s = wall_temperature[s - s_begin]: T_s + (thetabar - T_s) phi_s/phibar,
              the velocity's line (thetabar the W-weighted mean); an adiabatic one (T_s NaN): the mean of
              the theta_f weighted by F_sf/rho_f, the conduction pair's weights (conduction_pair: m F/(rho_f
              rho_s)), so that the heat the fluid conducts into the solid row sums to zero.
    A solid row with no fluid within rc gets U_s, rho_alone and 0. Sums in list order (particle-id order:
    the same values on any decomposition). v [L/T], rho [M L^-D], gravity (rows, D) [L T^-2], inv_c2 = 1/c^2;
    surface (rows, 2 D + 2): the solid row's body surface, [n | offset | c | R]: the cylinder
    phi(x) = |(x - c)_xy| - R (along z) when R > 0, else the plane phi(x) = n.x - offset.
    """
    if x.shape[1] == 2 and n_tensor <= 4 and theta_column < 0:
        _extrapolate_solid_rows_2d(x, v, rho, aux, s_begin, s_end, list_start, list_rows, wall_velocity, surface,
                                   gravity, rc, cw, kernel_id, mass, inv_c2, rho_alone, n_tensor, min_distance)
    else:
        _extrapolate_solid_rows_nd(x, v, rho, aux, s_begin, s_end, list_start, list_rows, wall_velocity, surface,
                                   gravity, rc, cw, kernel_id, mass, inv_c2, rho_alone, n_tensor, min_distance,
                                   theta_column, wall_temperature)


@njit(cache=True, error_model="numpy")
def _extrapolate_solid_rows_nd(x, v, rho, aux, s_begin, s_end, list_start, list_rows, wall_velocity, surface,
                               gravity, rc, cw, kernel_id, mass, inv_c2, rho_alone, n_tensor, min_distance,
                               theta_column, wall_temperature):
    """extrapolate_solid_rows for any D, fitted columns and temperature (the loops)."""
    dim = x.shape[1]
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    vs = np.zeros(dim)
    p = np.zeros(dim + 1)  # the fit's basis at a neighbour: [1, x_f - x_s]
    p[0] = 1.0
    M = np.zeros((dim + 1, dim + 1))
    R = np.zeros((dim + 1, max(n_tensor, 1)))
    for s in range(s_begin, s_end):
        row = s - s_begin
        w_sum = 0.0
        rho_sum = 0.0
        head = 0.0  # g_s . sum_f rho_f x_sf W_sf
        phi_sum = 0.0
        theta_sum = 0.0  # sum_f theta_f W_sf
        cond_sum = 0.0  # sum_f F_sf/rho_f, and with theta_f
        cond_theta = 0.0
        phi_s = surface_distance(surface, row, x, s, dim)
        vs[:] = 0.0
        M[:, :] = 0.0
        R[:, :] = 0.0
        for k in range(list_start[row], list_start[row + 1]):
            f = list_rows[k]
            r2 = distance2(x, s, f, dim)
            if r2 >= rc2:
                continue
            W = density_pair(mass, r2, inv_rc, cw, kernel_id)  # m W: the mass cancels in the ratios
            w_sum += W
            rho_sum += rho[f] * W
            phi_sum += surface_distance(surface, row, x, f, dim) * W
            if theta_column >= 0:
                theta_sum += aux[f, theta_column] * W
                Fr = pair_f(r2, inv_rc, f0, kernel_id) / rho[f]
                cond_sum += Fr
                cond_theta += Fr * aux[f, theta_column]
            for a in range(dim):
                p[a + 1] = x[f, a] - x[s, a]
                vs[a] += v[f, a] * W
                head -= hydrostatic_term(gravity[row, a], rho[f], p[a + 1], W)
            for a in range(dim + 1):
                for b in range(dim + 1):
                    M[a, b] += W * p[a] * p[b]
                for c in range(n_tensor):
                    R[a, c] += W * p[a] * aux[f, c]
        if w_sum > 0.0:
            ratio = surface_ratio(phi_s, phi_sum, w_sum, min_distance)
            for a in range(dim):
                v[s, a] = wall_line(wall_velocity[row, a], vs[a], w_sum, ratio)
            rho[s] = solid_density(rho_sum, head, inv_c2, w_sum)
            for a in range(1, dim + 1):
                M[a, a] += fit_damping(w_sum, rc2)
            solve_in_place(M, R, dim + 1, n_tensor)
            for c in range(n_tensor):
                aux[s, c] = R[0, c]
            if theta_column >= 0:
                T_s = wall_temperature[row]
                if np.isnan(T_s):
                    aux[s, theta_column] = cond_theta / cond_sum
                else:
                    aux[s, theta_column] = wall_line(T_s, theta_sum, w_sum, ratio)
        else:
            for a in range(dim):
                v[s, a] = wall_velocity[row, a]
            rho[s] = rho_alone
            for c in range(n_tensor):
                aux[s, c] = 0.0


@njit(cache=True, error_model="numpy")
def _extrapolate_solid_rows_2d(x, v, rho, aux, s_begin, s_end, list_start, list_rows, wall_velocity, surface,
                               gravity, rc, cw, kernel_id, mass, inv_c2, rho_alone, n_tensor, min_distance):
    """extrapolate_solid_rows for D = 2, at most 4 fitted columns and no temperature: the same operations in
    the same order (bitwise the same rows), the sums over a row's neighbours in scalar locals instead of
    the small M, R and p arrays of the loops over D (1.8x faster on the channel with cylinders; those loops
    with D a constant 2 were 1.6x slower than this, and filling M and R for a shared finish 1.2x, measured).
    The formulas are the loops' own: hydrostatic_term, surface_ratio, wall_line, solid_density,
    fit_damping."""
    rc2, f0, inv_rc = kernel_constants(rc, cw, kernel_id)
    M = np.zeros((3, 3))
    R = np.zeros((3, max(n_tensor, 1)))
    longest = 0
    for row in range(s_end - s_begin):
        longest = max(longest, list_start[row + 1] - list_start[row])
    width = longest + VECTOR_PAD
    near_row = np.zeros(width, np.uint32)  # rows beyond a row's count stay valid indices (the loops read them)
    near_r2 = np.ones(width)
    near_x0 = np.zeros(width)
    near_x1 = np.zeros(width)
    near_w = np.empty(width)
    near_phi = np.empty(width)
    for s in range(s_begin, s_end):
        row = s - s_begin
        xs0 = x[s, 0]
        xs1 = x[s, 1]
        g0 = gravity[row, 0]
        g1 = gravity[row, 1]
        w_sum = rho_sum = head = phi_sum = vs0 = vs1 = 0.0
        m00 = m01 = m02 = m11 = m12 = m21 = m22 = 0.0
        r00 = r01 = r02 = r03 = r10 = r11 = r12 = r13 = r20 = r21 = r22 = r23 = 0.0
        phi_s = surface_distance(surface, row, x, s, 2)
        # the fluid neighbours within rc, compacted without a branch, then their W and phi in a loop that
        # vectorises (the square roots), then the sums in list order
        m = compact_row_2d(x, list_rows[list_start[row]:list_start[row + 1]], s, rc2, True, near_row, near_r2)
        padded = (m + VECTOR_PAD - 1) & -VECTOR_PAD
        for q in range(padded):  # the neighbours' positions into contiguous scratch, for the loops below
            f = near_row[q]
            near_x0[q] = x[f, 0]
            near_x1[q] = x[f, 1]
        for q in range(padded):
            near_w[q] = density_pair(mass, near_r2[q], inv_rc, cw, kernel_id)
        radius = surface[row, 5]
        if radius > 0.0:  # the branch out of the loop, so that its square roots vectorise
            c0 = surface[row, 3]
            c1 = surface[row, 4]
            for q in range(padded):
                near_phi[q] = cylinder_distance(c0, c1, radius, near_x0[q], near_x1[q])
        else:
            for q in range(padded):
                near_phi[q] = surface_distance(surface, row, x, near_row[q], 2)
        for q in range(m):
            f = near_row[q]
            W = near_w[q]
            rho_f = rho[f]
            w_sum += W
            rho_sum += rho_f * W
            phi_sum += near_phi[q] * W
            p1 = near_x0[q] - xs0
            p2 = near_x1[q] - xs1
            vs0 += v[f, 0] * W
            vs1 += v[f, 1] * W
            head -= hydrostatic_term(g0, rho_f, p1, W)
            head -= hydrostatic_term(g1, rho_f, p2, W)
            w0 = W * 1.0  # W p_a with the basis p = [1, p1, p2], as the loops form it
            w1 = W * p1
            w2 = W * p2
            m00 += w0 * 1.0
            m01 += w0 * p1  # M[1, 0] is the same sum, w1 * 1.0 = W p1 (and M[2, 0] = M[0, 2])
            m02 += w0 * p2
            m11 += w1 * p1
            m12 += w1 * p2
            m21 += w2 * p1  # (W p2) p1: not always M[1, 2] to the last bit
            m22 += w2 * p2
            if n_tensor > 0:  # R[:, c] += W p aux_f,c, column by column
                r00, r10, r20 = _fit_column_terms(w0, w1, w2, aux[f, 0], r00, r10, r20)
            if n_tensor > 1:
                r01, r11, r21 = _fit_column_terms(w0, w1, w2, aux[f, 1], r01, r11, r21)
            if n_tensor > 2:
                r02, r12, r22 = _fit_column_terms(w0, w1, w2, aux[f, 2], r02, r12, r22)
            if n_tensor > 3:
                r03, r13, r23 = _fit_column_terms(w0, w1, w2, aux[f, 3], r03, r13, r23)
        if w_sum > 0.0:
            ratio = surface_ratio(phi_s, phi_sum, w_sum, min_distance)
            v[s, 0] = wall_line(wall_velocity[row, 0], vs0, w_sum, ratio)
            v[s, 1] = wall_line(wall_velocity[row, 1], vs1, w_sum, ratio)
            rho[s] = solid_density(rho_sum, head, inv_c2, w_sum)
            if n_tensor == 0:
                continue
            damping = fit_damping(w_sum, rc2)
            M[0, 0] = m00
            M[0, 1] = m01
            M[0, 2] = m02
            M[1, 0] = m01
            M[1, 1] = m11 + damping
            M[1, 2] = m12
            M[2, 0] = m02
            M[2, 1] = m21
            M[2, 2] = m22 + damping
            rs = (r00, r01, r02, r03, r10, r11, r12, r13, r20, r21, r22, r23)
            for c in range(n_tensor):
                R[0, c] = rs[c]
                R[1, c] = rs[4 + c]
                R[2, c] = rs[8 + c]
            solve_in_place(M, R, 3, n_tensor)
            for c in range(n_tensor):
                aux[s, c] = R[0, c]
        else:
            v[s, 0] = wall_velocity[row, 0]
            v[s, 1] = wall_velocity[row, 1]
            rho[s] = rho_alone
            for c in range(n_tensor):
                aux[s, c] = 0.0


# the solid rows' formulas (extrapolate_solid_rows), one home for both of its loops

@njit(inline="always")
def hydrostatic_term(g_a, rho_f, p_a, W):
    """g_a rho_f (x_f - x_s)_a W_sf: a neighbour's term of the hydrostatic head, subtracted (x_sf = -p)."""
    return g_a * rho_f * p_a * W


@njit(inline="always")
def surface_ratio(phi_s, phi_sum, w_sum, min_distance):
    """phi_s / phibar, phibar = sum_f phi_f W_sf / sum_f W_sf taken at least min_distance."""
    return phi_s / max(phi_sum / w_sum, min_distance)


@njit(inline="always")
def wall_line(wall_value, weighted_sum, w_sum, ratio):
    """The body's value at the surface continued through the fluid's weighted mean into the wall:
    U_s + (sum_f v_f W_sf / sum_f W_sf - U_s) phi_s/phibar (velocity, or a fixed wall temperature)."""
    return wall_value + (weighted_sum / w_sum - wall_value) * ratio


@njit(inline="always")
def solid_density(rho_sum, head, inv_c2, w_sum):
    """rho_s = [sum_f rho_f W_sf + g_s . sum_f rho_f x_sf W_sf / c^2] / sum_f W_sf."""
    return (rho_sum + head * inv_c2) / w_sum


@njit(inline="always")
def fit_damping(w_sum, rc2):
    """The damping of the stress fit's slopes, STRESS_FIT_DAMPING sum_f W_sf rc^2."""
    return STRESS_FIT_DAMPING * w_sum * rc2


@njit(inline="always")
def _fit_column_terms(w0, w1, w2, value, r0, r1, r2):
    """(r0, r1, r2) + (w0, w1, w2) value: one neighbour's terms of a column of the stress fit's right-hand side."""
    return r0 + w0 * value, r1 + w1 * value, r2 + w2 * value


@njit(inline="always")
def surface_distance(surface, row, x, i, dim):
    """phi(x_i) of the surface in surface[row] (extrapolate_solid_rows): > 0 in the fluid [L]."""
    radius = surface[row, 2 * dim + 1]
    if radius > 0.0:
        return cylinder_distance(surface[row, dim + 1], surface[row, dim + 2], radius, x[i, 0], x[i, 1])
    phi = -surface[row, dim]
    for a in range(dim):
        phi += surface[row, a] * x[i, a]
    return phi


@njit(inline="always")
def cylinder_distance(c0, c1, radius, x0, x1):
    """|(x0, x1) - (c0, c1)| - radius: the signed distance from a cylinder along z [L]."""
    d0 = x0 - c0
    d1 = x1 - c1
    return math.sqrt(d0 * d0 + d1 * d1) - radius


@njit(inline="always")
def solve_in_place(M, R, n, m):
    """R[:n, :m] <- M^-1 R by Gaussian elimination with partial pivoting (M[:n, :n] is overwritten; for
    the small symmetric positive definite systems of the stress fit)."""
    for col in range(n):
        pivot = col
        for r in range(col + 1, n):
            if abs(M[r, col]) > abs(M[pivot, col]):
                pivot = r
        if pivot != col:
            for c in range(n):
                M[col, c], M[pivot, c] = M[pivot, c], M[col, c]
            for c in range(m):
                R[col, c], R[pivot, c] = R[pivot, c], R[col, c]
        for r in range(col + 1, n):
            factor = M[r, col] / M[col, col]
            for c in range(col, n):
                M[r, c] -= factor * M[col, c]
            for c in range(m):
                R[r, c] -= factor * R[col, c]
    for col in range(n - 1, -1, -1):
        for c in range(m):
            total = R[col, c]
            for k in range(col + 1, n):
                total -= M[col, k] * R[k, c]
            R[col, c] = total / M[col, col]
