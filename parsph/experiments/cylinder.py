#!/usr/bin/env python
"""Newtonian flow past a confined cylinder against the benchmark: docs/validation.md#flow-past-a-confined-cylinder.

usage: python -m parsph cylinder [--per-radius 8,16,24] [--period 8] [--period-check 16] [--t-end 8]
                                [--out DIR]
       mpiexec -n P python -m parsph cylinder ...   (the same runs on P ranks)

A cylinder of radius R = 1 centred between plane walls 2H = 4R apart (blockage R/H = 0.5), periodic
along x with period L = --period radii, the fluid driven from rest by a uniform body force g = 0.1
(eta = rho0 = 1: Re = rho0 U R/eta ~ 0.016), c_s = 10 (Mach ~ 0.002), the smooth discretisation with the
pressure zero on the initial lattice (fluid.pressure_offset = c_s^2 times the lattice's summation
density: the SPH pressure force on a body carries a zeroth-order error proportional to the mean
pressure, measured d K / d P0 ~ 1.3 per rho0 v0^2 at 8 particles per radius), rc = 4 spacings.
The drag coefficient of the benchmark's pressure-driven flow (Alves, Pinho & Oliveira, J. Non-Newtonian
Fluid Mech. 97, 207, 2001: K = 132.36 for R/H = 0.5, Re -> 0) is
    K = (F_x + rho0 g V_cylinder) / (eta U),
F_x the fluid's x force on the cylinder per unit depth, U the mean velocity (flow rate / 2H), and
rho0 g V the force of the mean pressure gradient on the cylinder that the body force stands for
(p' = p - rho0 g x turns this flow into the pressure-driven one). Reported per resolution: K, its
deviation (target 2 %, converging), the momentum balance (walls and cylinder against g times the
fluid's mass), Re, Mach, particles, steps, seconds; and K at the period --period-check radii at the
middle resolution (the images' effect, target < 1 %). Writes DIR/cylinder.txt (default runs/cylinder).
Exit status 0 when the finest resolution meets 2 % and the images 1 %, 1 otherwise, 2 on bad input.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

BENCHMARK_K = 132.36  # Alves, Pinho & Oliveira (2001), Newtonian, R/H = 0.5, Re -> 0
R, ETA, G, C_S = 1.0, 1.0, 0.1, 10.0


def cylinder_config(per_radius, period, t_end, extra=()):
    """The confined cylinder with per_radius lattice spacings per radius and period x radii."""
    from .. import config
    Lx, Ly = period * R, 4.0 * R
    n = int(round(Lx * per_radius)) * int(round(Ly * per_radius))
    return config.load_discretised(None, [
        f"box.lengths=[{Lx}, {Ly}]", f"sph.n_particles={n}", "walls.kind=channel", f"walls.cylinders=[{Lx / 2}, {Ly / 2}, {R}]",
        "lees_edwards.shear_rate=0.0", "run.progress_seconds=0", f"run.t_end={t_end}", "polymer.stress_feedback=false",
        "fluid.input_units=reduced", f"fluid.eta={ETA}", f"fluid.c_s={C_S}", f"sph.cutoff={4.0 / per_radius}",
        f"sph.skin={0.5 / per_radius}", "body_force.kind=uniform", f"body_force.magnitude={G}", *extra], "smooth")


def lattice_density(per_radius, period, t_end):
    """The fluid's summation density on the initial lattice (the median over the particles: the bulk)."""
    from ..simulation import Simulation
    sim = Simulation(cylinder_config(per_radius, period, t_end), log=lambda *a: None)
    sim.start()
    st = sim.state
    local = st.rho[:st.n_owned]
    values = sim.comm.gather(local)
    median = float(np.median(np.concatenate(values))) if sim.comm.rank == 0 else None
    return sim.comm.bcast(median)


def run(per_radius, period, t_end):
    """One run; returns a dict of the measured numbers."""
    from ..simulation import Simulation
    rho_lattice = lattice_density(per_radius, period, t_end)
    cfg = cylinder_config(per_radius, period, t_end, [f"fluid.pressure_offset={C_S ** 2 * rho_lattice!r}"])
    sim = Simulation(cfg, log=lambda *a: None)
    d = sim.d
    t0 = time.monotonic()
    history = []
    for k in range(1, 9):  # K at 8 times: its last change says how steady the end is
        sim.advance(int(round(k * t_end / 8 / d.dt)) - sim.step)
        st = sim.state
        n = st.n_owned
        U = sim.comm.allreduce_sum(np.array([d.mass * st.v[:n, 0].sum()]))[0] / (d.rho0 * d.volume)
        F = sim.rates.wall_forces()
        V_cylinder = d.volume - d.n_particles * d.mass / d.rho0
        history.append(((F[2, 0] + d.rho0 * G * V_cylinder) / (ETA * U), U, F))
    K, U, F = history[-1]
    return {"per_radius": per_radius, "period": period, "fluid": d.n_particles, "solid": sim.walls.n_solid,
            "steps": sim.step, "K": K, "deviation": K / BENCHMARK_K - 1.0, "last_change": K / history[-2][0] - 1.0,
            "balance": float(F[:, 0].sum() / (G * d.mass * d.n_particles)), "Re": d.rho0 * U * R / ETA,
            "Mach": U / C_S, "seconds": time.monotonic() - t0, "ranks": sim.comm.size}


def table(results):
    lines = ["R/dy  L/R   fluid  solid   steps        K     dev  last change  balance      Re     Mach       s  ranks"]
    for r in results:
        lines.append(f"{r['per_radius']:>4} {r['period']:>4g} {r['fluid']:>7} {r['solid']:>6} {r['steps']:>7} "
                     f"{r['K']:8.3f} {r['deviation']:+7.4f} {r['last_change']:+12.5f} {r['balance']:8.5f} "
                     f"{r['Re']:7.4f} {r['Mach']:8.5f} {r['seconds']:7.1f} {r['ranks']:>6}")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m parsph cylinder", description=__doc__.split("\n")[0])
    p.add_argument("--per-radius", default="8,16,24", help="lattice spacings per radius (default 8,16,24)")
    p.add_argument("--period", type=float, default=8.0, help="period along x in radii (default 8)")
    p.add_argument("--period-check", type=float, default=16.0, help="the longer period of the images check "
                   "(radii; default 16; 0: none)")
    p.add_argument("--t-end", type=float, default=8.0, help="simulated time (default 8: 5 viscous decay times)")
    p.add_argument("--out", default="runs/cylinder", help="folder of cylinder.txt (default runs/cylinder)")
    args = p.parse_args(argv)
    try:
        resolutions = [int(s) for s in args.per_radius.split(",")]
        if not resolutions or min(resolutions) < 6 or args.period < 4 or args.t_end <= 0:
            raise ValueError
    except ValueError:
        print("parsph cylinder: error: give --per-radius integers >= 6, --period >= 4 and --t-end > 0",
              file=sys.stderr)
        return 2
    from ..parallel.comm import make_comm
    say = print if make_comm().rank == 0 else (lambda *a, **k: None)
    results = []
    for per_radius in resolutions:
        results.append(run(per_radius, args.period, args.t_end))
        say(f"cylinder: {per_radius} per radius done in {results[-1]['seconds']:.1f} s", flush=True)
    images = None
    if args.period_check:
        middle = resolutions[len(resolutions) // 2]
        longer = run(middle, args.period_check, args.t_end)
        same = next(r for r in results if r["per_radius"] == middle)
        images = same["K"] / longer["K"] - 1.0
        results.append(longer)
    text = table(results) + f"\nbenchmark K = {BENCHMARK_K} (Alves, Pinho & Oliveira 2001, R/H = 0.5, Re -> 0)"
    if images is not None:
        text += f"\nimages: K at period {args.period:g} R over K at {args.period_check:g} R - 1 = {images:+.4f}"
    finest = results[len(resolutions) - 1]
    ok = abs(finest["deviation"]) < 0.02 and (images is None or abs(images) < 0.01)
    text += f"\nverdict: {'PASS' if ok else 'FAIL'} (finest resolution within 2 %" + (", images within 1 %)" if images is not None else ")")
    say(text)
    if make_comm().rank == 0:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "cylinder.txt").write_text(text + "\n")
        say(f"cylinder: wrote {out / 'cylinder.txt'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
