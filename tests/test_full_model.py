"""The full model in complete SPH runs: diffusion, many dumbbells, protocols, body forces, 3D, FENE.

The cases, by the labels used below: V1 (FENE at rest) docs/validation.md#fene-springs; V2 (the
steady-shear pass rule) docs/validation.md#the-papers-shear-experiment; V3 (start-up, protocols) and
V10 (Newtonian body-force flows) docs/validation.md#protocols-and-body-forces; V12, P3-P5
(dumbbell-number diffusion: the corrected Eq. 53, the factor 2 of the diffusivity, the spring term)
docs/validation.md#dumbbell-number-diffusion and docs/physics.md#dumbbell-number-diffusion; V13, P9
(K dumbbells per particle) docs/validation.md#dumbbells; P1 (Eq. 69 in 3D) docs/physics.md#eq-69-in-3d.
Small reduced-unit boxes with fixed seeds. The whole file runs in well under 90 s on two cores
(numba cache warm; see the final report of tools/validate_full_model.py for the long runs).

Solvent. Unless a test says otherwise the dumbbells are passive (polymer.stress_feedback
= false: advected by the SPH flow, no force on it) and the solvent is the "smooth" one of
docs/physics.md#the-smooth-discretisation (items 2-3): no background pressure
(fluid.pressure_offset = c_s^2 rho0, so P = c_s^2 (rho - rho0)) and summation density. On the initial square lattice the
affinely sheared lattice is again a Bravais lattice (also across the Lees-Edwards images),
so every particle has the same density and the flow stays affine: the SPH velocity
gradient differs from the imposed one only by the lattice factor M_yy of
docs/validation.md#conventions (measured below: |gdot_sph/gdot - 1| <= 0.15 % in 2D with ~50
neighbours, 0.45 % in 3D with ~80). The viscous time step is at most 0.07 rc^2/(a + ab) (larger is
refused; the automatic one is 0.05, parsph/config/timestep.py), inside the measured stability limit
of the kick-predict scheme, 0.106 rc^2/(a + ab) with Lucy and 0.075 with Wendland C2. With the
paper's background pressure c_s^2 rho0 the square lattice is unstable (velocities grow
from round-off to ~0.05 within one time unit at c_s = 10, eta = 0.1), so it is not used here.

Statistics. Passive dumbbells in a homogeneous flow are independent from particle to
particle (each has its own counter-based noise; homogeneity, std_i(d_y v_x) < 1e-6, is asserted
where it matters). The affinely sheared lattice is linearly unstable (round-off velocity
perturbations grow ~x100 per 2 lambda_H at Wi = 10, ~1e-12 reached at t = 70 at Wi = 1), so
the runs here stay short and at Wi <= 2. Every standard error (SE) below is
therefore the standard deviation over the particles of a per-particle quantity (a
per-particle time average, a per-particle least-squares coefficient, a per-particle
moment at one time) divided by sqrt(M); where the flow is not homogeneous this is an
upper bound of the SE of the mean (the spread of the particle means is included).
Pass rule, as V2: |measured - theory| <= 3 SE + allowance, with the allowance for the SPH
gradient bias stated per test (1 % for quantities linear in the velocity gradient,
2 % for quadratic ones; 0 where no SPH gradient enters).
"""
import math

import numpy as np

from parsph import config, theory
from parsph.initial import make_initial
from parsph.kernels.sph import kernel_factors
from parsph.protocols import ShearProtocol
from parsph.simulation import Simulation
from util import reduced_config

QUIET = dict(log=lambda *a, **k: None)


def smooth_solvent(c_s, density="summation"):
    """--set assignments of the smooth solvent (module docstring)."""
    return [f"fluid.pressure_offset={c_s * c_s!r}", f"sph.density={density}"]


def make_config(n_side=30, dim=2, K=8, shear_rate=0.0, c_s=10.0, eta=0.2, C2=0.1, C4=1.0, t_end=10.0, seed=1,
                passive=True, neighbours=50, extra=()):
    """reduced_config with the smooth solvent, K dumbbells per particle and (default) passive dumbbells."""
    sets = smooth_solvent(c_s) + [f"polymer.dumbbells_per_particle={K}",
                                  f"polymer.stress_feedback={'false' if passive else 'true'}", *extra]
    return reduced_config(n_side=n_side, dim=dim, neighbours=neighbours, shear_rate=shear_rate, c_s=c_s, eta=eta,
                          C2=C2, C4=C4, t_end=t_end, seed=seed, extra=sets)


def sorted_rows(sim, name):
    """Owned rows of state field `name`, sorted by particle id (one rank)."""
    st = sim.state
    n = st.n_owned
    order = np.argsort(st.gid[:n], kind="stable")
    return getattr(st, name)[:n][order]


def particle_moments(sim):
    """(M, D, D): each particle's (1/K) sum_alpha Q_alpha Q_alpha, sorted by particle id."""
    Q = sorted_rows(sim, "Q")
    return np.einsum("ika,ikb->iab", Q, Q) / Q.shape[1]


def record(sim, t_end, interval, per_particle=True):
    """Advance sim to t_end, sampling every `interval` (a whole number of steps) from t = 0.

    Returns a dict of arrays: time, step, the observables strain, shear_rate, shear_rate_sph,
    QQ_mean, Q2_mean, polymer_stress; v_max = max_i |v_i| (components); grad_spread = std over
    the particles of d_y v_x (round-off while the flow is affine); and A (n_t, M, D, D), the
    per-particle moments, when per_particle.
    """
    every = max(1, int(round(interval / sim.dt)))
    keys = ("time", "step", "strain", "shear_rate", "shear_rate_sph", "QQ_mean", "Q2_mean", "polymer_stress")
    out = {k: [] for k in keys}
    out["A"] = []
    out["v_max"] = []
    out["grad_spread"] = []

    def sample():
        o = sim.observables()
        for k in keys:
            out[k].append(o[k])
        n = sim.state.n_owned
        out["v_max"].append(float(np.max(np.abs(sim.state.v[:n]))))
        out["grad_spread"].append(float(np.std(sim.state.gradv[:n, 1, 0])))
        if per_particle:
            out["A"].append(particle_moments(sim))

    sample()
    while sim.time < t_end - 0.5 * sim.dt:
        sim.advance(min(every, int(round((t_end - sim.time) / sim.dt))))
        sample()
    res = {k: np.asarray(v) for k, v in out.items() if len(v)}
    return res


def se_mean(per_particle):
    """Mean over axis 0 and its SE (std over the particles / sqrt(M)); any trailing shape."""
    x = np.asarray(per_particle, dtype=float)
    return x.mean(axis=0), x.std(axis=0, ddof=1) / math.sqrt(x.shape[0])


# ------------------------------------------------------------------------------------------
# 1. Polymer diffusion (V12, P3-P5)
DIFFUSIVITY = 0.025   # test value of polymer.diffusivity: 1/(D k^2 R) = 1.03 lambda_H at k = 2 pi, ~300 steps
EPS = 0.05


def _diffusion_run(spring_term, eps, seed, K, t_end, n_samples):
    """N_i(0) = 1 + eps cos(2 pi x_i) at rest, sampled n_samples + 1 times over [0, t_end].

    Returns (times, cos-mode amplitude of n = N rho, N (n_t, M), per-particle (1/K) sum Q^2 (n_t, M),
    the observable 'dumbbell_number' (n_t,), sim); rows sorted by particle id.
    """
    c_s = 10.0
    cfg = reduced_config(n_side=30, shear_rate=0.0, c_s=c_s, eta=0.1, C2=0.1, C4=1.0, t_end=t_end, seed=seed,
                         extra=["polymer.diffusion=true", f"polymer.diffusivity={DIFFUSIVITY}",
                                f"polymer.diffusion_spring_term={'true' if spring_term else 'false'}",
                                "polymer.stress_feedback=false", f"polymer.dumbbells_per_particle={K}",
                                # no background pressure; continuity keeps rho = 1 exactly at rest
                                *smooth_solvent(c_s, density="continuity")])
    d = config.resolve(cfg)
    init = make_initial(d, cfg)
    c = np.cos(2.0 * math.pi * init["x"][:, 0])
    init["dumbbell_number"] = 1.0 + eps * c
    sim = Simulation(cfg, initial=init, **QUIET)
    n_steps = int(round(t_end / sim.dt))
    stops = np.linspace(0, n_steps, n_samples + 1).round().astype(int)
    times, amp, Ns, Q2s, sums = [], [], [], [], []
    for target in stops:
        sim.advance(int(target) - sim.step)
        N = sorted_rows(sim, "Nd")
        n_d = N * sorted_rows(sim, "rho")
        times.append(sim.time)
        amp.append(float(n_d @ c / (c @ c)))
        Ns.append(N.copy())
        Q2s.append(np.sum(sorted_rows(sim, "Q") ** 2, axis=(1, 2)) / K)
        sums.append(sim.observables()["dumbbell_number"])
    return np.asarray(times), np.asarray(amp), np.asarray(Ns), np.asarray(Q2s), np.asarray(sums), sim


def _mode_rate(sim):
    k = 2.0 * math.pi
    R, _ = kernel_factors(2, sim.d.cutoff, k)
    return DIFFUSIVITY * k * k * R, R


def test_diffusion_mode_decay_ideal_chemical_potential():
    """V12 with the V(Q)/T term off: sum N_i conserved, n-mode decays at D k^2 R(k).

    N_i(0) = 1 + 0.05 cos(2 pi x_i), T uniform, v = 0 (no shear, passive dumbbells, no
    background pressure: the lattice stays at rest to round-off, asserted). Deterministic:
    (a) sum_i N_i constant to 1e-12 relative (antisymmetric pair flux, docs/validation.md#dumbbell-number-diffusion);
    (b) the Fourier amplitude of n = N rho decays as exp(-D k^2 R(k) t), R(k) the continuum
    kernel factor (0.984 here): the measured rate at t = 1 and 2 decay times within 3 %
    (measured +0.21 %: the lattice-sum error of the kernel's second moment, plus the
    O(eps^2/3) nonlinearity of (n_i + n_j) ln(n_i/n_j)). The shape stays a cosine: the
    residual is < 1e-5 of the amplitude (measured 1e-7), the sine projection < 1e-9.
    """
    t, amp, N, _, sums, sim = _diffusion_run(False, EPS, seed=3, K=1, t_end=2.1, n_samples=2)
    rate, R = _mode_rate(sim)
    assert np.max(np.abs(sums - sums[0])) <= 1e-12 * sums[0]
    assert np.max(np.abs(N.sum(axis=1) - N[0].sum())) <= 1e-12 * N[0].sum()
    assert float(np.max(np.abs(sorted_rows(sim, "v")))) < 1e-10  # nothing moved the fluid
    measured = -np.log(amp[1:] / amp[0]) / t[1:]
    print(f"diffusion (ideal mu): rate/(D k^2 R) = {measured / rate}, R = {R:.5f}")
    assert np.all(np.abs(measured / rate - 1.0) < 0.03), measured / rate
    # a diffusivity off by the factor 2 of P4 (D/2 instead of D) would be 50 % off
    x = sorted_rows(sim, "x")[:, 0]
    c, s = np.cos(2.0 * math.pi * x), np.sin(2.0 * math.pi * x)
    n_d = N[-1] * sorted_rows(sim, "rho")
    assert np.max(np.abs(n_d - 1.0 - amp[-1] * c)) < 1e-5 * amp[-1]   # measured 1e-7 (O(eps^2) harmonic)
    assert abs(n_d @ s / (s @ s)) < 1e-9 * amp[-1]


def test_diffusion_with_spring_term_same_mean_decay_and_anticorrelation():
    """V12 with V^d(Q)/T in mu/T (P5): same mean decay of the n-mode, N anticorrelated with Q^2.

    K = 8 dumbbells per particle (phi_i = (1/K) sum V/kT has variance 1/8 instead of 1;
    with K = 1 the chemical-potential term drives the N_i of strongly stretched particles
    towards e^{-phi_i} ~ 1e-3 and the explicit step overshoots below zero: measured N < 0,
    then NaN everywhere, after 4 steps at D_p = 0.025 and 80 steps at D_p = 0.001). The
    spring term adds an O(1) random flux per particle, so a single run's mode amplitude is
    dominated by it (|a_0|/eps reaches ~0.25 within 2 decay times). The mean response is
    measured against a control run with eps = 0 and the same seed: the dumbbells do not
    depend on N (no flow, passive), so the control has the identical Q history and
    a_eps(t) - a_0(t) is the response to the perturbation.
    Tolerance on exp(-D k^2 R t): 5 % (the 3 % of the ideal case plus the measured
    seed-to-seed spread of the response, 0.5-1.3 %). Sanity: sum N_i conserved to 1e-12,
    N_i > 0, corr(N_i, Q_i^2) < -0.5 (measured -0.95: with D_p = 0.025 the local exchange
    rate 20 D_p/rc^2 = 28/lambda_H is fast compared with the Q relaxation, so N_i follows
    e^{-phi_i}: the regime where P5 says the correlation appears).
    """
    K = 8
    t, a_eps, N, Q2, sums, sim = _diffusion_run(True, EPS, seed=4, K=K, t_end=2.1, n_samples=6)
    t0, a_0, _, _, _, _ = _diffusion_run(True, 0.0, seed=4, K=K, t_end=2.1, n_samples=6)
    assert np.array_equal(t, t0)
    rate, _ = _mode_rate(sim)
    response = (a_eps - a_0) / EPS
    expected = np.exp(-rate * t)
    corr = [float(np.corrcoef(N[j], Q2[j])[0, 1]) for j in range(1, len(t))]
    print(f"diffusion (spring term): response/theory = {np.round(response / expected, 4)}; "
          f"raw a_eps/(eps e^-rt) = {np.round(a_eps / EPS / expected, 3)}; corr(N, Q^2) = {np.round(corr, 3)}; "
          f"min N = {N.min():.3f}")
    assert np.all(np.abs(response[1:] / expected[1:] - 1.0) < 0.05)
    assert np.max(np.abs(sums - sums[0])) <= 1e-12 * sums[0]
    assert N.min() > 0.0
    assert max(corr) < -0.5
    # the control matters: without it the raw amplitude is off by more than the tolerance
    assert np.max(np.abs(a_eps[1:] / EPS / expected[1:] - 1.0)) > 0.05


# ------------------------------------------------------------------------------------------
# 2. Many dumbbells per particle (V13, P9)
def _steady_shear_run(K, seed, n_side=20, shear_rate=1.0, t_end=13.0, interval=0.1, c_s=5.0, eta=0.1):
    cfg = make_config(n_side=n_side, K=K, shear_rate=shear_rate, t_end=t_end, seed=seed, c_s=c_s, eta=eta)
    sim = Simulation(cfg, **QUIET)
    return record(sim, t_end, interval), sim


def test_many_dumbbells_same_mean_stress_and_variance_one_over_k():
    """V13: K = 1 and K = 8 give the same mean A_xy; the per-particle variance of tau_xy falls as 1/K.

    Steady shear Wi = 1 from equilibrium (linear profile from t = 0), passive dumbbells,
    400 particles, c_s = 5 (Mach 0.1; the affine flow of the smooth solvent does not depend
    on c_s, which only sets dt = 0.009), averages over t in [3, 13] (compared with the time
    average of the exact start-up curve hookean_moments over the same samples).
    Independent seeds for the two K.
    (a) mean: per-particle time averages of A_xy/C2^2 -> mean and SE over particles;
        |A_xy(K=8) - A_xy(K=1)| <= 3 sqrt(SE_1^2 + SE_8^2), each within 3 SE + 1 % of theory
        (1 %: SPH gradient bias on A_xy, here gdot_sph within 0.2 %).
    (b) variance: tau_i = (1/K) sum_alpha Qx Qy of particle i at 11 times 1 lambda_H apart
        (t = 3 ... 13; the autocorrelation of Qx Qy decays as ~e^-t, that of its square, which
        sets the error of a variance, as ~e^-2t, so the 11 variances are nearly independent);
        v_K = mean over the times of var_i(tau_i), SE = std/sqrt(11); the ratio v_8/v_1
        within 3 SE (propagated) of 1/8. The K = 1 variance itself is the Gaussian
        A_xx A_yy + A_xy^2 (theory at the same times, ~3.9 C2^4) within 3 SE + 2 %.
    """
    res = {}
    for K, seed in ((1, 11), (8, 12)):
        res[K], sim = _steady_shear_run(K, seed)
    C2sq = sim.d.C2 ** 2
    proto = ShearProtocol("steady", 1.0)
    means, ses, var_mean, var_se = {}, {}, {}, {}
    for K, r in res.items():
        t = r["time"]
        win = t >= 3.0 - 1e-9
        th = theory.hookean_moments(t[win], proto, 2, sim.d.C2)[:, 0, 1].mean() / C2sq
        per_particle = r["A"][win][:, :, 0, 1].mean(axis=0) / C2sq
        means[K], ses[K] = se_mean(per_particle)
        assert abs(means[K] - th) <= 3 * ses[K] + 0.01 * th, (K, means[K], ses[K], th)
        # the observable time series is the same particle average
        assert np.allclose(r["QQ_mean"][win][:, 0, 1].mean() / C2sq, means[K], rtol=1e-10)
        snaps = [int(np.argmin(np.abs(t - ts))) for ts in np.arange(3.0, 13.01, 1.0)]
        v = np.array([np.var(r["A"][j][:, 0, 1], ddof=1) for j in snaps]) / C2sq ** 2
        var_mean[K], var_se[K] = v.mean(), v.std(ddof=1) / math.sqrt(len(v))
        A_snap = theory.hookean_moments(t[snaps], proto, 2, sim.d.C2) / C2sq
        var_gauss = float(np.mean(A_snap[:, 0, 0] * A_snap[:, 1, 1] + A_snap[:, 0, 1] ** 2))
        gsph = r["shear_rate_sph"][win].mean()
        assert abs(gsph - 1.0) < 0.005, gsph
        assert np.max(r["grad_spread"]) < 1e-6  # homogeneous flow: the particles are independent
    diff = means[8] - means[1]
    se_diff = math.hypot(ses[1], ses[8])
    ratio = var_mean[8] / var_mean[1]
    se_ratio = ratio * math.hypot(var_se[8] / var_mean[8], var_se[1] / var_mean[1])
    print(f"V13: A_xy/C2^2 K=1 {means[1]:.4f} +- {ses[1]:.4f}, K=8 {means[8]:.4f} +- {ses[8]:.4f}; "
          f"var ratio {ratio:.4f} +- {se_ratio:.4f} (1/8 = 0.125), var K=1 {var_mean[1]:.3f} +- {var_se[1]:.3f} "
          f"(Gaussian {var_gauss:.3f})")
    assert abs(diff) <= 3 * se_diff
    assert abs(ratio - 1.0 / 8.0) <= 3 * se_ratio
    assert se_ratio < 0.03  # resolves 1/8 from 1/4 or 1/16
    assert abs(var_mean[1] / var_gauss - 1.0) <= 3 * var_se[1] / var_gauss + 0.02, (var_mean[1], var_gauss)


# ------------------------------------------------------------------------------------------
# 3. Shear protocols in the full SPH simulation (V3-style, passive Hookean dumbbells)
PROTOCOL_N_SIDE = 30
PROTOCOL_K = 8
GRADIENT_BIAS = 0.01   # allowance for quantities linear in the SPH gradient (|M_yy - 1| <= 0.7 %)


def _protocol_run(extra, t_end, seed, interval=0.05, eta=0.2):
    cfg = make_config(n_side=PROTOCOL_N_SIDE, K=PROTOCOL_K, eta=eta, t_end=t_end, seed=seed, extra=extra)
    sim = Simulation(cfg, **QUIET)
    return record(sim, t_end, interval), sim


def _assert_closed_forms(r, strain, rate, dt):
    """The time series 'strain' and 'shear_rate' equal the protocol's closed forms at t = step dt."""
    t = r["step"] * dt
    assert np.allclose(r["time"], t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["strain"], [strain(s) for s in t], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(r["shear_rate"], [rate(s) for s in t], rtol=1e-12, atol=1e-14)


def _compare_points(r, sim, A_theory, times, component, allowance, scale):
    """Per-time comparison of particle-mean moments with theory: |m - th| <= 3 SE + allowance * scale.

    component: function of the (M, D, D) per-particle moments -> (M,) values; returns the rows.
    """
    C2sq = sim.d.C2 ** 2
    rows = []
    for ts in times:
        j = int(np.argmin(np.abs(r["time"] - ts)))
        m, se = se_mean(component(r["A"][j]) / C2sq)
        th = component(A_theory[j][None])[0] / C2sq
        rows.append((r["time"][j], m, se, th))
        assert abs(m - th) <= 3 * se + allowance * scale, f"t = {r['time'][j]:.3f}: {m:.4f} +- {se:.4f} vs {th:.4f}"
    return rows


def _xy(A):
    return A[:, 0, 1]


def _n1(A):
    return A[:, 0, 0] - A[:, 1, 1]


def test_step_strain_relaxation():
    """Step strain gamma0 = 0.8 at t_s = 0.5 from equilibrium: A_xy = gamma0 C2^2 e^-(t - t_s),
    A_xx - A_yy = gamma0^2 C2^2 e^-(t - t_s) (theory.hookean_moments, step_strain_theory).

    The step is an affine map of particles and dumbbells (integrate.strain_particles) and the
    Lees-Edwards slide jumps by Ly gamma0 in the same step; the sheared lattice is again
    uniform, so the fluid must stay at rest: max |v| < 1e-9 asserted (a slide inconsistent with
    the displaced particles would give density defects at the boundary and flow). No SPH
    gradient enters: allowance 0; per-time SE over the 900 x 8 dumbbells (module docstring)
    at t - t_s = 0.01, 0.5, 1, 2. Also strain(t) = gamma0 [t >= t_s], shear_rate = 0.
    """
    g0, ts = 0.8, 0.5
    r, sim = _protocol_run(["lees_edwards.protocol=step", f"lees_edwards.strain_amplitude={g0}",
                            f"lees_edwards.step_time={ts}"], t_end=2.6, seed=21)
    _assert_closed_forms(r, lambda t: g0 if t >= ts else 0.0, lambda t: 0.0, sim.dt)
    assert np.max(r["v_max"]) < 1e-9, np.max(r["v_max"])
    proto = sim.protocol
    A_th = theory.hookean_moments(r["time"], proto, 2, sim.d.C2)
    Axy_th, N1_th = theory.step_strain_theory(r["time"], g0, sim.d.C2, ts)
    np.testing.assert_allclose(A_th[:, 0, 1], Axy_th, rtol=1e-12, atol=1e-16)
    after = ts + np.array([0.01, 0.5, 1.0, 2.0])
    rows = _compare_points(r, sim, A_th, after, _xy, 0.0, g0)
    rows += _compare_points(r, sim, A_th, after, _n1, 0.0, g0 ** 2)
    rows += _compare_points(r, sim, A_th, [0.25, 0.45], _xy, 0.0, g0)  # before the step: 0
    print("step strain (t, measured/C2^2, SE, theory):", [tuple(round(float(v), 4) for v in x) for x in rows])
    # the jump itself is resolved: at t_s + 0.01 A_xy/C2^2 = 0.79 with SE ~ 0.015
    assert rows[0][2] < 0.03


def test_cessation_of_shear():
    """Shear at Wi = 1 from equilibrium until t_s = 2.7, then gdot = 0: A_xy(t) of theory.hookean_moments.

    At the stop the Lees-Edwards velocity jump vanishes but the fluid still carries the
    linear profile; it relaxes by viscosity (sawtooth modes, slowest 1/(nu 4 pi^2) = 0.1).
    The particle mean of the SPH gradient is nevertheless 0 after the stop (on a uniform
    arrangement the SPH gradient of any periodic field averages to zero), and A_xy of each
    particle is linear in its own gradient history (A_yy = C2^2 while only d_y v_x acts),
    so the particle mean follows the instantaneous-stop theory; the box-mean SPH shear rate
    is asserted: within 0.5 % of 1 before (measured 0.9989 ... 1.0015), |gdot_sph| < 0.005
    after the stop (measured 1e-4: the arrangement stays nearly uniform). Allowance 1 % of
    Wi C2^2 (SPH gradient bias) at every time. Per-time SE over particles (an upper bound
    after the stop, when the particles no longer see one common gradient).
    """
    ts = 2.7
    r, sim = _protocol_run(["lees_edwards.protocol=cessation", "lees_edwards.shear_rate=1.0",
                            f"lees_edwards.stop_time={ts}"], t_end=5.0, seed=22)
    _assert_closed_forms(r, lambda t: min(t, ts), lambda t: 1.0 if t < ts else 0.0, sim.dt)
    t = r["time"]
    before = (t > 0.2) & (t < ts - 1e-9)
    after = t > ts + 0.2
    gs = r["shear_rate_sph"]
    print(f"cessation: gdot_sph before {gs[before].mean():.5f} [{gs[before].min():.5f}, {gs[before].max():.5f}], "
          f"after max |.| {np.abs(gs[after]).max():.4f}")
    assert np.all(np.abs(gs[before] - 1.0) < 0.005)
    assert np.all(np.abs(gs[after]) < 0.005)
    A_th = theory.hookean_moments(t, sim.protocol, 2, sim.d.C2)
    Axy_c, _ = theory.cessation_theory(t, 1.0, sim.d.C2, ts, from_steady_state=False)
    np.testing.assert_allclose(A_th[:, 0, 1], Axy_c, rtol=1e-10, atol=1e-16)
    rows = _compare_points(r, sim, A_th, [1.0, 2.0], _xy, GRADIENT_BIAS, 1.0)
    rows += _compare_points(r, sim, A_th, [ts, ts + 0.5, ts + 1.0, ts + 2.0], _xy, GRADIENT_BIAS, 1.0)
    print("cessation (t, A_xy/C2^2, SE, theory):", [tuple(round(float(v), 4) for v in x) for x in rows])


def test_oscillatory_shear_maxwell_moduli():
    """gamma = gamma0 sin(w t), gamma0 = 0.5, w = 2, from equilibrium: G', G'' of a Maxwell model.

    A_xy(t) = C2^2 gamma0 w [cos wt + w sin wt - e^-t]/(1 + w^2) exactly (oscillatory_theory,
    also theory.hookean_moments by RK4, asserted equal). Each particle's A_xy(t) over
    t in [0, 8] (2.5 periods) is fitted by least squares to a sin wt + b cos wt + c e^-t;
    G' = C4 a/gamma0, G'' = C4 b/gamma0 (mean and SE over particles: the fit is linear, so
    the mean of the per-particle fits is the fit of the mean) against maxwell_moduli(w, C3):
    |G/G_th - 1| <= 3 SE + 1 % (SPH gradient bias), likewise the amplitude |G*| and the
    phase angle delta = atan(G''/G') of the mean coefficients (SE propagated linearly;
    absolute tolerance 3 SE + 0.01 rad). The box-mean
    SPH shear rate follows gamma0 w cos(w t) within 1 % of its amplitude. As for
    cessation, the particle mean is exact even though the oscillating profile is not
    linear across the box (penetration depth sqrt(2 nu/w) = 0.45 Ly at nu = 0.2).
    """
    g0, w = 0.5, 2.0
    r, sim = _protocol_run(["lees_edwards.protocol=oscillatory", f"lees_edwards.strain_amplitude={g0}",
                            f"lees_edwards.angular_frequency={w}"], t_end=8.0, seed=23)
    _assert_closed_forms(r, lambda t: g0 * math.sin(w * t), lambda t: g0 * w * math.cos(w * t), sim.dt)
    t = r["time"]
    gs = r["shear_rate_sph"]
    dev = np.max(np.abs(gs - g0 * w * np.cos(w * t))) / (g0 * w)
    C2, C3, C4 = sim.d.C2, sim.d.C3, sim.d.C4
    A_rk4 = theory.hookean_moments(t, sim.protocol, 2, C2)[:, 0, 1]
    A_exact = theory.oscillatory_theory(t, g0, w, C2)
    np.testing.assert_allclose(A_rk4, A_exact, rtol=1e-6, atol=1e-9 * C2 ** 2)
    X = np.column_stack([np.sin(w * t), np.cos(w * t), np.exp(-t)])
    coef, *_ = np.linalg.lstsq(X, r["A"][:, :, 0, 1], rcond=None)   # (3, M)
    Gp, Gpp = C4 * coef[0] / g0, C4 * coef[1] / g0
    Gp_th, Gpp_th = theory.maxwell_moduli(w, C3)
    (m1, s1), (m2, s2) = se_mean(Gp), se_mean(Gpp)
    # amplitude and phase of the mean coefficients (per-particle amplitudes are biased upwards
    # by the noise), SE by linear propagation
    mag, mag_th = math.hypot(m1, m2), math.hypot(Gp_th, Gpp_th)
    se_mag = math.hypot(m1 * s1, m2 * s2) / mag
    ph, ph_th = math.atan2(m2, m1), math.atan2(Gpp_th, Gp_th)
    se_ph = math.hypot(m1 * s2, m2 * s1) / mag ** 2
    print(f"oscillatory: gdot_sph max dev {dev:.4f} of amplitude; G'/G'_th {m1 / Gp_th:.4f} +- {s1 / Gp_th:.4f}, "
          f"G''/G''_th {m2 / Gpp_th:.4f} +- {s2 / Gpp_th:.4f}, |G*|/th {mag / mag_th:.4f} +- {se_mag / mag_th:.4f}, "
          f"phase {ph:.4f} +- {se_ph:.4f} rad (theory {ph_th:.4f})")
    assert dev < 0.01
    for m, se, th in ((m1, s1, Gp_th), (m2, s2, Gpp_th), (mag, se_mag, mag_th)):
        assert abs(m / th - 1.0) <= 3 * se / th + GRADIENT_BIAS, (m / th, se / th)
    assert abs(ph - ph_th) <= 3 * se_ph + 0.01, (ph, ph_th, se_ph)


# ------------------------------------------------------------------------------------------
# 4. Newtonian body-force flows (V10-style, deterministic)
def _body_force_run(kind, magnitude, eta, c_s, t_stops, profile=None):
    """Run from rest (or from u_x = profile(y)) and return (t, y wrapped, v) at the t_stops."""
    cfg = reduced_config(n_side=30, c_s=c_s, eta=eta, C4=0.0, t_end=max(t_stops), seed=31,
                         extra=smooth_solvent(c_s) + [f"body_force.kind={kind}", f"body_force.magnitude={magnitude!r}",
                                                      "polymer.stress_feedback=false"])
    init = None
    if profile is not None:
        init = make_initial(config.resolve(cfg), cfg)
        init["v"][:, 0] = profile(init["x"][:, 1])
    sim = Simulation(cfg, initial=init, **QUIET)
    frames = []
    for ts in t_stops:
        sim.advance(int(round(ts / sim.dt)) - sim.step)
        x, v = sorted_rows(sim, "x"), sorted_rows(sim, "v")
        frames.append((sim.time, x[:, 1] - np.floor(x[:, 1]), v.copy()))
    return frames, sim


def test_sinusoidal_body_force_newtonian_profile():
    """Kolmogorov flow from rest, C4 = 0: u_x(y, t) = g sin(ky)/(nu k^2 R(k)) (1 - e^{-nu k^2 R t}).

    g sin(2 pi y), eta = 0.1 (dimension-correct coefficients: eta_eff = eta), smooth
    solvent, 900 particles. Deterministic: the sin(ky) projection of u_x at t = 1, 3, 5
    decay times T = 1/(nu k^2 R) equals theory.newtonian_body_force_profile (with t) within
    1 %; measured within 0.1 %. At 5 T the profile is within 0.7 % of the steady amplitude
    g/(nu k^2 R), and the same formula with R = 1 (no kernel factor) is 1.7 % off, outside
    the tolerance (the test sees R). Started on the analytic steady profile g sin(ky)/(nu k^2 R),
    the amplitude stays within 1 % of it over 2 T (measured +0.1 %). The shape is a sine
    (residual < 0.5 % of the amplitude) and v_y stays < 1e-3 of it.
    """
    eta, c_s = 0.1, 10.0
    k = 2.0 * math.pi
    d = config.resolve(reduced_config(n_side=30, c_s=c_s, eta=eta, C4=0.0))
    R, _ = kernel_factors(2, d.cutoff, k)
    nu = eta  # rho0 = 1
    u0 = 0.1
    g = u0 * nu * k * k * R
    T = theory.body_force_decay_time("sinusoidal", nu, 1.0, R)
    frames, sim = _body_force_run("sinusoidal", g, eta, c_s, [T, 3 * T, 5 * T])
    for t, y, v in frames:
        s = np.sin(k * y)
        amp = v[:, 0] @ s / (s @ s)
        th = theory.newtonian_body_force_profile("sinusoidal", g, nu, 1.0, y, R=R, t=t)
        amp_th = th @ s / (s @ s)
        print(f"sinusoidal: t/T = {t / T:.2f}: amplitude/theory = {amp / amp_th:.5f}")
        assert abs(amp / amp_th - 1.0) < 0.01
        assert np.max(np.abs(v[:, 0] - amp * s)) < 5e-3 * amp
        assert np.max(np.abs(v[:, 1])) < 1e-3 * amp
    steady = g / (nu * k * k * R)
    assert abs(amp / steady - 1.0) < 0.01
    # R(k) = 0.984 is resolved: the same start-up formula without the kernel factor is 1.7 % off
    th_R1 = theory.newtonian_body_force_profile("sinusoidal", g, nu, 1.0, y, R=1.0, t=t)
    assert abs(amp / (th_R1 @ s / (s @ s)) - 1.0) > 0.01
    # started on the analytic steady profile, it stays there (2 decay times)
    frames, _ = _body_force_run("sinusoidal", g, eta, c_s, [2 * T], profile=lambda y: steady * np.sin(k * y))
    t, y, v = frames[0]
    s = np.sin(k * y)
    amp = v[:, 0] @ s / (s @ s)
    print(f"sinusoidal: from the steady profile, after 2 T: amplitude/steady = {amp / steady:.5f}")
    assert abs(amp / steady - 1.0) < 0.01


def test_reverse_poiseuille_body_force_profile():
    """Square-wave force +g (y < 1/2), -g (y >= 1/2), from rest: the SPH profile vs the theory.

    The exact Newtonian profile has kinks at y = 0 and 1/2 (slope jumps). The SPH viscous
    operator smooths them: mode k_n = n 2 pi is damped by nu k_n^2 R(k_n) with the kernel
    factor R falling off at k_n rc >~ 1. Handled by comparing with
    theory.newtonian_body_force_profile at the same t with the callable R(k) applied mode by
    mode (40 odd modes; truncation < 0.3 % of the maximum): the whole profile within 1 % of the
    maximum (measured 0.2 %), and its n = 1 and 3 Fourier coefficients within 1 % and 3 %. The
    plain parabola (R = 1, t = None is the steady profile: at 5 T, mode 1 is within 0.7 % of
    it) is within 4 % of the maximum everywhere (measured 1.9 %, largest next to the
    kinks). eta = 0.1, g such that the maximum is 0.1; t = 1, 3, 5 decay times of mode 1.
    """
    eta, c_s = 0.1, 10.0
    k = 2.0 * math.pi
    d = config.resolve(reduced_config(n_side=30, c_s=c_s, eta=eta, C4=0.0))
    nu = eta
    g = 0.1 * 32.0 * nu      # max of the parabola g Ly^2/(32 nu) = 0.1
    cache = {}

    def R(kk):
        if kk not in cache:
            cache[kk] = kernel_factors(2, d.cutoff, kk, n_quad=300)[0]
        return cache[kk]

    T = theory.body_force_decay_time("reverse_poiseuille", nu, 1.0, R(k))
    frames, sim = _body_force_run("reverse_poiseuille", g, eta, c_s, [T, 3 * T, 5 * T])
    for t, y, v in frames:
        u = v[:, 0]
        th = theory.newtonian_body_force_profile("reverse_poiseuille", g, nu, 1.0, y, R=R, t=t, n_modes=40)
        umax = np.max(np.abs(th))
        dev = np.max(np.abs(u - th)) / umax
        modes = []
        for n in (1, 3):
            s = np.sin(n * k * y)
            modes.append((u @ s) / (th @ s))
        print(f"reverse Poiseuille: t/T = {t / T:.2f}: max |u - theory(R(k))| / max = {dev:.4f}, "
              f"mode 1 {modes[0]:.4f}, mode 3 {modes[1]:.4f}")
        assert dev < 0.01
        assert abs(modes[0] - 1.0) < 0.01 and abs(modes[1] - 1.0) < 0.03
    parabola = theory.newtonian_body_force_profile("reverse_poiseuille", g, nu, 1.0, y)  # steady, R = 1
    dev_parabola = np.max(np.abs(u - parabola)) / np.max(parabola)
    worst_y = y[np.argmax(np.abs(u - parabola))]
    print(f"reverse Poiseuille: steady parabola (R = 1): max dev {dev_parabola:.4f} of max at y = {worst_y:.3f}")
    assert dev_parabola < 0.04
    assert min(abs(worst_y - 0.0), abs(worst_y - 0.5), abs(worst_y - 1.0)) < 0.1  # the deviation sits at a kink


# ------------------------------------------------------------------------------------------
# 5. 3D steady shear (P1)
def test_3d_steady_shear_q2_ratio():
    """3D Hookean steady shear at Wi = 1: <Q^2>/<Q^2>_eq = 1 + (2/3) Wi^2 (P1; Eq. 69's 1 + Wi^2 is 2D).

    512 particles (8^3 lattice), K = 8, passive dumbbells in the smooth 3D solvent, linear
    profile and Lees-Edwards from t = 0, c_s = 5 (Mach 0.1; c_s only sets dt here), eta = 0.1.
    ~80 neighbours (rc = 2.68 lattice spacings): the simple-cubic lattice factor M_yy
    oscillates with rc/a (gdot_sph/gdot = 0.982, 0.967, 0.988, 1.0045, 1.010 at 40, 60, 70,
    80, 100 neighbours, measured), and at 50 neighbours it is 0.957, which would put
    <Q^2> 3.5 % below the theory for the imposed rate. Measured
    over t in [3, 13]: the per-particle time average of Q^2/(3 C2^2) (SE over particles),
    compared with the time average of the exact start-up curve hookean_moments over the
    same samples (its late value is 1 + 2/3 = 1.667), within 3 SE + 2 % (V2's allowance,
    Q^2 being quadratic in the gradient). Diagnostics asserted: Wi_eff = A_xy/A_yy of the
    last 5 lambda_H (V2 identity) and the box-mean SPH shear rate both within 1 % of 1 and of
    each other within 3 SE + 1 %, A_zz = A_yy = C2^2 within 3 SE + 1 %.
    """
    t_end = 13.0
    cfg = make_config(n_side=8, dim=3, K=8, shear_rate=1.0, c_s=5.0, eta=0.1, t_end=t_end, seed=41, neighbours=80)
    sim = Simulation(cfg, **QUIET)
    r = record(sim, t_end, 0.1)
    t = r["time"]
    C2sq = sim.d.C2 ** 2
    win = t >= 3.0 - 1e-9
    A_th = theory.hookean_moments(t[win], ShearProtocol("steady", 1.0), 3, sim.d.C2)
    q2_th = np.trace(A_th, axis1=1, axis2=2).mean() / (3 * C2sq)
    per_particle = np.trace(r["A"][win], axis1=2, axis2=3).mean(axis=0) / (3 * C2sq)
    m, se = se_mean(per_particle)
    late = t >= 8.0 - 1e-9
    Axy, se_xy = se_mean(r["A"][late][:, :, 0, 1].mean(axis=0) / C2sq)
    Ayy, se_yy = se_mean(r["A"][late][:, :, 1, 1].mean(axis=0) / C2sq)
    Azz, se_zz = se_mean(r["A"][late][:, :, 2, 2].mean(axis=0) / C2sq)
    wi_eff = Axy / Ayy
    se_wi = wi_eff * math.hypot(se_xy / Axy, se_yy / Ayy)
    gsph = r["shear_rate_sph"][late].mean()
    print(f"3D: <Q^2>/<Q^2>_eq {m:.4f} +- {se:.4f} vs {q2_th:.4f} (steady 1.6667); Wi_eff = A_xy/A_yy "
          f"{wi_eff:.4f} +- {se_wi:.4f}; gdot_sph {gsph:.5f}; A_yy {Ayy:.4f} +- {se_yy:.4f}, "
          f"A_zz {Azz:.4f} +- {se_zz:.4f}")
    assert abs(m / q2_th - 1.0) <= 3 * se / q2_th + 0.02
    assert abs(gsph - 1.0) < 0.01
    assert np.max(r["grad_spread"]) < 1e-6  # homogeneous flow: the particles are independent
    assert abs(wi_eff - gsph) <= 3 * se_wi + 0.01
    assert abs(Ayy - 1.0) <= 3 * se_yy + 0.01 and abs(Azz - 1.0) <= 3 * se_zz + 0.01
    # the 2D formula 1 + Wi^2 (= 2 at late times) would fail
    assert abs(m / (q2_th * 2.0 / (1.0 + 2.0 / 3.0)) - 1.0) > 3 * se / q2_th + 0.02


# ------------------------------------------------------------------------------------------
# 6. FENE dumbbells at rest (V1)
def test_fene_at_rest_equilibrium_q2():
    """FENE b = 10 at rest in SPH: <Q^2> = D C2^2 b/(b + D + 2) (V1) = 1.4286 C2^2 in 2D (Hookean: 2).

    Dumbbells start from Q = 0 (polymer.initial_Q = zero, so the stationary state is the
    integrator's, not the exact initial draw's), 576 particles x K = 8, no flow (no shear, the
    lattice stays at rest: gradv = 0), the semi-implicit FENE scheme of kernels/dumbbells.py.
    Average over t in [6, 14] (the Hookean relaxation from 0 is 1 - e^-t, 0.25 % short at t = 6;
    the stiffer FENE spring relaxes faster), per-particle time averages -> SE over particles;
    pass 3 SE + 2 %.
    Also |Q| < Q0 for every sample at the end, the Kramers-Giesekus (FDT) check
    <f Q_x^2> = <f Q_y^2> = C2^2 within 3 SE + 3 % (heavy-tailed, V1), and the time series
    'fene_scheme_acts' is reported (predictor overshoots, harmless for the corrector).
    """
    b, t_end = 10.0, 14.0
    cfg = make_config(n_side=24, K=8, c_s=5.0, eta=0.1, t_end=t_end, seed=61,
                      extra=["polymer.spring=fene", f"polymer.fene_b={b}", "polymer.initial_Q=zero"])
    sim = Simulation(cfg, **QUIET)
    Q0sq = sim.d.Q0sq
    t_list, q2, fqq = [], [], []
    every = int(round(0.1 / sim.dt))
    while sim.time < t_end - 0.5 * sim.dt:
        sim.advance(every)
        if sim.time >= 6.0 - 1e-9:
            Q = sorted_rows(sim, "Q")
            s2 = np.sum(Q * Q, axis=2)                          # (M, K)
            f = Q0sq / (Q0sq - s2)
            t_list.append(sim.time)
            q2.append(s2.mean(axis=1))
            fqq.append(np.einsum("ik,ika,ika->ia", f, Q, Q) / Q.shape[1])
    C2sq = sim.d.C2 ** 2
    m, se = se_mean(np.mean(q2, axis=0) / C2sq)
    fm, fse = se_mean(np.mean(fqq, axis=0) / C2sq)
    expect = 2 * b / (b + 4.0)
    acts = sim.observables()["fene_scheme_acts"]
    print(f"FENE at rest: <Q^2>/C2^2 = {m:.4f} +- {se:.4f} (theory {expect:.4f}, Hookean 2); "
          f"<f Qx^2>, <f Qy^2> / C2^2 = {fm.round(4)} +- {fse.round(4)}; fene_scheme_acts = {acts:.0f}, "
          f"max |Q|^2/Q0^2 = {np.max(np.sum(sorted_rows(sim, 'Q') ** 2, axis=2)) / Q0sq:.4f}")
    assert abs(m / expect - 1.0) <= 3 * se / expect + 0.02
    assert abs(m / 2.0 - 1.0) > 3 * se / 2.0 + 0.02   # visibly not Hookean
    assert np.all(np.abs(fm - 1.0) <= 3 * fse + 0.03)
    assert np.max(np.sum(sorted_rows(sim, "Q") ** 2, axis=2)) < Q0sq
    assert float(np.max(np.abs(sorted_rows(sim, "v")))) < 1e-10
