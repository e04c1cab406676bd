"""Dumbbells with K sample vectors per particle: Hookean and FENE springs, local temperature.

Paper reduced units throughout: time lambda_H = zeta/(4H), length L0.
Q has shape (n_rows, K, D): K = 1 is the single-Q model of the paper's Sec. VI,
K > 1 the CONNFESSIT-like average of Secs. II-V. Every sample alpha of particle i
obeys

    dQ = Q.gradv_i dt - (1/2) f(Q) Q dt + C2 sqrt(theta_i) dU,   theta_i = T_i/T0,

with gradv[i, a, b] = d_a v_b, (Q.A)_b = sum_a Q_a A_ab, C2 = sqrt(kB T0/(H L0^2))
[dimensionless], and the spring law f (spring_id):

    0  HOOKEAN  f = 1
    1  FENE     f = 1/(1 - Q^2/Q0sq),  Q0sq = b C2^2  [L0^2] (b taken at T0)

New spring laws get the next id and a branch in each dispatcher below.

Random numbers. The deviates of sample alpha of particle gid at `step` come from the
counter-based stream sample_key(seed, step, gid, alpha): for alpha = 0 this is
exactly rng.stream_key(seed, step, gid) (so K = 1 reproduces the one-sample scheme
bitwise), for alpha > 0 one more splitmix64 round, splitmix64(stream_key ^ alpha).
Nothing depends on storage order or rank count.
"""
import math

import numpy as np
from numba import njit

from .conformation import peterlin
from .integrate import ou_coefficients
from .rng import normal_pair, normals, splitmix64, stream_key, uniform_open

HOOKEAN = 0
FENE = 1

# step key reserved for the initial equilibrium draw (parsph.initial re-exports it)
INITIAL_STEP_KEY = np.uint64(2**62)

_BELOW_ONE = 1.0 - 2.0 ** -53     # largest double < 1
_SHRINK = 1.0 - 2.0 ** -52        # factor that lowers a double by one or two ulps
# Stored FENE vectors keep |Q|^2 <= Q0sq (1 - 2^-49) in the kernels' arithmetic: a margin
# of ~16 ulp, so |Q|^2 < Q0sq however |Q|^2 is summed (numpy, other orders); f <= 5.6e14.
_Q2_MARGIN = 1.0 - 2.0 ** -49
_SHRINK_VEC = 1.0 - 2.0 ** -50
_BIG = 1e150                      # |R|^2 above this is computed with scaling (overflow guard)


@njit(cache=True, inline="always")
def sample_key(seed, step, gid, alpha):
    """Stream key of sample alpha of particle gid at integer step (uint64).

    alpha = 0: rng.stream_key(seed, step, gid) itself; alpha > 0:
    splitmix64(stream_key(seed, step, gid) ^ alpha), an independent 64-bit key
    (a collision with another particle's or step's key is a 2^-64 coincidence).
    """
    key = stream_key(seed, step, gid)
    if alpha == 0:
        return key
    return splitmix64(key ^ np.uint64(alpha))


@njit(cache=True, inline="always")
def fene_f(q2, Q0sq):
    """FENE spring factor f = 1/(1 - Q^2/Q0sq), evaluated as Q0sq/(Q0sq - Q^2) [1]."""
    return Q0sq / (Q0sq - q2)


@njit(cache=True, error_model="numpy")
def fene_corrector_length(r, Q0, c):
    """The root L in [0, Q0) of L (1 + c/(1 - L^2/Q0^2)) = r (Oettinger's corrector length).

    r = |RHS| >= 0 [L0], Q0 [L0], c = dt/4 >= 0 [1]. With x = L/Q0, rho = r/Q0 the
    equation is g(x) = (1 - x)(1 + x)(rho - x) - c x = 0, a cubic with g(0) = rho > 0
    and g(1) = -c < 0; on the bracket [0, min(1, rho/(1 + c))], which holds the root
    (L(1 + c) <= r), g' = -2x(rho - x) - (1 - x^2) - c < 0, so the root there is the
    only one in [0, 1). Newton steps safeguarded by bisection, stopped when the
    predicted error after the step, (|g''| dx^2/2 + |dx|^3)/|g'|, is below 0.05 ulp of
    x, or when the step is below 1 ulp. g is evaluated in the factored form, whose
    rounding error near the root is ~ulp (rho + c x) (~ulp (1 - x) for x near 1), so x
    is within ~1 ulp of the exact root of the double inputs (tested: <= 2 ulp, 99.9 %
    <= 1 ulp, for c <= 0.25; <= 3 ulp up to c = 10). A root above the largest double
    below 1 gives x = 1 - 2^-53; L = x Q0 is lowered by an ulp if it rounds up to Q0,
    so L < Q0 always (update_dumbbells_k re-checks |Q| < Q0 on the vector as well).
    Returns nan for nan input.
    """
    rho = r / Q0
    if not rho > 0.0:
        if rho == 0.0:
            return 0.0
        return rho * Q0  # nan (or a negative r: not a length)
    hi = rho / (1.0 + c)
    if hi >= _BELOW_ONE:
        hi = _BELOW_ONE
        if (1.0 - hi) * (1.0 + hi) * (rho - hi) - c * hi >= 0.0:
            return hi * Q0  # the root lies within 1 ulp below 1
    lo = 0.0
    if rho < 1.0:
        # x0 = rho/(1 + c/(1 - rho^2)): just below the root (the left side increases with x)
        x = rho / (1.0 + c / ((1.0 - rho) * (1.0 + rho)))
    else:
        x = 1.0 - 0.5 * c / rho  # large rho: 1 - x ~ c/(2 rho)
    if not (lo <= x <= hi):
        x = 0.5 * (lo + hi)
    for _ in range(200):
        g = (1.0 - x) * (1.0 + x) * (rho - x) - c * x
        if g > 0.0:
            lo = x
        elif g < 0.0:
            hi = x
        else:
            break
        dg = -2.0 * x * (rho - x) - (1.0 - x) * (1.0 + x) - c
        xn = x - g / dg
        if not (lo <= xn <= hi):
            xn = 0.5 * (lo + hi)
            if xn == lo or xn == hi:
                break  # bracket = two adjacent doubles; x is one of them
            x = xn
            continue  # the stopping rule below is for Newton steps only
        dx = xn - x
        # Newton on a cubic: the error after this step is ~ (|g''| dx^2/2 + |dx|^3)/|g'|
        # (g''' = 6); stop when that is < 0.05 ulp of x, or when the step is below 1 ulp
        adx = abs(dx)
        err = (0.5 * abs(6.0 * x - 2.0 * rho) + adx) * adx * adx
        if err <= 5e-18 * abs(dg) * xn or adx <= 2.3e-16 * xn:
            x = xn
            break
        x = xn
    if x > _BELOW_ONE:
        x = _BELOW_ONE
    L = x * Q0
    while L >= Q0:  # rounding of x Q0 (only for x within an ulp of 1)
        L *= _SHRINK
    return L


@njit(cache=True, error_model="numpy")
def fill_normal_pairs(z0, z1, gid, n, seed, step):
    """(z0[al, i], z1[al, i]) = the first two deviates of sample al of row i < n, normals(sample_key(seed,
    step, gid[i], al)), for every al < z0.shape[0]. Sample-major, the innermost loop over the particles
    with contiguous stores: it vectorises for any K (rng.normal_pair has no call and no branch)."""
    for al in range(z0.shape[0]):
        for i in range(n):
            z0[al, i], z1[al, i] = normal_pair(sample_key(seed, step, gid[i], al), 0)


@njit(inline="always")
def deviate_rows(deviates, n_k, n):
    """(z0, z1), each (n_k, n): the scratch of fill_normal_pairs, views into deviates (float64, at least
    2 n_k n long, kept by the caller so that a step allocates nothing), or new arrays when it is None."""
    if deviates is None:
        z = np.empty((2, n_k, n))
    else:
        z = deviates[:2 * n_k * n].reshape((2, n_k, n))
    return z[0], z[1]


# rows per block of the 2D sample update (_hookean_k): its columns stay in L1
SAMPLE_BLOCK = 64


@njit(inline="always")
def _linear_sample_step_2d(q0, q1, a00, a01, a10, a11, h, hh, decay, sig, z0, z1):
    """One sample's 2D step (_hookean_k): advection h q.A + h^2/2 (q.A).A, the exact OU step with the
    deviates (z0, z1) (normals(sample_key(seed, step, gid, alpha)) for D = 2), advection; the
    arithmetic of the general loop in its order. Returns the new (q0, q1)."""
    for half in range(2):
        t0 = q0 * a00 + q1 * a10
        t1 = q0 * a01 + q1 * a11
        s0 = t0 * a00 + t1 * a10
        s1 = t0 * a01 + t1 * a11
        q0 += h * t0 + hh * s0
        q1 += h * t1 + hh * s1
        if half == 0:
            q0 = decay * q0 + sig * z0
            q1 = decay * q1 + sig * z1
    return q0, q1


@njit(cache=True, error_model="numpy")
def _hookean_k(Q, gradv, gid, theta, n, dt, C2, seed, step, factors, deviates, filled=False):
    """Linear-spring samples: the Strang/OU update per sample (relax rate f_i/2, f_i = factors[i], or 1
    for Hookean springs when factors is None), noise C2 sqrt(theta_i). filled: the 2D deviates are
    already in `deviates` (drawn for the same keys by the update before this one)."""
    n_k = Q.shape[1]
    dim = Q.shape[2]
    h = 0.5 * dt
    hh = 0.5 * h * h
    decay, root = ou_coefficients(dt, 0.5, 1.0)  # sig = (C2 sqrt(theta)) root, as ou_coefficients forms it
    if dim == 2:
        # the 2D form (_linear_sample_step_2d): the deviates first, in a loop that vectorises
        # (rng.normal_pair has no call and no branch)
        z0, z1 = deviate_rows(deviates, n_k, n)
        if not filled:
            fill_normal_pairs(z0, z1, gid, n, seed, step)
        # block by block: the rows' gradv, sig (and decay) and each sample's Q copied into contiguous
        # columns, so that the loop of the arithmetic vectorises over the rows (the same IEEE operations
        # on each sample, so the same values)
        B = SAMPLE_BLOCK
        cols = np.empty((8, B))  # a00, a01, a10, a11, sig, decay, q0, q1
        for start in range(0, n, B):
            k = min(B, n - start)
            for r in range(k):
                i = start + r
                if factors is not None:  # pruned by numba for the Hookean samples (factors = None)
                    decay, root = ou_coefficients(dt, 0.5 * factors[i], 1.0)
                cols[0, r] = gradv[i, 0, 0]
                cols[1, r] = gradv[i, 0, 1]
                cols[2, r] = gradv[i, 1, 0]
                cols[3, r] = gradv[i, 1, 1]
                cols[4, r] = (C2 * math.sqrt(theta[i])) * root
                cols[5, r] = decay
            for al in range(n_k):
                for r in range(k):
                    cols[6, r] = Q[start + r, al, 0]
                    cols[7, r] = Q[start + r, al, 1]
                for r in range(k):
                    q0, q1 = _linear_sample_step_2d(cols[6, r], cols[7, r], cols[0, r], cols[1, r], cols[2, r],
                                                    cols[3, r], h, hh, cols[5, r], cols[4, r], z0[al, start + r],
                                                    z1[al, start + r])
                    cols[6, r] = q0
                    cols[7, r] = q1
                for r in range(k):
                    Q[start + r, al, 0] = cols[6, r]
                    Q[start + r, al, 1] = cols[7, r]
        return
    # advection h q.A + h^2/2 (q.A).A, OU step, advection (tests/reference_dumbbells.py writes it out)
    xi = np.empty(dim)
    q = np.empty(dim)
    t1 = np.empty(dim)
    for i in range(n):
        if factors is not None:
            decay, root = ou_coefficients(dt, 0.5 * factors[i], 1.0)
        sig = (C2 * math.sqrt(theta[i])) * root
        for al in range(n_k):
            for a in range(dim):
                q[a] = Q[i, al, a]
            for half in range(2):
                for b in range(dim):
                    s = 0.0
                    for a in range(dim):
                        s += q[a] * gradv[i, a, b]
                    t1[b] = s
                for b in range(dim):
                    s = 0.0
                    for a in range(dim):
                        s += t1[a] * gradv[i, a, b]
                    q[b] += h * t1[b] + hh * s
                if half == 0:
                    normals(sample_key(seed, step, gid[i], al), xi)
                    for a in range(dim):
                        q[a] = decay * q[a] + sig * xi[a]
            for a in range(dim):
                Q[i, al, a] = q[a]


@njit(cache=True, error_model="numpy")
def _fene_k(Q, gradv, gid, theta, n, dt, C2, Q0sq, seed, step, deviates):
    """FENE samples by Oettinger's semi-implicit predictor-corrector; returns the predictor overshoots."""
    n_k = Q.shape[1]
    dim = Q.shape[2]
    Q0 = math.sqrt(Q0sq)
    q2max = Q0sq * _Q2_MARGIN
    c = 0.25 * dt
    sdt = math.sqrt(dt)
    acted = 0
    if dim == 2:  # the same arithmetic with scalar locals; the deviates first (fill_normal_pairs)
        z0, z1 = deviate_rows(deviates, n_k, n)
        fill_normal_pairs(z0, z1, gid, n, seed, step)
        for i in range(n):
            amp = C2 * math.sqrt(theta[i]) * sdt
            a00 = gradv[i, 0, 0]
            a01 = gradv[i, 0, 1]
            a10 = gradv[i, 1, 0]
            a11 = gradv[i, 1, 1]
            for al in range(n_k):
                q0 = Q[i, al, 0]
                q1 = Q[i, al, 1]
                fq = fene_f(q0 * q0 + q1 * q1, Q0sq)
                w0 = amp * z0[al, i]
                w1 = amp * z1[al, i]
                qa0 = q0 * a00 + q1 * a10
                qa1 = q0 * a01 + q1 * a11
                p0 = q0 + (qa0 - 0.5 * fq * q0) * dt + w0
                p1 = q1 + (qa1 - 0.5 * fq * q1) * dt + w1
                if not p0 * p0 + p1 * p1 < Q0sq:
                    acted += 1
                r0 = q0 + 0.5 * dt * ((p0 * a00 + p1 * a10) + qa0) - c * fq * q0 + w0
                r1 = q1 + 0.5 * dt * ((p0 * a01 + p1 * a11) + qa1) - c * fq * q1 + w1
                r = math.hypot(r0, r1)
                if r > 0.0:
                    scale = fene_corrector_length(r, Q0, c) / r
                else:
                    scale = 0.0
                while True:
                    q0 = scale * r0
                    q1 = scale * r1
                    n2 = q0 * q0 + q1 * q1
                    if n2 <= q2max or not n2 == n2:
                        break
                    scale *= _SHRINK_VEC
                Q[i, al, 0] = q0
                Q[i, al, 1] = q1
        return acted
    xi = np.empty(dim)
    q = np.empty(dim)
    qa = np.empty(dim)
    p = np.empty(dim)
    rhs = np.empty(dim)
    for i in range(n):
        amp = C2 * math.sqrt(theta[i]) * sdt
        for al in range(n_k):
            q2 = 0.0
            for a in range(dim):
                q[a] = Q[i, al, a]
                q2 += q[a] * q[a]
            fq = fene_f(q2, Q0sq)
            normals(sample_key(seed, step, gid[i], al), xi)
            # predictor Q* = Q + [Q.A - f(Q) Q/2] dt + dW
            p2 = 0.0
            for b in range(dim):
                s = 0.0
                for a in range(dim):
                    s += q[a] * gradv[i, a, b]
                qa[b] = s
                xi[b] *= amp  # dW
                p[b] = q[b] + (s - 0.5 * fq * q[b]) * dt + xi[b]
                p2 += p[b] * p[b]
            if not p2 < Q0sq:
                acted += 1
            # corrector right-hand side Q + (dt/2)(Q*.A + Q.A) - (dt/4) f(Q) Q + dW
            r2 = 0.0
            for b in range(dim):
                s = 0.0
                for a in range(dim):
                    s += p[a] * gradv[i, a, b]
                rhs[b] = q[b] + 0.5 * dt * (s + qa[b]) - c * fq * q[b] + xi[b]
                r2 += rhs[b] * rhs[b]
            if r2 > _BIG or not r2 > 1e-300:  # scaled norm: no overflow, no underflow
                m = 0.0
                for b in range(dim):
                    m = max(m, abs(rhs[b]))
                if m > 0.0:
                    r2 = 0.0
                    for b in range(dim):
                        r2 += (rhs[b] / m) ** 2
                    r = m * math.sqrt(r2)
                else:
                    r = 0.0
            else:
                r = math.sqrt(r2)
            if r > 0.0:
                scale = fene_corrector_length(r, Q0, c) / r
            else:
                scale = 0.0
            # |Q_new| < Q0 also after rounding, with the margin _Q2_MARGIN
            while True:
                n2 = 0.0
                for b in range(dim):
                    q[b] = scale * rhs[b]
                    n2 += q[b] * q[b]
                if n2 <= q2max or not n2 == n2:
                    break
                scale *= _SHRINK_VEC
            for b in range(dim):
                Q[i, al, b] = q[b]
    return acted


@njit(cache=True, error_model="numpy")
def update_dumbbells_k(Q, gradv, gid, theta, n, dt, C2, spring_id, Q0sq, seed, step, counts, deviates=None):
    """Advance the K samples of rows [0, n) by one step of
    dQ = Q.gradv_i dt - (1/2) f(Q) Q dt + C2 sqrt(theta_i) dU.

    Q (n_rows, K, D) [L0]; gradv (n_rows, D, D) [1/lambda_H], gradv[i, a, b] = d_a v_b,
    held fixed over the step; gid (n_rows,) int64; theta (n_rows,) = T_i/T0 [1]
    (all ones for the isothermal model); dt [lambda_H]; C2 [1]; Q0sq = b C2^2 [L0^2]
    (FENE only); seed, step: integers keying the deviates (sample_key); counts: int64,
    length >= 2; deviates: float64 scratch of >= 2 K n (deviate_rows) or None (allocated).

    HOOKEAN (0): per sample the Strang scheme (advection dt/2,
    exact Ornstein-Uhlenbeck step with relax rate 1/2 and amplitude C2 sqrt(theta_i),
    advection dt/2); K = 1, theta = 1 is the one-sample scheme of the paper's model
    bitwise.
    FENE (1): Oettinger's semi-implicit predictor-corrector (Stochastic Processes in
    Polymeric Fluids, 1996), dW = C2 sqrt(theta_i) sqrt(dt) xi for both stages:
        Q* = Q + [Q.A - f(Q) Q/2] dt + dW,
        [1 + (dt/4) f(Q_new)] Q_new = Q + (dt/2)(Q*.A + Q.A) - (dt/4) f(Q) Q + dW =: R,
    Q_new along R with length fene_corrector_length(|R|, Q0, dt/4), so |Q_new| < Q0
    always, for any finite gradv and dt (input must satisfy |Q| < Q0); the stored
    vector keeps |Q|^2 <= Q0sq (1 - 2^-49) so that any summation order of |Q|^2 stays
    below Q0sq. The predictor alone may leave the ball. Bounded is not accurate: with
    f(Q) explicit in both stages the stretched state is unstable when dt is large
    against 1/Wi (e.g. planar Wi = 20, b = 50: converges at dt = 0.01, cycles at 0.02).

    counts[0] += samples whose predictor reached |Q*| >= Q0 (where an explicit scheme
    would have failed; always 0 for Hookean); counts[1] += samples updated (n K).
    """
    if spring_id == HOOKEAN:
        _hookean_k(Q, gradv, gid, theta, n, dt, C2, seed, step, None, deviates)
        acted = 0
    elif spring_id == FENE:
        acted = _fene_k(Q, gradv, gid, theta, n, dt, C2, Q0sq, seed, step, deviates)
    else:
        raise ValueError("update_dumbbells_k: unknown spring_id")
    counts[0] += acted
    counts[1] += n * Q.shape[1]


@njit(cache=True, error_model="numpy")
def update_linear_samples(Q, gradv, gid, theta, factors, n, dt, C2, seed, step, deviates=None, filled=False):
    """Advance samples of the linear SDE dQ = Q.gradv_i dt - (f_i/2) Q dt + C2 sqrt(theta_i) dU, f_i =
    factors[i] fixed over the step, by the Hookean scheme (update_dumbbells_k: advection dt/2, exact OU
    step, advection dt/2) with the deviates of sample_key(seed, step, gid, alpha), the same as the
    samples' own. The control variate's shadow samples: with f_i the factor that
    conformation.update_conformation relaxed c_i with, c_i stays their exact second moment, step by
    step: c <- M^T (e^{-f dt} M^T c M + (s/f)(1 - e^{-f dt}) 1) M is E[Q Q] of this update.
    filled: `deviates` already holds this step's 2D deviates of these keys (the samples' update drew
    them into the same scratch just before), so they are not drawn twice."""
    _hookean_k(Q, gradv, gid, theta, n, dt, C2, seed, step, factors, deviates, filled)


@njit(cache=True, inline="always")
def _spring_factor(Q, i, al, spring_id, Q0sq):
    """f(Q) of sample al of row i: 1 (Hookean) or the FENE factor of its |Q|^2 (summed in order) [1]."""
    if spring_id != FENE:
        return 1.0
    q2 = 0.0
    for a in range(Q.shape[2]):
        q2 += Q[i, al, a] * Q[i, al, a]
    return fene_f(q2, Q0sq)


@njit(cache=True, error_model="numpy")
def control_variate_moments(Q, Q_shadow, conf, n, moments):
    """moments[i] = c_i + (1/K) sum_k [Q_k Q_k - S_k S_k] for rows i < n: the control-variate estimate of
    the particle's <Q Q> (models/polymer.ControlVariateSamples), unbiased since E[S S] = c_i. Q, Q_shadow
    (n_rows, K, D) the samples and their shadows, conf (n_rows, D, D) [L0^2]."""
    n_k = Q.shape[1]
    dim = Q.shape[2]
    for i in range(n):
        for a in range(dim):
            for b in range(dim):
                moments[i, a, b] = conf[i, a, b]
        for al in range(n_k):
            for a in range(dim):
                for b in range(dim):
                    moments[i, a, b] += (Q[i, al, a] * Q[i, al, b] - Q_shadow[i, al, a] * Q_shadow[i, al, b]) / n_k


@njit(cache=True, error_model="numpy")
def control_variate_terms(Q, Q_shadow, conf, n, spring_id, Q0sq, columns):
    """Per row i < n the columns of the regression form of the control variate [L0^2]:

        columns[i, 0:D2]      g_i = (1/K) sum_k f(Q_k) Q_k Q_k            (the sample mean)
        columns[i, D2:2 D2]   e_i = (1/K) sum_k f_P S_k S_k - f_P c_i     (the shadows' error, E[e] = 0)
        columns[i, 2D2:3D2]   g_i e_i,   columns[i, 3D2:4D2]   e_i e_i    (component by component)

    the terms of the box sums that give the coefficient beta = cov(g, e)/var(e) of tau = g - beta e
    (combine_control_variate; beta = 1: the plain control variate f_P c + (1/K) sum (f Q Q - f_P S S))."""
    n_k = Q.shape[1]
    dim = Q.shape[2]
    D2 = dim * dim
    if spring_id != HOOKEAN and spring_id != FENE:
        raise ValueError("control_variate_terms: unknown spring_id")
    for i in range(n):
        fp = peterlin(conf[i], Q0sq) if spring_id == FENE else 1.0
        for c in range(2 * D2):
            columns[i, c] = 0.0
        for al in range(n_k):
            f = _spring_factor(Q, i, al, spring_id, Q0sq)
            for a in range(dim):
                for b in range(dim):
                    columns[i, a * dim + b] += f * Q[i, al, a] * Q[i, al, b] / n_k
                    columns[i, D2 + a * dim + b] += fp * Q_shadow[i, al, a] * Q_shadow[i, al, b] / n_k
        for a in range(dim):
            for b in range(dim):
                c = a * dim + b
                e = columns[i, D2 + c] - fp * conf[i, a, b]
                columns[i, D2 + c] = e
                columns[i, 2 * D2 + c] = columns[i, c] * e
                columns[i, 3 * D2 + c] = e * e


@njit(cache=True, error_model="numpy")
def combine_control_variate(columns, beta, n, tau):
    """tau[i, :D2] = g_i - beta * e_i for rows i < n (columns of control_variate_terms; beta (D2,))."""
    D2 = beta.shape[0]
    for i in range(n):
        for c in range(D2):
            tau[i, c] = columns[i, c] - beta[c] * columns[i, D2 + c]


@njit(cache=True, error_model="numpy")
def polymer_tensor(Q, n, spring_id, Q0sq, C2, theta, tau, phi):
    """Per-row sample averages over the K samples, rows [0, n).

    tau[i] (D x D) = (1/K) sum_alpha f(Q_alpha) Q_alpha Q_alpha [L0^2]: the stress of
    Eq. 32 per dumbbell up to the factor -H n (Hookean f = 1; FENE f = Q0sq/(Q0sq - Q^2)).
    phi[i] = (1/K) sum_alpha V(Q_alpha)/(kB T_i) [1]: Hookean Q^2/(2 C2^2 theta_i),
    FENE -(b/2) ln(1 - Q^2/Q0sq)/theta_i with b = Q0sq/C2^2.
    The sums run over alpha in order and are divided by K at the end.
    """
    n_k = Q.shape[1]
    dim = Q.shape[2]
    if spring_id != HOOKEAN and spring_id != FENE:
        raise ValueError("polymer_tensor: unknown spring_id")
    for i in range(n):
        for a in range(dim):
            for b in range(dim):
                tau[i, a, b] = 0.0
        pot = 0.0
        for al in range(n_k):
            q2 = 0.0
            for a in range(dim):
                q2 += Q[i, al, a] * Q[i, al, a]
            if spring_id == HOOKEAN:
                f = 1.0
                pot += q2
            else:
                f = fene_f(q2, Q0sq)
                pot -= math.log1p(-q2 / Q0sq)
            for a in range(dim):
                fa = f * Q[i, al, a]
                for b in range(dim):
                    tau[i, a, b] += fa * Q[i, al, b]
        for a in range(dim):
            for b in range(dim):
                tau[i, a, b] /= n_k
        if spring_id == HOOKEAN:
            phi[i] = pot / (2.0 * C2 * C2 * theta[i] * n_k)
        else:
            phi[i] = 0.5 * (Q0sq / (C2 * C2)) * pot / (theta[i] * n_k)


@njit(cache=True, error_model="numpy")
def _gamma_variate(shape, key, counter):
    """Gamma(shape, 1) for shape >= 1 (Marsaglia & Tsang 2000) from words counter, counter+1, ... of `key`.

    Each trial uses three words: a normal (the first of rng.normal_pair) and the
    acceptance uniform; acceptance >= 95 %, so the loop is short.
    """
    d = shape - 1.0 / 3.0
    cc = 1.0 / math.sqrt(9.0 * d)
    ctr = counter
    while True:
        x = normal_pair(key, ctr)[0]
        u3 = uniform_open(key, ctr + 2)
        ctr += 3
        v = 1.0 + cc * x
        if v <= 0.0:
            continue
        v = v * v * v
        if math.log(u3) < 0.5 * x * x + d - d * v + d * math.log(v):
            return d * v


@njit(cache=True, error_model="numpy")
def equilibrium_dumbbells(gid, K, dim, C2, spring_id, Q0sq, seed, out):
    """Exact equilibrium draws at T0: out[i, alpha, :] for particle gid[i], alpha < K [L0].

    Keys: sample_key(seed, INITIAL_STEP_KEY = 2**62, gid, alpha).
    HOOKEAN: each component N(0, C2^2): the D normals of the stream times C2, so
    alpha = 0 equals what parsph.initial.make_initial draws (normals_for(seed, 2**62,
    gid, D) * C2).
    FENE: P(Q) ∝ (1 - Q^2/Q0sq)^(b/2), b = Q0sq/C2^2, i.e. s = Q^2/Q0sq ~ Beta(D/2, b/2 + 1)
    with a uniform direction. With z the same D normals, G1 = |z|^2/2 ~ Gamma(D/2)
    is independent of the direction z/|z|; G2 ~ Gamma(b/2 + 1) (Marsaglia-Tsang, from
    the words after the normals' of the same stream); s = G1/(G1 + G2), so
    Q = Q0 z / sqrt(|z|^2 + 2 G2), and |Q|^2 <= Q0sq (1 - 2^-49) is enforced after
    rounding (as in update_dumbbells_k; it moves |Q| only at the 1e-15 level).
    """
    n_rows = gid.shape[0]
    if out.shape[0] < n_rows or out.shape[1] != K or out.shape[2] != dim:
        raise ValueError("equilibrium_dumbbells: out must have shape (len(gid), K, dim)")
    if spring_id != HOOKEAN and spring_id != FENE:
        raise ValueError("equilibrium_dumbbells: unknown spring_id")
    z = np.empty(dim)
    first_word = 2 * ((dim + 1) // 2)  # words used by the dim normals (Box-Muller pairs)
    Q0 = math.sqrt(Q0sq)
    q2max = Q0sq * _Q2_MARGIN
    shape = 0.5 * Q0sq / (C2 * C2) + 1.0
    for i in range(n_rows):
        for al in range(K):
            key = sample_key(seed, INITIAL_STEP_KEY, gid[i], al)
            normals(key, z)
            if spring_id == HOOKEAN:
                for a in range(dim):
                    out[i, al, a] = z[a] * C2
                continue
            g2 = _gamma_variate(shape, key, first_word)
            z2 = 0.0
            for a in range(dim):
                z2 += z[a] * z[a]
            scale = Q0 / math.sqrt(z2 + 2.0 * g2)
            while True:
                n2 = 0.0
                for a in range(dim):
                    out[i, al, a] = scale * z[a]
                    n2 += out[i, al, a] * out[i, al, a]
                if n2 <= q2max:
                    break
                scale *= _SHRINK_VEC


@njit(cache=True)
def add_symmetric_rows(tensors, rows, n, coef):
    """tensors[i] += coef * rows[i] for i in [0, n), rows holding the upper triangle (a <= b, row by
    row) of symmetric D x D tensors: the explicit step c_i += dt D_c lap(c)_i of the conformation
    diffusion (coef = dt D_c [L0^2])."""
    if tensors.shape[1] == 2:  # the loops over D unrolled (kernels/integrate.py's notes): the same bits
        _add_symmetric_rows(tensors, rows, n, coef, 2)
    else:
        _add_symmetric_rows(tensors, rows, n, coef, tensors.shape[1])


@njit(inline="always")
def _add_symmetric_rows(tensors, rows, n, coef, dim):
    for i in range(n):
        k = 0
        for a in range(dim):
            for b in range(a, dim):
                v = coef * rows[i, k]
                tensors[i, a, b] += v
                if b != a:
                    tensors[i, b, a] += v
                k += 1
