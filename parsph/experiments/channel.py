#!/usr/bin/env python
"""Newtonian channel flows between walls against their series solutions: docs/validation.md#walls-and-channel-flows.

usage: python -m parsph channel [--case poiseuille|couette|all] [--sides 40,80] [--out DIR]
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
    """The configuration of `case` ('poiseuille' or 'couette') with side^2 particles."""
    from .. import config
    drive = (["body_force.kind=uniform", f"body_force.magnitude={8.0 * ETA * SCALE / H ** 2}"]
             if case == "poiseuille" else [f"walls.velocity_top={SCALE}"])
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
    forces = sim.rates.wall_forces()
    out = {"case": case, "side": side, "particles": d.n_particles, "steps": sim.step, "errors": errors,
           "slip": max(slips), "seconds": time.monotonic() - t0, "ranks": sim.comm.size}
    if case == "poiseuille":
        out["balance"] = float(forces[:, 0].sum() / (g * d.mass * d.n_particles))
    else:
        want = np.array(theory.channel_wall_shear_stress(d.eta, H, u_top=u_top))
        out["wall_stress"] = (forces[:, 0] / sim.walls.area / want).tolist()
    return out


def verdict(r):
    """Whether run r meets every target."""
    ok = max(r["errors"]) < TARGET and r["slip"] < TARGET
    if "balance" in r:
        ok &= abs(r["balance"] - 1.0) < TARGET
    if "wall_stress" in r:
        ok &= all(abs(s - 1.0) < TARGET for s in r["wall_stress"])
    return ok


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
    p.add_argument("--case", default="all", choices=("poiseuille", "couette", "all"))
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
    cases = ("poiseuille", "couette") if args.case == "all" else (args.case,)
    from ..parallel.comm import make_comm
    rank = make_comm().rank
    say = print if rank == 0 else (lambda *a, **k: None)
    results = []
    for case in cases:
        for side in sides:
            results.append(run_case(case, side))
            say(f"channel: {case} {side}^2 done in {results[-1]['seconds']:.1f} s", flush=True)
    text = table(results)
    say(text)
    if rank == 0:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "channel.txt").write_text(text + "\n")
        say(f"channel: wrote {out / 'channel.txt'}")
    return 0 if all(verdict(r) for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
