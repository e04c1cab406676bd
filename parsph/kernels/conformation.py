"""The conformation tensor c_i = <Q Q> of a particle's dumbbells: its update and its stress, per
constitutive law (polymer.representation = 'conformation'; the laws are described in
parsph/models/constitutive.py, which owns their parameters, equilibria and steady-shear theory).

Law ids (the kernel dispatch: a new law adds its id and one branch in each function below):
  0  OLDROYD_B  dc/dt = G^T c + c G - (c - s 1)                       tau = c
  1  FENE_P     dc/dt = G^T c + c G - (f c - s 1), f = 1/(1 - tr c/P)  tau = f c     (P = Q0^2 = b C2^2)
  2  GIESEKUS   dc/dt = G^T c + c G - (d + (P/s) d d), d = c - s 1     tau = c       (P = alpha)
with s = C2^2 theta, lambda_H = 1, G = gradv, (a, b) = d_a v_b; tau is what the momentum equation
reads per dumbbell (the stress up to -H n, as for the sample dumbbells).

Units: conf (n_rows, D, D) [L0^2]; gradv [1/lambda_H]; theta = T/T0 [1]; dt [lambda_H]; C2 [L0].
"""
import math

import numpy as np
from numba import njit

from .integrate import ou_coefficients

OLDROYD_B = 0
FENE_P = 1
GIESEKUS = 2
# the smallest 1 - tr c/Q0^2 FENE-P evaluates: the advection half-step may overshoot Q0^2 at a large
# dt gdot; the relaxation with the huge f this gives pulls c back inside at once
FENE_P_FLOOR = 1e-9


@njit(cache=True, error_model="numpy")
def update_conformation(conf, gradv, theta, n, dt, C2, law, parameter, factors=None):
    """Advance c_i of rows [0, n) by one step, the velocity gradient held fixed (Strang splitting):
        c <- M^T c M;  c <- relax(c, dt);  c <- M^T c M,   M = 1 + (dt/2) G + (dt/2)^2/2 G^2.
    Oldroyd-B: relax is exact (c <- e^{-dt} c + s (1 - e^{-dt}) 1), so the scheme is the exact second
    moment of the Hookean sample update (kernels/dumbbells.py), its K -> infinity limit. Giesekus: the
    exact solution d <- e^{-dt} d (1 + k (1 - e^{-dt}) d)^{-1}, k = alpha/s (d and d d commute). FENE-P:
    the linear step with the Peterlin factor f at the midpoint (second order).
    factors (n_rows,), optional: receives the relaxation-rate factor f_i of each row's step (1 for
    Oldroyd-B, the midpoint Peterlin factor for FENE-P), what the control variate's shadow samples
    relax with (kernels/dumbbells.update_linear_samples), so that c stays their exact second moment.
    """
    if conf.shape[1] == 2 and law == OLDROYD_B and factors is None:
        _update_oldroyd_b_2d(conf, gradv, theta, n, dt, C2)
    else:
        _update_conformation_nd(conf, gradv, theta, n, dt, C2, law, parameter, factors)


@njit(inline="always")
def _dot2(a0, b0, a1, b1):
    """a0 b0 + a1 b1 summed as the loops of _update_conformation_nd sum it (from 0.0, in order)."""
    acc = 0.0
    acc += a0 * b0
    acc += a1 * b1
    return acc


# rows per block of _update_oldroyd_b_2d: its scratch (13 columns of the block) stays in L1
OLDROYD_B_BLOCK = 64


@njit(inline="always")
def _oldroyd_b_row_2d(g00, g01, g10, g11, c00, c01, c10, c11, h, hh, d2, s2):
    """One row's Oldroyd-B step in 2D (update_conformation): the operations of _update_conformation_nd
    in the same order, in scalars; returns the new (c00, c01, c10, c11)."""
    m00 = 1.0 + h * g00 + hh * _dot2(g00, g00, g01, g10)
    m01 = 0.0 + h * g01 + hh * _dot2(g00, g01, g01, g11)
    m10 = 0.0 + h * g10 + hh * _dot2(g10, g00, g11, g10)
    m11 = 1.0 + h * g11 + hh * _dot2(g10, g01, g11, g11)
    for half in range(2):
        t00 = _dot2(c00, m00, c01, m10)  # t = c M
        t01 = _dot2(c00, m01, c01, m11)
        t10 = _dot2(c10, m00, c11, m10)
        t11 = _dot2(c10, m01, c11, m11)
        c00 = _dot2(m00, t00, m10, t10)  # c = M^T t
        c01 = _dot2(m00, t01, m10, t11)
        c10 = _dot2(m01, t00, m11, t10)
        c11 = _dot2(m01, t01, m11, t11)
        if half == 0:  # the exact relaxation
            c00 = d2 * c00 + s2
            c01 = d2 * c01 + 0.0
            c10 = d2 * c10 + 0.0
            c11 = d2 * c11 + s2
    return c00, c01, c10, c11


@njit(cache=True, error_model="numpy")
def _update_oldroyd_b_2d(conf, gradv, theta, n, dt, C2):
    """update_conformation for D = 2 and Oldroyd-B in scalar locals: the operations of
    _update_conformation_nd in the same order (bitwise the same c), without its D x D loops and
    scratch (3.4x faster at 4e4 particles, measured). Block by block: the rows' inputs are copied
    into contiguous columns, so that the loop of the arithmetic vectorises (the same IEEE operations
    on each row, so the same values; 3x faster than the row loop, measured)."""
    h = 0.5 * dt
    hh = 0.5 * h * h
    decay, root = ou_coefficients(dt, 0.5, 1.0)
    d2 = decay * decay
    B = OLDROYD_B_BLOCK
    cols = np.empty((13, B))  # gradv (4), conf (4), theta, then the new conf (4)
    for start in range(0, n, B):
        k = min(B, n - start)
        for q in range(k):
            i = start + q
            cols[0, q] = gradv[i, 0, 0]
            cols[1, q] = gradv[i, 0, 1]
            cols[2, q] = gradv[i, 1, 0]
            cols[3, q] = gradv[i, 1, 1]
            cols[4, q] = conf[i, 0, 0]
            cols[5, q] = conf[i, 0, 1]
            cols[6, q] = conf[i, 1, 0]
            cols[7, q] = conf[i, 1, 1]
            cols[8, q] = theta[i]
        for q in range(k):
            sig = (C2 * math.sqrt(cols[8, q])) * root
            s2 = sig * sig
            c00, c01, c10, c11 = _oldroyd_b_row_2d(cols[0, q], cols[1, q], cols[2, q], cols[3, q], cols[4, q],
                                                   cols[5, q], cols[6, q], cols[7, q], h, hh, d2, s2)
            cols[9, q] = c00
            cols[10, q] = c01
            cols[11, q] = c10
            cols[12, q] = c11
        for q in range(k):
            i = start + q
            conf[i, 0, 0] = cols[9, q]
            conf[i, 0, 1] = cols[10, q]
            conf[i, 1, 0] = cols[11, q]
            conf[i, 1, 1] = cols[12, q]


@njit(cache=True, error_model="numpy")
def _update_conformation_nd(conf, gradv, theta, n, dt, C2, law, parameter, factors):
    """update_conformation for any D and law (the loops)."""
    dim = conf.shape[1]
    h = 0.5 * dt
    hh = 0.5 * h * h
    decay, root = ou_coefficients(dt, 0.5, 1.0)
    d2 = decay * decay
    M = np.empty((dim, dim))
    c = np.empty((dim, dim))
    t = np.empty((dim, dim))
    work = np.empty((dim, dim))  # scratch of the FENE-P and Giesekus relaxations
    for i in range(n):
        for a in range(dim):
            for b in range(dim):
                gg = 0.0
                for e in range(dim):
                    gg += gradv[i, a, e] * gradv[i, e, b]
                M[a, b] = (1.0 if a == b else 0.0) + h * gradv[i, a, b] + hh * gg
                c[a, b] = conf[i, a, b]
        sig = (C2 * math.sqrt(theta[i])) * root
        s2 = sig * sig
        for half in range(2):
            for a in range(dim):  # t = c M
                for b in range(dim):
                    acc = 0.0
                    for e in range(dim):
                        acc += c[a, e] * M[e, b]
                    t[a, b] = acc
            for a in range(dim):  # c = M^T t
                for b in range(dim):
                    acc = 0.0
                    for e in range(dim):
                        acc += M[e, a] * t[e, b]
                    c[a, b] = acc
            if half == 0:
                f = 1.0
                if law == OLDROYD_B:
                    for a in range(dim):
                        for b in range(dim):
                            c[a, b] = d2 * c[a, b] + (s2 if a == b else 0.0)
                elif law == FENE_P:
                    f = _relax_fene_p(c, work, dt, C2 * C2 * theta[i], parameter)
                elif law == GIESEKUS:
                    _relax_giesekus(c, t, work, dt, C2 * C2 * theta[i], parameter)
                else:
                    raise ValueError("update_conformation: unknown constitutive law")
                if factors is not None:
                    factors[i] = f
        for a in range(dim):
            for b in range(dim):
                conf[i, a, b] = c[a, b]


@njit(cache=True, inline="always")
def peterlin(c, Q0sq):
    """FENE-P's f = 1/(1 - tr c/Q0^2) (with the floor FENE_P_FLOOR on the denominator)."""
    tr = 0.0
    for a in range(c.shape[0]):
        tr += c[a, a]
    return 1.0 / max(1.0 - tr / Q0sq, FENE_P_FLOOR)


@njit(cache=True, inline="always")
def _relax_linear(c, c0, f, dt, s):
    """c <- e^{-f dt} c0 + (s/f)(1 - e^{-f dt}) 1: dc/dt = -f c + s 1 with f fixed, exactly."""
    e = math.exp(-f * dt)
    for a in range(c.shape[0]):
        for b in range(c.shape[0]):
            c[a, b] = e * c0[a, b] + ((s / f) * (1.0 - e) if a == b else 0.0)


@njit(cache=True)
def _relax_fene_p(c, c0, dt, s, Q0sq):
    """dc/dt = -f(c) c + s 1 over dt: the exact linear step with f taken at the predicted midpoint
    (c0: D x D scratch, holds c at the start); returns that f."""
    c0[:, :] = c
    _relax_linear(c, c0, peterlin(c0, Q0sq), 0.5 * dt, s)  # predictor: c at dt/2
    f = peterlin(c, Q0sq)
    _relax_linear(c, c0, f, dt, s)                         # the step with f at the midpoint
    return f


@njit(cache=True)
def _relax_giesekus(c, work, inv, dt, s, alpha):
    """d <- e^{-dt} d A^{-1}, A = 1 + (alpha/s)(1 - e^{-dt}) d, d = c - s 1 (work, inv: D x D scratch)."""
    dim = c.shape[0]
    e = math.exp(-dt)
    k = alpha / s * (1.0 - e)
    for a in range(dim):
        for b in range(dim):
            c[a, b] -= s if a == b else 0.0            # c holds d
            work[a, b] = (1.0 if a == b else 0.0) + k * c[a, b]
    _inverse(work, inv)
    for a in range(dim):  # work = e d A^{-1}
        for b in range(dim):
            acc = 0.0
            for m in range(dim):
                acc += c[a, m] * inv[m, b]
            work[a, b] = e * acc
    for a in range(dim):  # symmetric in exact arithmetic (d and A commute): keep it so
        for b in range(dim):
            c[a, b] = 0.5 * (work[a, b] + work[b, a]) + (s if a == b else 0.0)


@njit(cache=True)
def _inverse(A, out):
    """out = the inverse of the 2 x 2 or 3 x 3 matrix A (cofactors)."""
    dim = A.shape[0]
    if dim == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        out[0, 0] = A[1, 1] / det
        out[0, 1] = -A[0, 1] / det
        out[1, 0] = -A[1, 0] / det
        out[1, 1] = A[0, 0] / det
        return
    for a in range(3):
        for b in range(3):
            # cofactor of (b, a): the adjugate's (a, b)
            r0, r1 = (b + 1) % 3, (b + 2) % 3
            c0, c1 = (a + 1) % 3, (a + 2) % 3
            out[a, b] = A[r0, c0] * A[r1, c1] - A[r0, c1] * A[r1, c0]
    det = A[0, 0] * out[0, 0] + A[0, 1] * out[1, 0] + A[0, 2] * out[2, 0]
    for a in range(3):
        for b in range(3):
            out[a, b] /= det


@njit(cache=True, error_model="numpy")
def conformation_stress(conf, n, law, parameter, aux):
    """aux[i, :D*D] = tau_i of rows [0, n): c (Oldroyd-B, Giesekus) or f(c) c (FENE-P)."""
    if conf.shape[1] == 2:  # the loops over D unrolled (kernels/integrate.py's notes): the same bits
        _conformation_stress_rows(conf, n, law, parameter, aux, 2)
    else:
        _conformation_stress_rows(conf, n, law, parameter, aux, conf.shape[1])


@njit(inline="always")
def _conformation_stress_rows(conf, n, law, parameter, aux, dim):
    for i in range(n):
        f = peterlin(conf[i], parameter) if law == FENE_P else 1.0  # 1.0 * c is c, bit for bit
        for a in range(dim):
            for b in range(dim):
                aux[i, a * dim + b] = f * conf[i, a, b]
