"""Dumbbells with K samples per particle (parsph/kernels/dumbbells.py): Hookean and FENE.

Paper units (time lambda_H, length L0), C2 = 0.3, fixed seeds. Every statistical
tolerance comes from a standard error estimated in the test itself, from samples that
are independent by construction (distinct (gid, alpha) keys):
* single snapshots or exact draws: SE of a mean = sample std / sqrt(number of samples);
* time averages: the dumbbells are split into G = 25 groups of distinct rows; the
  groups' time averages are independent, SE = std(group means, ddof=1)/sqrt(G);
* variances and their ratios: SE from the sample fourth moment (delta method);
* the one distribution test (2D FENE draws) uses the Kolmogorov-Smirnov 1 % value.
References, by the labels used below: V1 (equilibrium) docs/validation.md#dumbbells and
docs/validation.md#fene-springs; V6 (kinematics) docs/validation.md#dumbbells; V8 (FENE
zero-shear limits) docs/validation.md#fene-springs; V13/P9 (1/K variance) docs/validation.md#dumbbells.
"""
from fractions import Fraction

import numpy as np
import pytest

from parsph import initial
from parsph.kernels import dumbbells as db
from parsph.kernels import rng
from reference_dumbbells import hookean_step

C2 = 0.3
SEED = np.uint64(20240611)
G = 25  # independent groups of dumbbells for time-average standard errors


def _u(k):
    return np.uint64(k)


def step_k(Q, A, gid, theta, dt, step, spring=db.HOOKEAN, Q0sq=0.0, seed=SEED, counts=None, n=None):
    if counts is None:
        counts = np.zeros(2, np.int64)
    n = Q.shape[0] if n is None else n
    db.update_dumbbells_k(Q, A, gid, theta, n, dt, C2, spring, Q0sq, seed, _u(step), counts)
    return counts


def fene_draws(n, K, dim, b, seed=SEED, first_gid=0):
    gid = np.arange(first_gid, first_gid + n, dtype=np.int64)
    Q = np.empty((n, K, dim))
    db.equilibrium_dumbbells(gid, K, dim, C2, db.FENE, b * C2 ** 2, seed, Q)
    return gid, Q


def group_mean_se(per_group):
    """Mean and standard error over the leading axis (independent groups)."""
    per_group = np.asarray(per_group)
    return per_group.mean(axis=0), per_group.std(axis=0, ddof=1) / np.sqrt(per_group.shape[0])


# --------------------------------------------------------------------------------------
# Hookean: the existing Strang scheme, keys, samples, local temperature


@pytest.mark.parametrize("dim", [2, 3])
def test_hookean_k1_theta1_is_the_reference_scheme_bitwise(dim):
    """K = 1, theta = 1 is the Strang/OU scheme written out in tests/reference_dumbbells.py, bit for bit.

    Random Q, random gradv (all components, O(1) so advection matters), scattered gids,
    10 steps; ghost rows beyond n are not touched.
    """
    r = np.random.default_rng(100 + dim)
    n, n_rows, dt = 400, 410, 0.05
    Q = r.normal(scale=C2, size=(n_rows, dim))
    A = r.normal(scale=2.0, size=(n_rows, dim, dim))
    gid = r.permutation(20 * n_rows)[:n_rows].astype(np.int64)
    for ref in [hookean_step]:
        Qr = Q.copy()
        Qk = Q[:, None, :].copy()
        counts = np.zeros(2, np.int64)
        for step in range(10):
            ref(Qr, A, gid, n, dt, 0.5, C2, SEED, _u(step))
            step_k(Qk, A, gid, np.ones(n_rows), dt, step, counts=counts, n=n)
        assert np.array_equal(Qk[:, 0, :], Qr), ref.__name__
        assert np.array_equal(Qk[n:, 0, :], Q[n:])
        assert list(counts) == [0, 10 * n]


def test_hookean_local_temperature_is_the_noise_amplitude_bitwise():
    """theta_i = 2 on every row equals the reference scheme with noise_amp = C2 sqrt(2), bitwise (3D)."""
    r = np.random.default_rng(11)
    n, dim = 300, 3
    Q = r.normal(scale=C2, size=(n, dim))
    A = r.normal(size=(n, dim, dim))
    gid = np.arange(n, dtype=np.int64)
    Qk = Q[:, None, :].copy()
    for step in range(5):
        hookean_step(Q, A, gid, n, 0.02, 0.5, C2 * np.sqrt(2.0), SEED, _u(step))
        step_k(Qk, A, gid, np.full(n, 2.0), 0.02, step)
    assert np.array_equal(Qk[:, 0, :], Q)


def test_sample_keys():
    """alpha = 0 is rng.stream_key itself; alpha > 0 is one more splitmix64 round of key ^ alpha."""
    for step in (0, 7, 2 ** 62):
        for gid in (0, 1, 12345, 2 ** 40 + 3):
            k0 = np.uint64(rng.stream_key(SEED, _u(step), np.int64(gid)))
            assert np.uint64(db.sample_key(SEED, _u(step), np.int64(gid), 0)) == k0
            for alpha in (1, 2, 15):
                expect = np.uint64(rng.splitmix64(k0 ^ np.uint64(alpha)))
                assert np.uint64(db.sample_key(SEED, _u(step), np.int64(gid), alpha)) == expect


def test_samples_of_a_particle_are_independent_and_distinct():
    """One Hookean step from Q = 0 at gradv = 0 gives Q = sig xi: the deviates themselves.

    Sample correlations between any two (alpha, component) columns are ~ 0 within 4 SE
    (SE of a correlation coefficient of independent variables = 1/sqrt(n)); each column
    has variance sig^2 = C2^2 (1 - e^-dt) within 4 SE (sqrt(2/n) relative); different
    alpha never give equal deviates; sample 0 does not depend on K; and sample 1 of
    particle g is uncorrelated with sample 0 of particle g + 1 (no key aliasing).
    """
    n, K, dim, dt = 40000, 4, 2, 0.1
    gid = np.arange(n, dtype=np.int64)
    A = np.zeros((n, dim, dim))
    Q = np.zeros((n, K, dim))
    step_k(Q, A, gid, np.ones(n), dt, 3)
    sig = C2 * np.sqrt(1.0 - np.exp(-dt))
    x = Q.reshape(n, K * dim) / sig
    c = np.corrcoef(x.T)
    off = np.abs(c[~np.eye(K * dim, dtype=bool)])
    assert off.max() < 4.0 / np.sqrt(n), off.max()
    assert np.all(np.abs(x.var(axis=0) - 1.0) < 4.0 * np.sqrt(2.0 / n))
    for a in range(K):
        for b in range(a + 1, K):
            assert not np.any(Q[:, a, :] == Q[:, b, :])
    Q1 = np.zeros((n, 1, dim))
    step_k(Q1, A, gid, np.ones(n), dt, 3)
    assert np.array_equal(Q1[:, 0, :], Q[:, 0, :])
    shifted = np.corrcoef(Q[1:, 0, 0], Q[:-1, 1, 0])[0, 1]
    assert abs(shifted) < 4.0 / np.sqrt(n)


def test_hookean_local_temperature_variance():
    """Noise at the local temperature: stationary variance C2^2 theta_i per component.

    3D, K = 4, theta = 2 on even rows and 0.5 on odd rows, gradv = 0, dt = 0.1 (the OU
    step is exact, so no dt bias); start from the T0 equilibrium, 200 steps (the excess
    variance decays as e^-t, 2e-9 at t = 20). Snapshot over independent samples:
    SE of the variance estimate = sqrt(<Q^4> - <Q^2>^2)/sqrt(N); tolerance 3 SE.
    """
    n, K, dim, dt = 10000, 4, 3, 0.1
    gid = np.arange(n, dtype=np.int64)
    theta = np.where(gid % 2 == 0, 2.0, 0.5)
    Q = np.empty((n, K, dim))
    db.equilibrium_dumbbells(gid, K, dim, C2, db.HOOKEAN, 0.0, SEED, Q)
    A = np.zeros((n, dim, dim))
    for step in range(200):
        step_k(Q, A, gid, theta, dt, step)
    for th in (2.0, 0.5):
        z = Q[theta == th].ravel()
        var = np.mean(z * z)
        se = np.sqrt(np.mean(z ** 4) - var ** 2) / np.sqrt(z.size)
        assert abs(var - C2 ** 2 * th) < 3 * se, (th, var / C2 ** 2, se / C2 ** 2)


# --------------------------------------------------------------------------------------
# FENE: corrector root, equilibrium, strong flow, zero-shear limit


def _g_exact(x, rho, c):
    x = Fraction(x)
    return (1 - x) * (1 + x) * (Fraction(rho) - x) - Fraction(c) * x


def _ulps_from_root(rho, c):
    """Doubles between the returned x and the exact root (0: the root is within 1 ulp of x)."""
    x = db.fene_corrector_length(2.0 * rho, 2.0, c) / 2.0  # powers of 2: rho and x exact
    k = 0
    if _g_exact(x, rho, c) > 0:  # root above x
        while _g_exact(np.nextafter(x, 2.0), rho, c) > 0:
            x = np.nextafter(x, 2.0)
            k += 1
    else:
        while _g_exact(np.nextafter(x, -1.0), rho, c) < 0:
            x = np.nextafter(x, -1.0)
            k += 1
    return k


def test_fene_corrector_length_root_and_bounds():
    """L (1 + c/(1 - L^2/Q0^2)) = r: checked with exact rational arithmetic.

    rho = r/Q0 over 1e-8..1e12, c = dt/4 over 1e-6..0.25 (dt <= 1): the exact root is
    within 2 ulp of x = L/Q0, and within 1 ulp in >= 99 % of cases (a few ulp is the
    rounding of g itself near the root); up to c = 10 within 3 ulp. L < Q0 always, also
    for r = 1e300, and the limits r = 0 and c = 0 are right.
    """
    r = np.random.default_rng(7)
    errs = []
    for _ in range(1500):
        errs.append(_ulps_from_root(10 ** r.uniform(-8, 12), 10 ** r.uniform(-6, np.log10(0.25))))
    errs = np.array(errs)
    assert errs.max() <= 1 and np.mean(errs == 0) >= 0.99, np.bincount(errs)
    big_c = [_ulps_from_root(10 ** r.uniform(-8, 12), 10 ** r.uniform(-1, 1)) for _ in range(300)]
    assert max(big_c) <= 2
    Q0 = 1.7
    for rr in (1e-300, 1e-3, 1.0, Q0, 10.0, 1e8, 1e300):
        for c in (0.0, 1e-16, 1e-3, 0.25, 100.0):
            L = db.fene_corrector_length(rr, Q0, c)
            assert 0.0 <= L < Q0 and L <= rr
    assert db.fene_corrector_length(0.0, Q0, 0.01) == 0.0
    assert db.fene_corrector_length(0.5, 1.0, 0.0) == 0.5  # dt = 0: identity


@pytest.mark.parametrize("dim", [2, 3])
def test_fene_step_is_the_predictor_corrector(dim):
    """One FENE step against a numpy transcription of the scheme with the same deviates.

    Q* = Q + [Q.A - f(Q) Q/2] dt + dW, R = Q + (dt/2)(Q*.A + Q.A) - (dt/4) f(Q) Q + dW,
    Q_new = L R/|R| with L from bisection (200 halvings) of L (1 + (dt/4)/(1 - L^2/Q0^2)) = |R|;
    dW = C2 sqrt(theta_i dt) xi, xi = rng.normals(sample_key(seed, step, gid, alpha)).
    Agreement to 1e-12 relative; the corrector equation [1 + (dt/4) f(Q_new)] Q_new = R
    holds to 1e-12 relative; counts[0] = number of |Q*| >= Q0. Sample 0 starts at
    |Q| = 0.999 Q0 (f = 500, f dt/2 = 12.5), where the predictor overshoots.
    """
    r = np.random.default_rng(20 + dim)
    n, K, b, dt, step = 300, 3, 10.0, 0.05, 17
    Q0sq = b * C2 ** 2
    gid, Q = fene_draws(n, K, dim, b)
    Q[:, 0] *= (0.999 * np.sqrt(Q0sq) / np.linalg.norm(Q[:, 0], axis=-1))[:, None]  # f = 500
    A = r.normal(scale=3.0, size=(n, dim, dim))
    theta = r.uniform(0.5, 2.0, size=n)
    xi = np.empty((n, K, dim))
    buf = np.empty(dim)
    for i in range(n):
        for al in range(K):
            rng.normals(np.uint64(db.sample_key(SEED, _u(step), gid[i], al)), buf)
            xi[i, al] = buf
    dW = C2 * np.sqrt(theta * dt)[:, None, None] * xi
    f = 1.0 / (1.0 - np.einsum("ika,ika->ik", Q, Q) / Q0sq)[..., None]
    QA = np.einsum("ika,iab->ikb", Q, A)
    Qs = Q + (QA - 0.5 * f * Q) * dt + dW
    R = Q + 0.5 * dt * (np.einsum("ika,iab->ikb", Qs, A) + QA) - 0.25 * dt * f * Q + dW
    rn = np.linalg.norm(R, axis=-1)
    lo, hi = np.zeros_like(rn), np.full_like(rn, np.sqrt(Q0sq))
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        above = mid * (1.0 + 0.25 * dt / (1.0 - mid ** 2 / Q0sq)) > rn
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    expect = (0.5 * (lo + hi) / rn)[..., None] * R
    counts = step_k(Q, A, gid, theta, dt, step, db.FENE, Q0sq)
    assert np.allclose(Q, expect, rtol=1e-12, atol=1e-12 * np.sqrt(Q0sq))
    f_new = 1.0 / (1.0 - np.einsum("ika,ika->ik", Q, Q) / Q0sq)[..., None]
    assert np.allclose((1.0 + 0.25 * dt * f_new) * Q, R, rtol=1e-12, atol=1e-12 * np.sqrt(Q0sq))
    assert counts[0] == np.sum(np.einsum("ika,ika->ik", Qs, Qs) >= Q0sq) and counts[1] == n * K
    assert counts[0] > 0


@pytest.mark.parametrize("b,dim,theta",
                         [(10, 2, 1.0), (50, 2, 1.0), (10, 3, 1.0), (50, 3, 1.0), (10, 2, 2.0)])
def test_fene_update_equilibrium(b, dim, theta):
    """gradv = 0: the predictor-corrector samples P(Q) ∝ (1 - Q^2/Q0^2)^(b/(2 theta)).

    <Q^2> = D C2^2 b/(b/theta + D + 2) (V1; theta = 1 the paper's) within 3 SE + 0.5 %
    (0.5 % for the O(dt^2) bias at dt = 0.01; measured, b = 10, D = 2, 4e4 dumbbells,
    t = 30: +0.06 +- 0.06 %, and no bias within 0.1 % even at dt = 0.1);
    FDT check <f Q_a Q_b> = theta C2^2 delta_ab within 3 SE + 2 % (loose: f Q Q is
    heavy-tailed, V1). 4000 dumbbells (500 rows x K = 8) from exact equilibrium draws,
    t = 20 with 2 discarded, sampled every 0.1; SE from G = 25 groups of 20 rows.
    """
    n, K, dt, t_end, t_min = 500, 8, 0.01, 20.0, 2.0
    Q0sq = b * C2 ** 2
    gid, Q = fene_draws(n, K, dim, b, seed=_u(31 + b + dim))
    theta_rows = np.full(n, theta)
    A = np.zeros((n, dim, dim))
    tau = np.empty((n, dim, dim))
    phi = np.empty(n)
    counts = np.zeros(2, np.int64)
    q2_sum = np.zeros(G)
    f_sum = np.zeros((G, dim, dim))
    m = 0
    n_steps = int(round(t_end / dt))
    for step in range(n_steps):
        step_k(Q, A, gid, theta_rows, dt, step, db.FENE, Q0sq, seed=_u(77 + b), counts=counts)
        if (step + 1) % 10 == 0 and (step + 1) * dt > t_min:
            q2_sum += np.einsum("ika,ika->i", Q, Q).reshape(G, -1).mean(axis=1) / K
            db.polymer_tensor(Q, n, db.FENE, Q0sq, C2, theta_rows, tau, phi)
            f_sum += tau.reshape(G, -1, dim, dim).mean(axis=1)
            m += 1
    assert np.all(np.einsum("ika,ika->ik", Q, Q) < Q0sq)
    assert counts[1] == n_steps * n * K
    expect = dim * C2 ** 2 * b / (b / theta + dim + 2)
    q2, se = group_mean_se(q2_sum / m / expect)
    assert abs(q2 - 1) <= 3 * se + 0.005, (q2, se)
    fqq, fse = group_mean_se(f_sum / m / (theta * C2 ** 2))
    for a in range(dim):
        for c in range(dim):
            ref = 1.0 if a == c else 0.0
            assert abs(fqq[a, c] - ref) <= 3 * fse[a, c] + 0.02, (a, c, fqq[a, c], fse[a, c])


@pytest.mark.parametrize("b,dim", [(10, 2), (50, 2), (10, 3), (50, 3), (2, 3)])
def test_fene_equilibrium_draws(b, dim):
    """equilibrium_dumbbells(FENE): s = Q^2/Q0^2 ~ Beta(D/2, b/2 + 1), uniform direction.

    4e5 independent draws: <Q^2> = Q0^2 E[s] and E[s^2] within 3 SE (sample std/sqrt(N));
    isotropy <Q_a Q_b> = delta_ab <Q^2>/D within 3 SE; |Q| < Q0 for every draw; in 2D
    (Beta(1, b/2 + 1) has the CDF 1 - (1 - s)^(b/2 + 1)) the Kolmogorov-Smirnov distance
    is below its 1 % critical value 1.63/sqrt(N).
    """
    n, K = 100000, 4
    Q0sq = b * C2 ** 2
    seed = _u(1000 + 10 * b + dim)  # a seed per case: the cases are independent
    gid, Q = fene_draws(n, K, dim, b, seed=seed)
    q = Q.reshape(-1, dim)
    s = np.einsum("ia,ia->i", q, q) / Q0sq
    N = s.size
    assert s.max() < 1.0
    al, be = dim / 2.0, b / 2.0 + 1.0
    m1 = al / (al + be)
    m2 = al * (al + 1) / ((al + be) * (al + be + 1))
    assert abs(s.mean() - m1) < 3 * s.std() / np.sqrt(N)
    assert abs(np.mean(s * s) - m2) < 3 * np.std(s * s) / np.sqrt(N)
    assert np.isclose(Q0sq * m1, dim * C2 ** 2 * b / (b + dim + 2))
    for a in range(dim):
        for c in range(dim):
            y = q[:, a] * q[:, c] / Q0sq
            ref = m1 / dim if a == c else 0.0
            assert abs(y.mean() - ref) < 3 * y.std() / np.sqrt(N), (a, c)
    if dim == 2:
        ss = np.sort(s)
        cdf = 1.0 - (1.0 - ss) ** be
        ks = max(np.max(np.arange(1, N + 1) / N - cdf), np.max(cdf - np.arange(N) / N))
        assert ks < 1.63 / np.sqrt(N), ks
    # the draws do not depend on storage order
    gid2 = gid[::-1].copy()
    Q2 = np.empty_like(Q)
    db.equilibrium_dumbbells(gid2, K, dim, C2, db.FENE, Q0sq, seed, Q2)
    assert np.array_equal(Q2[::-1], Q)


def test_hookean_equilibrium_draws_match_initial_conditions():
    """alpha = 0 is bitwise what parsph.initial draws today; other alpha: N(0, C2^2) within 3 SE."""
    assert int(db.INITIAL_STEP_KEY) == initial.INITIAL_STEP_KEY
    for dim in (2, 3):
        n, K = 100000, 3
        gid = np.arange(n, dtype=np.int64) * 3 + 1
        Q = np.empty((n, K, dim))
        db.equilibrium_dumbbells(gid, K, dim, C2, db.HOOKEAN, 0.0, SEED, Q)
        ref = np.zeros((n, dim))
        rng.normals_for(SEED, np.uint64(initial.INITIAL_STEP_KEY), gid, dim, ref)
        ref *= C2
        assert np.array_equal(Q[:, 0, :], ref)
        z = Q[:, 1:, :].ravel() / C2
        assert abs(z.var() - 1.0) < 3 * np.sqrt(2.0 / z.size)
        assert abs(np.corrcoef(Q[:, 1, 0], Q[:, 2, 0])[0, 1]) < 3 / np.sqrt(n)


@pytest.mark.parametrize("dim", [2, 3])
def test_fene_strong_elongation_stays_inside(dim):
    """Planar elongation gradv = 20 diag(1, -1[, 0]), b = 50, dt = 0.05 (Wi dt = 1 per step).

    1e4 samples (2500 rows x K = 4) from equilibrium, 200 steps: after every step every
    |Q| < Q0; the explicit predictor left the ball in a large fraction of the updates
    (counts[0] > 0: the corrector had to act; ~40 % here), and counts[1] counts all
    updates. Then absurd kinematics (|gradv| ~ 1e6, dt = 10) still keep |Q| < Q0 and
    finite. Bounded is not accurate: at this dt the stretched state is unstable under
    the scheme and samples cycle between stretched and collapsed (mean Q^2/Q0^2 ~ 0.7).
    Accuracy at dt = 0.01 without noise (theta = 0): every sample reaches the exact
    fixed point of the flow, 20 = f/2, i.e. Q^2/Q0^2 = 1 - 1/40, to 1e-9.
    """
    n, K, b, dt, n_steps = 2500, 4, 50, 0.05, 200
    Q0sq = b * C2 ** 2
    gid, Q = fene_draws(n, K, dim, b)
    A = np.zeros((n, dim, dim))
    A[:, 0, 0] = 20.0
    A[:, 1, 1] = -20.0
    theta = np.ones(n)
    counts = np.zeros(2, np.int64)
    for step in range(n_steps):
        step_k(Q, A, gid, theta, dt, step, db.FENE, Q0sq, counts=counts)
        q2 = np.einsum("ika,ika->ik", Q, Q)
        assert np.all(q2 < Q0sq) and np.all(np.isfinite(Q)), step
    assert counts[0] > 0
    assert counts[1] == n_steps * n * K
    acted_fraction = counts[0] / counts[1]
    assert 0.05 < acted_fraction < 0.95, acted_fraction
    r = np.random.default_rng(5)
    A = r.normal(scale=1e6, size=(n, dim, dim))
    for step in range(5):
        step_k(Q, A, gid, theta, 10.0, n_steps + step, db.FENE, Q0sq, counts=counts)
        assert np.all(np.einsum("ika,ika->ik", Q, Q) < Q0sq) and np.all(np.isfinite(Q))
    _, Q = fene_draws(n, K, dim, b)
    A = np.zeros((n, dim, dim))
    A[:, 0, 0] = 20.0
    A[:, 1, 1] = -20.0
    for step in range(300):
        step_k(Q, A, gid, np.zeros(n), 0.01, step, db.FENE, Q0sq)
    s = np.einsum("ika,ika->ik", Q, Q) / Q0sq
    assert np.max(np.abs(s - (1.0 - 1.0 / 40.0))) < 1e-9


def _fene_shear_response(dim, b, Wi, n, draw_seed, noise_seed, response):
    """Group means (G groups of rows) of response(Q, Qref) averaged over t in (4, 20], sampled every 0.1:
    Q in the prescribed shear gradv[1, 0] = Wi, Qref its Wi = 0 control copy (same draws, same noise keys).
    n rows x K = 8 FENE dumbbells, dt = 0.01."""
    K, dt, t_end, t_min = 8, 0.01, 20.0, 4.0
    Q0sq = b * C2 ** 2
    gid, Q = fene_draws(n, K, dim, b, seed=draw_seed)
    Qref = Q.copy()
    A = np.zeros((n, dim, dim))
    A[:, 1, 0] = Wi
    A0 = np.zeros_like(A)
    theta = np.ones(n)
    acc = np.zeros(G)
    m = 0
    for step in range(int(round(t_end / dt))):
        step_k(Q, A, gid, theta, dt, step, db.FENE, Q0sq, seed=noise_seed)
        step_k(Qref, A0, gid, theta, dt, step, db.FENE, Q0sq, seed=noise_seed)
        if (step + 1) % 10 == 0 and (step + 1) * dt > t_min:
            acc += response(Q, Qref).reshape(G, -1).mean(axis=1)
            m += 1
    return acc / m


@pytest.mark.parametrize("b,dim", [(10, 2), (10, 3)])
def test_fene_zero_shear_viscosity(b, dim):
    """Prescribed shear v_x = Wi y, i.e. gradv[1, 0] = d_y v_x = Wi = 0.1 (as in
    tests/test_dumbbell_integrator.py):
    eta_p/C3 = <f Qx Qy>/(Wi C2^2) -> b/(b + D + 2) (V8).

    Control variate (V8): a Wi = 0 copy with the same initial draws and the same noise
    keys; the estimator <f Qx Qy>_Wi - <f Qx Qy>_0 has mean <f Qx Qy>_Wi and ~6x smaller
    SE. 4000 dumbbells (500 rows x K = 8), dt = 0.01, t = 20 with 4 discarded (the
    response starts from equilibrium and relaxes in ~1), SE from G = 25 groups;
    tolerance 3 SE + 2 % + k Wi^2, where k Wi^2 bounds the O(Wi^2) shear thinning:
    eta_p(Wi)/eta_p0 - 1 = -k Wi^2 with k = 0.08 (3D), 0.10 (2D) at b = 10, measured
    with this estimator at Wi = 0.5 (16000 dumbbells, SE 0.3 %), i.e. -0.1 % at Wi = 0.1.
    """
    Wi = 0.1
    Q0sq = b * C2 ** 2
    n = 500
    theta = np.ones(n)
    tau = np.empty((n, dim, dim))
    tau0 = np.empty((n, dim, dim))
    phi = np.empty(n)

    def f_qxqy_response(Q, Qref):
        db.polymer_tensor(Q, n, db.FENE, Q0sq, C2, theta, tau, phi)
        db.polymer_tensor(Qref, n, db.FENE, Q0sq, C2, theta, tau0, phi)
        return tau[:, 0, 1] - tau0[:, 0, 1]

    acc = _fene_shear_response(dim, b, Wi, n, _u(900 + dim), _u(4242 + dim), f_qxqy_response)
    eta, se = group_mean_se(acc / (Wi * C2 ** 2))
    expect = b / (b + dim + 2)
    thinning = 0.1 * Wi ** 2
    assert abs(eta / expect - 1) <= 3 * se / expect + 0.02 + thinning, (eta, expect, se)


@pytest.mark.parametrize("b,dim", [(10, 2), (10, 3)])
def test_fene_zero_shear_first_normal_stress_coefficient(b, dim):
    """Prescribed shear gradv[1, 0] = d_y v_x = Wi = 0.1 (v_x = Wi y, so dQ_x = Wi Q_y dt):
    Psi_1/C3 = 2 <Qx Qy>/(Wi C2^2) -> 2 b^2/((b + D + 2)(b + D + 4)) (V8).

    Giesekus estimator, no f(Q): with kappa = gradv^T (kappa_xy = Wi the only entry),
    the identity of V6, C4 <f QQ> - C3 1 = C4 (kappa A + A kappa^T - dA/dt), in steady
    state (dA/dt = 0) gives tau_xx = 2 C4 Wi A_xy, tau_yy = 0, tau_xy = C4 Wi A_yy, so
    N1 = tau_xx - tau_yy = 2 C4 Wi A_xy and Psi_1 = N1/Wi^2 = 2 C4 A_xy/Wi, i.e.
    Psi_1/C3 = 2 A_xy/(Wi C2^2) (C3 = C4 C2^2; Hookean A_xy = Wi C2^2 gives 2). Its SE
    is ~7x smaller than the Kramers N1/Wi^2 = (<f Qx Qx> - <f Qy Qy>)/Wi^2 at Wi = 1
    (the two agree there: 0.671 +- 0.004 vs 0.677 +- 0.007, b = 10, 3D), and the
    Kramers one is useless at Wi = 0.1 (its O(1) noise is divided by Wi^2).

    Control variate: a FENE Wi = 0 copy with the same initial draws and noise keys;
    <Qx Qy>_0 = 0 exactly, and the difference is the O(Wi) response alone (relative SE
    0.7 % vs 5 % without it; a Hookean copy in the same shear, exact A_xy(t) known,
    does worse: 6 % alone, 2.7 % on top of the Wi = 0 copy, since FENE and Hookean
    paths differ by O(1)). 4000 dumbbells (500 rows x K = 8), dt = 0.01, t = 20 with
    4 discarded (the response starts from equilibrium; Hookean A_xy ∝ 1 - e^-t would
    leave 0.1 % averaged over [4, 20], FENE relaxes faster), sampled every 0.1, fixed
    seeds; SE from G = 25 independent groups of 20 rows (measured: 0.898 +- 0.008 in
    2D, 0.783 +- 0.006 in 3D). Tolerance 3 SE + 2 % + k Wi^2, k Wi^2 the O(Wi^2) shear
    thinning:
    Psi_1(Wi)/Psi_1,0 - 1 = -k Wi^2, measured with this estimator (16000 dumbbells):
    k = 0.16 +- 0.02 (3D), 0.18 +- 0.02 (2D) at Wi = 0.5, 0.14 / 0.16 at Wi = 1, about
    twice eta_p's; k = 0.2 bounds it, i.e. -0.2 % at Wi = 0.1.
    """
    Wi = 0.1
    acc = _fene_shear_response(dim, b, Wi, 500, _u(1900 + dim), _u(5252 + dim),
                               lambda Q, Qref: Q[..., 0] * Q[..., 1] - Qref[..., 0] * Qref[..., 1])
    psi1, se = group_mean_se(2.0 * acc / (Wi * C2 ** 2))
    expect = 2.0 * b ** 2 / ((b + dim + 2) * (b + dim + 4))
    thinning = 0.2 * Wi ** 2
    assert abs(psi1 / expect - 1) <= 3 * se / expect + 0.02 + thinning, (psi1, expect, se)


# --------------------------------------------------------------------------------------
# polymer_tensor


def test_polymer_tensor_values():
    """tau = (1/K) sum f Q Q (Hookean f = 1: bitwise the same sum), FENE f, phi = <V>/(kB T_i).

    Rows >= n are not touched.
    """
    r = np.random.default_rng(3)
    n, n_rows, K, dim, b = 50, 60, 5, 3, 10.0
    Q0sq = b * C2 ** 2
    _, Q = fene_draws(n_rows, K, dim, b)
    theta = r.uniform(0.5, 2.0, size=n_rows)
    tau = np.full((n_rows, dim, dim), -7.0)
    phi = np.full(n_rows, -7.0)
    db.polymer_tensor(Q, n, db.HOOKEAN, 0.0, C2, theta, tau, phi)
    s = np.zeros((n_rows, dim, dim))
    for al in range(K):
        s += Q[:, al, :, None] * Q[:, al, None, :]
    assert np.array_equal(tau[:n], s[:n] / K)
    q2 = np.einsum("ika,ika->ik", Q, Q)
    assert np.allclose(phi[:n], np.mean(q2, axis=1)[:n] / (2 * C2 ** 2 * theta[:n]), rtol=1e-13, atol=0)
    assert np.all(tau[n:] == -7.0) and np.all(phi[n:] == -7.0)
    db.polymer_tensor(Q, n, db.FENE, Q0sq, C2, theta, tau, phi)
    f = 1.0 / (1.0 - q2 / Q0sq)
    ref = np.einsum("ik,ika,ikb->iab", f, Q, Q) / K
    assert np.allclose(tau[:n], ref[:n], rtol=1e-12, atol=0)
    vfene = -(b / 2) * np.log(1.0 - q2 / Q0sq)
    assert np.allclose(phi[:n], vfene.mean(axis=1)[:n] / theta[:n], rtol=1e-12, atol=0)
    assert np.all(tau[n:] == -7.0) and np.all(phi[n:] == -7.0)


@pytest.mark.parametrize("spring", [db.HOOKEAN, db.FENE])
def test_polymer_tensor_variance_falls_as_one_over_k(spring):
    """Equilibrium: the per-particle variance of tau_xy scales as 1/K (V13, P9).

    20000 particles for each K = 1, 4, 16, drawn with different seeds (independent
    estimates), 2D, FENE b = 10. Var_1/Var_K = K within 3 SE, the SE from the delta
    method: relative SE of a sample variance = sqrt((m4/var^2 - 1)/N), added in quadrature.
    """
    n, dim, b = 20000, 2, 10.0
    Q0sq = b * C2 ** 2 if spring == db.FENE else 0.0
    gid = np.arange(n, dtype=np.int64)
    theta = np.ones(n)
    var, rel = {}, {}
    for j, K in enumerate((1, 4, 16)):
        Q = np.empty((n, K, dim))
        db.equilibrium_dumbbells(gid, K, dim, C2, spring, Q0sq, _u(500 + j), Q)
        tau = np.empty((n, dim, dim))
        phi = np.empty(n)
        db.polymer_tensor(Q, n, spring, Q0sq, C2, theta, tau, phi)
        x = tau[:, 0, 1] - tau[:, 0, 1].mean()
        v = np.mean(x * x)
        var[K] = v
        rel[K] = np.sqrt((np.mean(x ** 4) / v ** 2 - 1.0) / n)
    for K in (4, 16):
        ratio = var[1] / var[K]
        se = ratio * np.hypot(rel[1], rel[K])
        assert abs(ratio - K) < 3 * se, (K, ratio, se)


def test_unknown_spring_id_is_an_error():
    Q = np.zeros((2, 1, 2))
    with pytest.raises(ValueError):
        db.update_dumbbells_k(Q, np.zeros((2, 2, 2)), np.arange(2), np.ones(2), 2, 0.01, C2, 7, 1.0,
                              SEED, _u(0), np.zeros(2, np.int64))
    with pytest.raises(ValueError):
        db.polymer_tensor(Q, 2, 7, 1.0, C2, np.ones(2), np.zeros((2, 2, 2)), np.zeros(2))
    with pytest.raises(ValueError):
        db.equilibrium_dumbbells(np.arange(2), 1, 2, C2, 7, 1.0, SEED, Q)
