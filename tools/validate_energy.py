#!/usr/bin/env python
"""Energy equation of the non-isothermal model: the measurements of docs/validation.md#energy-equation
(V11 below: viscous heating and heat conduction; the energy drift), and the conservation
invariants C1 (momentum) and C4 (sum E_i under conduction).

usage: python tools/validate_energy.py [--quick] [--only CASE ...] [--json FILE]

CASE is one of drift, conduction, heating, heating3d, polymer, entropy (default: all).
--quick runs the sizes of tests/test_energy.py (the unit tests import the functions below);
the default sizes are larger and longer (about 5-10 min on one core in total).
Prints one table: case, quantity, measured, theory, relative deviation, tolerance, PASS/FAIL
('info' rows are diagnostics without a verdict). Exit status 0 when every checked row passes,
1 otherwise.

Model, units (docs/physics.md#units-and-notation, docs/physics.md#energy-equation; reduced
units, rho0 = 1, T0 = 1): E_i = m c_v theta_i, theta = T/T0; 'ideal' solvent pressure
c_s^2 rho theta (entropy S^s = m c_v ln theta - m c_s^2 ln rho), 'isothermal' pressure
c_s^2 rho (independent of T); conductivity kappa T0.
In 2D every extensive quantity (E, kinetic energy, entropy, V) is per unit depth L0, and
V = L_x L_y. Viscous coefficients: the D-correct a, b of docs/physics.md#friction-in-d-dimensions
(eta_eff = eta).

Cases and where each tolerance comes from:
  drift       total energy sum(m v^2/2 + E_i) of a decaying shear wave v_x = u0 sin 2 pi y
              (periodic, ideal pressure, C4 = 0) over a fixed time for dt, dt/2, dt/4, ...:
              the order p = slope of log|drift| vs log dt must be >= 1.8 (kick-drift-kick is
              second order); |drift| <= (c dt/rc)^2 x (kinetic energy dissipated): the booking
              of the dissipated energy into E is exact in continuous time
              (docs/physics.md#energy-equation), and a second-
              order scheme errs by O((omega dt)^2) relative, with omega <= c/rc the fastest
              frequency the kernel resolves (c = adiabatic sound speed).
  conduction  v = 0, isothermal pressure with fluid.pressure_offset = c_s^2 (P = 0 at rho = 1:
              nothing moves, exactly), theta = 1 + eps cos(2 pi n x): (a) sum E_i constant to
              1e-13 relative (pairwise antisymmetric conduction; round-off is ~1e-16 per step);
              (b) Fourier amplitude decay rate vs the continuum kernel kappa k^2 R(k)/(rho c_v)
              within 2 % (V11; the lattice sum differs from the kernel integral by ~0.2 %) and
              vs the exact lattice eigenvalue (2 kappa m/(rho^2 c_v)) sum_j F_ij (1 - cos k x_ij)
              within z^2, z = lambda dt (a second-order integrator of a linear mode).
  heating     steady Lees-Edwards shear, C4 = 0, smooth solvent (pressure_offset = c_s^2,
              summation density: the flow stays affine): the internal-energy slope over whole
              strain periods (the sheared lattice repeats every strain 1) vs V eta gdot^2
              within 3 % (kernel second-moment bias of a sheared lattice: 0.2-0.7 % on lattices,
              docs/validation.md#conventions); and the LE energy balance
              d(U + K_pec) = -V gdot P_xy,total dt over one period sampled every step (the same
              pair sums, booked by the trapezoid rule): round-off bound n_steps eps U/dU.
              Long run only: the same in the paper's discretisation (background pressure c_s^2,
              continuity density), where the particle arrangement is a plastic solid: heating
              several times V eta gdot^2, checked against -V gdot <P_xy,total> (3 SE + 1 %).
  heating3d   the same in 3D (a = 5 eta/3, a b = 5 eta/3: the e(e.v) heating term is on).
  polymer     the same with Hookean dumbbells (C4 > 0, K dumbbells per particle, Q drawn from
              the steady-shear Gaussian so there is no start-up transient): slope vs
              V (eta + eta_p) gdot^2, eta_p = C3 = C4 C2^2, tolerance 3 SE + 3 % (SE from
              block slopes, blocks >= 2 lambda_H = 2 correlation times of Q Q; fixed seeds).
              Also: dU/dt vs -V gdot <P_xy,total> (the balance, in expectation: 3 SE + 1 %) and,
              as diagnostics, the polymer stress <-tau_xy>/C3, the friction stress and the
              solvent arrangement stress (conservative virial minus polymer stress) / (eta gdot).
  entropy     decaying shear wave + temperature sinusoid, ideal pressure, summation density,
              C4 = 0, conduction on, uniform boost (0.3, 0.2) (particles cross the boundaries):
              the entropy observable must not decrease between outputs by more than its
              round-off bound (see entropy_roundoff_bound); total momentum drift <= 1e-13 of
              sum m|v| (C1).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from parsph import config  # noqa: E402
from parsph.initial import make_initial  # noqa: E402
from parsph.kernels.sph import kernel_f, kernel_factors, kernel_norm  # noqa: E402
from parsph.simulation import Simulation  # noqa: E402

EPS = float(np.finfo(float).eps)


# ----------------------------------------------------------------------------- set-up
def reduced(n_side=30, dim=2, neighbours=50, sets=()):
    """Configuration: n_side^dim particles in the unit box, rc for ~neighbours neighbours, the
    non-isothermal model in reduced units, plus sets ('section.key=value', later ones win).
    The same rc rule as tests/util.reduced_config."""
    n = n_side ** dim
    rc = math.sqrt((neighbours + 1) / (n * math.pi)) if dim == 2 else ((neighbours + 1) * 3 / (4 * math.pi * n)) ** (1 / 3)
    base = [f"box.dim={dim}", "box.lengths=[" + ", ".join(["1.0"] * dim) + "]", f"sph.n_particles={n}",
            f"sph.cutoff={rc:.6f}", f"sph.skin={0.25 * rc:.6f}", "fluid.input_units=reduced", "fluid.eta=0.01",
            "fluid.c_s=10.0", "polymer.C2=0.1", "polymer.C4=0.0", "lees_edwards.shear_rate=0.0", "run.t_end=1.0",
            "run.seed=1", "run.progress_seconds=0", "energy.model=non_isothermal"]
    return config.load(assignments=base + list(sets))


def simulation(cfg, velocity=None, temperature=None, Q=None):
    """Simulation from the lattice start of cfg, with velocity(x) -> (N, D), temperature(x) -> (N,)
    and Q (N, K, D) replacing the defaults."""
    d = config.resolve(cfg)
    init = make_initial(d, cfg)
    x = init["x"]
    if velocity is not None:
        init["v"] = np.asarray(velocity(x), float).reshape(init["v"].shape)
    if temperature is not None:
        init["temperature"] = np.asarray(temperature(x), float)
    if Q is not None:
        init["Q"] = np.asarray(Q, float).reshape(init["Q"].shape)
    return Simulation(cfg, initial=init, log=lambda *a, **k: None)


def sound_speed(d, theta=1.0):
    """Adiabatic sound speed of the solvent [v0]: c_s sqrt((1 + R/c_v) theta) for the ideal solvent."""
    return d.c_s * math.sqrt((1.0 + d.C5 / d.c_v) * theta) if d.ideal_pressure else d.c_s


def fit_slope(t, y):
    return float(np.polyfit(np.asarray(t), np.asarray(y), 1)[0])


def block_slopes(t, y, t_min, block_time):
    """Regression slopes of y(t) over contiguous blocks of block_time within t >= t_min."""
    t, y = np.asarray(t), np.asarray(y)
    out = []
    start = t_min
    while start + block_time <= t[-1] + 1e-9:
        sel = (t >= start - 1e-9) & (t <= start + block_time + 1e-9)
        out.append(fit_slope(t[sel], y[sel]))
        start += block_time
    return np.array(out)


# ----------------------------------------------------------------------------- 1. drift
def energy_drift(n_side=30, dts=(2e-3, 1e-3, 5e-4), t_total=0.3, u0=1.0, c_v=100.0, eta=0.01, sets=()):
    """Total-energy drift of a decaying shear wave for each dt (same physical time t_total).

    Returns dict: dt, drift (E_tot(T) - E_tot(0)), dissipated (kinetic energy lost), E0,
    order (slope of log|drift| vs log dt), bound ((c dt/rc)^2 x dissipated, per dt), c, rc."""
    out = {"dt": [], "drift": [], "dissipated": [], "bound": []}
    for dt in dts:
        cfg = reduced(n_side, sets=[f"fluid.eta={eta}", f"energy.c_v_reduced={c_v}", "energy.conductivity_reduced=0.0",
                                    "energy.pressure=ideal", f"run.dt={dt}", f"run.t_end={t_total}", *sets])
        sim = simulation(cfg, velocity=lambda x: np.stack([u0 * np.sin(2 * np.pi * x[:, 1]), 0 * x[:, 1]], 1))
        o0 = sim.observables()
        sim.advance(int(round(t_total / dt)))
        o1 = sim.observables()
        c = sound_speed(sim.d)
        out["dt"].append(dt)
        out["drift"].append(o1["total_energy"] - o0["total_energy"])
        out["dissipated"].append(o0["kinetic_energy"] - o1["kinetic_energy"])
        out["bound"].append((c * dt / sim.d.cutoff) ** 2 * (o0["kinetic_energy"] - o1["kinetic_energy"]))
        out["E0"] = o0["total_energy"]
        out["c"], out["rc"] = c, sim.d.cutoff
    out["order"] = fit_slope(np.log(out["dt"]), np.log(np.abs(out["drift"])))
    return out


# ----------------------------------------------------------------------------- 2. conduction
def lattice_eigenvalue(d, k, kappa, c_v):
    """Decay rate of theta = 1 + eps cos(k x) under the SPH conduction term on the square lattice
    of d (uniform rho = 1): (2 kappa m/(rho^2 c_v)) sum_j F(r_ij) (1 - cos k x_ij), periodic images
    included (Eq. 43: dE_i/dt = -2 kappa sum_j m^2 F/(rho_i rho_j)(theta_i - theta_j))."""
    h = d.spacing
    rc = d.cutoff
    cw = kernel_norm("lucy", 2, rc)
    m = int(math.ceil(rc / min(h))) + 1
    s = 0.0
    for i in range(-m, m + 1):
        for j in range(-m, m + 1):
            r = math.hypot(i * h[0], j * h[1])
            if 0.0 < r < rc:
                s += kernel_f(r, rc, cw, 0) * (1.0 - math.cos(k * i * h[0]))
    return 2.0 * kappa * d.mass / (d.rho0 ** 2 * c_v) * s


def conduction(n_side=30, c_v=10.0, kappa=0.25, eps=0.1, dt=2e-3, n_steps=1000, n_out=20, mode=1, sets=()):
    """Heat-conduction mode with v = 0 (nothing moves). Returns dict with the fitted rate and the
    references (continuum R(k), lattice eigenvalue), the largest relative change of sum E_i, max|v|."""
    cfg = reduced(n_side, sets=[f"energy.c_v_reduced={c_v}", f"energy.conductivity_reduced={kappa}",
                                "energy.pressure=isothermal", "fluid.pressure_offset=100.0", "fluid.c_s=10.0",
                                f"run.dt={dt}", *sets])
    k = 2.0 * math.pi * mode
    sim = simulation(cfg, temperature=lambda x: 1.0 + eps * np.cos(k * x[:, 0]))
    st, d = sim.state, sim.d

    def amplitude():
        n = st.n_owned
        return 2.0 / n * float(np.sum(sim.temperature() * np.cos(k * st.x[:n, 0])))

    t, amp, U = [sim.time], [amplitude()], [sim.observables()["internal_energy"]]
    for _ in range(n_out):
        sim.advance(n_steps // n_out)
        t.append(sim.time)
        amp.append(amplitude())
        U.append(sim.observables()["internal_energy"])
    t, amp, U = np.array(t), np.array(amp), np.array(U)
    rate = -fit_slope(t[1:], np.log(amp[1:]))  # from the first output on (the integrator's start-up mode has gone)
    R, _ = kernel_factors(2, d.cutoff, k)
    lam = lattice_eigenvalue(d, k, kappa, c_v)
    return {"rate": rate, "rate_continuum": kappa * k * k * R / (d.rho0 * c_v), "rate_lattice": lam,
            "z": lam * dt, "R": R, "energy_change": float(np.max(np.abs(U - U[0])) / U[0]),
            "max_speed": float(np.max(np.abs(st.v[:st.n_owned]))), "decay": amp[-1] / amp[0], "steps": sim.step}


# ----------------------------------------------------------------------------- 3. heating
def steady_shear_Q(n, K, dim, C2, gdot, seed=7):
    """Q (n, K, dim) drawn from the Hookean steady-shear distribution: Gaussian with covariance
    C2^2 [[1 + 2 Wi^2, Wi], [Wi, 1]] (plus C2^2 along z in 3D), Wi = gdot (lambda_H = 1)."""
    A = np.eye(dim) * C2 ** 2
    A[0, 0] += 2.0 * gdot ** 2 * C2 ** 2
    A[0, 1] = A[1, 0] = gdot * C2 ** 2
    L = np.linalg.cholesky(A)
    return np.random.default_rng(seed).standard_normal((n, K, dim)) @ L.T


def viscous_heating(n_side=30, dim=2, neighbours=50, gdot=1.0, eta=0.01, C4=0.0, C2=0.1, K=1, c_v=1000.0,
                    t_skip=1.0, t_end=4.0, every=10, block_time=2.0, balance_steps=0, smooth=True, sets=()):
    """Internal-energy slope in steady LE shear.

    smooth: fluid.pressure_offset = c_s^2, sph.density = summation and the T-independent solvent
    pressure c_s^2 rho (no background pressure: the flow stays affine); False = the paper's discretisation (background pressure c_s^2, continuity).
    balance_steps > 0: afterwards, observables every step over that many steps for the exact
    LE balance d(U + K_pec) = -V gdot P_xy,total dt (trapezoid, as the integrator books E).
    Returns dict: slope, theory (V (eta + eta_p) gdot^2), block slopes and SE, the balance
    -V gdot <P_xy,total>, the polymer stress <-tau_xy>/C3, <theta>, u_rms, balance_error, ..."""
    # the offset needs a T-independent solvent pressure (config refuses it with P = rho R T)
    smooth_sets = ["fluid.pressure_offset=100.0", "sph.density=summation"] if smooth else []
    pressure = "isothermal" if smooth else "ideal"
    cfg = reduced(n_side, dim, neighbours, sets=[f"fluid.eta={eta}", f"polymer.C4={C4}", f"polymer.C2={C2}",
                                                 f"polymer.dumbbells_per_particle={K}", f"energy.c_v_reduced={c_v}",
                                                 "energy.conductivity_reduced=0.0", f"energy.pressure={pressure}",
                                                 f"lees_edwards.shear_rate={gdot}", f"run.t_end={t_end}",
                                                 *smooth_sets, *sets])
    d = config.resolve(cfg)
    Q = steady_shear_Q(d.n_particles, K, dim, C2, gdot) if C4 > 0 else None
    sim = simulation(cfg, Q=Q)
    V = d.volume
    rows = []
    n_end = int(round(t_end / sim.dt))
    while True:
        o = sim.observables()
        P = o["pressure_conservative"] + o["pressure_friction"] + o["pressure_kinetic"]
        rows.append((o["time"], o["internal_energy"], P[1, 0], o["polymer_stress"][1, 0], o["temperature_mean"],
                     o["kinetic_energy_peculiar"], o["shear_rate_sph"], o["pressure_friction"][1, 0],
                     o["pressure_conservative"][1, 0]))
        if sim.step >= n_end:
            break
        sim.advance(min(every, n_end - sim.step))
    r = np.array(rows)
    t, U = r[:, 0], r[:, 1]
    sel = t >= t_skip - 1e-9
    theory = V * (eta + d.eta_p) * gdot ** 2
    blocks = block_slopes(t, U, t_skip, block_time)
    out = {"slope": fit_slope(t[sel], U[sel]), "theory": theory, "theory_newtonian": V * eta * gdot ** 2,
           "blocks": blocks, "se": float(np.std(blocks, ddof=1) / math.sqrt(len(blocks))) if len(blocks) > 1 else math.nan,
           "balance": float(-V * gdot * np.mean(r[sel, 2])), "polymer_stress": float(-np.mean(r[sel, 3]) / d.C3) if d.C3 else 0.0,
           "theta": float(np.mean(r[sel, 4])), "u_rms": float(math.sqrt(2 * np.mean(r[sel, 5]) / V)),
           "shear_rate_sph": float(np.mean(r[sel, 6])), "friction_stress": float(-np.mean(r[sel, 7]) / (eta * gdot)),
           "arrangement_stress": float(-np.mean(r[sel, 8] - r[sel, 3]) / (eta * gdot)),
           "dt": sim.dt, "steps": sim.step, "n": d.n_particles}
    if balance_steps:
        U_, K_, W_ = [], [], []
        for s in range(balance_steps + 1):
            o = sim.observables()
            P = o["pressure_conservative"] + o["pressure_friction"] + o["pressure_kinetic"]
            U_.append(o["internal_energy"])
            K_.append(o["kinetic_energy_peculiar"])
            W_.append(-V * o["shear_rate"] * P[1, 0])
            if s < balance_steps:
                sim.advance(1)
        W_ = np.array(W_)
        work = sim.dt * (np.sum(W_) - 0.5 * (W_[0] + W_[-1]))
        gain = (U_[-1] - U_[0]) + (K_[-1] - K_[0])
        out.update(balance_gain=gain, balance_work=work, balance_error=abs(gain / work - 1.0),
                   balance_bound=balance_steps * EPS * U_[0] / abs(gain))
    return out


# ----------------------------------------------------------------------------- 4./5. entropy, momentum
def entropy_roundoff_bound(d, steps_between, S_terms_abs):
    """Largest entropy decrease between two outputs that round-off alone can produce [m_s v0^2/T0].

    S = m sum_i (c_v ln theta_i - c_s^2 ln rho_i) (C4 = 0). Per output, the logs of theta_i =
    E_i/(m c_v) and rho_i carry <= 2 eps absolute error each, <= 2 eps V (c_v + c_s^2) summed
    (N m = V), and the summation <= log2(N) eps sum_i |term_i|; two outputs enter a difference.
    Between the outputs each E_i takes 2 rounded kicks per step (relative error <= eps/2 each):
    <= steps eps V c_v in S. The density is recomputed from positions (summation): no accumulation."""
    n = d.n_particles
    return EPS * (4.0 * d.volume * (d.c_v + d.C5) + steps_between * d.volume * d.c_v
                  + 2.0 * math.log2(n) * S_terms_abs)


def entropy_and_momentum(n_side=30, dt=1e-3, n_steps=1000, every=10, c_v=100.0, kappa=0.5, eta=0.01, u0=0.1,
                         eps=0.05, boost=(0.3, 0.2), sets=()):
    """Entropy at every output and total momentum of a decaying shear wave + temperature sinusoid.

    Returns dict: dS (successive differences), tol (round-off bound per difference),
    momentum_drift (max_t |P(t) - P(0)|), p_abs (sum m|v| at t = 0), S0, n_rebuilds."""
    cfg = reduced(n_side, sets=[f"fluid.eta={eta}", f"energy.c_v_reduced={c_v}", f"energy.conductivity_reduced={kappa}",
                                "energy.pressure=ideal", "sph.density=summation", f"run.dt={dt}", *sets])

    def velocity(x):
        v = np.zeros_like(x)
        v[:, 0] = u0 * np.sin(2 * np.pi * x[:, 1]) + boost[0]
        v[:, 1] = boost[1]
        return v

    sim = simulation(cfg, velocity=velocity, temperature=lambda x: 1.0 + eps * np.cos(2 * np.pi * x[:, 0]))
    st, d = sim.state, sim.d
    S, P, tol_terms = [], [], []
    p_abs = d.mass * float(np.sum(np.abs(st.v[:st.n_owned])))
    while True:
        o = sim.observables()
        n = st.n_owned
        S.append(o["entropy"])
        P.append(np.asarray(o["momentum"]))
        tol_terms.append(d.mass * float(np.sum(np.abs(d.c_v * np.log(sim.temperature())) + np.abs(d.C5 * np.log(st.rho[:n])))))
        if sim.step >= n_steps:
            break
        sim.advance(min(every, n_steps - sim.step))
    S, P = np.array(S), np.array(P)
    tol = np.array([entropy_roundoff_bound(d, every, max(a, b)) for a, b in zip(tol_terms, tol_terms[1:])])
    return {"S": S, "dS": np.diff(S), "tol": tol, "momentum_drift": float(np.max(np.abs(P - P[0]))),
            "momentum": P[0], "p_abs": p_abs, "n_rebuilds": sim.domain.n_builds, "steps": sim.step, "dt": sim.dt}


# ----------------------------------------------------------------------------- table
class Table:
    def __init__(self):
        self.rows = []

    def add(self, case, quantity, measured, theory, tol, kind="rel", note=""):
        """kind 'rel': pass if |measured/theory - 1| <= tol; 'max': pass if measured <= tol;
        'min': pass if measured >= tol; 'info': shown only (no verdict; tol ignored)."""
        if kind == "info":
            dev = measured / theory - 1.0 if theory else math.nan
            ok = None
        elif kind == "rel":
            dev = measured / theory - 1.0
            ok = abs(dev) <= tol
        elif kind == "max":
            dev = math.nan
            ok = measured <= tol
        else:
            dev = math.nan
            ok = measured >= tol
        self.rows.append(dict(case=case, quantity=quantity, measured=measured, theory=theory, deviation=dev,
                              tolerance=tol, kind=kind, ok=ok if ok is None else bool(ok), note=note))

    def text(self):
        head = f"{'case':<11} {'quantity':<56} {'measured':>12} {'theory':>12} {'rel.dev':>10} {'tolerance':>12}  result"
        lines = [head, "-" * len(head)]
        for r in self.rows:
            th = "-" if r["theory"] is None else f"{r['theory']:.6g}"
            dev = "-" if math.isnan(r["deviation"]) else f"{r['deviation']:+.2e}"
            tol = "-" if r["kind"] == "info" else {"rel": f"{r['tolerance']:.2e}", "max": f"<= {r['tolerance']:.2e}",
                                                     "min": f">= {r['tolerance']:.3g}"}[r["kind"]]
            verdict = "info" if r["ok"] is None else ("PASS" if r["ok"] else "FAIL")
            lines.append(f"{r['case']:<11} {r['quantity']:<56} {r['measured']:>12.6g} {th:>12} {dev:>10} {tol:>12}  "
                         f"{verdict}{'  ' + r['note'] if r['note'] else ''}")
        return "\n".join(lines)


def run_cases(cases, quick, table):
    times = {}
    if "drift" in cases:
        t0 = time.monotonic()
        r = energy_drift() if quick else energy_drift(n_side=40, dts=(2e-3, 1e-3, 5e-4, 2.5e-4), t_total=1.0)
        times["drift"] = time.monotonic() - t0
        table.add("drift", f"order p of |dE_tot| ~ dt^p ({len(r['dt'])} dt)", r["order"], None, 1.8, kind="min")
        for dt, dr, dk, b in zip(r["dt"], r["drift"], r["dissipated"], r["bound"]):
            table.add("drift", f"|dE_tot|/E_tot dt={dt:.3g}", abs(dr) / r["E0"], None, None, kind="info")
            table.add("drift", f"|dE_tot|/dissipated dt={dt:.3g}", abs(dr) / dk, None, b / dk, kind="max")
    if "conduction" in cases:
        t0 = time.monotonic()
        runs = [conduction()] if quick else [conduction(n_side=50, n_steps=3000, n_out=30),
                                              conduction(n_side=50, n_steps=1000, n_out=20, mode=2)]
        times["conduction"] = time.monotonic() - t0
        for r, mode in zip(runs, (1, 2)):
            table.add("conduction", f"max|sum E - sum E0|/sum E0 ({r['steps']} steps)", r["energy_change"], None,
                      1e-13, kind="max")
            table.add("conduction", f"decay rate k=2pi*{mode} vs kappa k^2 R/(rho c_v)", r["rate"],
                      r["rate_continuum"], 0.02)
            table.add("conduction", f"decay rate k=2pi*{mode} vs lattice eigenvalue", r["rate"], r["rate_lattice"],
                      r["z"] ** 2)
    if "heating" in cases:
        t0 = time.monotonic()
        if quick:
            r = viscous_heating(t_end=3.0, balance_steps=327)
        else:
            r = viscous_heating(n_side=50, neighbours=50, t_end=11.0, balance_steps=500)
        times["heating"] = time.monotonic() - t0
        table.add("heating", "dU/dt / (V eta gdot^2), smooth solvent", r["slope"], r["theory"], 0.03)
        table.add("heating", "LE balance d(U+K_pec) vs -V gdot int P_xy dt", r["balance_error"], None,
                  r["balance_bound"], kind="max")
        if not quick:
            p = viscous_heating(n_side=50, t_end=11.0, smooth=False, block_time=2.0)
            table.add("heating", "paper discretisation: dU/dt vs V eta gdot^2", p["slope"], p["theory"], None,
                      kind="info", note="(solid-like solvent: arrangement stress)")
            table.add("heating", "paper discretisation: dU/dt vs -V gdot<P_xy>", p["slope"], p["balance"],
                      3 * p["se"] / p["slope"] + 0.01, note=f"(SE {p['se'] / p['slope']:.2%})")
            times["heating"] = time.monotonic() - t0
    if "heating3d" in cases:
        t0 = time.monotonic()
        r = viscous_heating(n_side=10 if quick else 14, dim=3, neighbours=110, t_end=3.0 if quick else 4.0,
                            balance_steps=100)
        times["heating3d"] = time.monotonic() - t0
        table.add("heating3d", "dU/dt / (V eta gdot^2), 3D smooth solvent", r["slope"], r["theory"], 0.03)
        table.add("heating3d", "LE balance d(U+K_pec) vs -V gdot int P_xy dt", r["balance_error"], None,
                  r["balance_bound"], kind="max")
    if "polymer" in cases:
        t0 = time.monotonic()
        if quick:
            r = viscous_heating(C4=1.0, C2=0.1, K=8, t_end=11.0, every=20)
            label = "C2=0.1 C4=1 K=8 N=900"
        else:  # the paper's polymer constants (Sec. VII B) at c_s = 10, rc = 0.08, 2500 particles
            r = viscous_heating(n_side=50, neighbours=49, C4=188.5, C2=4.6876e-3, K=8, c_v=12540.0, t_end=21.0,
                                every=10)
            label = "paper C2,C4 K=8 N=2500"
            # K = 32: the polymer noise disorders the lattice less; the arrangement stress, the excess
            # heating over (eta + eta_p) gdot^2, falls ~ 1/sqrt(K) (measured 4.7 % -> 2.2 % of eta gdot)
            r32 = viscous_heating(n_side=50, neighbours=49, C4=188.5, C2=4.6876e-3, K=32, c_v=12540.0, t_end=21.0,
                                  every=10)
            se32 = r32["se"] / r32["theory"]
            table.add("polymer", "dU/dt / (V (eta+eta_p) gdot^2) paper C2,C4 K=32 N=2500", r32["slope"], r32["theory"],
                      0.03, note=f"(SE {se32:.2%}; arrangement {r32['arrangement_stress']:.3f} eta gdot)")
        times["polymer"] = time.monotonic() - t0
        se = r["se"] / r["theory"]
        table.add("polymer", f"dU/dt / (V (eta+eta_p) gdot^2) {label}", r["slope"], r["theory"], 3 * se + 0.03,
                  note=f"(SE {se:.2%})")
        table.add("polymer", "-V gdot <P_xy,total> vs V (eta+eta_p) gdot^2", r["balance"], r["theory"], None,
                  kind="info")
        table.add("polymer", "dU/dt vs -V gdot <P_xy,total> (balance)", r["slope"], r["balance"], 3 * se + 0.01,
                  note="(K_pec, v_pred: in expectation)")
        table.add("polymer", "<-tau_xy>/C3 (polymer stress)", r["polymer_stress"], 1.0, None, kind="info",
                  note=f"(u_rms {r['u_rms']:.2g})")
        table.add("polymer", "-<P_xy,friction>/(eta gdot)", r["friction_stress"], 1.0, None, kind="info")
        table.add("polymer", "-<P_xy,cons - tau_xy>/(eta gdot) (arrangement)", r["arrangement_stress"], None, None,
                  kind="info")
    if "entropy" in cases:
        t0 = time.monotonic()
        r = entropy_and_momentum() if quick else entropy_and_momentum(n_side=40, n_steps=10000, every=10)
        times["entropy"] = time.monotonic() - t0
        worst = float(np.min(r["dS"] / r["tol"]))
        table.add("entropy", f"min dS/bound over {len(r['dS'])} outputs", worst, None, -1.0, kind="min",
                  note=f"(bound {np.max(r['tol']):.1e}, min dS {np.min(r['dS']):.2e})")
        table.add("entropy", f"momentum drift/sum m|v| ({r['steps']} steps)", r["momentum_drift"] / r["p_abs"], None,
                  1e-13, kind="max", note=f"({r['n_rebuilds']} list rebuilds)")
    return times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the unit-test sizes")
    ap.add_argument("--only", nargs="+", choices=("drift", "conduction", "heating", "heating3d", "polymer", "entropy"),
                    help="run only these cases")
    ap.add_argument("--json", type=Path, help="also write the table as JSON to this file")
    args = ap.parse_args(argv)
    cases = args.only or ("drift", "conduction", "heating", "heating3d", "polymer", "entropy")
    table = Table()
    t0 = time.monotonic()
    times = run_cases(cases, args.quick, table)
    print(table.text())
    print("wall seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in times.items())
          + f"; total {time.monotonic() - t0:.1f}")
    if args.json:
        args.json.write_text(json.dumps({"rows": table.rows, "seconds": times}, indent=2, default=float))
    return 0 if all(r["ok"] is not False for r in table.rows) else 1


if __name__ == "__main__":
    sys.exit(main())
