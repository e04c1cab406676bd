#!/usr/bin/env python
"""Long acceptance measurements of the full model (docs/validation.md#dumbbells, docs/validation.md#fene-springs).

usage: python tools/validate_full_model.py [--parts i,ii,iii] [--t-end 30] [--t-end-fene 30,18]
                                           [--t-end-3d 30] [--k-list 8,1] [--solvent paper|smooth]
                                           [--reference tests/data/fene_bd_reference.json] [--json FILE]

Parts (each prints rows of one table: quantity, measured +- SE, theory, deviation, tolerance,
pass/fail; SE = 1 standard error):

 (i)   steady shear at the paper's parameters (the default configuration: fluid.input_units
       = "si", 2500 particles, rc = 0.08, c_s = 37.2, eta_s = 0.01, C3 = 4.142e-3), gdot = 1,
       the coupled model (polymer stress acts on the fluid), one run per K in --k-list
       (dumbbells_per_particle; default 8 then 1, side by side). Linear profile and
       Lees-Edwards from t = 0. eta_p, Psi_1, <Q^2>/<Q^2>_eq from the time series with
       block-average SE (blocks of --block-time = 5 lambda_H after --steady-after = 5;
       the default t_end = 30 gives 5 blocks). Pass rule of
       docs/validation.md#the-papers-shear-experiment: eta_p and <Q^2> within 3 SE + 2 %, Psi_1
       within 3 SE + 4 %. The SPH shear rate and the solvent noise (u_rms,
       docs/validation.md#the-papers-shear-experiment) are printed as diagnostics. --solvent
       smooth adds fluid.pressure_offset = c_s^2 and summation density (items 2-3 of
       docs/physics.md#the-smooth-discretisation; a departure from the paper's
       discretisation, not from its model). About 2.5 min (K = 8) and
       1.5 min (K = 1) per 25 lambda_H on one core.
 (ii)  FENE b = 50, 2D, steady shear at Wi = 1 and 10 in the SPH simulation against the
       Brownian-dynamics reference tests/data/fene_bd_reference.json (tools/fene_bd.py;
       skipped with a message when the file or the case is missing). Passive dumbbells
       (polymer.stress_feedback = false: the reference is for homogeneous shear, and a coupled
       run would measure the model's own flow modification) in the smooth reduced-unit
       solvent (c_s = 10 at Wi = 1, 40 at Wi = 10, so the Mach number gdot Ly/(2 c_s) stays
       <= 0.125; eta = 0.1), 900 particles x K = 8 dumbbells on a square lattice (~50
       neighbours). eta_p/C3 = <f Qx Qy>/(Wi C2^2), Psi_1/C3 = <f (Qx^2 - Qy^2)>/(Wi C2)^2,
       <Q^2>/C2^2, averaged over t >= 5; SE over particles of the per-particle time averages
       (passive dumbbells in homogeneous flow are independent), combined with the reference
       SE. Pass: within 3 % (eta_p, <Q^2>; Psi_1: 3 % + 3 SE). The affinely sheared lattice of
       the smooth solvent is linearly unstable at Wi = 10: round-off perturbations of the
       velocity grow ~x100 per 2 lambda_H and reach a 3 % gradient inhomogeneity at t ~ 23-26
       (c_s = 40; ~18 at c_s = 10), after which eta_p rises by ~10 %. Hence t_end = 18 at
       Wi = 10 (30 at Wi = 1, where the growth is ~1e-12 at t = 70), and every run reports
       max_t std_i(d_y v_x)/gdot: above 1e-3 its rows FAIL (the flow is not the reference's).
 (iii) 3D Hookean steady shear at Wi = 1, passive dumbbells in the smooth 3D solvent,
       1000 particles (10^3) x K = 8, ~80 neighbours (the simple-cubic lattice factor is
       0.4 % there; at 50 neighbours it is -4.3 %), c_s = 5, eta = 0.1: <Q^2>/<Q^2>_eq =
       1 + (2/3) Wi^2 (docs/physics.md#eq-69-in-3d) within 3 SE + 2 %, compared with the exact
       start-up curve averaged over the same samples (t >= 5); Wi_eff = A_xy/A_yy
       (docs/physics.md#hookean-reference-results) and the SPH shear rate as diagnostics.

Measured (t_end 25, 4 blocks): (i) paper solvent: K = 8 eta_p +3.7 +- 1.7 %, Psi_1 and <Q^2>
2-3x theory (the solvent's particle noise, docs/validation.md#the-papers-shear-experiment),
K = 1 alike; smooth solvent: K = 8 eta_p -0.8 +- 0.2 %, Psi_1 -1.8 %, <Q^2> -1.0 % (all pass),
K = 1 -6.8 %, -11.5 %, -6.8 % (the single-Q shortfall of
docs/validation.md#the-measurements-behind-the-smooth-discretisation). (ii), (iii) at the
defaults: every row within 0.7 %.

Measured run times on the 2-core VM (shared): (i) t_end 25: 206-239 s (K = 8) + 105-127 s
(K = 1); (ii) 26 s (Wi = 1, t_end 30) + ~65 s (Wi = 10, t_end 18); (iii) 17 s (t_end 30).

Exit status: 0 if every row passed (skipped parts do not count), 1 otherwise, 2 on bad arguments.
"""
import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from parsph import analysis, config, theory  # noqa: E402
from parsph.kernels.dumbbells import polymer_tensor  # noqa: E402
from parsph.protocols import ShearProtocol  # noqa: E402
from parsph.simulation import Simulation  # noqa: E402

C3_PAPER = 4.142e-3
DEFAULT_REFERENCE = ROOT / "tests" / "data" / "fene_bd_reference.json"


def quiet(*a, **k):
    pass


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def row(part, quantity, value, se, ref, tol_rel, note=""):
    """A table row; tol_rel is the allowed |value/ref - 1|."""
    dev = value / ref - 1.0 if ref else float("nan")
    ok = bool(abs(dev) <= tol_rel) if tol_rel is not None and np.isfinite(dev) else None
    return dict(part=part, quantity=quantity, value=float(value), se=float(se), theory=float(ref) if ref else None,
                deviation=float(dev), tolerance=None if tol_rel is None else float(tol_rel), passed=ok, note=note)


def progress(sim, t_end, label, wall0, last):
    now = time.monotonic()
    if now - last[0] >= 30.0:
        last[0] = now
        rate = sim.step / max(now - wall0, 1e-9)
        left = (t_end - sim.time) / sim.dt / max(rate, 1e-9)
        log(f"  {label}: t = {sim.time:.2f}/{t_end:g}, {now - wall0:.0f} s, ~{left:.0f} s left")


# ----------------------------------------------------------------------------- part (i)
def part_i(a):
    rows = []
    gdot = 1.0
    for K in a.k_list:
        sets = [f"polymer.dumbbells_per_particle={K}", f"lees_edwards.shear_rate={gdot}", f"run.t_end={a.t_end}",
                "run.progress_seconds=0", f"sph.n_particles={a.particles}", f"run.seed={a.seed}"]
        if a.solvent == "smooth":
            c5 = config.resolve(config.load(assignments=sets)).C5
            sets += [f"fluid.pressure_offset={c5!r}", "sph.density=summation"]
        cfg = config.load(assignments=sets)
        sim = Simulation(cfg, log=quiet)
        d = sim.d
        every = max(1, int(round(0.05 / sim.dt)))
        keys = ("time", "polymer_stress", "Q2_mean", "shear_rate_sph", "kinetic_energy_peculiar",
                "pressure_conservative")
        ts = {k: [] for k in keys}
        wall0, last = time.monotonic(), [time.monotonic()]
        label = f"(i) K = {K}"
        log(f"{label}: {d.n_particles} particles, dt = {sim.dt:.4g}, {d.n_steps} steps, solvent {a.solvent}")
        while sim.step < d.n_steps:
            sim.advance(min(every, d.n_steps - sim.step))
            o = sim.observables()
            for k in keys:
                ts[k].append(o[k])
            progress(sim, a.t_end, label, wall0, last)
        wall = time.monotonic() - wall0
        ts = {k: np.asarray(v) for k, v in ts.items()}
        s = analysis.steady_summary(ts, 2, gdot, d.C2, d.C4, a.steady_after, a.block_time)
        noise = analysis.noise_summary(ts, d, a.steady_after, a.block_time)
        th = s["theory"]
        note = f"{s['n_blocks']} blocks of {a.block_time:g}, {wall:.0f} s"
        tag = f"K={K}"
        rows.append(row("i", f"eta_p ({tag})", s["eta_p"], s["eta_p_se"], C3_PAPER,
                        3 * s["eta_p_se"] / C3_PAPER + 0.02, note))
        rows.append(row("i", f"Psi_1 ({tag})", s["psi_1"], s["psi_1_se"], 2 * C3_PAPER,
                        3 * s["psi_1_se"] / (2 * C3_PAPER) + 0.04))
        rows.append(row("i", f"<Q^2>/<Q^2>_eq ({tag})", s["Q2_ratio"], s["Q2_ratio_se"], th["Q2_ratio"],
                        3 * s["Q2_ratio_se"] / th["Q2_ratio"] + 0.02))
        rows.append(row("i", f"gdot_sph ({tag})", s["shear_rate_sph"], s["shear_rate_sph_se"], gdot, None,
                        "diagnostic"))
        rows.append(row("i", f"u_rms/c_s ({tag})", noise.get("u_rms_over_c_s", float("nan")), 0.0, None, None,
                        "diagnostic: solvent particle noise"))
        if abs(d.C3 / C3_PAPER - 1.0) > 1e-3:
            rows[-5]["note"] += f"; configured C3 = {d.C3:.5g}"
    return rows


# ----------------------------------------------------------------------------- part (ii)
def _passive_shear_run(a, dim, n_side, neighbours, K, wi, c_s, eta, t_end, spring_sets, label, seed):
    """Passive dumbbells in steady shear in the smooth reduced-unit solvent.

    Per-particle time averages of tau = (1/K) sum f Q Q and Q^2 over t >= steady_after.
    Returns (tau_mean (M, D, D), q2_mean (M,), sim, gsph, wall, nonaffine): gsph = mean box-mean
    SPH shear rate; nonaffine = max over the samples of std_i(d_y v_x at particle i)/gdot, the
    inhomogeneity of the SPH gradient (round-off, ~1e-14, while the sheared lattice stays a lattice)."""
    n = n_side ** dim
    if dim == 2:
        rc = math.sqrt((neighbours + 1) / (n * math.pi))
    else:
        rc = ((neighbours + 1) * 3 / (4 * math.pi * n)) ** (1 / 3)
    sets = [f"box.dim={dim}", f"box.lengths=[{', '.join(['1.0'] * dim)}]", f"sph.n_particles={n}",
            f"sph.cutoff={rc:.6f}", f"sph.skin={0.25 * rc:.6f}", "fluid.input_units=reduced", f"fluid.eta={eta}",
            f"fluid.c_s={c_s}", f"fluid.pressure_offset={c_s * c_s!r}", "sph.density=summation",
            "polymer.C2=0.1", "polymer.C4=1.0", "polymer.stress_feedback=false",
            f"polymer.dumbbells_per_particle={K}", f"lees_edwards.shear_rate={wi}", f"run.t_end={t_end}",
            f"run.seed={seed}", "run.progress_seconds=0", *spring_sets]
    cfg = config.load(assignments=sets)
    sim = Simulation(cfg, log=quiet)
    d = sim.d
    D = dim
    every = max(1, int(round(0.05 / sim.dt)))
    tau = np.zeros((n, D, D))
    phi = np.zeros(n)
    theta = np.ones(n)
    acc_tau = np.zeros((n, D, D))
    acc_q2 = np.zeros(n)
    gs = []
    nonaffine = 0.0
    count = 0
    wall0, last = time.monotonic(), [time.monotonic()]
    log(f"{label}: {n} particles x K = {K}, dt = {sim.dt:.4g}, {d.n_steps} steps")
    while sim.step < d.n_steps:
        sim.advance(min(every, d.n_steps - sim.step))
        if sim.time >= a.steady_after - 1e-9:
            st = sim.state
            m = st.n_owned
            order = np.argsort(st.gid[:m], kind="stable")
            Q = np.ascontiguousarray(st.Q[:m][order])
            polymer_tensor(Q, m, d.spring_id, d.Q0sq, d.C2, theta, tau, phi)
            acc_tau += tau
            acc_q2 += np.sum(Q * Q, axis=(1, 2)) / K
            count += 1
            gs.append(sim.observables()["shear_rate_sph"])
            nonaffine = max(nonaffine, float(np.std(st.gradv[:m, 1, 0])) / abs(wi))
        progress(sim, t_end, label, wall0, last)
    return acc_tau / count, acc_q2 / count, sim, float(np.mean(gs)), time.monotonic() - wall0, nonaffine


NONAFFINE_LIMIT = 1e-3  # above this the flow is no longer the homogeneous shear of the theory/reference


def _homogeneity_note(nonaffine):
    return (f"gradient inhomogeneity {nonaffine:.1e}" + ("" if nonaffine <= NONAFFINE_LIMIT else
            f" > {NONAFFINE_LIMIT:g}: the sheared lattice went unstable, flow not homogeneous"))


def _mean_se(x):
    x = np.asarray(x, dtype=float)
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x)))


def part_ii(a):
    path = Path(a.reference)
    if not path.is_file():
        log(f"(ii) SKIPPED: the Brownian-dynamics reference {path} does not exist yet "
            f"(make it with: python tools/fene_bd.py --out {path})")
        return [], f"skipped: {path} not found"
    ref = json.loads(path.read_text())
    rows = []
    skipped = []
    b = 50.0
    for wi, c_s, t_end in ((1.0, 10.0, a.t_end_fene[0]), (10.0, 40.0, a.t_end_fene[-1])):
        case = next((c for c in ref.get("cases", []) if c.get("dim") == 2 and c.get("spring", "fene") == "fene"
                     and abs(float(c.get("b", 0)) - b) < 1e-9 and abs(float(c.get("wi", -1)) - wi) < 1e-9), None)
        if case is None:
            log(f"(ii) Wi = {wi:g} SKIPPED: no 2D FENE b = 50 case with this Wi in {path}")
            skipped.append(wi)
            continue
        tau, q2, sim, gsph, wall, nonaffine = _passive_shear_run(
            a, 2, 30, 50, 8, wi, c_s, 0.1, t_end, ["polymer.spring=fene", f"polymer.fene_b={b}"],
            f"(ii) FENE Wi = {wi:g}", a.seed + 1)
        C2sq = sim.d.C2 ** 2
        eta, eta_se = _mean_se(tau[:, 0, 1] / (wi * C2sq))
        psi, psi_se = _mean_se((tau[:, 0, 0] - tau[:, 1, 1]) / (wi * wi * C2sq))
        qq, qq_se = _mean_se(q2 / C2sq)
        note = f"t_end {t_end:g}, gdot_sph/gdot = {gsph / wi:.4f}, {_homogeneity_note(nonaffine)}, {wall:.0f} s"
        for name, v, se, key, tol in (("eta_p/C3", eta, eta_se, "eta_p", None),
                                      ("Psi_1/C3", psi, psi_se, "Psi_1", "se"),
                                      ("<Q^2>/C2^2", qq, qq_se, "Q2", None)):
            r_val, r_se = float(case[key]), float(case.get(key + "_se", 0.0))
            se_tot = math.hypot(se, v / r_val * r_se)
            tol_rel = 0.03 + (3 * se_tot / r_val if tol == "se" else 0.0)
            rows.append(row("ii", f"FENE b=50 Wi={wi:g} {name}", v, se_tot, r_val, tol_rel, note))
            if nonaffine > NONAFFINE_LIMIT:
                rows[-1]["passed"] = False
            note = ""
    return rows, (f"skipped Wi = {skipped}" if skipped else "")


# ----------------------------------------------------------------------------- part (iii)
def part_iii(a):
    wi = 1.0
    tau, q2, sim, gsph, wall, nonaffine = _passive_shear_run(a, 3, 10, 80, 8, wi, 5.0, 0.1, a.t_end_3d, [],
                                                             "(iii) 3D Wi = 1", a.seed + 2)
    C2sq = sim.d.C2 ** 2
    # the exact start-up curve averaged over the same sample times as the run
    every = max(1, int(round(0.05 / sim.dt)))
    steps = np.arange(every, sim.d.n_steps + 1, every)
    if steps[-1] != sim.d.n_steps:
        steps = np.append(steps, sim.d.n_steps)
    t = steps * sim.dt
    t = t[t >= a.steady_after - 1e-9]
    A = theory.hookean_moments(t, ShearProtocol("steady", wi), 3, sim.d.C2)
    q2_th = float(np.trace(A, axis1=1, axis2=2).mean() / (3 * C2sq))
    axy_th = float(A[:, 0, 1].mean() / C2sq)
    m, se = _mean_se(q2 / (3 * C2sq))
    rows = [row("iii", "3D <Q^2>/<Q^2>_eq (Wi=1)", m, se, q2_th, 3 * se / q2_th + 0.02,
                f"steady value {1 + 2 * wi * wi / 3:.4f}; {_homogeneity_note(nonaffine)}; {wall:.0f} s")]
    if nonaffine > NONAFFINE_LIMIT:
        rows[0]["passed"] = False
    axy, axy_se = _mean_se(tau[:, 0, 1] / C2sq)
    ayy, ayy_se = _mean_se(tau[:, 1, 1] / C2sq)
    azz, azz_se = _mean_se(tau[:, 2, 2] / C2sq)
    wi_eff = axy / ayy
    rows.append(row("iii", "3D A_xy/A_yy (Wi_eff)", wi_eff, wi_eff * math.hypot(axy_se / axy, ayy_se / ayy),
                    gsph * axy_th, None, "diagnostic: reference = gdot_sph x start-up factor"))
    rows.append(row("iii", "3D gdot_sph", gsph, 0.0, wi, None, "diagnostic (box-mean SPH gradient)"))
    rows.append(row("iii", "3D A_yy/C2^2", ayy, ayy_se, 1.0, 3 * ayy_se + 0.01))
    rows.append(row("iii", "3D A_zz/C2^2", azz, azz_se, 1.0, 3 * azz_se + 0.01))
    return rows


# ----------------------------------------------------------------------------- table
def format_table(rows):
    head = (f"{'quantity':<34s} {'measured':>12s} {'+- SE':>10s} {'theory':>12s} {'deviation':>10s} "
            f"{'tolerance':>10s}  result")
    lines = [head, "-" * len(head)]
    for r in rows:
        th = f"{r['theory']:12.5g}" if r["theory"] is not None else f"{'-':>12s}"
        dev = f"{100 * r['deviation']:+9.2f}%" if np.isfinite(r["deviation"]) else f"{'-':>10s}"
        tol = f"{100 * r['tolerance']:9.2f}%" if r["tolerance"] is not None else f"{'-':>10s}"
        res = {True: "pass", False: "FAIL", None: "info"}[r["passed"]]
        lines.append(f"{r['quantity']:<34s} {r['value']:12.5g} {r['se']:10.2g} {th} {dev} {tol}  {res}"
                     + (f"   ({r['note']})" if r["note"] else ""))
    return "\n".join(lines)


def _floats(text):
    return [float(x) for x in text.split(",") if x.strip()]


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--parts", default="i,ii,iii", help="which parts to run, e.g. i or i,iii (default all)")
    p.add_argument("--t-end", type=float, default=30.0, help="(i) simulated time [lambda_H] (default 30)")
    p.add_argument("--t-end-fene", default="30,18",
                   help="(ii) simulated time at Wi = 1 and Wi = 10 (default 30,18: at Wi = 10 the sheared lattice "
                        "of the smooth solvent is unstable and round-off perturbations reach O(1 %%) at t ~ 23)")
    p.add_argument("--t-end-3d", type=float, default=30.0, help="(iii) simulated time (default 30)")
    p.add_argument("--k-list", default="8,1", help="(i) dumbbells per particle, one run each (default 8,1)")
    p.add_argument("--particles", type=int, default=2500, help="(i) number of particles (default 2500)")
    p.add_argument("--solvent", choices=("paper", "smooth"), default="paper",
                   help="(i) 'paper': the default discretisation; 'smooth': no background pressure + "
                        "summation density")
    p.add_argument("--steady-after", type=float, default=5.0, help="averages over t >= this (default 5)")
    p.add_argument("--block-time", type=float, default=5.0, help="(i) block length of the SE (default 5)")
    p.add_argument("--seed", type=int, default=20031015)
    p.add_argument("--reference", default=str(DEFAULT_REFERENCE), help="(ii) Brownian-dynamics reference JSON")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    a = p.parse_args(argv)
    a.parts = [x.strip() for x in a.parts.split(",") if x.strip()]
    bad = [x for x in a.parts if x not in ("i", "ii", "iii")]
    if bad:
        p.error(f"--parts: unknown part(s) {bad}; use i, ii, iii")
    try:
        a.k_list = [int(x) for x in a.k_list.split(",") if x.strip()]
    except ValueError:
        p.error("--k-list: give integers, e.g. 8,1")
    if not a.k_list or min(a.k_list) < 1:
        p.error("--k-list: dumbbells per particle must be >= 1")
    try:
        a.t_end_fene = _floats(a.t_end_fene)
    except ValueError:
        p.error("--t-end-fene: give one or two numbers, e.g. 30,18")
    if len(a.t_end_fene) not in (1, 2):
        p.error("--t-end-fene: give one time (both Wi) or two (Wi = 1, Wi = 10)")
    for name in ("t_end", "t_end_3d"):
        if getattr(a, name) <= a.steady_after:
            p.error(f"--{name.replace('_', '-')} must exceed --steady-after ({a.steady_after:g})")
    if min(a.t_end_fene) <= a.steady_after:
        p.error(f"--t-end-fene must exceed --steady-after ({a.steady_after:g})")
    return a


def main(argv=None):
    a = parse_args(argv)
    command = "python tools/validate_full_model.py " + " ".join(
        shlex.quote(x) for x in (sys.argv[1:] if argv is None else argv))
    t0 = time.monotonic()
    rows, notes = [], []
    if "i" in a.parts:
        rows += part_i(a)
    if "ii" in a.parts:
        r, note = part_ii(a)
        rows += r
        if note:
            notes.append(f"(ii) {note}")
    if "iii" in a.parts:
        rows += part_iii(a)
    total = time.monotonic() - t0
    print(f"# {command}")
    print(format_table(rows))
    for n in notes:
        print(f"# {n}")
    print(f"# total wall time {total:.0f} s")
    if a.json:
        clean = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                 for r in rows]
        Path(a.json).write_text(json.dumps(dict(command=command, rows=clean, notes=notes, wall_seconds=total),
                                           indent=1) + "\n")
    return 0 if all(r["passed"] is not False for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
