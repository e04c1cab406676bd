"""Energy equation of the non-isothermal model (energy.model = non_isothermal; paper Eq. 43,
docs/physics.md#energy-equation; the cases of docs/validation.md#energy-equation. Labels used
below: V11 viscous heating and heat conduction; the invariants C1 (momentum) and C4 (sum E_i
under conduction alone; not the polymer constant C4); P7 the energy balance, exact in continuous
time (docs/physics.md#energy-equation)).

The set-ups and measurements are the functions of tools/validate_energy.py (run at these
small sizes here; the tool runs the longer versions and prints a table). Reduced units
(rho0 = T0 = 1), 2D unless stated: every extensive quantity (E_i, kinetic energy, entropy,
V = L_x L_y) is per unit depth L0. Viscous coefficients: the D-correct a, b of
docs/physics.md#friction-in-d-dimensions (eta_eff = eta). C4 = 0 (no polymer) except in the
polymer heating test. Every run is deterministic (fixed seeds; the Q noise is keyed by
(seed, step, gid)), so the numbers in the docstrings are reproducible; the tolerances are
derived below, not fitted to them.

Measured on this machine (tools/validate_energy.py --quick):
  drift        order 2.51; |dE_tot|/dissipated 5.5e-4, 9.2e-5, 1.7e-5 at dt 2e-3, 1e-3, 5e-4
               (bounds 4.4e-2, 1.1e-2, 2.8e-3); |dE_tot|/E_tot 3.6e-7 .. 1.1e-8
  conduction   sum E_i: 1.8e-16 (bound 1e-13); rate vs continuum +0.21 % (2 %),
               vs lattice eigenvalue -1.6e-6 (z^2 = 3.8e-6)
  heating      Newtonian -0.044 % (3 %); LE balance 7e-11 (round-off bound 7e-9)
  polymer      +3.4 % (3 SE + 3 % = 6.1 %, SE 1.0 %)
  entropy      min dS = 3.7e-5 against a round-off bound of 4e-13 (100 outputs)
  momentum     9e-15 of sum m|v| (bound 1e-13), 1000 steps, 37 list rebuilds
"""
import functools
import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

TOOLS = Path(__file__).resolve().parent.parent / "tools"


@functools.lru_cache(maxsize=None)
def tool():
    if str(TOOLS) not in sys.path:
        sys.path.insert(0, str(TOOLS))
    return importlib.import_module("validate_energy")


# ----------------------------------------------------------------------------- test 7: drift
def test_total_energy_drift_is_second_order_in_dt():
    """Total energy sum(m v^2/2 + E_i) of a decaying shear wave, periodic box (no LE), ideal
    pressure, continuity density, C4 = 0, conduction off: v_x = u0 sin(2 pi y), u0 = 1
    (Mach 0.07; the wave gives a quarter of its kinetic energy to E within T = 0.3), c_v = 100,
    900 particles, dt = 2e-3, 1e-3, 5e-4 (acoustic Courant number c dt/rc = 0.21 .. 0.05).

    Exact in continuous time (P7): the reversible work cancels the conservative power pairwise,
    the viscous heating the friction loss. The kick-drift-kick scheme with the predictor is
    second order, so the drift over the fixed time T is C dt^p with p >= 2:
      * all drifts have the same sign (the asymptotic regime; otherwise the fit means nothing);
      * p = slope of log|drift| vs log dt >= 1.8 (p = 1 for a first-order booking of E);
      * |drift| <= (c dt/rc)^2 x (kinetic energy dissipated) for each dt: the local error of a
        second-order scheme is O((omega dt)^2) relative to the energy exchanged, and
        omega <= c/rc (c the adiabatic sound speed) is the fastest frequency the kernel
        resolves. A heating term booked wrongly by a factor (e.g. without the 1/2) leaves
        |drift|/dissipated = O(1) and fails.
    """
    r = tool().energy_drift(n_side=30, dts=(2e-3, 1e-3, 5e-4), t_total=0.3, u0=1.0, c_v=100.0)
    drift = np.array(r["drift"])
    lines = [f"dt={dt:.2g}: drift {d:+.3e}, relative {d / r['E0']:.2e}, of dissipated {d / k:.2e} (bound {b / k:.2e})"
             for dt, d, k, b in zip(r["dt"], drift, r["dissipated"], r["bound"])]
    report = "; ".join(lines) + f"; order {r['order']:.3f}"
    print(report)
    assert np.all(np.sign(drift) == np.sign(drift[0])), report
    assert r["order"] >= 1.8, report
    for d, b in zip(drift, r["bound"]):
        assert abs(d) <= b, report
    assert min(r["dissipated"]) > 0.05, report  # the heating is visible: 0.066 of 0.25 kinetic energy


# ----------------------------------------------------------------------------- V11, C4: conduction
def test_conduction_alone_conserves_energy_and_decays_at_the_kernel_rate():
    """v = 0, isothermal pressure with fluid.pressure_offset = c_s^2 (P = c_s^2 rho - c_s^2 = 0 at
    rho = 1: nothing moves, exactly), theta = 1 + 0.1 cos(2 pi x), c_v = 10, kappa = 0.25,
    900 particles on the lattice, 1000 steps of dt = 2e-3 (the mode decays to e^-1.95).

    (a) sum E_i is conserved to round-off: the conduction term is pairwise antisymmetric (C4).
        Round-off: each E_i (~ m c_v) takes two rounded kicks per step, random, so
        |d sum E|/sum E ~ eps sqrt(2 n_steps/N) ~ 3e-16; the limit 1e-13 (invariant C4)
        is a worst-case linear accumulation n_steps eps/2 = 1.1e-13.
    (b) the Fourier amplitude of theta decays at rate lambda:
        vs the continuum kernel, lambda = kappa k^2 R(k)/(rho c_v), within 2 % (V11; R(k) from
        sph.kernel_factors; a lattice sum differs from the kernel integral by ~0.2 % here);
        vs the lattice eigenvalue (2 kappa m/(rho^2 c_v)) sum_j F_ij (1 - cos k x_ij) (the mode is
        an exact eigenvector of the periodic lattice), within z^2, z = lambda dt: the rate
        error of a second-order integrator of a linear mode is O(z^2) (-0.41 z^2 for this
        scheme); a first-order one errs by z/2 = 1e-3 and fails.
    """
    r = tool().conduction(n_side=30, c_v=10.0, kappa=0.25, eps=0.1, dt=2e-3, n_steps=1000, n_out=20)
    report = (f"rate {r['rate']:.8g}, continuum {r['rate_continuum']:.8g}, lattice {r['rate_lattice']:.8g}, "
              f"z {r['z']:.3g}, max|dsumE|/sumE {r['energy_change']:.2e}, max|v| {r['max_speed']:.1e}")
    print(report)
    assert r["max_speed"] <= 1e-12, "particles moved: the conduction test needs a T-independent, zero pressure. " + report
    assert r["decay"] < 0.2, report  # the mode did decay (the test has teeth)
    assert r["energy_change"] <= 1e-13, report
    assert r["rate"] == pytest.approx(r["rate_continuum"], rel=0.02), report
    assert r["rate"] == pytest.approx(r["rate_lattice"], rel=r["z"] ** 2), report


# ----------------------------------------------------------------------------- V11: viscous heating
def test_newtonian_viscous_heating_in_steady_shear():
    """Steady Lees-Edwards shear gdot = 1, C4 = 0, eta = 0.01, c_v = 1000 (theta rises by 3e-5),
    T-independent pressure c_s^2 rho (the offset needs it), smooth solvent (fluid.pressure_offset = c_s^2 and summation density: with
    the background pressure c_s^2 the lattice is a plastic solid whose arrangement stress heats
    at 12 eta gdot^2, docs/validation.md#the-papers-shear-experiment); 900 particles, linear profile from t = 0.

    sum_i dE_i/dt = V eta gdot^2 (V = 1): the slope of the internal_energy series over
    t = 1 .. 3 (the first strain unit is left out; two whole strain periods of the sheared
    lattice, which repeats at every unit strain), within 3 %: the allowance for the kernel
    second-moment (M-tensor) bias of a sheared lattice (0.2-0.7 % on lattices,
    docs/validation.md#conventions). It catches the paper's 2D coefficients (25/24: +4.2 %)
    and a missing or doubled heating term.

    LE energy balance, exact per step: d(U + K_pec) = -V gdot P_xy,total dt (the pair virials of
    the observables are the same pair sums as the rates, and E is kicked by the trapezoid rule),
    checked over one strain period (327 steps) sampled every step. Round-off bound: each step
    rounds every E_i (worst case, all one way) by eps E_i: n_steps eps U/dU = 7e-9.
    """
    r = tool().viscous_heating(n_side=30, gdot=1.0, eta=0.01, c_v=1000.0, t_skip=1.0, t_end=3.0, every=10,
                               balance_steps=327)
    report = (f"slope {r['slope']:.7g}, theory {r['theory']:.7g} (ratio {r['slope'] / r['theory']:.5f}); balance "
              f"error {r['balance_error']:.2e} (bound {r['balance_bound']:.1e}); gdot_sph {r['shear_rate_sph']:.5f}")
    print(report)
    assert r["slope"] == pytest.approx(r["theory"], rel=0.03), report
    assert r["balance_error"] <= r["balance_bound"], report


def test_polymer_work_heats_the_solvent():
    """As the Newtonian test with Hookean dumbbells: C2 = 0.1, C4 = 1 (eta_p = C3 = C4 C2^2 = 0.01
    = eta, so the polymer supplies half of the heating), K = 8 dumbbells per particle (stress
    noise / sqrt(8)), Q drawn from the steady-shear Gaussian (covariance C2^2 [[3, 1], [1, 1]]
    at Wi = 1, numpy seed 7; no start-up transient), run.seed = 1, t = 1 .. 11.

    sum_i dE_i/dt = V (eta + eta_p) gdot^2: the polymer work enters E through the reversible
    term -(Pi/d^2):sum omega v. Tolerance 3 SE + 3 %: SE from the slopes of 5 blocks of
    2 lambda_H (2 correlation times of Q Q); the 3 % is the discretisation allowance of the
    Newtonian test. Measured +3.4 %: the solvent arrangement stress of the (now disordered)
    particles adds ~7 % of eta gdot (the balance -V gdot <P_xy,total> is +2.9 %, the polymer
    stress <-tau_xy>/C3 = 0.99). Losing the polymer work would give -50 % and fail; the SE
    must be small enough for that: <= 2 %.
    """
    r = tool().viscous_heating(n_side=30, gdot=1.0, eta=0.01, C4=1.0, C2=0.1, K=8, c_v=1000.0, t_skip=1.0,
                               t_end=11.0, every=20, block_time=2.0)
    se = r["se"] / r["theory"]
    report = (f"slope {r['slope']:.6g}, theory {r['theory']:.6g} (ratio {r['slope'] / r['theory']:.4f}), SE {se:.2%}, "
              f"balance {r['balance'] / r['theory']:.4f}, polymer stress/C3 {r['polymer_stress']:.4f}, "
              f"blocks {np.round(r['blocks'] / r['theory'], 4).tolist()}")
    print(report)
    assert len(r["blocks"]) == 5 and se <= 0.02, report
    assert r["slope"] == pytest.approx(r["theory"], rel=3 * se + 0.03), report


# ----------------------------------------------------------------------------- entropy, C1 momentum
@functools.lru_cache(maxsize=None)
def wave_run():
    """Decaying shear wave v_x = 0.1 sin(2 pi y) + temperature sinusoid theta = 1 + 0.05 cos(2 pi x),
    uniform boost (0.3, 0.2) (particles cross the periodic boundaries and migrate, the lists
    are rebuilt), ideal pressure, summation density, eta = 0.01, kappa = 0.5, c_v = 100, C4 = 0,
    no LE; 900 particles, 1000 steps of dt = 1e-3, output every 10 steps.

    dt = 1e-3 (Courant 0.1) rather than the automatic 2.4e-3: with summation density and the
    ideal pressure at gamma = 1 + c_s^2/c_v = 2 the automatic step is unstable (energy grows
    exponentially after t ~ 2; stable at dt <= 1.5e-3, and with continuity density)."""
    return tool().entropy_and_momentum(n_side=30, dt=1e-3, n_steps=1000, every=10, c_v=100.0, kappa=0.5,
                                       eta=0.01, u0=0.1, eps=0.05, boost=(0.3, 0.2))


def test_entropy_never_decreases_without_shear():
    """The 'entropy' observable S = m sum_i (c_v ln theta_i - c_s^2 ln rho_i) (ideal solvent, C4 = 0)
    is non-decreasing at every output step, up to round-off only.

    With summation density the reversible part is entropy-neutral per particle in continuous
    time (P7); the viscous and conduction terms produce entropy >= 0. The integrator's error
    of the reversible part is O(dt^2) and smaller than the production here (measured by
    halving dt: ~5e-6 of the smallest interval's 4e-5 at dt = 1e-3), so the allowance is the
    round-off bound of tools/validate_energy.entropy_roundoff_bound:
        eps [4 V (c_v + c_s^2) + k V c_v + 2 log2(N) m sum_i |terms_i|]  (~4e-13),
    i.e. the log evaluations of two outputs, the rounded kicks of E_i over the k = 10 steps
    between them, and the summation. A wrong sign of the heating or conduction term, or a
    reversible part that is not entropy-neutral beyond O(dt^2), fails.
    """
    r = wave_run()
    worst = int(np.argmin(r["dS"] / r["tol"]))
    report = (f"min dS {np.min(r['dS']):.3e} at output {worst} (bound {r['tol'][worst]:.2e}); "
              f"S rose from {r['S'][0]:.6g} to {r['S'][-1]:.6g} over {len(r['dS'])} outputs")
    print(report)
    assert np.all(r["dS"] >= -r["tol"]), report


def test_momentum_conserved_in_the_non_isothermal_model():
    """Total momentum sum m v of the same run (periodic, no LE) changes by at most 1e-13 of
    sum m|v| (invariant C1), pair forces being antisymmetric.

    Round-off: the acceleration of a particle is a sum of pair terms of size m F 2P/rho^2 r with
    P ~ c_s^2 = 100, sum_j |a_ij| ~ 2 c_s^2 (4/rc) = 6e3; rounding it leaves eps 6e3 per particle,
    so sum m v moves by ~ m dt sqrt(N) eps 6e3 = 4e-17 per step, ~1e-15 after 1000 random steps
    (measured 5e-15 absolute, 9e-15 of sum m|v| = 0.5); 1e-13 leaves a factor 10. A pair term
    that is not antisymmetric (e.g. across the periodic images) moves it by O(dt |a_ij|) and fails.
    """
    r = wave_run()
    rel = r["momentum_drift"] / r["p_abs"]
    report = f"max|P(t) - P(0)| = {r['momentum_drift']:.2e}, sum m|v| = {r['p_abs']:.3g}, relative {rel:.2e}, " \
             f"{r['n_rebuilds']} list rebuilds"
    print(report)
    assert r["n_rebuilds"] > 1, report  # particles migrated through the boundaries
    assert rel <= 1e-13, report
