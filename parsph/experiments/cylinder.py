#!/usr/bin/env python
"""Newtonian flow past a confined cylinder against the benchmark: docs/validation.md#flow-past-a-confined-cylinder.

usage: python -m parsph cylinder [--per-radius 8,16,24] [--period 8] [--period-check 16] [--t-end 8]
                                [--wi 0.1,0.2,...] [--wi-per-radius 16] [--elasticity 6] [--out DIR]
                                [--set KEY=VALUE ...] [--t-end-lambda 10] [--background-scale 1] [--split]
                                [--samples 8]
       mpiexec -n P python -m parsph cylinder ...   (the same runs on P ranks)

A cylinder of radius R = 1 centred between plane walls 2H = 4R apart (blockage R/H = 0.5), periodic
along x with period L = --period radii, the fluid driven from rest by a uniform body force g = 0.1
(eta = rho0 = 1: Re = rho0 U R/eta ~ 0.016), c_s = 10 (Mach ~ 0.002), the smooth discretisation with the
pressure zero on the initial lattice (fluid.pressure_offset = c_s^2 times the lattice's summation
density: the SPH pressure force on a body carries a zeroth-order error proportional to the mean
pressure, measured d K / d P0 ~ 1.3 per rho0 v0^2 at 8 particles per radius), rc = 4 spacings; the
Oldroyd-B runs keep a background pressure P0 = K eta U/(2H) (below).
The drag coefficient of the benchmark's pressure-driven flow (Alves, Pinho & Oliveira, J. Non-Newtonian
Fluid Mech. 97, 207, 2001: K = 132.36 for R/H = 0.5, Re -> 0) is
    K = (F_x + rho0 g V_cylinder) / (eta U),
F_x the fluid's x force on the cylinder per unit depth, U the mean velocity (flow rate / 2H), and
rho0 g V the force of the mean pressure gradient on the cylinder that the body force stands for
(p' = p - rho0 g x turns this flow into the pressure-driven one). Reported per resolution: K, its
deviation (target 2 %, converging), the momentum balance (walls and cylinder against g times the
fluid's mass), Re, Mach, particles, steps, seconds; and K at the period --period-check radii at the
middle resolution (the images' effect, target < 1 %).
--wi: Oldroyd-B (conformation tensor) at beta = eta_s/eta = 0.59 and these Weissenberg numbers
Wi = lam U/R, at --wi-per-radius, with the elasticity number E = lam eta/(rho0 R^2) (default 6, so
Re = Wi/E <= 0.1 at Wi = 0.6), to t = 10 lam; g is set for U ~ Wi R/lam and Wi is the measured one;
c_s keeps the density change across the cylinder near 1 %, and the background pressure P0 the wake's
pressure positive; the conformation diffusion is held at D_c = 5/512 R^2/lam at every resolution
(CONFORMATION_DIFFUSIVITY, below).
Compared with the benchmark's K(Wi) (Alves et al. 2001: 130.36, 126.62, 123.19, 120.59, 118.83, 117.78
at Wi = 0.1 ... 0.6, interpolated at the measured Wi; target 3 %). Writes DIR/cylinder.txt (default
runs/cylinder).
Investigation options: --set configuration items after the tool's own; --t-end-lambda the Oldroyd-B runs'
length; --background-scale times their background pressure; --split the cylinder's drag in pressure (with
rho0 g V), friction and polymer parts (K_p + K_v + K_tau = K, means over the last fifth of the run);
--samples K at that many times (more than 8: also its mean and spread over the last fifth, K_avg).
Exit status 0 when the finest resolution meets 2 % and the images 1 %, 1 otherwise, 2 on bad input.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..config.presets import SMOOTH_CONFORMATION_DIFFUSION_NUMBER

BENCHMARK_K = 132.36  # Alves, Pinho & Oliveira (2001), Newtonian, R/H = 0.5, Re -> 0
# Oldroyd-B, beta = 0.59 (same benchmark): K at Wi = 0.1 ... 0.6
BENCHMARK_WI = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
BENCHMARK_K_WI = (130.36, 126.62, 123.19, 120.59, 118.83, 117.78)
BETA, C2_OB = 0.59, 0.1
U_PER_G = 0.197  # U/(g R^2 rho0/eta) of an Oldroyd-B run (Wi ~ 0.36, 8 per radius, L = 8R): sets g for a Wi
R, ETA, G, C_S = 1.0, 1.0, 0.1, 10.0
CUTOFF_SPACINGS = 4.0  # rc in lattice spacings at every resolution


def cutoff(per_radius):
    """rc [L0] at per_radius lattice spacings per radius."""
    return CUTOFF_SPACINGS * R / per_radius


# The Oldroyd-B runs' conformation diffusion, fixed in the flow's units: the smooth preset's
# SMOOTH_CONFORMATION_DIFFUSION_NUMBER rc^2 at 16 per radius (rc = R/4), D_c = 5/512 R^2/lam (diffusion
# length sqrt(D_c lam) = 0.1 R). The preset's own D_c shrinks with rc^2, so its diffusion length stays 1.6
# spacings at every resolution, the polymer stress layer on the cylinder is never resolved, and K levelled
# off 3.7 % above the benchmark at Wi 0.6 from 24 to 32 per radius; with D_c held fixed K converges
# (measured: docs/validation.md#flow-past-a-confined-cylinder).
CONFORMATION_DIFFUSIVITY = SMOOTH_CONFORMATION_DIFFUSION_NUMBER * cutoff(16) ** 2


def cylinder_config(per_radius, period, t_end, extra=()):
    """The confined cylinder with per_radius lattice spacings per radius and period x radii."""
    from .. import config
    Lx, Ly = period * R, 4.0 * R
    n = int(round(Lx * per_radius)) * int(round(Ly * per_radius))
    return config.load_discretised(None, [
        f"box.lengths=[{Lx}, {Ly}]", f"sph.n_particles={n}", "walls.kind=channel", f"walls.cylinders=[{Lx / 2}, {Ly / 2}, {R}]",
        "lees_edwards.shear_rate=0.0", "run.progress_seconds=0", f"run.t_end={t_end}", "polymer.stress_feedback=false",
        "fluid.input_units=reduced", f"fluid.eta={ETA}", f"fluid.c_s={C_S}", f"sph.cutoff={cutoff(per_radius)}",
        f"sph.skin={0.5 / per_radius}", "body_force.kind=uniform", f"body_force.magnitude={G}", *extra], "smooth")


def lattice_density(per_radius, period, t_end, sets=()):
    """The fluid's summation density on the initial lattice (the median over the particles: the bulk)."""
    from ..simulation import Simulation
    geometry = [a for a in sets if a.split("=", 1)[0].strip() in ("sph.kernel", "sph.cutoff")]
    sim = Simulation(cylinder_config(per_radius, period, t_end, geometry), log=lambda *a: None)
    sim.start()
    st = sim.state
    local = st.rho[:st.n_owned]
    values = sim.comm.gather(local)
    median = float(np.median(np.concatenate(values))) if sim.comm.rank == 0 else None
    return sim.comm.bcast(median)


def oldroyd_b_settings(wi, elasticity):
    """--set items of the Oldroyd-B cylinder at Weissenberg number wi and elasticity number E (lam = R = rho0
    = 1: eta = E), and (eta, g, c_s). The sound speed keeps the density change of the pressure across the
    cylinder, ~ K eta U/(2H), near 1 % (at c_s = 10, Wi = 0.3, E = 6 it was 60 %, and fluid crossed into
    the cylinder)."""
    eta = elasticity
    g = wi * eta / U_PER_G
    c_s = C_S * max(1.0, (BENCHMARK_K * eta * wi * R / (4.0 * R)) ** 0.5)
    return ["polymer.stress_feedback=true", f"polymer.conformation_diffusivity={CONFORMATION_DIFFUSIVITY!r}",
            f"fluid.eta={BETA * eta!r}", f"polymer.C2={C2_OB}",
            f"polymer.C4={(1 - BETA) * eta / C2_OB ** 2!r}", f"body_force.magnitude={g!r}", f"fluid.c_s={c_s!r}"], \
        eta, g, c_s


def force_split(sim):
    """The cylinder's x force split into (pressure, friction, polymer) parts at the last rate evaluation:
    Rates.wall_forces with the friction, or everything but the polymer stress, switched off (a collective)."""
    from ..kernels import pairs
    rates, st, d = sim.rates, sim.state, sim.d
    body = sim.walls.body_names.index("cylinder 0")
    total = rates.wall_forces()[0][body, 0]
    no_friction = rates.wall_forces(friction=False)[0][body, 0]
    polymer_stress = np.zeros_like(st.stress_rho2)
    pairs.compute_stress_rho2(st.rho_pred, st.aux, st.n_total, 0.0, rates.C3_momentum, rates.C4_momentum,
                              np.zeros(d.dim * d.dim), polymer_stress)
    polymer = rates.wall_forces(polymer_stress, friction=False)[0][body, 0]
    return no_friction - polymer, total - no_friction, polymer


def run(per_radius, period, t_end, wi=None, elasticity=6.0, sets=(), background_scale=1.0, split=False, samples=8):
    """One run (Newtonian, or Oldroyd-B at Weissenberg number wi); returns a dict of the measured numbers.
    sets: --set items after the tool's own (they win); background_scale: times the Oldroyd-B background
    pressure; split: also the drag's pressure, friction and polymer parts (K_p, K_v, K_tau), means over the
    last fifth of the run; samples: K at this many times (K_avg, K_std, Wi_avg: over the last fifth)."""
    from ..simulation import Simulation
    extra, eta, g, c_s = oldroyd_b_settings(wi, elasticity) if wi is not None else ([], ETA, G, C_S)
    extra = [*extra, *sets]
    rho_lattice = lattice_density(per_radius, period, t_end, sets)
    # Oldroyd-B: a background pressure of the size of the pressure jump across the cylinder, K eta U/(2H)
    # with the benchmark's K and the expected U: it keeps the pressure in the wake positive (without it, at
    # Wi = 0.3, fluid was pulled into the cylinder's rear at t = 2, measured), at a bias of its zeroth-order
    # error of ~0.5 % (1.3 per rho0 v0^2 of K at eta U = 0.017, measured on the lattice; on disordered
    # particles it raised the Newtonian K by ~5 %, docs/validation.md#flow-past-a-confined-cylinder). The
    # Newtonian runs have none: with it, at 24 per radius, fluid entered the cylinder at t = 7.4 (measured)
    background = background_scale * BENCHMARK_K * eta * wi * R / (4.0 * R) if wi is not None else 0.0
    cfg = cylinder_config(per_radius, period, t_end,
                          [*extra, f"fluid.pressure_offset={c_s ** 2 * rho_lattice - background!r}"])
    sim = Simulation(cfg, log=lambda *a: None)
    d = sim.d
    t0 = time.monotonic()
    history = []
    split_history = []
    V_cylinder = d.volume - d.n_particles * d.mass / d.rho0
    last = max(2, samples // 5)  # the samples of the averages
    for k in range(1, samples + 1):  # K at 8 times: its last change says how steady the end is
        sim.advance(int(round(k * t_end / samples / d.dt)) - sim.step)
        st = sim.state
        n = st.n_owned
        U = sim.comm.allreduce_sum(np.array([d.mass * st.v[:n, 0].sum()]))[0] / (d.rho0 * d.volume)
        F, _ = sim.rates.wall_forces()
        history.append(((F[2, 0] + d.rho0 * g * V_cylinder) / (eta * U), U, F))
        if split and k > samples - last:
            p, v, tau = force_split(sim)
            split_history.append(((p + d.rho0 * g * V_cylinder) / (eta * U), v / (eta * U), tau / (eta * U)))
    K, U, F = history[-1]
    wi_measured = U / R  # lam = 1
    tail = np.array([h[0] for h in history[-last:]])
    parts = {"K_avg": float(tail.mean()), "K_std": float(tail.std()),
             "Wi_avg": float(np.mean([h[1] for h in history[-last:]])) / R}
    if split:
        parts.update(zip(("K_p", "K_v", "K_tau"), np.mean(split_history, axis=0)))
    reference = BENCHMARK_K if wi is None else float(np.interp(wi_measured, BENCHMARK_WI, BENCHMARK_K_WI))
    return {"per_radius": per_radius, "period": period, "fluid": d.n_particles, "solid": sim.walls.n_solid,
            "steps": sim.step, "K": K, "reference": reference, "deviation": K / reference - 1.0,
            "last_change": K / history[-2][0] - 1.0, "Wi": None if wi is None else wi_measured,
            "balance": float(F[:, 0].sum() / (g * d.mass * d.n_particles)), "Re": d.rho0 * U * R / eta,
            "Mach": U / c_s, "seconds": time.monotonic() - t0, "ranks": sim.comm.size,
            "history": [h[0] for h in history], **parts}


def table(results):
    lines = ["R/dy  L/R     Wi   fluid  solid   steps        K  K bench     dev  last change  balance      Re     "
             "Mach       s  ranks"]
    for r in results:
        wi = "   -  " if r["Wi"] is None else f"{r['Wi']:6.3f}"
        lines.append(f"{r['per_radius']:>4} {r['period']:>4g} {wi} {r['fluid']:>7} {r['solid']:>6} {r['steps']:>7} "
                     f"{r['K']:8.3f} {r['reference']:8.2f}"
                     f" {r['deviation']:+7.4f} {r['last_change']:+12.5f} {r['balance']:8.5f} "
                     f"{r['Re']:7.4f} {r['Mach']:8.5f} {r['seconds']:7.1f} {r['ranks']:>6}"
                     + (f"  K_avg {r['K_avg']:8.3f} +- {r['K_std']:6.3f} Wi_avg {r['Wi_avg']:6.3f}" if len(r["history"]) > 8 else "")
                     + (f"  K_p {r['K_p']:8.3f} K_v {r['K_v']:8.3f} K_tau {r['K_tau']:8.3f}" if "K_p" in r else ""))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m parsph cylinder", description=__doc__.split("\n")[0])
    p.add_argument("--per-radius", default="8,16,24", help="lattice spacings per radius (default 8,16,24)")
    p.add_argument("--period", type=float, default=8.0, help="period along x in radii (default 8)")
    p.add_argument("--period-check", type=float, default=16.0, help="the longer period of the images check "
                   "(radii; default 16; 0: none)")
    p.add_argument("--t-end", type=float, default=8.0, help="simulated time (default 8: 5 viscous decay times)")
    p.add_argument("--wi", default="", help="Oldroyd-B runs at these Weissenberg numbers (comma-separated)")
    p.add_argument("--wi-per-radius", type=int, default=16, help="resolution of the Oldroyd-B runs (default 16)")
    p.add_argument("--elasticity", type=float, default=6.0, help="E = lam eta/(rho0 R^2) of the Oldroyd-B runs")
    p.add_argument("--out", default="runs/cylinder", help="folder of cylinder.txt (default runs/cylinder)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="a configuration item after the tool's own (repeatable; e.g. "
                        "polymer.conformation_diffusivity=0)")
    p.add_argument("--t-end-lambda", type=float, default=10.0, help="the Oldroyd-B runs' simulated time in lam "
                   "(default 10)")
    p.add_argument("--background-scale", type=float, default=1.0, help="times the Oldroyd-B background pressure "
                   "K eta U/(2H) (default 1)")
    p.add_argument("--split", action="store_true", help="also the drag's pressure, friction and polymer parts")
    p.add_argument("--samples", type=int, default=8, help="K at this many times of a run (default 8; more: also "
                   "the mean and spread over the last fifth)")
    args = p.parse_args(argv)
    try:
        resolutions = [int(s) for s in args.per_radius.split(",")] if args.per_radius else []
        weissenberg = [float(s) for s in args.wi.split(",")] if args.wi else []
        if (resolutions and min(resolutions) < 6) or args.period < 4 or args.t_end <= 0 or \
                any(not 0 < w <= 1 for w in weissenberg) or args.elasticity <= 0:
            raise ValueError
    except ValueError:
        print("parsph cylinder: error: give --per-radius integers >= 6, --period >= 4, --t-end > 0, --wi in "
              "(0, 1] and --elasticity > 0", file=sys.stderr)
        return 2
    from ..parallel.comm import make_comm
    say = print if make_comm().rank == 0 else (lambda *a, **k: None)
    results = []
    for per_radius in resolutions:
        results.append(run(per_radius, args.period, args.t_end, sets=args.sets, split=args.split))
        say(f"cylinder: {per_radius} per radius done in {results[-1]['seconds']:.1f} s", flush=True)
    images = None
    if args.period_check and resolutions:
        middle = resolutions[len(resolutions) // 2]
        longer = run(middle, args.period_check, args.t_end, sets=args.sets, split=args.split)
        same = next(r for r in results if r["per_radius"] == middle)
        images = same["K"] / longer["K"] - 1.0
        results.append(longer)
    viscoelastic = []
    for wi in weissenberg:
        viscoelastic.append(run(args.wi_per_radius, args.period, args.t_end_lambda, wi, args.elasticity, args.sets,
                                args.background_scale, args.split, args.samples))
        say(f"cylinder: K history {' '.join(f'{k:.2f}' for k in viscoelastic[-1]['history'])}", flush=True)
        say(f"cylinder: Oldroyd-B Wi = {wi:g} done in {viscoelastic[-1]['seconds']:.1f} s", flush=True)
    text = table(results + viscoelastic) + (f"\nbenchmark K = {BENCHMARK_K} (Alves, Pinho & Oliveira 2001, R/H = 0.5, "
                                            "Re -> 0; Oldroyd-B beta = 0.59: K(Wi) interpolated at the measured Wi)")
    if images is not None:
        text += f"\nimages: K at period {args.period:g} R over K at {args.period_check:g} R - 1 = {images:+.4f}"
    ok = not resolutions or abs(results[len(resolutions) - 1]["deviation"]) < 0.02
    ok &= images is None or abs(images) < 0.01
    ok &= all(abs(r["deviation"]) < 0.03 for r in viscoelastic)
    text += (f"\nverdict: {'PASS' if ok else 'FAIL'} (Newtonian: finest resolution within 2 %, images within 1 %; "
             "Oldroyd-B within 3 %)")
    say(text)
    if make_comm().rank == 0:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "cylinder.txt").write_text(text + "\n")
        say(f"cylinder: wrote {out / 'cylinder.txt'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
