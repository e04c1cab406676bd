#!/usr/bin/env python
"""Brownian-dynamics reference for FENE dumbbells in prescribed homogeneous steady shear.

An independent check of parsph's FENE implementation (docs/validation.md#fene-springs; below, V1
labels the equilibrium, V7 the FENE-P closed form, V8 the zero-shear limits):
no SPH, and nothing here imports parsph.

usage: python tools/fene_bd.py [--dim 2,3] [--b 50] [--wi 0,0.1,1,10] [--n-dumbbells 100000]
                               [--t-end 60] [--t-discard 10] [--t-burn T] [--dts auto | DT1,DT2,DT3]
                               [--spring fene|hookean] [--no-control] [--seed 20260612]
                               [--out FILE.json] [--quick]

Model (dimensionless paper units: time lambda_H = zeta/(4H), length L0, C2^2 = kB T/(H L0^2);
everything below is in units C2 = 1, i.e. lengths in C2, stresses in C3 = n kB T):

    dQ = kappa.Q dt - (1/2) f(Q) Q dt + dW,      <dW_a dW_b> = delta_ab dt,

in D = 2 or 3 dimensions, shear v_x = Wi y (kappa_xy = Wi, the only nonzero entry), FENE
factor f = 1/(1 - Q^2/b) (Q0^2 = b C2^2), Hookean f = 1 (--spring hookean).
Observables (Kramers stress tau_p = -C3 (<f QQ> - 1)):

    eta_p/C3 = <f Qx Qy>/Wi,  Psi_1/C3 = (<f Qx Qx> - <f Qy Qy>)/Wi^2,  Q2/C2^2 = <Q^2>.

The Giesekus forms of the same quantities, exact in steady state for continuous time,
eta_p/C3 = <Qy^2> and Psi_1/C3 = 2 <Qx Qy>/Wi, are reported next to them as a
consistency check ("eta_p_giesekus", "Psi_1_giesekus"); they agree with the Kramers
forms after the dt -> 0 extrapolation. Exact checks: equilibrium <Q^2> = D b/(b+D+2);
zero-shear limits eta_p0/C3 = b/(b+D+2), Psi_1,0/C3 = 2 b^2/((b+D+2)(b+D+4)) (V8); the
O(Wi^2) shear-thinning coefficient eta_p/C3 = eta_p0/C3 + c2 Wi^2 + O(Wi^4) is computed
exactly (rational arithmetic, wi2_coefficient) from the second-order Fokker-Planck solution.

Integrator (the semi-implicit predictor-corrector of Oettinger, Stochastic Processes in
Polymeric Fluids, 1996, for FENE dumbbells; weak order 2 for this additive-noise SDE):
    predictor  Q* = Q + [kappa.Q - f(Q) Q/2] dt + dW
    corrector  [1 + (dt/4) f(Q')] Q' = Q + (dt/2) kappa.(Q* + Q) - (dt/4) f(Q) Q + dW  (same dW)
Q' is parallel to the right-hand side R; its length q solves the cubic
    q^3 - |R| q^2 - b (1 + dt/4) q + b |R| = 0,
which has exactly one root in [0, sqrt b) (the left side of the corrector is monotone in
q there), so |Q| < sqrt(b) always. The root is taken from the trigonometric formula
(three real roots, the middle one; trig part in single precision for speed) and polished
by two Newton steps in double precision, vectorised with numpy (corrector_length;
agrees with bisection to 1e-12).

Run (per case): at t = 0 an exact equilibrium sample (FENE: Q^2/b ~ Beta(D/2, b/2 + 1),
uniform direction) is put in shear; one chain runs at the largest dt up to t_burn
(default t_discard - 2: it only shortens the start-up transient, e^-t and (1 + t) e^-t
for Hookean dumbbells), then it is copied into one chain per dt; averages are taken over
[t_discard, t_end], every 4 fine steps (0.02-0.04 lambda_H).

Statistics:
  * dt -> 0: three time steps dt, 2 dt, 4 dt (--dts auto: dt = min(0.01, 0.05/Wi), so
    Wi dt <= 0.05) run side by side on the same Brownian path (the coarse increments are
    sums of the fine ones), so the three estimates are strongly correlated and their
    extrapolation costs almost no variance. The scheme is weakly second order (checked on
    the Hookean chain, whose stationary moments are exact: hookean_discrete_stationary,
    bias = Wi dt^2/16 in <Qx Qy>), so the reference value is the intercept of the
    least-squares fit a + c dt^2 to the three points ("dt2"); the quadratic a + b dt +
    c dt^2 through them ("quad") and its linear coefficient b ("lin_coef", zero within its
    SE for a second-order scheme) are reported as checks. At these dt the FENE dt bias is
    ~1e-5 relative (per_dt values), far below the SE.
  * control variate: a Hookean copy (f = 1) driven by the same increments as the finest
    chain (and the burn-in chain), started from the same sample. The exact expectation of
    its per-dumbbell time averages of Px Px, Px Py, Py Py, P^2 (including the start-up
    transient, for this discrete chain) follows from the linear covariance recursion
    A' = M A M^T + dt N N^T. Each FENE estimate (after the dt -> 0 combination) is
    regressed on these four controls (least squares over the dumbbells) and corrected;
    "variance_reduction" = var(raw)/var(residual): 120-430 at Wi <= 0.1, 17-64 at Wi = 1,
    2-13 at Wi = 10 (the Hookean copy then stretches far beyond sqrt b).
  * error bars: dumbbells are independent, so each dumbbell's time average is an
    independent replica; SE = standard deviation of the control-variate residuals over
    the dumbbells / sqrt(N). "se_groups" repeats it over 20 groups of dumbbells.
  * seeds: one numpy SeedSequence(seed, spawn_key=(D, round(1e6 Wi), spring)) per case,
    so any case can be re-run alone with the same numbers.

Examples:
    python tools/fene_bd.py --quick --dim 2 --wi 0,0.1          # ~1 s: a smoke check
    python tools/fene_bd.py --spring hookean --quick --wi 1      # Hookean check
    python tools/fene_bd.py --out tests/data/fene_bd_reference.json
The full default run (D = 2, 3; Wi = 0, 0.1, 1, 10; 1e5 dumbbells, t_end 60) took 850 s
of CPU on one core (80-95 s per case, 165-180 s at Wi = 10, which has twice the steps;
~17 ms per fine step in 3D: three chains, the Hookean copy and the noise; 24 min wall on
a shared machine); it prints one line per case. --quick: ~0.5 s per case. Exit status
0, or 2 on bad arguments.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import platform
import shlex
import sys
import time
from fractions import Fraction

import numpy as np

DEFAULTS = dict(dims=[2, 3], b=50.0, wis=[0.0, 0.1, 1.0, 10.0], n_dumbbells=100_000,
                t_end=60.0, t_discard=10.0, seed=20260612)
QUICK = dict(n_dumbbells=3000, t_end=10.0, t_discard=6.0)
SAMPLE_INTERVAL = 0.02          # time between samples of the observables (lambda_H)
N_GROUPS = 20                   # groups of dumbbells for the SE cross-check


# ----------------------------------------------------------------------------- exact results
def zero_shear_limits(dim, b):
    """FENE (V1, V8): eta_p0/C3, Psi_1,0/C3 and the equilibrium <Q^2>/C2^2."""
    return dict(eta_p0=b / (b + dim + 2), psi1_0=2 * b * b / ((b + dim + 2) * (b + dim + 4)),
                Q2_eq=dim * b / (b + dim + 2))


def hookean_exact(dim, wi, h=1.0):
    """Continuous-time stationary <Q Q> of a Hookean dumbbell with spring factor h in shear."""
    A = np.eye(dim) / h
    A[0, 1] = A[1, 0] = wi / h ** 2
    A[0, 0] = 1 / h + 2 * wi ** 2 / h ** 3
    return A


def fenep_shear(dim, b, wi):
    """FENE-P closed form (V7): eta_p/C3, Psi_1/C3, <Q^2>/C2^2 (for comparison only)."""
    # b Z^3 - (b + D) Z^2 - 2 Wi^2 = 0, the real root > 1 (Newton from above)
    z = (b + dim) / b + 1.0 + abs(wi)
    for _ in range(200):
        g = b * z ** 3 - (b + dim) * z ** 2 - 2 * wi ** 2
        z_new = z - g / (3 * b * z ** 2 - 2 * (b + dim) * z)
        if abs(z_new - z) < 1e-15 * z:
            z = z_new
            break
        z = z_new
    return dict(eta_p=1 / z, Psi_1=2 / z ** 2, Q2=b * (1 - 1 / z))


def _beta_moments(dim, b, mmax):
    """<u^m> and <u^m f> at equilibrium, u = Q^2/b ~ Beta(D/2, b/2 + 1), f = 1/(1 - u)."""
    a, c = Fraction(dim, 2), b / 2 + 1
    mu, muf = [Fraction(1)], [(dim + b) / b]
    for i in range(mmax):
        mu.append(mu[-1] * (a + i) / (a + c + i))
        muf.append(muf[-1] * (a + i) / (a + b / 2 + i))
    return mu, muf


def _solve_fractions(A, rhs):
    n = len(rhs)
    M = [list(row) + [r] for row, r in zip(A, rhs)]
    for i in range(n):
        p = next(k for k in range(i, n) if M[k][i] != 0)
        M[i], M[p] = M[p], M[i]
        for k in range(n):
            if k != i and M[k][i] != 0:
                fac = M[k][i] / M[i][i]
                M[k] = [x - fac * y for x, y in zip(M[k], M[i])]
    return [M[i][n] / M[i][i] for i in range(n)]


def wi2_coefficient(dim, b, n_basis=6):
    """c2 in eta_p/C3 = b/(b+D+2) + c2 Wi^2 + O(Wi^4) for FENE dumbbells (exact, rational b).

    Stationary Fokker-Planck psi = psi_eq (1 + Wi h1 + Wi^2 h2 + ...), units C2 = 1:
    (1/2) L h = kappa^.Q . grad h - f Qx Qy h with L h = psi_eq^-1 div(psi_eq grad h);
    h1 = Qx Qy, (1/2) L h2 = Qy^2 - f Qx^2 Qy^2. By the Giesekus identity
    eta_p/C3 = <Qy^2>, so c2 = <Qy^2 h2>_eq, which needs only the l = 0 and l = 2 angular
    parts of h2 (radial functions of u = Q^2/b). They are found by Galerkin in powers
    of u; every matrix element is a Beta-function moment, so the solve is exact in
    rational arithmetic. The solution is a low-degree polynomial: the result does not
    change beyond n_basis = 4 (tests check 4 vs 8). Hookean limit: c2 -> -4/b -> 0.
    """
    b = Fraction(b).limit_denominator(10 ** 9)
    K = n_basis
    mu, muf = _beta_moments(dim, b, 2 * K + 4)
    c_l2 = Fraction(dim - 2, (dim - 1) * (dim + 4))   # <n_x^2 n_y^2 Y>/<Y^2>, Y = n_y^2 - 1/D
    y2 = Fraction(2 * (dim - 1), dim * dim * (dim + 2))  # <Y^2> over the unit sphere
    g = {}
    for ell, lam in ((0, 0), (2, 2 * dim)):
        # weak form: -<v' g' + lam v g / r^2> = 2 <v S_l>, v = u^j, g = sum_k g_k u^k
        A = [[-(4 * j * k + lam) / b * mu[j + k - 1] for k in range(1, K + 1)]
             for j in range(1, K + 1)]
        if ell == 0:
            rhs = [2 * (b * mu[j + 1] / dim - b * b * muf[j + 2] / (dim * (dim + 2)))
                   for j in range(1, K + 1)]
        else:
            rhs = [2 * (b * mu[j + 1] - c_l2 * b * b * muf[j + 2]) for j in range(1, K + 1)]
        g[ell] = _solve_fractions(A, rhs)
    ks = range(1, K + 1)
    ug0 = sum(gk * mu[k + 1] for k, gk in zip(ks, g[0]))
    mg0 = sum(gk * mu[k] for k, gk in zip(ks, g[0]))
    ug2 = sum(gk * mu[k + 1] for k, gk in zip(ks, g[2]))
    return float(b * (ug0 - mu[1] * mg0) / dim + y2 * b * ug2)


# ----------------------------------------------------------------------------- Hookean chain
def hookean_step_matrices(dim, wi, dt, h=1.0):
    """The scheme applied to a Hookean spring h is linear: Q' = M Q + N dW."""
    K = np.zeros((dim, dim))
    K[0, 1] = wi
    eye = np.eye(dim)
    d = 1 + h * dt / 4
    M = (eye + dt * K - (h * dt / 4) * eye + (dt * dt / 2) * K @ (K - (h / 2) * eye)) / d
    N = (eye + (dt / 2) * K) / d
    return M, N


def hookean_discrete_stationary(dim, wi, dt, h=1.0):
    """Exact stationary <QQ> of the discrete Hookean chain (discrete Lyapunov equation)."""
    M, N = hookean_step_matrices(dim, wi, dt, h)
    n = dim * dim
    S = np.linalg.solve(np.eye(n) - np.kron(M, M), (dt * N @ N.T).reshape(n))
    return S.reshape(dim, dim)


def hookean_expected_average(dim, wi, dt, h, A0, n_steps, sample_steps):
    """Expected <QQ> of the discrete Hookean chain averaged over the given step numbers.

    A_0 = A0, A_{n+1} = M A_n M^T + dt N N^T; sample_steps is a sorted array of n."""
    M, N = hookean_step_matrices(dim, wi, dt, h)
    Qn = dt * N @ N.T
    A = np.array(A0, dtype=float)
    acc = np.zeros((dim, dim))
    want = set(int(s) for s in sample_steps)
    for n in range(1, n_steps + 1):
        A = M @ A @ M.T + Qn
        if n in want:
            acc += A
    return acc / len(want)


# ----------------------------------------------------------------------------- FENE integrator
def _middle_root(r, r2, b, c, dtype):
    """Trigonometric formula for the middle real root of q^3 - r q^2 - b c q + b r = 0,
    the trigonometric part evaluated in `dtype` (float32 is much faster here)."""
    bc = b * c
    mp = r2 * (1.0 / 3.0)
    mp += bc                                   # -p of the depressed cubic (q = t + r/3)
    s = r2 * (-2.0 / 27.0)
    s += b * (1 - c / 3)
    s *= r                                     # s of t^3 + p t + s = 0
    m = np.sqrt(mp * (4.0 / 3.0))              # 2 sqrt(-p/3)
    arg = s / (mp * m)
    arg *= -3.0
    np.clip(arg, -1.0, 1.0, out=arg)
    t = np.arccos(arg.astype(dtype, copy=False))
    t *= dtype(1.0 / 3.0)
    t -= dtype(2 * np.pi / 3)
    np.cos(t, out=t)
    q = t.astype(np.float64)
    q *= m
    q += r * (1.0 / 3.0)
    return q


def _newton(q, r, b, bc, sqb, n):
    """n Newton steps on g(q) = q^3 - r q^2 - b c q + b r (a step that would leave
    [0, sqrt b) is not taken). Returns q and the size of the last step."""
    dq = np.zeros_like(q)
    for _ in range(n):
        g = q - r
        g *= q
        g -= bc
        dg = g + q * (2 * q - r)               # g'(q) = 3q^2 - 2rq - bc (< 0 at the root)
        g *= q
        g += b * r
        g /= dg
        q_new = q - g
        ok = (q_new >= 0) & (q_new < sqb)
        np.copyto(q, q_new, where=ok)
        dq = np.where(ok, np.abs(g), np.inf)
    return q, dq


def corrector_length(r, b, dt, r2=None):
    """Root q in [0, sqrt b) of q (1 + (dt/4)/(1 - q^2/b)) = r, i.e. of
    g(q) = q^3 - r q^2 - b c q + b r = 0 with c = 1 + dt/4 (r >= 0, array; r2 = r^2).

    g(0) = b r >= 0 and g(sqrt b) = -b^1.5 dt/4 < 0, so it is the middle of the three
    real roots: trigonometric formula in single precision, clipped into [0, q_right] with
    q_right = min(r, sqrt b (1 - min(1/2, dt sqrt(b)/(16 r)))), a point right of the root,
    then two Newton steps in double precision (1e-7 -> 1e-14 -> round-off). Where the
    last step is still > 1e-12 (1 + q) (in practice never), the formula is evaluated in
    double precision and polished again. Tests check the result against bisection."""
    c = 1.0 + dt / 4
    if r2 is None:
        r2 = r * r
    sqb = math.sqrt(b)
    bc = b * c
    q = _middle_root(r, r2, b, c, np.float32)
    with np.errstate(divide="ignore"):
        eps = np.minimum(0.5, (dt * sqb / 16) / r)
    q_right = np.minimum(r, sqb * (1 - eps))
    np.clip(q, 0.0, q_right, out=q)
    q, dq = _newton(q, r, b, bc, sqb, 2)
    bad = np.flatnonzero(dq > 1e-12 * (1 + q))
    if bad.size:
        rb = r[bad]
        qb = _middle_root(rb, r2[bad], b, c, np.float64)
        np.clip(qb, 0.0, q_right[bad], out=qb)
        q[bad], _ = _newton(qb, rb, b, bc, sqb, 4)
    np.minimum(q, sqb * (1 - 1e-15), out=q)
    return q


def step(Q, dW, wi, dt, b, spring="fene", h=1.0):
    """One predictor-corrector step; Q, dW of shape (D, N). Returns the new Q (Q is kept).

    spring "fene": f = b/(b - Q^2); "hookean": f = h (constant)."""
    if spring == "fene":
        f = np.einsum("ij,ij->j", Q, Q)
        np.subtract(b, f, out=f)
        np.divide(b, f, out=f)                  # f = b/(b - Q^2)
        a = f * (-0.25 * dt)
        a += 1.0
    else:
        f = h
        a = 1.0 - 0.25 * dt * h
    R = Q * a
    R += dW
    if wi != 0.0:
        # (kappa.Q*)_x = Wi Q*_y with Q*_y = Q_y (1 - f dt/2) + dW_y
        qy = Q[1] * (a + a - 1.0)  # 1 - f dt/2 = 2a - 1
        qy += dW[1]
        qy += Q[1]
        qy *= 0.5 * dt * wi
        R[0] += qy
    if spring != "fene":
        R *= 1.0 / (1.0 + 0.25 * dt * h)
        return R
    r2 = np.einsum("ij,ij->j", R, R)
    r = np.sqrt(r2)
    q = corrector_length(r, b, dt, r2=r2)
    np.divide(q, r, out=q, where=r > 0)        # scale (q = 0 where r = 0)
    R *= q
    return R


def sample_equilibrium(rng, n, dim, b, spring="fene"):
    """Exact equilibrium sample, shape (dim, n): FENE P(Q) ∝ (1 - Q^2/b)^(b/2) via
    Q^2/b ~ Beta(D/2, b/2 + 1) and a uniform direction; Hookean N(0, 1) per component."""
    g = rng.standard_normal((dim, n))
    if spring != "fene":
        return g
    u = rng.beta(dim / 2, b / 2 + 1, size=n)
    return g * (np.sqrt(b * u) / np.sqrt((g * g).sum(0)))


def _check_dts(dts):
    dts = sorted(float(x) for x in dts)
    if len(dts) < 1 or dts[0] <= 0:
        raise ValueError("time steps must be positive")
    ratios = [d / dts[0] for d in dts]
    m = [int(round(x)) for x in ratios]
    if any(abs(x - k) > 1e-9 * k for x, k in zip(ratios, m)) or len(set(m)) != len(m):
        raise ValueError(f"time steps {dts} must be distinct integer multiples of the smallest")
    return dts, m


def auto_dts(wi):
    """dt, 2 dt, 4 dt with dt = min(0.01, 0.05/Wi) (Wi dt <= 0.05 at the finest step)."""
    dt0 = 0.01 if wi <= 5.0 else 0.05 / wi
    return [dt0, 2 * dt0, 4 * dt0]


def simulate(dim, b, wi, n, t_end, t_discard, dts, seed, spring="fene", control=True,
             t_burn=None, progress=None):
    """Run the coupled chains; return the per-dumbbell time averages over [t_discard, t_end].

    From an exact equilibrium sample at t = 0 (shear switched on then), one chain is run
    at the largest dt up to t_burn (default: t_discard - 2, at least 0; it only shortens
    the start-up transient), then it is copied into one chain per dt, which all run on the
    same Brownian path (coarse increments = sums of fine ones). The Hookean control copy
    starts from the same sample and sees the same increments throughout (at the burn-in
    dt, then the finest dt). Returns dict with "dts", "obs" {name: array (n_dt, n)},
    "ctrl" (4, n) or None, "ctrl_mean" (exact expectations of the controls), timings."""
    dts, mult = _check_dts(dts)
    dt0 = dts[0]
    lcm = math.lcm(*mult)
    every = max(1, int(round(SAMPLE_INTERVAL / dt0 / lcm))) * lcm
    n_total = int(round(t_end / dt0 / every)) * every
    n_skip = int(round(t_discard / dt0 / every)) * every
    if t_burn is None:
        t_burn = max(0.0, t_discard - 2.0)
    n_burn = min(int(round(t_burn / dt0 / lcm)) * lcm, n_skip)
    if n_total - n_skip < every:
        raise ValueError("t_end - t_discard is shorter than one sample interval")
    ss = np.random.SeedSequence(seed, spawn_key=(int(dim), int(round(wi * 1e6)),
                                                 0 if spring == "fene" else 1))
    rng = np.random.default_rng(ss)
    t0c, t0w = time.process_time(), time.perf_counter()
    Q = sample_equilibrium(rng, n, dim, b, spring)
    use_ctrl = control and spring == "fene"
    P = Q.copy() if use_ctrl else None
    # burn-in: one chain at the largest dt (and the Hookean copy with the same increments)
    dtb, mb = dts[-1], mult[-1]
    for _ in range(n_burn // mb):
        dW = rng.standard_normal((dim, n))
        dW *= math.sqrt(dtb)
        Q = step(Q, dW, wi, dtb, b, spring)
        if use_ctrl:
            P = step(P, dW, wi, dtb, b, "hookean", 1.0)
    chains = [Q.copy() for _ in dts]
    acc_noise = [np.zeros((dim, n)) if m > 1 else None for m in mult]
    names = ("fxx", "fxy", "fyy", "q2", "xx", "xy", "yy")
    sums = {k: np.zeros((len(dts), n)) for k in names}
    csum = np.zeros((4, n)) if use_ctrl else None
    sqdt = math.sqrt(dt0)
    n_samp = 0
    sample_steps = []
    for it in range(n_burn + 1, n_total + 1):
        dW = rng.standard_normal((dim, n))
        dW *= sqdt
        for k, m in enumerate(mult):
            if m == 1:
                chains[k] = step(chains[k], dW, wi, dt0, b, spring)
            else:
                acc_noise[k] += dW
                if it % m == 0:
                    chains[k] = step(chains[k], acc_noise[k], wi, dts[k], b, spring)
                    acc_noise[k][...] = 0.0
        if use_ctrl:
            P = step(P, dW, wi, dt0, b, "hookean", 1.0)
        if it > n_skip and it % every == 0:
            n_samp += 1
            sample_steps.append(it)
            for k, Qk in enumerate(chains):
                xx, xy, yy = Qk[0] * Qk[0], Qk[0] * Qk[1], Qk[1] * Qk[1]
                q2 = xx + yy
                for a in range(2, dim):
                    q2 = q2 + Qk[a] * Qk[a]
                f = b / (b - q2) if spring == "fene" else 1.0
                sums["fxx"][k] += f * xx
                sums["fxy"][k] += f * xy
                sums["fyy"][k] += f * yy
                sums["q2"][k] += q2
                sums["xx"][k] += xx
                sums["xy"][k] += xy
                sums["yy"][k] += yy
            if use_ctrl:
                pxx, pxy, pyy = P[0] * P[0], P[0] * P[1], P[1] * P[1]
                p2 = pxx + pyy
                for a in range(2, dim):
                    p2 = p2 + P[a] * P[a]
                csum[0] += pxx
                csum[1] += pxy
                csum[2] += pyy
                csum[3] += p2
        if progress and it % max(1, n_total // 10) == 0:
            progress(it / n_total)
    obs = {k: v / n_samp for k, v in sums.items()}
    out = dict(dts=dts, mult=mult, obs=obs, n_samples=n_samp, sample_every=every * dt0,
               n_fine_steps=n_total - n_burn, t_end=n_total * dt0, t_discard=n_skip * dt0,
               t_burn=n_burn * dt0)
    out["ctrl"] = out["ctrl_mean"] = out["hookean_expected_average"] = None
    if use_ctrl or spring != "fene":
        # exact expectation of the time averages of a Hookean chain (the control copy, or
        # in Hookean mode the finest chain): covariance recursion from the initial
        # covariance (FENE or Hookean equilibrium), burn-in steps at dtb, then at dt0
        A = (zero_shear_limits(dim, b)["Q2_eq"] / dim if spring == "fene" else 1.0) * np.eye(dim)
        if n_burn:
            Mb, Nb = hookean_step_matrices(dim, wi, dtb)
            Qb = dtb * Nb @ Nb.T
            for _ in range(n_burn // mb):
                A = Mb @ A @ Mb.T + Qb
        steps = np.asarray(sample_steps) - n_burn
        Aavg = hookean_expected_average(dim, wi, dt0, 1.0, A, n_total - n_burn, steps)
        if use_ctrl:
            out["ctrl"] = csum / n_samp
            out["ctrl_mean"] = np.array([Aavg[0, 0], Aavg[0, 1], Aavg[1, 1], np.trace(Aavg)])
        else:
            out["hookean_expected_average"] = Aavg
    out["cpu"] = time.process_time() - t0c
    out["wall"] = time.perf_counter() - t0w
    return out


# ----------------------------------------------------------------------------- analysis
def extrapolation_weights(dts, kind="dt2"):
    """Weights w with sum_k w_k X(dt_k) = intercept of the fit.

    kind "dt2": least squares a + c dt^2 (weak order 2); "quad": a + b dt + c dt^2
    through three points; "lin_coef": the coefficient b of that quadratic (a check:
    zero for a second-order scheme); "none": the finest dt alone."""
    dts = np.asarray(dts, float)
    if kind == "none" or len(dts) == 1:
        w = np.zeros(len(dts))
        w[np.argmin(dts)] = 1.0
        return w
    if kind == "dt2":
        X = np.column_stack([np.ones_like(dts), dts ** 2])
        return np.linalg.pinv(X)[0]
    if len(dts) != 3:
        raise ValueError("'quad' and 'lin_coef' need three time steps")
    V = np.column_stack([np.ones_like(dts), dts, dts ** 2])
    inv = np.linalg.inv(V)
    return inv[0] if kind == "quad" else inv[1]


def cv_estimate(z, ctrl=None, ctrl_mean=None):
    """Mean of per-dumbbell values z with its SE, optionally with control variates.

    ctrl (n_c, n) with exact expectations ctrl_mean: z_cv = z - beta.(ctrl - ctrl_mean),
    beta by least squares. Returns (value, se, se_raw, variance_reduction, se_groups)."""
    n = z.size
    zc = z - z.mean()
    var_raw = zc.var(ddof=1)
    if ctrl is not None:
        Y = (ctrl - ctrl_mean[:, None]).T
        Yc = Y - Y.mean(0)
        beta, *_ = np.linalg.lstsq(Yc, zc, rcond=None)
        resid = z - Y @ beta
        k = ctrl.shape[0]
    else:
        resid = z
        k = 0
    value = resid.mean()
    var_res = resid.var(ddof=1) * (n - 1) / max(n - 1 - k, 1)
    se = math.sqrt(var_res / n)
    groups = np.array([g.mean() for g in np.array_split(resid, N_GROUPS)])
    se_groups = float(groups.std(ddof=1) / math.sqrt(N_GROUPS))
    red = var_raw / var_res if var_res > 0 else float("inf")
    return float(value), se, math.sqrt(var_raw / n), float(red), se_groups


def per_dumbbell_observables(sim, wi, dim):
    """The observables of each dumbbell at each dt: {name: array (n_dt, n)}."""
    o = sim["obs"]
    out = {"Q2": o["q2"], "fxx": o["fxx"], "fyy": o["fyy"]}
    if wi != 0:
        out["eta_p"] = o["fxy"] / wi
        out["Psi_1"] = (o["fxx"] - o["fyy"]) / wi ** 2
        out["eta_p_giesekus"] = o["yy"]
        out["Psi_1_giesekus"] = 2 * o["xy"] / wi
    return out


def analyse(sim, wi, dim, kinds=("dt2", "quad", "lin_coef")):
    """dt -> 0 extrapolation and control variates for every observable."""
    res = {}
    ctrl, cmean = sim["ctrl"], sim["ctrl_mean"]
    for name, X in per_dumbbell_observables(sim, wi, dim).items():
        entry = {}
        for kind in kinds:
            w = extrapolation_weights(sim["dts"], kind)
            z = np.tensordot(w, X, axes=1)
            v, se, se_raw, red, se_g = cv_estimate(z, ctrl, cmean)
            entry[kind] = dict(value=v, se=se, se_without_cv=se_raw, variance_reduction=red,
                               se_groups=se_g)
        entry["per_dt"] = []
        for k, dt in enumerate(sim["dts"]):
            v, se, se_raw, red, _ = cv_estimate(X[k], ctrl, cmean)
            entry["per_dt"].append(dict(dt=dt, value=v, se=se))
        res[name] = entry
    return res


def run_case(dim, b, wi, n, t_end, t_discard, dts=None, seed=DEFAULTS["seed"], spring="fene",
             control=True, t_burn=None, progress=None):
    """Simulate and analyse one case; returns a JSON-ready dict (see module docstring)."""
    dts = auto_dts(wi) if dts is None else list(dts)
    sim = simulate(dim, b, wi, n, t_end, t_discard, dts, seed, spring, control, t_burn, progress)
    an = analyse(sim, wi, dim)
    case = dict(dim=dim, b=b, wi=wi, spring=spring, n_dumbbells=n, t_end=sim["t_end"],
                t_discard=sim["t_discard"], t_burn=sim["t_burn"], dts=sim["dts"], sample_interval=sim["sample_every"],
                n_samples=sim["n_samples"], seed=seed,
                control_variate=("hookean copy, same noise, finest dt" if sim["ctrl"] is not None
                                 else "none"),
                extrapolation="least squares a + c dt^2 over the three dt (weak order 2)",
                cpu_seconds=round(sim["cpu"], 2), wall_seconds=round(sim["wall"], 2))
    main_names = ["Q2"] + (["eta_p", "Psi_1"] if wi != 0 else [])
    for name in main_names:
        case[name] = an[name]["dt2"]["value"]
        case[name + "_se"] = an[name]["dt2"]["se"]
    case["details"] = an
    if spring == "fene":
        zs = zero_shear_limits(dim, b)
        case["exact"] = dict(zs, wi2_coefficient=wi2_coefficient(dim, b))
        case["fenep"] = fenep_shear(dim, b, wi)
    else:
        A = hookean_exact(dim, wi)
        E = sim["hookean_expected_average"]
        case["exact"] = dict(Q2=float(np.trace(A)), eta_p=1.0, Psi_1=2.0, Axx=float(A[0, 0]),
                             Axy=wi, Ayy=1.0)
        # what the finest chain estimates exactly (its time step and start-up transient)
        case["exact_finest_dt_average"] = dict(
            Q2=float(np.trace(E)), Axx=float(E[0, 0]), Axy=float(E[0, 1]), Ayy=float(E[1, 1]),
            eta_p=float(E[0, 1] / wi) if wi else None,
            Psi_1=float((E[0, 0] - E[1, 1]) / wi ** 2) if wi else None)
    return case


# ----------------------------------------------------------------------------- command line
def _floats(text):
    return [float(x) for x in text.split(",") if x.strip()]


def _ints(text):
    return [int(x) for x in text.split(",") if x.strip()]


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="See the module docstring for the model and the scheme.")
    p.add_argument("--dim", type=_ints, default=None, help="dimensions, e.g. 2,3 (default 2,3)")
    p.add_argument("--b", type=float, default=DEFAULTS["b"], help="FENE b = Q0^2/C2^2 (50)")
    p.add_argument("--wi", type=_floats, default=None, help="Wi list (default 0,0.1,1,10)")
    p.add_argument("--n-dumbbells", type=int, default=None, help="dumbbells (1e5; quick 3000)")
    p.add_argument("--t-end", type=float, default=None, help="end time (60; quick 10)")
    p.add_argument("--t-discard", type=float, default=None,
                   help="averages start here (10; quick 6)")
    p.add_argument("--t-burn", type=float, default=None,
                   help="run one chain at the largest dt up to here (default t-discard - 2)")
    p.add_argument("--dts", default="auto",
                   help="time steps DT1,DT2,DT3 (integer multiples of the smallest) or 'auto': "
                        "dt x (1,2,4), dt = min(0.01, 0.05/Wi)")
    p.add_argument("--spring", choices=("fene", "hookean"), default="fene")
    p.add_argument("--no-control", action="store_true", help="no control variate")
    p.add_argument("--seed", type=int, default=DEFAULTS["seed"])
    p.add_argument("--out", default=None, help="write the results to this JSON file")
    p.add_argument("--quick", action="store_true",
                   help="3000 dumbbells, t_end 10, t_discard 6 (a few seconds per case)")
    a = p.parse_args(argv)
    base = dict(DEFAULTS, **(QUICK if a.quick else {}))
    a.dim = a.dim or base["dims"]
    a.wi = a.wi if a.wi is not None else base["wis"]
    a.n_dumbbells = a.n_dumbbells or base["n_dumbbells"]
    a.t_end = a.t_end if a.t_end is not None else base["t_end"]
    a.t_discard = a.t_discard if a.t_discard is not None else base["t_discard"]
    if any(d not in (2, 3) for d in a.dim):
        p.error("--dim must be 2 and/or 3")
    if a.b <= 0 or a.n_dumbbells < 2 * N_GROUPS or a.t_end <= a.t_discard or a.t_discard < 0:
        p.error("need b > 0, n-dumbbells >= 40, t-end > t-discard >= 0")
    if any(w < 0 for w in a.wi):
        p.error("--wi must be >= 0")
    a.dts_list = None if a.dts == "auto" else _floats(a.dts)
    if a.dts_list is not None:
        if len(a.dts_list) != 3:
            p.error("--dts needs three time steps")
        try:
            _check_dts(a.dts_list)
        except ValueError as e:
            p.error(str(e))
    return a


def _fmt(case, name):
    if name not in case:
        return f"{'-':>20}"
    return f"{case[name]:10.5f} ± {case[name + '_se']:.5f}"


def main(argv=None):
    a = parse_args(argv)
    command = "python tools/fene_bd.py " + " ".join(shlex.quote(x) for x in
                                                      (sys.argv[1:] if argv is None else argv))
    t0 = time.perf_counter()
    cases = []
    print(f"# {'D':>1} {'Wi':>5} {'eta_p/C3':>20} {'Psi_1/C3':>20} {'Q2/C2^2':>20}  cpu[s]", flush=True)
    for dim in a.dim:
        for wi in a.wi:
            c = run_case(dim, a.b, wi, a.n_dumbbells, a.t_end, a.t_discard, a.dts_list, a.seed,
                         a.spring, not a.no_control, a.t_burn)
            cases.append(c)
            print(f"  {dim:1d} {wi:5g} {_fmt(c, 'eta_p')} {_fmt(c, 'Psi_1')} {_fmt(c, 'Q2')}"
                  f"  {c['cpu_seconds']:.0f}", flush=True)
    total = time.perf_counter() - t0
    result = dict(
        description="Brownian-dynamics reference for FENE dumbbells in homogeneous steady shear "
                    "(tools/fene_bd.py; docs/validation.md#fene-springs). Values dt -> 0 extrapolated "
                    "(least squares a + c dt^2), control variate Hookean copy.",
        units="eta_p in C3 lambda_H (eta_p/C3), Psi_1 in C3 lambda_H^2, Q2 = <Q^2> in C2^2; "
              "Wi = lambda_H gdot; SE = standard error (1 sigma) over independent dumbbells",
        model="dQ = kappa.Q dt - f(Q) Q dt/2 + dW (C2 = 1), f = 1/(1 - Q^2/b); "
              "eta_p = <f Qx Qy>/Wi, Psi_1 = (<f Qx Qx> - <f Qy Qy>)/Wi^2 (Kramers)",
        command=command, date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        seed=a.seed, b=a.b, spring=a.spring, n_dumbbells=a.n_dumbbells,
        t_end=a.t_end, t_discard=a.t_discard, dts=a.dts,
        total_wall_seconds=round(total, 1),
        total_cpu_seconds=round(sum(c["cpu_seconds"] for c in cases), 1),
        python=platform.python_version(), numpy=np.__version__, cases=cases)
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(result, fh, indent=1)
            fh.write("\n")
        print(f"# wrote {a.out} ({total:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
