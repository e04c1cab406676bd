#!/usr/bin/env python
"""Velocity and polymer shear-stress profiles across y from a run's snapshots, against theory where one applies.

usage: python -m parsph profile DIR [--snapshot FILE] [--bins N] [--out DIR2]

DIR is a run folder (python -m parsph run --out DIR, with output.snapshot_every or
output.snapshot_times). For the last snapshot (or FILE) the fluid particles' u_x and, for Hookean
dumbbells (conformation tensor or samples), the polymer shear stress tau_xy = C4 <Q_x Q_y> are
averaged in N bins across y (default: one per lattice row). Between channel walls the profiles are
set against their solutions at the snapshot's time, started from rest:
  * Newtonian (polymer.stress_feedback = false, or C4 = 0): theory.channel_startup_profile with the
    body force and the wall speeds (start-up of Poiseuille and/or Couette flow);
  * Oldroyd-B (Hookean, feedback, walls at rest, uniform body force): theory.oldroyd_b_channel_startup
    (Waters & King), u_x and tau_xy.
Writes DIR2/profile.txt (default DIR2 = DIR): y, u_x, u_x theory, tau_xy, tau_xy theory per bin,
with the largest deviation over the largest |theory| in the header, and DIR2/profile.png.
Exit status 0, 2 on bad input (no run folder, no snapshot).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def binned(y, values, bins, height):
    """Per bin of [0, height): (centres, means) of values (NaN in an empty bin)."""
    k = np.clip((y / height * bins).astype(int), 0, bins - 1)
    count = np.bincount(k, None, bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(k, values, bins) / count
    return (np.arange(bins) + 0.5) * height / bins, mean


def theory_profiles(cfg, d, y, t):
    """(u_x, tau_xy or None, what) of the channel solutions at time t, or (None, None, reason)."""
    from .. import theory
    w, bf, po = cfg["walls"], cfg["body_force"], cfg["polymer"]
    if d.walls != "channel" or d.cylinders:
        return None, None, "no theory: not a plain channel"
    g = bf["magnitude"] if bf["kind"] == "uniform" else 0.0
    if bf["kind"] not in ("none", "uniform"):
        return None, None, f"no theory for body_force.kind = {bf['kind']!r}"
    H, nu = d.lengths[1], d.eta / d.rho0
    passive = not po["stress_feedback"] or d.C4 == 0.0
    if passive:
        u = theory.channel_startup_profile(y, t, H, nu, g=g, u_bottom=w["velocity_bottom"], u_top=w["velocity_top"])
        return u, None, "Newtonian start-up series (theory.channel_startup_profile)"
    hookean = (po["representation"] == "conformation" and po["constitutive"] == "oldroyd_b") or \
        (po["representation"] == "samples" and po["spring"] == "hookean")
    if not hookean or w["velocity_bottom"] or w["velocity_top"]:
        return None, None, "no theory: the Oldroyd-B solution is for Hookean dumbbells and walls at rest"
    u, tau = theory.oldroyd_b_channel_startup(y, t, H, d.rho0, d.eta, d.eta_p, 1.0, g)
    return u, tau, "Oldroyd-B start-up (Waters & King; theory.oldroyd_b_channel_startup)"


def polymer_shear_stress(snap, cfg, d):
    """tau_xy = C4 <Q_x Q_y> per particle for Hookean dumbbells, else None."""
    po = cfg["polymer"]
    if po["representation"] == "conformation" and po["constitutive"] == "oldroyd_b" and "conformation" in snap:
        return d.C4 * snap["conformation"][:, 0, 1]
    if po["representation"] == "samples" and po["spring"] == "hookean":
        Q = snap["Q"].reshape(len(snap["id"]), -1, d.dim)
        return d.C4 * np.mean(Q[:, :, 0] * Q[:, :, 1], axis=1)
    return None


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m parsph profile", description=__doc__.split("\n")[0])
    p.add_argument("run", help="run folder")
    p.add_argument("--snapshot", default=None, help="snapshot file (default: the run's last)")
    p.add_argument("--bins", type=int, default=0, help="bins across y (default: one per lattice row)")
    p.add_argument("--out", default=None, help="folder of profile.txt and profile.png (default: the run folder)")
    args = p.parse_args(argv)
    from .. import config
    from ..errors import ParsphError
    from ..io.snapshot import read_snapshot
    run = Path(args.run)
    cfg_path = run / "config.resolved.toml"
    snaps = sorted((run / "snapshots").glob("snap_*.h5"))
    path = Path(args.snapshot) if args.snapshot else (snaps[-1] if snaps else None)
    if not cfg_path.is_file() or path is None or not path.is_file():
        print(f"parsph profile: error: {run} is not a run folder with a snapshot (it needs config.resolved.toml "
              "and snapshots/snap_*.h5: set output.snapshot_every or output.snapshot_times)", file=sys.stderr)
        return 2
    if args.bins < 0:
        print(f"parsph profile: error: --bins {args.bins}: give a positive number, or 0 (one per lattice row)",
              file=sys.stderr)
        return 2
    try:
        cfg = config.load(cfg_path)
        d = config.resolve(cfg)
        snap = read_snapshot(path)
    except ParsphError as e:
        print(f"parsph profile: error: {e}", file=sys.stderr)
        return 2
    if "body" in snap:  # the fluid's rows only (the solid particles follow them)
        fluid = snap["body"] < 0
        snap = {k: (v[fluid] if k != "attrs" else v) for k, v in snap.items()}
    t = float(snap["attrs"]["time"])
    H = d.lengths[1]
    bins = args.bins or d.lattice[1]
    y, u = binned(snap["r"][:, 1], snap["v"][:, 0], bins, H)
    tau_p = polymer_shear_stress(snap, cfg, d)
    tau = binned(snap["r"][:, 1], tau_p, bins, H)[1] if tau_p is not None else np.full(bins, np.nan)
    u_th, tau_th, what = theory_profiles(cfg, d, y, t)
    lines = [f"# profiles across y of {path.name} (t = {t:.6g} lambda_H), {bins} bins; theory: {what}"]
    if u_th is not None:
        lines.append(f"# max |u_x - theory| / max |theory| = {np.nanmax(np.abs(u - u_th)) / np.max(np.abs(u_th)):.4g}")
    if tau_th is not None:
        lines.append(f"# max |tau_xy - theory| / max |theory| = "
                     f"{np.nanmax(np.abs(tau - tau_th)) / np.max(np.abs(tau_th)):.4g}")
    lines.append("# y [L0]  u_x [v0]  u_x theory  tau_xy [rho0 v0^2]  tau_xy theory")
    none = np.full(bins, np.nan)
    for row in zip(y, u, u_th if u_th is not None else none, tau, tau_th if tau_th is not None else none):
        lines.append("  ".join(f"{v: .6e}" for v in row))
    out = Path(args.out) if args.out else run
    out.mkdir(parents=True, exist_ok=True)
    (out / "profile.txt").write_text("\n".join(lines) + "\n")
    figure(out / "profile.png", y, u, u_th, tau, tau_th, t)
    print("\n".join(lines[:3]))
    print(f"profile: wrote {out / 'profile.txt'} and {out / 'profile.png'}")
    return 0


def figure(path, y, u, u_th, tau, tau_th, t):
    from .analyze import _plt, _save
    plt = _plt()
    panels = 2 if np.any(np.isfinite(tau)) else 1
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4), squeeze=False)
    ax = axes[0, 0]
    ax.plot(u, y, "o", ms=3, label="parsph")
    if u_th is not None:
        ax.plot(u_th, y, "-", label="theory")
    ax.set_xlabel("u_x [v0]")
    ax.set_ylabel("y [L0]")
    ax.set_title(f"t = {t:.4g}")
    ax.legend()
    if panels == 2:
        ax = axes[0, 1]
        ax.plot(tau, y, "o", ms=3, label="parsph")
        if tau_th is not None:
            ax.plot(tau_th, y, "-", label="theory")
        ax.set_xlabel("tau_xy [rho0 v0^2]")
        ax.legend()
    return _save(fig, path, plt)


if __name__ == "__main__":
    sys.exit(main())
