"""Per-row updates of the time integrator (the scheme: docs/physics.md#time-integration; the step:
docs/architecture.md#one-step-simulationadvance): kick-drift-kick halves, the Ornstein-Uhlenbeck
coefficients, the Lees-Edwards wrap, halo packing, the rebuild criterion, local sums, shifting."""
import math

import numpy as np
from numba import njit

# Per-row loops over D (or a few columns) are written once, in an inline="always" function that takes D as
# an argument; the kernel calls it with the literal 2 where D is 2, so that LLVM unrolls the inner loops
# (3-6x faster for these memory-light loops at 4e4 rows, measured), and with D otherwise: one body, the
# same operations in the same order, so the same bits either way.


@njit(cache=True, error_model="numpy")
def first_half(x, v, v_pred, rho, rho_pred, acc, drhodt, n, dt, evolve_rho):
    """Kick v and rho by dt/2, drift x by dt, predict v and rho at the new time.

    After the call: v = v^{n+1/2}, x = x^{n+1}, rho = rho^{n+1/2},
    v_pred = v + dt/2 a^n and rho_pred = rho + dt/2 drho^n (used by the rates).
    """
    if x.shape[1] == 2:  # (D a constant: module notes)
        _first_half_rows(x, v, v_pred, rho, rho_pred, acc, drhodt, n, dt, evolve_rho, 2)
    else:
        _first_half_rows(x, v, v_pred, rho, rho_pred, acc, drhodt, n, dt, evolve_rho, x.shape[1])


@njit(inline="always")
def _first_half_rows(x, v, v_pred, rho, rho_pred, acc, drhodt, n, dt, evolve_rho, dim):
    h = 0.5 * dt
    for i in range(n):
        for a in range(dim):
            vh = v[i, a] + h * acc[i, a]
            v[i, a] = vh
            x[i, a] += dt * vh
            v_pred[i, a] = vh + h * acc[i, a]
        if evolve_rho:
            rh = rho[i] + h * drhodt[i]
            rho[i] = rh
            rho_pred[i] = rh + h * drhodt[i]
        else:
            rho_pred[i] = rho[i]


@njit(cache=True, error_model="numpy")
def second_half(v, rho, acc, drhodt, n, dt, evolve_rho):
    """Final kick: v^{n+1} = v^{n+1/2} + dt/2 a^{n+1} (and rho likewise)."""
    if v.shape[1] == 2:
        _second_half_rows(v, rho, acc, drhodt, n, dt, evolve_rho, 2)
    else:
        _second_half_rows(v, rho, acc, drhodt, n, dt, evolve_rho, v.shape[1])


@njit(inline="always")
def _second_half_rows(v, rho, acc, drhodt, n, dt, evolve_rho, dim):
    h = 0.5 * dt
    for i in range(n):
        for a in range(dim):
            v[i, a] += h * acc[i, a]
        if evolve_rho:
            rho[i] += h * drhodt[i]


@njit(cache=True, inline="always")
def ou_coefficients(dt, relax_rate, noise_amp):
    """Exact Ornstein-Uhlenbeck step q <- decay q + sig xi for dq = -relax_rate q dt + noise_amp dU.

    The stationary variance noise_amp^2 / (2 relax_rate) is kept exactly for any dt.
    """
    decay = math.exp(-relax_rate * dt)
    if relax_rate > 0:
        return decay, noise_amp * math.sqrt((1.0 - decay * decay) / (2.0 * relax_rate))
    return decay, noise_amp * math.sqrt(dt)


@njit(cache=True, error_model="numpy")
def wrap_lees_edwards(x, v, v_pred, n, lengths, offset, shear_velocity):
    """Map owned rows back into the box; Lees-Edwards remap on y crossings.

    Through y = Ly: y -= Ly, x -= offset, v_x -= shear_velocity (= gdot Ly);
    through y = 0: the opposite. x (and z) are plainly periodic.
    Returns (n_up, n_down): crossings through the top and the bottom.
    """
    dim = x.shape[1]
    Lx = lengths[0]
    Ly = lengths[1]
    n_up = 0
    n_down = 0
    for i in range(n):
        if not (abs(x[i, 1]) < 4.0 * Ly):  # non-finite or far away: a broken state the guards report
            if math.isfinite(x[i, 1]):
                k = math.floor(x[i, 1] / Ly)
                x[i, 1] -= k * Ly
                x[i, 0] -= k * offset
                v[i, 0] -= k * shear_velocity
                v_pred[i, 0] -= k * shear_velocity
            continue
        while x[i, 1] >= Ly:
            x[i, 1] -= Ly
            x[i, 0] -= offset
            v[i, 0] -= shear_velocity
            v_pred[i, 0] -= shear_velocity
            n_up += 1
        while x[i, 1] < 0.0:
            x[i, 1] += Ly
            x[i, 0] += offset
            v[i, 0] += shear_velocity
            v_pred[i, 0] += shear_velocity
            n_down += 1
        for a in range(dim):
            if a == 1:
                continue
            La = lengths[a]
            if not math.isfinite(x[i, a]):
                continue
            xa = x[i, a] - math.floor(x[i, a] / La) * La
            if xa >= La:  # round-off guard
                xa -= La
            x[i, a] = xa
    return n_up, n_down


@njit(cache=True, error_model="numpy")
def pack_halo(x, v_pred, rho_pred, aux, rows, out):
    """out[k] = [x, v_pred, rho_pred, aux] of row rows[k] (a halo message, 2 D + 1 + W columns)."""
    dim = x.shape[1]
    width = aux.shape[1]
    for k in range(rows.shape[0]):
        r = rows[k]
        for a in range(dim):
            out[k, a] = x[r, a]
            out[k, dim + a] = v_pred[r, a]
        out[k, 2 * dim] = rho_pred[r]
        for c in range(width):
            out[k, 2 * dim + 1 + c] = aux[r, c]


@njit(cache=True, error_model="numpy")
def unpack_halo(buf, x, v_pred, rho_pred, aux, first_row, shift, image_y, slide, shear_velocity):
    """Write halo message rows into ghost rows first_row... with the image transform.

    x_g = (x_src + shift_g) + image_y_g * slide e_x   (slide: image displacement since the build)
    v_g = v_src + image_y_g * shear_velocity e_x;  rho and aux unchanged.
    The same arithmetic in the same order on any number of ranks.
    """
    dim = x.shape[1]
    width = aux.shape[1]
    for k in range(buf.shape[0]):
        r = first_row + k
        for a in range(dim):
            x[r, a] = buf[k, a] + shift[k, a]
            v_pred[r, a] = buf[k, dim + a]
        x[r, 0] += image_y[k] * slide
        v_pred[r, 0] += image_y[k] * shear_velocity
        rho_pred[r] = buf[k, 2 * dim]
        for c in range(width):
            aux[r, c] = buf[k, 2 * dim + 1 + c]


@njit(cache=True, error_model="numpy")
def copy_images(x, v_pred, rho_pred, aux, first_row, src, shift):
    """Periodic copies: row first_row + k = row src[k] shifted by shift[k] (src rows precede first_row)."""
    dim = x.shape[1]
    width = aux.shape[1]
    for k in range(src.shape[0]):
        r = first_row + k
        s = src[k]
        for a in range(dim):
            x[r, a] = x[s, a] + shift[k, a]
            v_pred[r, a] = v_pred[s, a]
        rho_pred[r] = rho_pred[s]
        for c in range(width):
            aux[r, c] = aux[s, c]


@njit(cache=True, error_model="numpy")
def outer_into(Q, n, aux):
    """aux[i, a D + b] = Q[i, 0, a] Q[i, 0, b]: tau of one Hookean dumbbell per particle (rows [0, n))."""
    dim = Q.shape[2]
    for i in range(n):
        for a in range(dim):
            for b in range(dim):
                aux[i, a * dim + b] = Q[i, 0, a] * Q[i, 0, b]


@njit(cache=True, error_model="numpy")
def first_half_scalar(value, value_pred, rate, n, dt):
    """Kick-predict of a scalar field (internal energy, dumbbell number) as first_half does for rho:
    value <- value + dt/2 rate (the half step), value_pred <- value + dt/2 rate (read by the pair terms)."""
    h = 0.5 * dt
    for i in range(n):
        vh = value[i] + h * rate[i]
        value[i] = vh
        value_pred[i] = vh + h * rate[i]


@njit(cache=True, error_model="numpy")
def second_half_scalar(value, rate, n, dt):
    """Final kick of a scalar field: value^{n+1} = value^{n+1/2} + dt/2 rate^{n+1}."""
    h = 0.5 * dt
    for i in range(n):
        value[i] += h * rate[i]


@njit(cache=True, error_model="numpy")
def strain_particles(x, Q, n, strain, y_mid):
    """Impulsive affine shear by `strain` (step-strain protocol): x += strain (y - y_mid) e_x and
    every sample dumbbell Q_x += strain Q_y (the dumbbells deform with the fluid)."""
    for i in range(n):
        x[i, 0] += strain * (x[i, 1] - y_mid)
    strain_dumbbells(Q, n, strain)


@njit(cache=True, error_model="numpy")
def strain_dumbbells(Q, n, strain):
    """Q_x += strain Q_y for every sample of rows [0, n) (Q (n_rows, K, D)): the dumbbells' part of
    strain_particles, also for the control variate's shadow samples."""
    for i in range(n):
        for s in range(Q.shape[1]):
            Q[i, s, 0] += strain * Q[i, s, 1]


@njit(cache=True, error_model="numpy")
def max_peculiar_displacement2(x, x_build, n, strain_since_build, y_ref):
    """max_i |x_i - x_build_i - strain (y_build_i - y_ref) e_x|^2: displacement relative to the affine shear.

    strain_since_build = gdot * (t - t_build). Pairs move apart by at most
    twice this (times 1 + strain) plus the affine separation gdot |y_ij| dt,
    so the Verlet criterion stays exact under Lees-Edwards while the lab-frame
    displacement (up to gdot Ly/2 per unit time) would force rebuilds every
    few steps at high shear.
    """
    if x.shape[1] == 2:
        return _max_peculiar_rows(x, x_build, n, strain_since_build, y_ref, 2)
    return _max_peculiar_rows(x, x_build, n, strain_since_build, y_ref, x.shape[1])


@njit(inline="always")
def _max_peculiar_rows(x, x_build, n, strain_since_build, y_ref, dim):
    m = 0.0
    for i in range(n):
        s = 0.0
        for a in range(dim):
            d = x[i, a] - x_build[i, a]
            if a == 0:
                d -= strain_since_build * (x_build[i, 1] - y_ref)
            s += d * d
        if s > m:
            m = s
    return m


@njit(cache=True, error_model="numpy")
def next_peculiar_displacement2(x, v, acc, x_build, n, dt, strain_since_build, y_ref):
    """max_peculiar_displacement2 of the positions the next first_half will produce.

    first_half drifts x by dt (v + dt/2 a) with v and a of the end of this step,
    and this evaluates the very same expression, so the value is bitwise the one
    the next step would compute: the rebuild decision's reduction can be posted
    a step ahead and its latency hidden behind the next step's first half.
    """
    if x.shape[1] == 2:
        return _next_peculiar_rows(x, v, acc, x_build, n, dt, strain_since_build, y_ref, 2)
    return _next_peculiar_rows(x, v, acc, x_build, n, dt, strain_since_build, y_ref, x.shape[1])


@njit(inline="always")
def _next_peculiar_rows(x, v, acc, x_build, n, dt, strain_since_build, y_ref, dim):
    h = 0.5 * dt
    m = 0.0
    for i in range(n):
        s = 0.0
        for a in range(dim):
            vh = v[i, a] + h * acc[i, a]
            d = (x[i, a] + dt * vh) - x_build[i, a]
            if a == 0:
                d -= strain_since_build * (x_build[i, 1] - y_ref)
            s += d * d
        if s > m:
            m = s
    return m


@njit(cache=True, error_model="numpy")
def local_sums(x, v, Q, mass, n, shear_rate, y_mid, gradv):
    """Partial sums over owned rows for the time series, packed in one vector.

    Layout (D = dim): [sum Q_a Q_b (D*D) | sum Q.Q | sum m v^2/2 | sum m v_a (D) |
    sum gradv_ab (D*D) | sum m u_a u_b (D*D)], u = v - gdot (y - y_mid) e_x.
    Q is (n, K, D): the dumbbell sums are per particle averages over its K samples.
    """
    dim = x.shape[1]
    K = Q.shape[1]
    inv_k = 1.0 / K
    d2 = dim * dim
    o_q2 = d2
    o_ke = d2 + 1
    o_mom = d2 + 2
    o_grad = o_mom + dim
    o_uu = o_grad + d2
    out = np.zeros(o_uu + d2)
    u = np.empty(dim)
    for i in range(n):
        ke = 0.0
        for a in range(dim):
            ke += v[i, a] * v[i, a]
            out[o_mom + a] += mass * v[i, a]
            u[a] = v[i, a]
        for s in range(K):
            for a in range(dim):
                out[o_q2] += inv_k * Q[i, s, a] * Q[i, s, a]
                for b in range(dim):
                    out[a * dim + b] += inv_k * Q[i, s, a] * Q[i, s, b]
        u[0] -= shear_rate * (x[i, 1] - y_mid)
        out[o_ke] += 0.5 * mass * ke
        for a in range(dim):
            for b in range(dim):
                out[o_grad + a * dim + b] += gradv[i, a, b]
                out[o_uu + a * dim + b] += mass * u[a] * u[b]
    return out


@njit(cache=True, error_model="numpy")
def shift_particles(x, v, gradv, grad_c, n, coefficient, rc):
    """Particle shifting: x <- x + dr, v <- v + dr . grad v, with dr = -coefficient rc^2 grad C.

    The velocity is re-interpolated to the new position with the SPH gradient
    (first order), so the imposed flow is kept; total momentum then changes
    at second order in the disorder (it is not conserved to round-off).
    """
    dim = x.shape[1]
    s = coefficient * rc * rc
    for i in range(n):
        for a in range(dim):
            d = -s * grad_c[i, a]
            x[i, a] += d
            for b in range(dim):
                v[i, b] += d * gradv[i, a, b]


@njit(cache=True)
def column_sums(values, n, k, out):
    """out[c] = values[0, c] + values[1, c] + ... + values[n - 1, c] for c < k, added row after row (left
    to right): the order and so the bits of numpy's values[:n, :k].sum(axis=0) on a row-major array
    (its iterator adds whole rows into the output), without numpy's per-row inner-loop call
    (0.5 ms -> 0.05 ms for 4e4 rows of 4 columns). out[c] = 0.0 when n = 0."""
    if k == 4:  # (the mean stress of D = 2)
        _column_sums(values, n, 4, out)
    else:
        _column_sums(values, n, k, out)


@njit(inline="always")
def _column_sums(values, n, k, out):
    for c in range(k):
        out[c] = values[0, c] if n > 0 else 0.0
    for i in range(1, n):
        for c in range(k):
            out[c] += values[i, c]
