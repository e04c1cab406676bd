#!/usr/bin/env python
"""Figures of one run folder against theory where one applies.

usage: python -m parsph plot DIR [--out DIR2]

Reads DIR with parsph.open_run (also while the run goes on) and writes into DIR2 (default DIR/figures):
  stress.png      the polymer shear stress -tau_xy and first normal stress difference N1 against time;
  q2.png          <Q^2>/<Q^2>_eq against time;
  energy.png      the kinetic energy (lab frame and peculiar) against time;
  shear_rate.png  the SPH shear rate the dumbbells see against the imposed one;
  profile.png     (runs with a body force or walls, and a snapshot) u_x(y) of the last snapshot, against the
                  Newtonian solution at its time where it applies (python -m parsph profile).
Theory: Hookean dumbbells (polymer.spring = 'hookean' samples, or the Oldroyd-B conformation tensor)
under any shear protocol (steady start-up, cessation, step strain, oscillatory) from theory.hookean_moments
started at equilibrium at t = 0: the shear stress -P_xy = C4 A_xy (exact for the box mean in any
velocity profile, A_xy being linear in the shear rate); N1 = C4 (A_xx - A_yy) and <Q^2> = tr A for
steady shear and step strain only (cessation and oscillatory shear leave the profile non-linear, and
these are not linear in the shear rate: measured, at strain 0.5 and omega = 6 the box's <Q^2> is 8 times
its equilibrium, the homogeneous theory's ~1.2). Other laws in steady shear: their steady values (the
run summary's theory) as horizontal lines. FENE sample springs in steady shear: the repository's stored
Brownian-dynamics steady values (tests/data/fene_bd_*.json, tools/fene_bd.py) where a case has the run's
D, b and Wi. Runs with walls or a body force get no stress theory.
Exit status 0; 2 on bad input (not a run folder, no time series rows yet).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def stress_theory(run, t):
    """(label, -tau_xy(t), N1(t), Q2(t)/Q2_eq or None) of the run's polymer in homogeneous shear, or None."""
    from .. import analysis, theory
    from ..config.resolve import shear_protocol
    from ..models.constitutive import summary_theory
    cfg, p = run.config, run.parameters
    po = cfg["polymer"]
    if cfg["walls"]["kind"] != "none" or cfg["walls"]["cylinders"] or cfg["body_force"]["kind"] != "none":
        return None
    dim, C2, C4 = int(p["dim"]), float(p["C2"]), float(p["C4"])
    protocol = shear_protocol(cfg)
    hookean = (po["representation"] == "samples" and po["spring"] == "hookean") or \
        (po["representation"] == "conformation" and po["constitutive"] == "oldroyd_b")
    if hookean:
        A = theory.hookean_moments(t, protocol, dim, C2)
        # the box mean of A_xy is linear in the local shear rate, so it follows the imposed mean rate in any
        # profile; N1 and <Q^2> are not, and cessation and oscillatory shear leave the profile non-linear
        # (the walls' motion diffuses in over sqrt(nu t) or sqrt(2 nu/omega)): theirs only for steady and step
        homogeneous = protocol.kind in ("steady", "step")
        return ("Hookean theory", C4 * A[:, 0, 1], C4 * (A[:, 0, 0] - A[:, 1, 1]) if homogeneous else None,
                np.trace(A, axis1=1, axis2=2) / (dim * C2 * C2) if homogeneous else None)
    if po["representation"] == "samples" and po["spring"] == "fene" and protocol.kind == "steady":
        case = analysis.fene_reference(dim, float(po["fene_b"]), protocol.shear_rate)
        if case is None:
            return None
        C3, rate, ones = C4 * C2 * C2, protocol.shear_rate, np.ones_like(t)
        q2_eq = dim * float(po["fene_b"]) / (float(po["fene_b"]) + dim + 2)  # in C2^2
        return (f"Brownian dynamics, b = {po['fene_b']:g}", case["eta_p"] * C3 * rate * ones,
                case["Psi_1"] * C3 * rate * rate * ones, case["Q2"] / q2_eq * ones)
    if po["representation"] == "conformation" and protocol.kind == "steady" and protocol.shear_rate > 0:
        th = summary_theory(cfg, dim, protocol.shear_rate, C2, C4)
        ones = np.ones_like(t)
        return (f"{po['constitutive']} steady", -th["tau_xy"] * ones, th["N1"] * ones, th["Q2_ratio"] * ones)
    return None


def _labelled_save(fig, path, plt):
    """Save fig to path; returns (path, [(x label, y label, number of lines) per axes])."""
    from .analyze import _save
    axes = [(ax.get_xlabel(), ax.get_ylabel(), len(ax.get_lines())) for ax in fig.get_axes()]
    return _save(fig, path, plt), axes


def _against_time(plt, path, t, curves, ylabel, title):
    """One figure of curves [(values, matplotlib style, label), ...] against t; saved by _labelled_save."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for values, style, label in curves:
        ax.plot(t, values, style, lw=1 if style else None, label=label)
    ax.set_xlabel("t [lambda_H]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _labelled_save(fig, path, plt)


def figures(run, out):
    """Write the figures of `run` into folder `out`; returns [(path, axes labels and line counts)]."""
    from .analyze import _plt
    plt = _plt()
    ts, p = run.timeseries, run.parameters
    t = ts["time"]
    dim, C2 = int(p["dim"]), float(p["C2"])
    P = ts["polymer_stress"]
    th = stress_theory(run, t)
    # polymer_stress is a pressure tensor: the shear stress is -P_xy, N1 = P_yy - P_xx
    stress = [(-P[:, 0, 1], "", "shear stress -P_xy (parsph)"), (P[:, 1, 1] - P[:, 0, 0], "", "N1 = P_yy - P_xx (parsph)")]
    q2 = [(ts["Q2_mean"] / (dim * C2 * C2), "", "parsph")]
    if th is not None:
        stress.append((th[1], "k--", f"-P_xy ({th[0]})"))
        if th[2] is not None:
            stress.append((th[2], "k:", f"N1 ({th[0]})"))
        if th[3] is not None:
            q2.append((th[3], "k--", th[0]))
    paths = [
        _against_time(plt, out / "stress.png", t, stress, f"stress [{ts.units['polymer_stress']}]", "polymer stress"),
        _against_time(plt, out / "q2.png", t, q2, "<Q^2> / <Q^2>_eq [1]", "dumbbell extension"),
        _against_time(plt, out / "energy.png", t, [(ts["kinetic_energy"], "", "lab frame"),
                                                   (ts["kinetic_energy_peculiar"], "", "peculiar (imposed shear taken out)")],
                      f"kinetic energy [{ts.units['kinetic_energy']}]", "kinetic energy"),
        _against_time(plt, out / "shear_rate.png", t, [(ts["shear_rate_sph"], "", "SPH shear rate seen by Q"),
                                                       (ts["shear_rate"], "k--", "imposed")],
                      "shear rate [1/lambda_H]", "shear rate"),
    ]
    cfg = run.config
    if (cfg["body_force"]["kind"] != "none" or cfg["walls"]["kind"] != "none") and run.snapshots:
        paths.append(velocity_profile(run, out, plt))
    return paths


def velocity_profile(run, out, plt):
    """u_x(y) of the last snapshot (fluid rows) binned per lattice row, against the Newtonian solution at
    its time where one applies (the channel's start-up solutions of python -m parsph profile, or a
    periodic body force from rest)."""
    from .. import config, theory
    from .profile import binned, theory_profiles
    cfg = run.config
    d = config.resolve(config.load(run.folder / "config.resolved.toml"))
    snap = run.snapshot()
    fluid = snap["body"] < 0 if "body" in snap else np.ones(len(snap["id"]), bool)
    Ly = d.lengths[1]
    y, u = binned(snap["r"][fluid, 1], snap["v"][fluid, 0], d.lattice[1], Ly)
    bf = cfg["body_force"]
    exact, label = None, None
    if d.walls == "channel":  # the channel solutions of python -m parsph profile
        exact, _, label = theory_profiles(cfg, d, y, snap.time)
    elif not d.cylinders and bf["kind"] != "uniform" and (not cfg["polymer"]["stress_feedback"] or d.C4 == 0.0):
        exact = theory.newtonian_body_force_profile(bf["kind"], bf["magnitude"], d.eta / d.rho0, Ly, y, t=snap.time)
        label = "Newtonian start-up"
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(u, y, "o", ms=3, label="parsph")
    if exact is not None:
        ax.plot(exact, y, "k-", lw=1, label=label)
    ax.set_xlabel("u_x [v0]")
    ax.set_ylabel("y [L0]")
    ax.set_title(f"velocity profile, t = {snap.time:.4g}")
    ax.legend(fontsize=8)
    return _labelled_save(fig, out / "profile.png", plt)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m parsph plot", description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", help="a run folder")
    ap.add_argument("--out", help="folder for the PNGs (default RUN_DIR/figures)")
    args = ap.parse_args(argv)
    from .. import open_run
    from ..io.reader import RunFolderError
    try:
        run = open_run(args.run_dir)
        if len(run.timeseries["time"]) < 2:
            raise RunFolderError(f"{args.run_dir}: fewer than two time-series rows yet")
    except (RunFolderError, OSError, KeyError) as e:
        print(f"python -m parsph plot: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(args.run_dir) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    for path, _ in figures(run, out):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
