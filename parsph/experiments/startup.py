#!/usr/bin/env python
"""Start-up of shear with replicas: docs/validation.md#start-up-of-shear (Hookean dumbbells, Figs. 6-7 of the paper).

usage: python -m parsph startup [CONFIG] [--replicas 16] [--rate 1.0] [--t-end 5] [--jobs J]
                               [--out DIR] [--set KEY=VALUE ...] [--seed-base 1]
                               [--chi2-spacing 1.0] [--analyze-only] [--dry-run]

Runs R replicas of the start-up from equilibrium (run.seed = seed_base + k, k = 0..R-1) as
subprocesses into DIR/rep_<k>/ (default DIR: runs/startup), J at once (default: the
number of cores). Then averages A_xy(t) = <Q_x Q_y> and A_xx(t) = <Q_x^2> over the
replicas, with standard errors SE = std(ddof=1)/sqrt(R) from the replica scatter, and
compares them with parsph.analysis.startup_theory:
    A_xy = gdot C2^2 (1 - e^-t),  A_xx = C2^2 [1 + 2 gdot^2 (1 - (1 + t) e^-t)]
(A_yy = C2^2 is shown for information).

Reported per quantity:
  * chi^2/dof and the fraction of points within 2 SE over every output time t > 0;
    for information only: consecutive output times are strongly correlated (A relaxes
    on ~1 lambda_H), so this chi^2/dof scatters far more than sqrt(2/dof);
  * the verdict statistic: chi^2/dof over output times spaced --chi2-spacing apart
    (default 1 lambda_H, close to independent), divided by (R-1)/(R-3), the mean of a
    squared Student-t with R-1 degrees of freedom (the SE comes from R replicas).
    PASS when chi^2/dof < 1 + 3 sqrt(2/dof) for both A_xy and A_xx.
    (--chi2-spacing 0 uses every output time without the Student factor: the literal
    rule, which a correct solver fails about 1 time in 3.)
Writes DIR/startup.txt and DIR/startup.png. The exit status is 0 whether the comparison
passes or fails (the verdict is printed); 1 when runs failed or nothing could be
analysed, 2 on bad input, 130 when interrupted.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import sweep
FORBIDDEN = {"lees_edwards.shear_rate": "--rate", "run.t_end": "--t-end", "run.seed": "--seed-base"}


# ----------------------------------------------------------------------------- analysis
def read_replicas(directory):
    """Replica folders DIR/rep_* -> (t, {name: array (R, n)}, info, notes)."""
    from . import analyze as asw
    d = Path(directory)
    notes = []
    series, params, cfgs, names = [], [], [], []
    for f in sorted(p for p in d.glob("rep_*") if p.is_dir()):
        path = f / "timeseries.h5"
        if not path.is_file():
            notes.append(f"{f.name}: no timeseries.h5 (skipped)")
            continue
        try:
            ts, par, cfg_text = asw.read_run_timeseries(path)
        except (OSError, KeyError) as e:
            notes.append(f"{f.name}: unreadable ({e}) (skipped)")
            continue
        if len(ts["time"]) < 2:
            notes.append(f"{f.name}: fewer than 2 rows (skipped)")
            continue
        if not (f / "summary.json").is_file():
            notes.append(f"{f.name}: partial (t = {ts['time'][-1]:.4g}; still running or stopped)")
        series.append(ts)
        params.append(par)
        cfgs.append(cfg_text)
        names.append(f.name)
    if not series:
        return None, None, None, notes
    keys = ("shear_rate", "C2", "dim", "dt")
    p0 = params[0]
    for name, p in zip(names[1:], params[1:]):
        for k in keys:
            if not np.isclose(float(p.get(k, np.nan)), float(p0.get(k, np.nan)), rtol=1e-12, equal_nan=True):
                raise ValueError(f"{name}: parameter {k} = {p.get(k)} differs from {names[0]} ({p0.get(k)}): "
                                 f"replicas must differ only in run.seed")
    n = min(len(ts["time"]) for ts in series)
    t = series[0]["time"][:n]
    for name, ts in zip(names, series):
        if not np.allclose(ts["time"][:n], t, rtol=0, atol=1e-9 * max(1.0, float(t[-1]))):
            raise ValueError(f"{name}: output times differ from {names[0]}")
    data = {"Axy": np.array([ts["QQ_mean"][:n, 0, 1] for ts in series]),
            "Axx": np.array([ts["QQ_mean"][:n, 0, 0] for ts in series]),
            "Ayy": np.array([ts["QQ_mean"][:n, 1, 1] for ts in series])}
    seeds = []
    import tomllib
    initial_q = set()
    for c in cfgs:
        try:
            cfg = tomllib.loads(c)
            seeds.append(cfg["run"]["seed"])
            initial_q.add(cfg["polymer"].get("initial_Q", "equilibrium"))
        except Exception:
            seeds.append(None)
    if len({s for s in seeds if s is not None}) < len([s for s in seeds if s is not None]):
        notes.append("WARNING: some replicas have the same run.seed: they are not independent")
    if initial_q - {"equilibrium"}:
        notes.append(f"WARNING: polymer.initial_Q = {sorted(initial_q)}: the start-up theory assumes equilibrium at t = 0")
    info = {"shear_rate": float(p0["shear_rate"]), "C2": float(p0["C2"]), "dim": int(p0["dim"]),
            "dt": float(p0.get("dt", np.nan)), "replicas": names, "seeds": seeds, "n_times": int(n)}
    return t, data, info, notes


def chi2_stats(t, mean, se, theory, R, spacing):
    """chi^2/dof, fraction within 2 SE (all t > 0), and the thinned, Student-corrected verdict statistic."""
    ok = (t > 0) & (se > 0) & np.isfinite(se)
    z = (mean[ok] - theory[ok]) / se[ok]
    out = {"dof_all": int(ok.sum()), "chi2_all": float(np.mean(z ** 2)) if ok.any() else math.nan,
           "within_2se": float(np.mean(np.abs(z) < 2.0)) if ok.any() else math.nan}
    if spacing and spacing > 0:
        targets = spacing * np.arange(1, int(math.floor(t[-1] / spacing + 1e-9)) + 1)
        idx = set()
        for tt in targets:
            i = int(np.argmin(np.abs(t - tt)))
            if ok[i] and abs(t[i] - tt) <= 0.5 * spacing:
                idx.add(i)
        idx = sorted(idx)
        factor = (R - 1.0) / (R - 3.0) if R > 3 else math.inf
    else:
        idx = list(np.nonzero(ok)[0])
        factor = 1.0
    idx = np.asarray(idx, dtype=int)
    out["verdict_times"] = [float(x) for x in t[idx]]
    dof = len(idx)
    out["dof"] = dof
    out["student_factor"] = factor
    if dof == 0:
        out.update(chi2=math.nan, limit=math.nan, passed=None)
        return out
    zz = (mean[idx] - theory[idx]) / se[idx]
    out["chi2"] = float(np.mean(zz ** 2) / factor)
    out["limit"] = 1.0 + 3.0 * math.sqrt(2.0 / dof)
    out["passed"] = bool(out["chi2"] < out["limit"])
    return out


# A deterministic estimator (the conformation tensor; Hookean samples with the control variate, whose
# stress is the conformation tensor) gives every replica the same A to round-off: the SE is ~0 and a
# chi^2 is undefined. Its verdict is the largest deviation from the theory over t > 0, relative to the
# largest |theory|, against this tolerance (the 1 % that A_yy/C2^2 - 1 is held to).
DETERMINISTIC_TOLERANCE = 0.01
ROUND_OFF_SPREAD = 1e-12  # replicas within this relative SE of each other count as one deterministic result


def deterministic_stats(t, mean, theory):
    """The verdict of a deterministic estimator: max |mean - theory| over t > 0 / max |theory|."""
    ok = t > 0
    scale = float(np.max(np.abs(theory[ok]))) if ok.any() else math.nan
    deviation = float(np.max(np.abs(mean[ok] - theory[ok])) / scale) if ok.any() and scale > 0 else math.nan
    return {"deterministic": True, "deviation": deviation, "limit": DETERMINISTIC_TOLERANCE,
            "passed": bool(deviation <= DETERMINISTIC_TOLERANCE) if math.isfinite(deviation) else None}


def analyse_startup(directory, spacing=1.0, figure=True):
    from parsph.analysis import startup_theory
    d = Path(directory)
    t, data, info, notes = read_replicas(d)
    res = {"directory": str(d), "notes": notes, "spacing": spacing}
    if t is None:
        res["verdict"] = "n/a"
        res["error"] = "no replica with a time series"
        return res
    R = len(info["replicas"])
    res.update(info=info, R=R)
    if R < 4:
        res["verdict"] = "n/a"
        res["error"] = f"{R} replica(s) with data: need at least 4 for replica standard errors"
        return res
    C2sq = info["C2"] ** 2
    g, dim = info["shear_rate"], info["dim"]
    Axy_th, Axx_th, _ = startup_theory(t, dim, g, info["C2"])
    theory = {"Axy": Axy_th / C2sq, "Axx": Axx_th / C2sq, "Ayy": np.ones_like(t)}
    stats, mean, se = {}, {}, {}
    for k in ("Axy", "Axx", "Ayy"):
        a = data[k] / C2sq
        mean[k] = a.mean(axis=0)
        se[k] = a.std(axis=0, ddof=1) / math.sqrt(R)
    deterministic = all(np.all(se[k] <= ROUND_OFF_SPREAD * np.max(np.abs(mean[k]))) for k in mean)
    for k in mean:
        stats[k] = (deterministic_stats(t, mean[k], theory[k]) if deterministic
                    else chi2_stats(t, mean[k], se[k], theory[k], R, spacing))
    res["deterministic"] = deterministic
    verdict_q = [stats["Axy"]["passed"], stats["Axx"]["passed"]]
    if deterministic:  # A_yy = C2^2 exactly is part of the verdict then (it has no noise to excuse it)
        verdict_q.append(stats["Ayy"]["passed"])
    res["verdict"] = "FAIL" if False in verdict_q else ("PASS" if all(v is True for v in verdict_q) else "n/a")
    res.update(t=t, mean=mean, se=se, theory=theory, stats=stats)
    text = format_startup(res)
    (d / "startup.txt").write_text(text + "\n", encoding="utf-8")
    (d / "startup.json").write_text(json.dumps(_jsonable({k: res[k] for k in ("directory", "info", "R", "spacing",
                                                                                "stats", "verdict", "notes")}),
                                               indent=2) + "\n")
    res["text"] = text
    if figure:
        res["figure"] = plot_startup(d / "startup.png", res)
    return res


def format_startup(res):
    info, st, R = res["info"], res["stats"], res["R"]
    t_last = float(res["t"][-1])
    seeds = [s for s in info["seeds"] if s is not None]
    sp = res["spacing"]
    lines = [
        f"# parsph start-up of shear (docs/validation.md#start-up-of-shear): gdot = {info['shear_rate']:g}, {info['dim']}D, "
        f"C2^2 = {info['C2'] ** 2:.5g}, {R} replicas"
        + (f" (seeds {min(seeds)}..{max(seeds)})" if seeds else "") + f", t = 0..{t_last:.4g}, {info['n_times']} output times",
        "# A = particle average <Q Q> in units of C2^2; mean over replicas; SE = std(ddof=1)/sqrt(R)",
        "# theory: A_xy = gdot (1 - e^-t), A_xx = 1 + 2 gdot^2 (1 - (1 + t) e^-t), A_yy = 1",
        "#",
        "# all t > 0 (correlated points, information): chi2/dof, fraction within 2 SE",
        (f"# verdict: chi2/dof at t = {sp:g}, {2 * sp:g}, ... divided by (R-1)/(R-3) = {(R - 1) / (R - 3):.3f}; "
         if sp and sp > 0 else "# verdict: chi2/dof over every output time t > 0 (literal rule); ")
        + "PASS if chi2/dof < 1 + 3 sqrt(2/dof) for A_xy and A_xx",
        "#",
        f"# {'quantity':8s} {'chi2/dof(all)':>13s} {'dof':>5s} {'within 2SE':>10s}   {'chi2/dof':>8s} {'dof':>4s} "
        f"{'limit':>6s}  result",
    ]
    if res.get("deterministic"):
        lines[-5:] = [
            "#",
            "# deterministic estimator: the replicas agree to round-off (SE ~ 0), so no chi^2; verdict: the largest",
            f"# |mean - theory| over t > 0 relative to the largest |theory|, PASS if <= {DETERMINISTIC_TOLERANCE:g} "
            "for A_xy, A_xx and A_yy",
            "#",
            f"# {'quantity':8s} {'max deviation':>13s} {'limit':>6s}  result",
        ]
    for k, lab in (("Axy", "A_xy"), ("Axx", "A_xx"), ("Ayy", "A_yy")):
        s = st[k]
        if s.get("deterministic"):
            res_s = "n/a" if s["passed"] is None else ("ok" if s["passed"] else "FAIL")
            lines.append(f"# {lab:8s} {s['deviation']:13.3e} {s['limit']:6.3f}  {res_s}")
            continue
        res_s = "n/a" if s["passed"] is None else ("ok" if s["passed"] else "FAIL")
        if k == "Ayy":
            res_s += " (information)"
        lines.append(f"# {lab:8s} {s['chi2_all']:13.3f} {s['dof_all']:5d} {100 * s['within_2se']:9.1f}%   "
                     f"{s['chi2']:8.3f} {s['dof']:4d} {s['limit']:6.3f}  {res_s}")
    lines.append(f"# VERDICT: {res['verdict']}")
    for n in res["notes"]:
        lines.append(f"# note: {n}")
    lines.append("#")
    cols = ["t", "Axy_mean", "Axy_se", "Axy_theory", "Axx_mean", "Axx_se", "Axx_theory", "Ayy_mean", "Ayy_se"]
    lines.append("# " + " ".join(f"{c:>11s}" for c in cols))
    m, se, th = res["mean"], res["se"], res["theory"]
    for i, ti in enumerate(res["t"]):
        vals = [ti, m["Axy"][i], se["Axy"][i], th["Axy"][i], m["Axx"][i], se["Axx"][i], th["Axx"][i],
                m["Ayy"][i], se["Ayy"][i]]
        lines.append("  " + " ".join(f"{v:11.5g}" for v in vals))
    return "\n".join(lines)


def plot_startup(path, res):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t, m, se, th, st = res["t"], res["mean"], res["se"], res["theory"], res["stats"]
    g = res["info"]["shear_rate"]
    step = max(1, len(t) // 60)
    sel = np.arange(0, len(t), step)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    panels = (("Axy", r"$A_{xy}/C_2^2$", r"theory $\dot\gamma(1-e^{-t})$"),
              ("Axx", r"$A_{xx}/C_2^2$", r"theory $1 + 2\dot\gamma^2[1-(1+t)e^{-t}]$"),
              ("Ayy", r"$A_{yy}/C_2^2$", "theory 1"))
    for ax, (k, ylab, thlab) in zip(axes.ravel()[:3], panels):
        ax.plot(t, th[k], "-", color="k", lw=1.5, label=thlab)
        ax.errorbar(t[sel], m[k][sel], yerr=se[k][sel], fmt="o", ms=3, color="C0", capsize=2,
                    label=f"mean of {res['R']} replicas ± SE")
        s = st[k]
        vt = np.isin(t, s.get("verdict_times", []))
        if vt.any() and res["spacing"]:
            ax.plot(t[vt], m[k][vt], "s", mfc="none", mec="C3", ms=8, label="points of the verdict")
        tag = "" if s["passed"] is None else ("ok" if s["passed"] else "FAIL")
        if s.get("deterministic"):
            ax.set_title(f"{ylab}: max deviation {s['deviation']:.2e} (limit {s['limit']:g}, deterministic) {tag}",
                         fontsize=9)
        else:
            ax.set_title(f"{ylab}: chi2/dof = {s['chi2']:.2f} (limit {s['limit']:.2f}, {s['dof']} dof) {tag}"
                         + (" [info]" if k == "Ayy" else ""), fontsize=9)
        ax.set_xlabel(r"time $t$ [$\lambda_H$]")
        ax.set_ylabel(ylab)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    ax = axes[1, 1]
    for k, c, lab in (("Axy", "C0", r"$A_{xy}$"), ("Axx", "C3", r"$A_{xx}$")):
        z = np.where(se[k] > 0, (m[k] - th[k]) / np.where(se[k] > 0, se[k], 1), np.nan)
        ax.plot(t, z, "-", color=c, lw=1, label=lab)
    ax.axhline(2, color="0.4", ls="--", lw=1, label=r"$\pm 2$ SE")
    ax.axhline(-2, color="0.4", ls="--", lw=1)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel(r"time $t$ [$\lambda_H$]")
    ax.set_ylabel("(mean - theory) / SE")
    ax.set_title("normalised residuals", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle(rf"Start-up of shear, $\dot\gamma$ = {g:g} (docs/validation.md#start-up-of-shear): {res['verdict']}", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


# ----------------------------------------------------------------------------- main
def build_parser():
    p = argparse.ArgumentParser(prog="python -m parsph startup", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[2:]))
    p.add_argument("config", nargs="?", help="TOML configuration (default: the paper's case)")
    p.add_argument("--replicas", type=int, default=16, help="number of replicas R (default 16, at least 4)")
    p.add_argument("--rate", type=float, default=1.0, help="shear rate gdot (default 1)")
    p.add_argument("--t-end", type=float, default=5.0, help="simulated time per replica (default 5)")
    p.add_argument("--jobs", type=int, default=None, metavar="J", help="replicas at once (default: cpu count)")
    p.add_argument("--out", default="runs/startup", metavar="DIR", help="folder (default: runs/startup)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="configuration override passed to every replica (repeatable)")
    p.add_argument("--seed-base", type=int, default=1, help="run.seed of replica k is seed_base + k (default 1)")
    p.add_argument("--chi2-spacing", type=float, default=1.0, metavar="T",
                   help="time spacing of the verdict's chi^2 points (default 1; 0 = every output time)")
    p.add_argument("--status-seconds", type=float, default=30.0, metavar="S", help="status line interval (default 30)")
    p.add_argument("--discretisation", choices=("paper", "smooth"), default="paper",
                   help="paper (default): the configuration as given; smooth: the preset of ./run shear under "
                        "CONFIG and --set (docs/configuration.md#discretisation-presets)")
    p.add_argument("--analyze-only", action="store_true", help="analyse the replicas already in DIR, run nothing")
    p.add_argument("--dry-run", action="store_true", help="check the input and print the commands, run nothing")
    return p


def plan(a):
    U = sweep.UsageError
    if a.replicas < 4:
        raise U(f"--replicas {a.replicas}: need at least 4 (the standard errors come from the replica scatter)")
    if not (math.isfinite(a.rate) and a.rate > 0):
        raise U(f"--rate {a.rate}: must be a positive shear rate")
    if not (math.isfinite(a.t_end) and a.t_end > 0):
        raise U(f"--t-end {a.t_end}: must be positive")
    if a.jobs is not None and a.jobs < 1:
        raise U(f"--jobs {a.jobs}: need at least 1")
    if not (math.isfinite(a.chi2_spacing) and a.chi2_spacing >= 0):
        raise U("--chi2-spacing must be >= 0")
    if a.chi2_spacing > a.t_end:
        raise U(f"--chi2-spacing {a.chi2_spacing:g} is longer than --t-end {a.t_end:g}: no time point would be tested")
    if a.seed_base < 0:
        raise U("--seed-base must be >= 0")
    for key, opt in FORBIDDEN.items():
        sweep.check_sets(a.sets, forbidden=(key,), what=opt)
    if a.config and not Path(a.config).is_file():
        raise U(f"configuration file {a.config} not found")
    config_path = str(Path(a.config).resolve()) if a.config else None
    base = [f"lees_edwards.shear_rate={a.rate!r}", f"run.t_end={a.t_end!r}"]
    if a.discretisation != "paper":  # the preset's keys as --set items, under the user's (as the sweep does)
        config, ConfigError = sweep.import_parsph_config()
        try:
            loaded = config.load(config_path, base + list(a.sets), validate=False)
            a.sets = config.discretisation_assignments(a.discretisation, loaded, base + list(a.sets)) + list(a.sets)
        except ConfigError as e:
            raise U(f"configuration: {e}") from None
    cfg = sweep.check_config(config_path, a.sets, {"replica 0": base + [f"run.seed={a.seed_base}"]})["replica 0"]
    warn = []
    if cfg["polymer"]["initial_Q"] != "equilibrium":
        warn.append(f"polymer.initial_Q = {cfg['polymer']['initial_Q']!r}: the start-up theory assumes equilibrium at t = 0")
    if not cfg["lees_edwards"]["initial_profile"]:
        warn.append("lees_edwards.initial_profile = false: the flow starts from rest, the theory assumes shear from t = 0")
    base += sweep.progress_set(cfg, a.status_seconds)
    out = Path(a.out).resolve()
    width = max(2, len(str(a.replicas - 1)))
    jobs = []
    for k in range(a.replicas):
        folder = out / f"rep_{k:0{width}d}"
        cmd = sweep.launch_prefix(1) + ([config_path] if config_path else []) + ["--out", str(folder)] + sweep.NO_PRESET
        for s in base + [f"run.seed={a.seed_base + k}"] + list(a.sets):
            cmd += ["--set", s]
        jobs.append(sweep.Job(k, cmd, folder, label=f"rep {k:0{width}d}"))
    n_jobs = min(a.jobs if a.jobs is not None else max(1, os.cpu_count() or 1), len(jobs))
    return jobs, n_jobs, out, warn


def main(argv=None):
    a = build_parser().parse_args(argv)
    try:
        jobs, n_jobs, out, warn = plan(a)
    except sweep.UsageError as e:
        print(f"startup: error: {e}", file=sys.stderr)
        return 2
    try:
        sys.stdout.reconfigure(line_buffering=True, errors="replace")
    except AttributeError:
        pass
    for w in warn:
        print(f"startup: WARNING: {w}")
    if a.dry_run:
        for j in jobs:
            print(" ".join(sweep._quote(c) for c in j.cmd) + f"  > {j.log}")
        return 0
    failed, aborted, interrupted = [], [], False
    t0 = time.time()
    if not a.analyze_only:
        print(f"startup: {len(jobs)} replicas of gdot = {a.rate:g}, t_end = {a.t_end:g}, seeds "
              f"{a.seed_base}..{a.seed_base + len(jobs) - 1}, into {out}, {n_jobs} at once")
        out.mkdir(parents=True, exist_ok=True)
        aborted, interrupted = sweep.run_jobs(jobs, n_jobs, a.status_seconds)
        failed = [j for j in jobs if j.rc not in (0, None) and not j.stopped]
        print(f"startup: {sum(j.rc == 0 for j in jobs)} of {len(jobs)} replicas finished in "
              f"{sweep._fmt_time(time.time() - t0)}" + (f"; FAILED: {', '.join(j.label for j in failed)}" if failed else ""))
    elif not out.is_dir():
        print(f"startup: error: {out} is not a folder", file=sys.stderr)
        return 2
    print()
    try:
        res = analyse_startup(out, a.chi2_spacing)
    except ValueError as e:
        print(f"startup: cannot analyse {out}: {e}", file=sys.stderr)
        return 1
    if "error" in res:
        for n in res["notes"]:
            print(f"note: {n}")
        print(f"startup: cannot analyse {out}: {res['error']}")
        return 130 if interrupted else 1
    lines = res["text"].splitlines()
    print("\n".join(s for s in lines if s.startswith("#")))
    print(f"table: {out / 'startup.txt'}; figure: {res.get('figure', '-')}")
    print(f"\nV3 start-up comparison: {res['verdict']}")
    if interrupted:
        return 130
    return 1 if failed or aborted else 0


if __name__ == "__main__":
    sys.exit(main())
