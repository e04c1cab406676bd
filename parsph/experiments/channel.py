#!/usr/bin/env python
"""Newtonian channel flows between walls against their series solutions: docs/validation.md#walls-and-channel-flows.

usage: python -m parsph channel [--case poiseuille|couette|oldroyd_b|all] [--sides 40,80] [--replicas 8]
                               [--out DIR]
       mpiexec -n P python -m parsph channel ...   (the same runs on P ranks)

Start-up from rest of plane Poiseuille flow (a uniform body force g, walls at rest) and of plane Couette
flow (the top wall set moving at U), in the unit channel H = 1 with eta = 0.1 (viscous time
H^2/nu = 10 lambda_H), c_s = 20 (Mach 0.05 at the velocity scale 1: u_max = g H^2/(8 nu) = 1, or U = 1),
the smooth discretisation (Wendland C2, summation density), rc = 4 lattice spacings, side^2 particles.
Reported at t = 0.05, 0.1, 0.2, 0.5 and 1 viscous times (the last is steady to 5e-5):
  * the largest deviation of the row-averaged u_x(y) from theory.channel_startup_profile, over the
    velocity scale (target: 1 %, converging with resolution);
  * no slip: the parabola through the three rows next to each wall, evaluated at the wall, over the
    centre velocity (target 1 %);
  * Poiseuille: the x force on both walls over g times the fluid's mass (momentum balance, target 1 %);
  * Couette: the stress on each wall over eta U/H (target 1 %);
  * particles, steps and wall-clock time.
Oldroyd-B start-up of Poiseuille flow (case oldroyd_b) at E = lam eta/(rho H^2) = 1, beta = eta_s/eta = 0.5,
Re = Wi = 1 (eta_s = eta_p = 0.5, lam = 1, g = 8: u_steady = 1), against Waters & King's solution
(theory.oldroyd_b_channel_startup): the centre-line velocity (the two middle rows) every 0.01 lambda_H to
t = 3, its largest deviation over u_steady (target 2 %), the overshoot's height and time (2 %); with the
conformation tensor at each side, and with K = 8 Hookean samples (sample mean, the background pressure
kept) from --replicas seeds at the first side, where the target is |mean - exact| < 3 SE + 2 %.
Writes DIR/channel.txt (default DIR: runs/channel). Exit status 0 when every target is met, 1 when one
is missed, 2 on bad input.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

H, ETA, C_S, SCALE = 1.0, 0.1, 20.0, 1.0  # height [L0], viscosity, sound speed, velocity scale [v0]
TIMES = (0.05, 0.1, 0.2, 0.5, 1.0)  # in viscous times H^2/nu
TARGET = 0.01


def channel_config(side, case, extra=()):
    """The configuration of `case` ('poiseuille', 'couette'; else extra drives the flow) with side^2 particles."""
    from .. import config
    drive = {"poiseuille": ["body_force.kind=uniform", f"body_force.magnitude={8.0 * ETA * SCALE / H ** 2}"],
             "couette": [f"walls.velocity_top={SCALE}"]}.get(case, [])
    return config.load_discretised(None, [
        f"box.lengths=[{H}, {H}]", f"sph.n_particles={side * side}", "walls.kind=channel",
        "lees_edwards.shear_rate=0.0", "run.progress_seconds=0", "run.t_end=100", "polymer.stress_feedback=false",
        "fluid.input_units=reduced", f"fluid.eta={ETA}", f"fluid.c_s={C_S}", f"sph.cutoff={4.0 / side}",
        f"sph.skin={0.5 / side}", *drive, *extra], "smooth")


def row_profile(sim, side):
    """(y, u): the fluid's mean u_x in each of the side lattice rows, over all ranks (a collective)."""
    st = sim.state
    n = st.n_owned
    rows = np.clip((st.x[:n, 1] / H * side).astype(int), 0, side - 1)
    sums = sim.comm.allreduce_sum(np.concatenate([np.bincount(rows, st.v[:n, 0], side),
                                                  np.bincount(rows, None, side).astype(float)]))
    return (np.arange(side) + 0.5) * H / side, sums[:side] / sums[side:]


OB = {"eta_s": 0.5, "eta_p": 0.5, "C2": 0.1, "g": 8.0, "t_end": 3.0, "every": 0.01}


def oldroyd_b_config(side, samples=0, seed=1):
    ob = OB
    extra = ["polymer.stress_feedback=true", f"fluid.eta={ob['eta_s']}", f"polymer.C2={ob['C2']}",
             f"polymer.C4={ob['eta_p'] / ob['C2'] ** 2}", "body_force.kind=uniform", f"body_force.magnitude={ob['g']}",
             f"run.seed={seed}"]
    if samples:
        extra += ["polymer.representation=samples", f"polymer.dumbbells_per_particle={samples}"]
    return channel_config(side, "oldroyd_b", extra)


def centre_line(side, samples=0, seed=1):
    """(t, u_centre(t), exact(t), seconds): one Oldroyd-B start-up."""
    from .. import theory
    from ..simulation import Simulation
    sim = Simulation(oldroyd_b_config(side, samples, seed), log=lambda *a: None)
    ob = OB
    t0 = time.monotonic()
    times, measured, exact = [], [], []
    middle = slice(side // 2 - 1, side // 2 + 1)
    for k in range(1, int(round(ob["t_end"] / ob["every"])) + 1):
        sim.advance(int(round(k * ob["every"] / sim.dt)) - sim.step)
        y, u = row_profile(sim, side)
        times.append(sim.time)
        measured.append(u[middle].mean())
        exact.append(theory.oldroyd_b_channel_startup(y[middle], sim.time, H, sim.d.rho0, ob["eta_s"], ob["eta_p"],
                                                      1.0, ob["g"])[0].mean())
    return np.array(times), np.array(measured), np.array(exact), time.monotonic() - t0, sim


def peak(t, u):
    """(time, value) of the maximum of u(t): the vertex of the parabola through the largest sample and its
    neighbours."""
    i = int(np.argmax(u))
    a, b, c = np.polyfit(t[i - 1:i + 2], u[i - 1:i + 2], 2)
    return -b / (2 * a), c - b * b / (4 * a)


def run_oldroyd_b(side, samples=0, replicas=1):
    """The Oldroyd-B case at one side: conformation tensor (samples 0) or K samples from `replicas` seeds."""
    ob = OB
    u_steady = ob["g"] * H * H / (8.0 * (ob["eta_s"] + ob["eta_p"]))
    curves, seconds = [], 0.0
    for seed in range(1, replicas + 1):
        t, u, exact, s, sim = centre_line(side, samples, seed)
        curves.append(u)
        seconds += s
    curves = np.array(curves)
    mean = curves.mean(axis=0)
    se = curves.std(axis=0, ddof=1) / np.sqrt(replicas) if replicas > 1 else np.zeros_like(mean)
    (tp, up), (te, ue) = peak(t, mean), peak(t, exact)
    return {"case": "oldroyd_b" + (f" K={samples}" if samples else ""), "side": side,
            "particles": sim.d.n_particles, "steps": sim.step, "replicas": replicas,
            "deviation": float(np.max(np.abs(mean - exact)) / u_steady),
            "beyond_3se": float(np.max(np.abs(mean - exact) - 3.0 * se) / u_steady),
            "se_max": float(np.max(se) / u_steady),
            "peak": (tp, up / u_steady), "peak_exact": (te, ue / u_steady), "seconds": seconds, "ranks": sim.comm.size}


def run_case(case, side, log=print):
    """One resolution of one case; returns a dict of the measured numbers."""
    from .. import theory
    from ..simulation import Simulation
    sim = Simulation(channel_config(side, case), log=lambda *a: None)
    d = sim.d
    nu = d.eta / d.rho0
    g = 8.0 * ETA * SCALE / H ** 2 if case == "poiseuille" else 0.0
    u_top = SCALE if case == "couette" else 0.0
    t0 = time.monotonic()
    errors = []
    for t in TIMES:
        sim.advance(int(round(t * H * H / nu / d.dt)) - sim.step)
        y, u = row_profile(sim, side)
        exact = theory.channel_startup_profile(y, sim.time, H, nu, g=g, u_top=u_top)
        errors.append(float(np.max(np.abs(u - exact)) / SCALE))
    centre = u[side // 2]
    slips = []
    for rows, wall, speed in ((slice(0, 3), 0.0, 0.0), (slice(-3, None), H, u_top)):
        slips.append(abs(float(np.polyval(np.polyfit(y[rows], u[rows], 2), wall)) - speed) / abs(centre))
    forces, _ = sim.rates.wall_forces()
    out = {"case": case, "side": side, "particles": d.n_particles, "steps": sim.step, "errors": errors,
           "slip": max(slips), "seconds": time.monotonic() - t0, "ranks": sim.comm.size}
    if case == "poiseuille":
        out["balance"] = float(forces[:, 0].sum() / (g * d.mass * d.n_particles))
    else:
        want = np.array(theory.channel_wall_shear_stress(d.eta, H, u_top=u_top))
        out["wall_stress"] = (forces[:, 0] / np.asarray(sim.walls.wetted) / want).tolist()
    return out


def verdict(r):
    """Whether run r meets every target."""
    if r["case"].startswith("oldroyd_b"):
        height, when = r["peak"][1] / r["peak_exact"][1] - 1.0, r["peak"][0] / r["peak_exact"][0] - 1.0
        close = r["beyond_3se"] < 0.02 if r["replicas"] > 1 else r["deviation"] < 0.02
        return close and abs(height) < 0.02 + 3 * r["se_max"] and abs(when) < 0.02
    ok = max(r["errors"]) < TARGET and r["slip"] < TARGET
    if "balance" in r:
        ok &= abs(r["balance"] - 1.0) < TARGET
    if "wall_stress" in r:
        ok &= all(abs(s - 1.0) < TARGET for s in r["wall_stress"])
    return ok


def oldroyd_b_table(results):
    lines = ["case            side  particles  steps  replicas  max|u_c - exact|/u_s  beyond 3 SE   peak t (exact)"
             "    peak u/u_s (exact)       s  verdict"]
    for r in results:
        lines.append(f"{r['case']:<14} {r['side']:>5} {r['particles']:>10} {r['steps']:>6} {r['replicas']:>9}  "
                     f"{r['deviation']:>20.4f}  {r['beyond_3se'] if r['replicas'] > 1 else float('nan'):>11.4f}   "
                     f"{r['peak'][0]:.4f} ({r['peak_exact'][0]:.4f})   {r['peak'][1]:.4f} ({r['peak_exact'][1]:.4f})"
                     f"  {r['seconds']:7.1f}  {'PASS' if verdict(r) else 'FAIL'}")
    return "\n".join(lines)


def table(results):
    head = ("case        side  particles   steps  " + "  ".join(f"t={t:<4g}" for t in TIMES)
            + "   slip   balance/stress       s  ranks  verdict")
    lines = [head, "            (max |u - u_series| / velocity scale at t in H^2/nu; slip: |u_wall - U| / u_centre)"]
    for r in results:
        extra = (f"{r['balance']:.4f}" if "balance" in r else
                 " ".join(f"{s:.4f}" for s in r["wall_stress"]))
        lines.append(f"{r['case']:<10} {r['side']:>5} {r['particles']:>10} {r['steps']:>7}  "
                     + "  ".join(f"{e:6.4f}" for e in r["errors"])
                     + f"  {r['slip']:.4f}  {extra:<15} {r['seconds']:7.1f}  {r['ranks']:>5}  "
                     + ("PASS" if verdict(r) else "FAIL"))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m parsph channel", description=__doc__.split("\n")[0])
    p.add_argument("--case", default="all", choices=("poiseuille", "couette", "oldroyd_b", "all"))
    p.add_argument("--replicas", type=int, default=8, help="seeds of the K = 8 samples run (default 8; 0: none)")
    p.add_argument("--sides", default="40,80", help="particles per side, comma-separated (default 40,80)")
    p.add_argument("--out", default="runs/channel", help="folder of channel.txt (default runs/channel)")
    args = p.parse_args(argv)
    try:
        sides = [int(s) for s in args.sides.split(",")]
        if not sides or min(sides) < 12:
            raise ValueError
    except ValueError:
        print(f"parsph channel: error: --sides {args.sides!r}: give integers >= 12, e.g. 20,40,80", file=sys.stderr)
        return 2
    cases = ("poiseuille", "couette", "oldroyd_b") if args.case == "all" else (args.case,)
    if args.replicas < 0 or args.replicas == 1:
        print(f"parsph channel: error: --replicas {args.replicas}: give 0 or at least 2 (the SE needs two)",
              file=sys.stderr)
        return 2
    from ..parallel.comm import make_comm
    rank = make_comm().rank
    say = print if rank == 0 else (lambda *a, **k: None)
    results, viscoelastic = [], []
    for case in cases:
        for side in sides:
            if case == "oldroyd_b":
                viscoelastic.append(run_oldroyd_b(side))
            else:
                results.append(run_case(case, side))
            say(f"channel: {case} {side}^2 done", flush=True)
        if case == "oldroyd_b" and args.replicas:
            viscoelastic.append(run_oldroyd_b(sides[0], samples=8, replicas=args.replicas))
            say(f"channel: oldroyd_b K = 8 {sides[0]}^2, {args.replicas} replicas done", flush=True)
    text = "\n\n".join(part for part in (table(results) if results else "",
                                         oldroyd_b_table(viscoelastic) if viscoelastic else "") if part)
    say(text)
    if rank == 0:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "channel.txt").write_text(text + "\n")
        say(f"channel: wrote {out / 'channel.txt'}")
    return 0 if all(verdict(r) for r in results + viscoelastic) else 1


if __name__ == "__main__":
    sys.exit(main())
