#!/usr/bin/env python
"""FENE dumbbells that push on the flow: a shear sweep's steady state against Brownian dynamics.

usage: python tools/fene_feedback.py DIR [--reference FILE ...] [--steady-after 5] [--block-time 5]

DIR is a sweep folder (gdot_<rate>/timeseries.h5), for example the paper's case with FENE b = 50
samples and the control-variate stress (the smooth preset's default for samples):

    python -m parsph sweep --rates 10,5,1 --out runs/fene_cv --set polymer.representation=samples \\
        --set polymer.dumbbells_per_particle=8 --set polymer.spring=fene

For every rate with a 2D reference case at Wi = gdot lambda_H (tools/fene_bd.py: homogeneous shear, no
SPH, an integrator extrapolated to dt -> 0; default references tests/data/fene_bd_*.json, e.g.
fene_bd_reference.json and fene_bd_wi5.json) it prints eta_p/C3, Psi_1/C3 and <Q^2>/C2^2 of the run (block means over
t >= steady-after, blocks of block-time; SE = block scatter), the reference, the deviation and the
pass rule |dev| <= 3 SE + 2 % (SE of run and reference combined), and 3 SE of the run <= 10 % of the
reference (else the row fails as unresolved). Also the steady-state identity of
the dumbbell equation, xy component: <f Q_x Q_y> = gdot_SPH <Q_y Q_y> (from d<QQ>/dt = 0, exact for
any spring law in homogeneous shear), as the ratio of its two sides (pass within 0.5 %), the
variance-reduction factor of tau_xy over the particles (time series stress_variance_ratio, median over
the window) and in time (variance of the raw box mean over that of the one the flow felt), and the
solvent's velocity noise u_rms. Exit status 0 if every checked row passes, 1 otherwise, 2 on bad input.
"""
import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from parsph import analysis  # noqa: E402
from parsph.experiments.analyze import analyse_run, find_runs, read_run_timeseries  # noqa: E402

TOLERANCE = 0.02         # + 3 SE, eta_p, Psi_1, <Q^2>
IDENTITY_TOLERANCE = 0.005
UNRESOLVED = 0.10        # 3 SE above this share of the reference: the row fails as unresolved


def run_values(folder, steady_after, block_time):
    """(record of analyse_run, {quantity: (value, se)} in the reference's units, extra diagnostics)."""
    rec = analyse_run(folder, steady_after=steady_after, block_time=block_time)
    if rec.get("status") not in ("done", "partial") or "eta_p" not in rec:
        return rec, None, None
    C3, C2, dim = rec["C3"], rec["C2"], rec["dim"]
    values = {"eta_p": (rec["eta_p"] / C3, rec["eta_p_se"] / C3),
              "Psi_1": (rec["psi_1"] / C3, rec["psi_1_se"] / C3),
              "Q2": (rec["Q2_ratio"] * dim, rec["Q2_ratio_se"] * dim)}  # Q2_ratio = <Q^2>/(D C2^2)
    ts, _, _ = read_run_timeseries(Path(folder) / "timeseries.h5")
    t = ts["time"]
    fqxqy = -ts["polymer_stress"][:, 0, 1] / rec["C4"]      # isothermal: P_xy = -C4 <f Q_x Q_y>
    rhs = ts["shear_rate_sph"] * ts["QQ_mean"][:, 1, 1]
    m_l, se_l, _ = analysis.block_mean(t, fqxqy, steady_after, block_time)
    m_r, se_r, _ = analysis.block_mean(t, rhs, steady_after, block_time)
    ratio = m_l / m_r
    extra = {"identity": (ratio, abs(ratio) * math.hypot(se_l / m_l, se_r / m_r))}
    window = t >= steady_after
    if "stress_variance_ratio" in ts:  # over the particles (independent noise), median of the window's rows
        vr = ts["stress_variance_ratio"][window]
        finite = vr[np.isfinite(vr)]
        extra["variance_reduction"] = float(np.median(finite)) if len(finite) else math.inf
    if "polymer_stress_raw" in ts:  # in time, of the box means (shared noise: the error that is left)
        raw, used = ts["polymer_stress_raw"][window, 0, 1], ts["polymer_stress"][window, 0, 1]
        extra["variance_reduction_in_time"] = float(np.var(raw) / np.var(used)) if np.var(used) > 0 else math.inf
    extra["u_rms"] = rec.get("u_rms", math.nan)
    extra["shear_rate_sph"] = rec.get("shear_rate_sph", math.nan)
    return rec, values, extra


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folder")
    p.add_argument("--reference", action="append", default=None, help="tools/fene_bd.py output (repeatable)")
    p.add_argument("--steady-after", type=float, default=5.0)
    p.add_argument("--block-time", type=float, default=5.0)
    a = p.parse_args(argv)
    folder = Path(a.folder)
    if not folder.is_dir():
        print(f"error: {folder} is not a folder", file=sys.stderr)
        return 2
    try:  # {Wi: case} of the 2D cases, later files winning
        refs = {float(c["wi"]): c for c in analysis.fene_bd_cases(a.reference) if c["dim"] == 2}
    except ValueError as e:
        print(f"error: cannot read the reference {e}", file=sys.stderr)
        return 2
    runs, _ = find_runs(folder)
    if not runs:
        print(f"error: no gdot_<rate> runs in {folder}", file=sys.stderr)
        return 2
    ok = True
    print(f"{'Wi':>5} {'quantity':>10} {'run':>22} {'BD reference':>22} {'dev':>8} {'allowed':>8}  verdict")
    for run in runs:
        rec, values, extra = run_values(run, a.steady_after, a.block_time)
        wi = rec.get("gdot", math.nan)
        if values is None:
            print(f"{wi:>5g} {'-':>10} {rec.get('status', '?')}: {rec.get('note', '')}")
            ok = False
            continue
        case = refs.get(float(wi))
        for q, (v, se) in values.items():
            if case is None:
                print(f"{wi:>5g} {q:>10} {v:>12.5f} +- {se:<8.5f} {'(no reference)':>22}")
                continue
            r, rse = case[q], case[q + "_se"]
            dev = v / r - 1.0
            allowed = 3.0 * math.hypot(se / r, rse / r) + TOLERANCE
            # a check whose 3 SE exceed 10 % of the reference resolves nothing: it fails as unresolved
            passed = abs(dev) <= allowed and 3.0 * se / abs(r) <= UNRESOLVED
            ok &= passed
            print(f"{wi:>5g} {q:>10} {v:>12.5f} +- {se:<8.5f} {r:>12.5f} +- {rse:<8.5f} {100 * dev:>+7.2f}% "
                  f"{100 * allowed:>7.2f}%  {'PASS' if passed else 'FAIL'}")
        ratio, rse = extra["identity"]
        passed = abs(ratio - 1.0) <= IDENTITY_TOLERANCE
        ok &= passed
        print(f"{wi:>5g} {'identity':>10} {ratio:>12.5f} +- {rse:<8.5f} {'1':>12} {'':>10} {100 * (ratio - 1):>+7.2f}% "
              f"{100 * IDENTITY_TOLERANCE:>7.2f}%  {'PASS' if passed else 'FAIL'}   "
              f"(<f Qx Qy>/(gdot_SPH <Qy^2>); gdot_SPH/gdot = {extra['shear_rate_sph'] / wi:.4f})")
        print(f"{wi:>5g} {'':>10} variance reduction of tau_xy: over particles {extra.get('variance_reduction', math.nan):.3g}, "
              f"in time {extra.get('variance_reduction_in_time', math.nan):.3g}; u_rms {extra['u_rms']:.3g}")
    print("all rows pass" if ok else "some rows FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
