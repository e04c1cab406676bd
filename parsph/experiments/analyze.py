#!/usr/bin/env python
"""Steady-shear statistics of a parsph shear-rate sweep: table, acceptance check, Figs. 2-7.

usage: python -m parsph analyze DIR [--steady-after T] [--block-time T] [--no-figures]

DIR is a sweep folder (one run folder DIR/gdot_<rate>/ per shear rate, as written by
python -m parsph sweep, ./run shear) or a single run folder (DIR/timeseries.h5). For every run the steady
averages use t >= steady_after with block-average standard errors (blocks of
block_time; parsph.analysis.steady_summary); both default to the run's stored
configuration (output.steady_after, output.block_time).

Writes DIR/table.txt (aligned text), DIR/table.json and the figures
fig2_tau_xy.png, fig3_N1.png, fig4_eta_psi.png, fig5_Q2.png, fig6_Q2_startup.png,
fig7_Q_scatter.png. Missing, empty and still-running runs are reported, not fatal
(timeseries.h5 is readable while a run goes on).

Acceptance rule (the pass rule of docs/validation.md#the-papers-shear-experiment), SE_rel = SE/|theory|:
  |eta_p/C3 - 1|          <= 3 SE_rel + 2 %
  |Q2ratio/theory - 1|    <= 3 SE_rel + 2 %
  |Psi_1/(2 C3) - 1|      <= 3 SE_rel + 4 %   (gdot >= 1 only)
A criterion whose SE cannot be computed (fewer than 2 blocks) is "n/a".

Exit status: 0 when every analysed run passes, 1 when a run fails or no run could be
analysed, 2 on bad arguments. Missing/partial runs alone do not change the status.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from .. import analysis

# name -> (relative tolerance, minimum shear rate for the check)
ACCEPTANCE = {"eta_p": (0.02, 0.0), "Q2_ratio": (0.02, 0.0), "psi_1": (0.04, 1.0)}
# a checked quantity must be resolved: with 3 SE above this fraction of theory the 3 SE + tol rule
# cannot fail (a run that ran away has huge block scatter), so such a check fails as unresolved
MAX_3SE = 0.10
FIG7_TIMES = (0.1, 0.3, 0.6, 1.0, 2.0, 4.0)
FIG6_RATE = 0.156
QUANTITIES = ("tau_xy", "N1", "eta_p", "psi_1", "Q2_ratio", "Ayy_ratio", "shear_rate_sph")
NEEDED = ("time", "polymer_stress", "QQ_mean", "Q2_mean", "shear_rate_sph")


# ----------------------------------------------------------------------------- reading
def read_run_timeseries(path, retries=5, wait=0.5):
    """Datasets needed here, the parameters group and the stored configuration.

    Retries while the solver holds the file open for a flush; arrays are cut to a
    common length (a reader without the lock may see a flush half done).
    """
    import h5py

    last = None
    for attempt in range(retries):
        try:
            kw = {"locking": False} if attempt == retries - 1 else {}
            with h5py.File(path, "r", **kw) as f:
                ts = {k: f[k][()] for k in NEEDED if k in f}
                for k in ("step", "strain", "shear_rate", "kinetic_energy_peculiar", "pressure_conservative",
                          "polymer_stress_raw", "stress_variance_ratio"):
                    if k in f:
                        ts[k] = f[k][()]
                params = dict(f["parameters"].attrs) if "parameters" in f else {}
                cfg_text = f.attrs.get("config", "")
            if isinstance(cfg_text, bytes):
                cfg_text = cfg_text.decode()
            missing = [k for k in ("time", "polymer_stress", "QQ_mean", "Q2_mean") if k not in ts]
            if missing:
                raise KeyError(f"{path}: datasets {', '.join(missing)} missing (not a parsph time series?)")
            n = min(len(v) for v in ts.values())
            ts = {k: np.asarray(v[:n]) for k, v in ts.items()}
            return ts, params, cfg_text
        except KeyError:
            raise
        except (OSError, RuntimeError) as e:  # locked, being extended, or truncated
            last = e
            time.sleep(wait)
    raise OSError(f"{path}: could not be read ({last})")


def _cfg_get(cfg, section, key, default=None):
    try:
        return cfg[section][key]
    except (KeyError, TypeError):
        return default


def _log_hint(folder):
    """Last non-empty line of run.log (to say why a run has no data)."""
    log = Path(folder) / "run.log"
    if not log.is_file():
        return ""
    try:
        with open(log, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            lines = [s.strip() for s in f.read().decode(errors="replace").splitlines() if s.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


def _block_span(t, t_min, block_time):
    """(first time used, last time used, n_samples) of parsph.analysis.block_mean's selection."""
    t = np.asarray(t)
    sel = t[t >= t_min]
    if len(sel) == 0:
        return math.nan, math.nan, 0
    span = sel[-1] - sel[0] + (sel[1] - sel[0] if len(sel) > 1 else 0.0)
    nb = int(span // block_time)
    if nb >= 2:
        used = sel[sel < sel[0] + block_time * nb]
    else:
        used = sel
    return float(used[0]), float(used[-1]), int(len(used))


def analyse_run(folder, steady_after=None, block_time=None):
    """One run folder -> dict with status, steady statistics, theory and acceptance."""
    folder = Path(folder)
    rec = {"folder": str(folder), "name": folder.name}
    path = folder / "timeseries.h5"
    if not path.is_file():
        rec["status"] = "missing"
        hint = _log_hint(folder)
        rec["note"] = "no timeseries.h5" + (f" (run.log: {hint})" if hint else " and no run.log")
        rec["gdot"] = _rate_from_name(folder.name)
        return rec
    try:
        ts, par, cfg_text = read_run_timeseries(path)
    except (OSError, KeyError) as e:
        rec.update(status="unreadable", note=str(e), gdot=_rate_from_name(folder.name))
        return rec
    try:
        cfg = tomllib.loads(cfg_text) if cfg_text else {}
    except tomllib.TOMLDecodeError:
        cfg = {}
    gdot = float(par.get("shear_rate", _cfg_get(cfg, "lees_edwards", "shear_rate", math.nan)))
    dim = int(par.get("dim", ts["QQ_mean"].shape[-1] if ts["QQ_mean"].ndim == 3 else 2))
    C2 = float(par["C2"]) if "C2" in par else math.nan
    C4 = float(par["C4"]) if "C4" in par else math.nan
    C3 = float(par.get("C3", C4 * C2 ** 2))
    t_end = _cfg_get(cfg, "run", "t_end")
    dt = float(par.get("dt", math.nan))
    t_min = steady_after if steady_after is not None else _cfg_get(cfg, "output", "steady_after", 5.0)
    bt = block_time if block_time is not None else _cfg_get(cfg, "output", "block_time", 5.0)
    rec.update(gdot=gdot, dim=dim, C2=C2, C3=C3, C4=C4, dt=dt, t_end=t_end, steady_after=float(t_min),
               block_time=float(bt), n_rows=int(len(ts["time"])))
    th = analysis.hookean_theory(dim, gdot, C2, C4)
    rec["theory"] = {"tau_xy": th["tau_xy"], "N1": th["N1"], "eta_p": th["eta_p"], "psi_1": th["psi_1"],
                     "Q2_ratio": th["Q2_ratio"], "Q2_eq": th["Q2_eq"], "Ayy_ratio": 1.0,
                     "shear_rate_sph": gdot}
    t = ts["time"]
    if len(t) == 0:
        rec.update(status="empty", note="timeseries.h5 has no rows yet")
        return rec
    rec["t_last"] = float(t[-1])
    finished = (folder / "summary.json").is_file()
    if t_end is not None and not finished and t[-1] < float(t_end) - 0.5 * (dt if dt == dt else 0.0) - 1e-12:
        rec["status"] = "partial"
        rec["note"] = f"partial (still running, or stopped): t = {t[-1]:.4g} of {float(t_end):.4g}"
    else:
        rec["status"] = "done"
    if not np.all(np.isfinite(ts["polymer_stress"])):
        rec["note"] = (rec.get("note", "") + "; " if rec.get("note") else "") + "non-finite stress rows"
    if t[-1] < t_min:
        rec["status_steady"] = "no steady data"
        rec["note"] = (rec.get("note", "") + "; " if rec.get("note") else "") + \
            f"no data after steady_after = {t_min:g} yet (t = {t[-1]:.4g})"
        return rec
    _add_steady_statistics(rec, ts, par, t_min, bt)
    rec["acceptance"] = acceptance(rec)
    rec["verdict"] = verdict(rec["acceptance"])
    return rec


def _add_steady_statistics(rec, ts, par, t_min, bt):
    """The block means of the steady window (t >= t_min, blocks of bt), the solvent noise and the
    start-up bias of that window into rec."""
    t, dim, gdot, C2, C3, C4 = ts["time"], rec["dim"], rec["gdot"], rec["C2"], rec["C3"], rec["C4"]
    s = analysis.steady_summary(ts, dim, gdot, C2, C4, t_min, bt)
    for q in ("tau_xy", "N1", "eta_p", "psi_1", "Q2_ratio", "shear_rate_sph"):
        if q in s:
            rec[q] = float(s[q])
            rec[q + "_se"] = float(s[q + "_se"])
    m, se, nb = analysis.block_mean(t, ts["QQ_mean"][:, 1, 1] / C2 ** 2, t_min, bt)
    rec["Ayy_ratio"], rec["Ayy_ratio_se"] = float(m), float(se)
    rec["n_blocks"] = int(s["n_blocks"])
    # the solvent's particle noise (parsph.analysis.noise_summary), when the run wrote the datasets
    if "kinetic_energy_peculiar" in ts and "pressure_conservative" in ts and "mass" in par:
        from types import SimpleNamespace
        d = SimpleNamespace(mass=float(par["mass"]), n_particles=int(par["n_particles"]), c_s=float(par["c_s"]),
                            eta=float(par["eta"]), C3=C3, shear_rate=gdot)
        rec.update({k: float(v) for k, v in analysis.noise_summary(ts, d, t_min, bt).items()})
    t0, t1, ns = _block_span(t, t_min, bt)
    rec.update(steady_from=t0, steady_to=t1, n_samples=ns)
    # start-up from equilibrium at t = 0: A_xy/A_xy(steady) = 1 - e^-t, (A_xx - A_yy)/steady = 1 - (1 + t) e^-t
    tw = t[(t >= t0) & (t <= t1)]
    if len(tw):
        rec["startup_bias"] = {"eta_p": -float(np.mean(np.exp(-tw))),
                               "psi_1": -float(np.mean((1 + tw) * np.exp(-tw)))}
        if min(rec["startup_bias"].values()) < -0.005:
            rec["note"] = (rec.get("note", "") + "; " if rec.get("note") else "") + \
                (f"the start-up transient is not over at t = {t0:.3g}: the Hookean start-up alone makes this window "
                 f"{100 * rec['startup_bias']['eta_p']:+.1f} % in eta_p, {100 * rec['startup_bias']['psi_1']:+.1f} % "
                 f"in Psi_1 (use a later --steady-after)")


def _rate_from_name(name):
    try:
        return float(name.split("gdot_", 1)[1])
    except (IndexError, ValueError):
        return math.nan


def acceptance(rec):
    """Per-criterion check of the V2 acceptance rule; pass is True/False, or None (not testable)."""
    out = {}
    g = rec["gdot"]
    for q, (tol, g_min) in ACCEPTANCE.items():
        th = rec["theory"][q]
        m, se = rec.get(q, math.nan), rec.get(q + "_se", math.nan)
        c = {"tol": tol, "theory": th}
        if abs(g) < g_min:
            c.update(applies=False, passed=None, why=f"only checked for gdot >= {g_min:g}")
            if math.isfinite(m) and th:
                c.update(deviation=m / th - 1.0, se_rel=se / abs(th))  # for information
        elif not (math.isfinite(m) and th):
            c.update(applies=True, passed=None, why="no value")
        else:
            dev = m / th - 1.0
            se_rel = se / abs(th)
            c.update(applies=True, deviation=dev, se_rel=se_rel)
            if not math.isfinite(se_rel):
                c.update(passed=None, why="no standard error (fewer than 2 blocks)")
            elif 3.0 * se_rel > MAX_3SE:
                c.update(bound=3.0 * se_rel + tol, passed=False,
                         why=f"unresolved: 3 SE = {300 * se_rel:.3g} % of theory > {100 * MAX_3SE:g} % "
                             f"(not stationary, or too short)")
            else:
                bound = 3.0 * se_rel + tol
                c.update(bound=bound, passed=bool(abs(dev) <= bound))
        out[q] = c
    return out


def verdict(acc):
    applied = [c for c in acc.values() if c["applies"]]
    if any(c["passed"] is False for c in applied):
        return "FAIL"
    if any(c["passed"] is None for c in applied) or not applied:
        return "n/a"
    return "PASS"


# ----------------------------------------------------------------------------- folders
def find_runs(directory):
    """Run folders of a sweep (DIR/gdot_*), or [DIR] when DIR is itself a run folder."""
    d = Path(directory)
    if (d / "timeseries.h5").is_file():
        return [d], True
    return sorted(p for p in d.glob("gdot_*") if p.is_dir()), False


def analyse(directory, steady_after=None, block_time=None, figures=True, log=print):
    """Analyse a sweep folder; writes table.txt, table.json and the figures. Returns the result dict."""
    d = Path(directory)
    runs, single = find_runs(d)
    recs = [analyse_run(r, steady_after, block_time) for r in runs]
    recs.sort(key=lambda r: (math.isnan(r.get("gdot", math.nan)), r.get("gdot", math.nan)))
    good = [r for r in recs if "verdict" in r]
    n_fail = sum(r["verdict"] == "FAIL" for r in good)
    result = {
        "directory": str(d), "single_run": single,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "acceptance_rule": {q: {"tolerance": tol, "min_shear_rate": gmin, "rule": "|x/theory - 1| <= 3 SE/|theory| + tolerance"}
                            for q, (tol, gmin) in ACCEPTANCE.items()},
        "steady_after_override": steady_after, "block_time_override": block_time,
        "runs": recs,
        "n_runs": len(recs), "n_analysed": len(good), "n_failed": n_fail,
        "verdict": ("FAIL" if n_fail else ("PASS" if good and all(r["verdict"] == "PASS" for r in good) else "n/a")),
    }
    table = format_table(result)
    (d / "table.txt").write_text(table + "\n", encoding="utf-8")
    (d / "table.json").write_text(json.dumps(_jsonable(result), indent=2) + "\n", encoding="utf-8")
    result["table"] = table
    result["figures"] = {}
    result["figure_notes"] = []
    if figures and not recs:
        result["figure_notes"].append("no run folders: no figures")
    elif figures:
        result["figures"], result["figure_notes"] = make_figures(d, recs)
    return result


# ----------------------------------------------------------------------------- table
def _pm(m, se, fmt="{: .4e}"):
    if m is None or not math.isfinite(m):
        return "-"
    s = fmt.format(m)
    return s + (f" ± {se:.1e}" if se is not None and math.isfinite(se) else " ± nan")


def _mark(c):
    if not c["applies"]:
        return "-"
    if c["passed"] is None:
        return "n/a"
    return "ok" if c["passed"] else "FAIL"


def _dev(c):
    if "deviation" not in c:
        return "-"
    if not c.get("applies"):
        return f"{100 * c['deviation']:+.2f}% (not checked)"
    b = c.get("bound")
    if c.get("why", "").startswith("unresolved"):
        return f"{100 * c['deviation']:+.2f}% (3 SE > {100 * MAX_3SE:g}%)"
    return f"{100 * c['deviation']:+.2f}%" + (f" (<= {100 * b:.1f}%)" if b is not None else "")


def format_table(result):
    recs = result["runs"]
    good = [r for r in recs if "verdict" in r]
    head = []
    if good:
        r0 = good[0]
        head.append(f"# parsph shear sweep {result['directory']}: {r0['dim']}D, C2^2 = {r0['C2'] ** 2:.5g}, "
                    f"C3 = {r0['C3']:.5g} (theory eta_p = C3, Psi_1 = 2 C3 = {2 * r0['C3']:.5g}, "
                    f"<Q^2>_eq = {r0['theory']['Q2_eq']:.5g})")
    else:
        head.append(f"# parsph shear sweep {result['directory']}")
    head.append("# steady averages over [from, to] in blocks; ± = block-average standard error; "
                "'dev' = value/theory - 1 and the allowed bound 3 SE/|theory| + tol")
    head.append("# acceptance: eta_p tol 2 %, <Q^2>/<Q^2>_eq tol 2 %, Psi_1 tol 4 % (gdot >= 1 only); "
                "A_yy/C2^2 and the SPH shear rate are shown for information")
    head.append("# u_rms: solvent velocity noise relative to the imposed profile; P_yx arr.: shear stress carried by the "
                "particle arrangement (conservative virial - polymer stress), to compare with eta_s gdot and eta_p gdot")
    cols = ["gdot", "steady t", "blocks", "tau_xy", "theory", "N1=tyy-txx", "theory",
            "eta_p", "dev eta_p", "Psi_1", "dev Psi_1", "<Q2>/<Q2>eq", "theory", "dev Q2",
            "A_yy/C2^2", "gdot_SPH", "u_rms", "P_yx arr.", "eta", "psi", "Q2", "verdict"]
    rows = []
    for r in recs:
        if "verdict" not in r:
            continue
        th, acc = r["theory"], r["acceptance"]
        rows.append([
            f"{r['gdot']:g}", f"{r['steady_from']:.3g}-{r['steady_to']:.4g}", f"{r['n_blocks']}x{r['block_time']:g}",
            _pm(r.get("tau_xy"), r.get("tau_xy_se")), f"{th['tau_xy']: .4e}",
            _pm(r.get("N1"), r.get("N1_se")), f"{th['N1']: .4e}",
            _pm(r.get("eta_p"), r.get("eta_p_se")), _dev(acc["eta_p"]),
            _pm(r.get("psi_1"), r.get("psi_1_se")), _dev(acc["psi_1"]),
            _pm(r.get("Q2_ratio"), r.get("Q2_ratio_se"), "{:.5g}"), f"{th['Q2_ratio']:.5g}", _dev(acc["Q2_ratio"]),
            _pm(r.get("Ayy_ratio"), r.get("Ayy_ratio_se"), "{:.4f}"),
            _pm(r.get("shear_rate_sph"), r.get("shear_rate_sph_se"), "{:.4f}"),
            f"{r['u_rms']:.3g}" if "u_rms" in r else "-",
            f"{r['lattice_stress_yx']:.3g}" if "lattice_stress_yx" in r else "-",
            _mark(acc["eta_p"]), _mark(acc["psi_1"]), _mark(acc["Q2_ratio"]),
            r["verdict"] + (" (partial)" if r["status"] == "partial" else ""),
        ])
    lines = list(head)
    if rows:
        w = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(cols)]
        lines.append("  ".join(c.rjust(w[i]) if i < len(cols) - 1 else c for i, c in enumerate(cols)))
        for row in rows:
            lines.append("  ".join(v.rjust(w[i]) if i < len(cols) - 1 else v for i, v in enumerate(row)))
    else:
        lines.append("(no run with steady data)")
    notes = []
    for r in recs:
        gd = r.get("gdot", math.nan)
        label = f"gdot = {gd:g}" if math.isfinite(gd) else r["name"]
        if r.get("status") in ("missing", "unreadable", "empty"):
            notes.append(f"{label} ({r['name']}): {r['status']}: {r.get('note', '')}")
        elif r.get("note"):
            notes.append(f"{label}: {r['note']}")
    if notes:
        lines.append("")
        lines.extend("# " + n for n in notes)
    lines.append("")
    n_an = sum("verdict" in r for r in recs)
    lines.append(f"overall: {result['verdict']} ({n_an} of {len(recs)} runs analysed, {result['n_failed']} failed)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- figures
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _steady(recs):
    return [r for r in recs if "verdict" in r and math.isfinite(r.get("gdot", math.nan)) and r["gdot"] > 0]


def _arr(recs, key):
    return np.array([r.get(key, math.nan) for r in recs], dtype=float)


def _grange(g):
    lo, hi = float(np.min(g)), float(np.max(g))
    return np.geomspace(lo / 1.5, hi * 1.5, 200)


def _loglog_signed(ax, g, y, se, label, marker, color):
    """Log-log plot of |y|: filled symbols where y > 0, open where y <= 0 (wrong sign)."""
    pos = y > 0
    ay = np.abs(y)
    lower = np.minimum(se, ay * 0.999)  # keep the lower bar above zero on a log axis
    yerr = np.vstack([lower, se])
    if pos.any():
        ax.errorbar(g[pos], ay[pos], yerr=yerr[:, pos], fmt=marker, color=color, ms=6, capsize=3, label=label)
    if (~pos).any():
        ax.errorbar(g[~pos], ay[~pos], yerr=yerr[:, ~pos], fmt=marker, mfc="none", color=color, ms=7, capsize=3,
                    label=label + " (negative: |value| shown)")


def make_figures(d, recs):
    plt = _plt()
    files, notes = {}, []
    st = [r for r in _steady(recs) if all(math.isfinite(r.get(q, math.nan)) for q in ("tau_xy", "N1"))]
    if not st:
        notes.append("no run with steady data: figures 2-5 skipped")
    else:
        g = _arr(st, "gdot")
        gg = _grange(g)
        C3 = st[0]["C3"]
        dim = st[0]["dim"]
        Q2eq = st[0]["theory"]["Q2_eq"]
        subtitle = f"{dim}D, t >= {st[0]['steady_after']:g}, block SE"

        def loglog_figure(name, title, theory, theory_label, key, sign, marker, color, ylabel):
            fig, ax = plt.subplots(figsize=(6, 4.5))
            ax.plot(gg, theory, "-", color="k", label=theory_label)
            _loglog_signed(ax, g, sign * _arr(st, key), _arr(st, key + "_se"), "parsph", marker, color)
            ax.set_xscale("log"); ax.set_yscale("log")
            ax.set_xlabel(r"shear rate $\dot\gamma$ [$1/\lambda_H$]")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{title} ({subtitle})", fontsize=10)
            ax.legend(fontsize=8); ax.grid(True, which="both", alpha=0.3)
            files[name] = _save(fig, d / f"{name}_{key}.png", plt)

        loglog_figure("fig2", "Fig. 2: polymer shear stress", C3 * gg,
                      r"theory $-\tau_{xy} = C_3\,\dot\gamma$ (Eq. 65)", "tau_xy", -1, "^", "C0",
                      r"$-\tau_{xy}$ [$\rho_0 v_0^2$]")
        loglog_figure("fig3", "Fig. 3: first normal stress difference", 2 * C3 * gg ** 2,
                      r"theory $2 C_3 \dot\gamma^2$ (Eq. 66)", "N1", +1, "o", "C3",
                      r"$\tau_{yy} - \tau_{xx}$ [$\rho_0 v_0^2$]")

        # Fig. 4: eta_p and Psi_1
        fig, ax = plt.subplots(figsize=(6, 4.5))
        ax.axhline(C3, color="C0", ls="-", label=r"theory $\eta_p = C_3$ (Eq. 67)")
        ax.axhline(2 * C3, color="C3", ls="-", label=r"theory $\Psi_1 = 2 C_3$ (Eq. 68)")
        eta, eta_se = _arr(st, "eta_p"), _arr(st, "eta_p_se")
        psi, psi_se = _arr(st, "psi_1"), _arr(st, "psi_1_se")
        # the two symbols are shifted by +-3 % in gdot so that their error bars do not hide each other
        ax.errorbar(g / 1.03, eta, yerr=eta_se, fmt="<", color="C0", ms=6, capsize=3, label=r"$\eta_p$ parsph")
        ax.errorbar(g * 1.03, psi, yerr=psi_se, fmt="o", color="C3", ms=6, capsize=3, label=r"$\Psi_1$ parsph")
        ax.set_xscale("log")
        ax.set_xlim(gg[0], gg[-1])
        vals = np.concatenate([eta[np.isfinite(eta)], psi[np.isfinite(psi)], [C3, 2 * C3, 0.0]])
        lo, hi = float(vals.min()), float(vals.max())
        nonzero = vals[vals != 0]
        if nonzero.size and np.all(nonzero > 0) and nonzero.max() / nonzero.min() > 20:
            # values spread over decades (a run far off theory): a log axis keeps the theory lines readable
            ax.set_yscale("log")
            ax.set_ylim(nonzero.min() / 2, nonzero.max() * 2)
        else:
            pad = 0.15 * (hi - lo)
            ax.set_ylim(lo - pad, hi + 1.6 * pad)  # error bars larger than this are clipped (low-rate Psi_1)
        ax.set_xlabel(r"shear rate $\dot\gamma$ [$1/\lambda_H$]")
        ax.set_ylabel(r"$\eta_p$ [$\rho_0 L_0 v_0$],  $\Psi_1$ [$\rho_0 L_0^2$]")
        ax.set_title(f"Fig. 4: $\\eta_p$ and $\\Psi_1$ ({subtitle})", fontsize=10)
        ax.legend(fontsize=8, loc="upper left", ncol=2); ax.grid(True, which="both", alpha=0.3)
        files["fig4"] = _save(fig, d / "fig4_eta_psi.png", plt)

        # Fig. 5: <Q^2>
        fig, ax = plt.subplots(figsize=(6, 4.5))
        fac = 1.0 if dim == 2 else 2.0 / 3.0
        lab = r"$(1 + \dot\gamma^2)$" if dim == 2 else r"$(1 + \frac{2}{3}\dot\gamma^2)$"
        ax.plot(gg, Q2eq * (1 + fac * gg ** 2), "-", color="k", label=f"theory {lab}" + r"$\,\langle Q^2\rangle_{eq}$ (Eq. 69)")
        ax.axhline(Q2eq, color="0.5", ls="--", label=r"equilibrium $\langle Q^2\rangle_{eq} = %d\,C_2^2$" % dim)
        q2, q2se = _arr(st, "Q2_ratio") * Q2eq, _arr(st, "Q2_ratio_se") * Q2eq
        ax.errorbar(g, q2, yerr=np.vstack([np.minimum(q2se, q2 * 0.999), q2se]), fmt="^", color="C2", ms=6,
                    capsize=3, label="parsph")
        ax.set_xscale("log"); ax.set_yscale("log")
        ax.set_xlabel(r"shear rate $\dot\gamma$ [$1/\lambda_H$]")
        ax.set_ylabel(r"$\langle Q^2\rangle$ [$L_0^2$]")
        ax.set_title(f"Fig. 5: mean square dumbbell elongation ({subtitle})", fontsize=10)
        ax.legend(fontsize=8); ax.grid(True, which="both", alpha=0.3)
        files["fig5"] = _save(fig, d / "fig5_Q2.png", plt)

    f6, n6 = fig6(d, recs, plt)
    files.update(f6); notes += n6
    f7, n7 = fig7(d, recs, plt)
    files.update(f7); notes += n7
    return files, notes


def _save(fig, path, plt):
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)


def fig6(d, recs, plt):
    cand = [r for r in recs if r.get("n_rows") and math.isfinite(r.get("gdot", math.nan)) and r["gdot"] > 0]
    if not cand:
        return {}, ["fig6: no run with data: skipped"]
    r = min(cand, key=lambda r: abs(math.log(r["gdot"] / FIG6_RATE)))
    ts, _, _ = read_run_timeseries(Path(r["folder"]) / "timeseries.h5")
    t, q2 = ts["time"], ts["Q2_mean"]
    Q2eq, g = r["theory"]["Q2_eq"], r["gdot"]
    tt = np.linspace(0, max(float(t[-1]), 1e-9), 400)
    _, _, q2th = analysis.startup_theory(tt, r["dim"], g, r["C2"])
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.plot(t, q2, ".", ms=2.5, color="C0", label=rf"parsph, $\dot\gamma$ = {g:g}")
    ax.plot(tt, Q2eq * q2th, "-", color="k", lw=1.5, label="start-up theory (docs/validation.md#start-up-of-shear)")
    ax.axhline(Q2eq, color="C3", ls="--", lw=1.2, label=r"equilibrium $\langle Q^2\rangle_{eq}$")
    ax.set_xlabel(r"time $t$ [$\lambda_H$]")
    ax.set_ylabel(r"$\langle Q^2\rangle$ [$L_0^2$]")
    title = rf"Fig. 6: $\langle Q^2\rangle(t)$ at $\dot\gamma$ = {g:g}"
    if abs(math.log(g / FIG6_RATE)) > math.log(1.2):
        title += f" (closest run to {FIG6_RATE})"
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8); ax.grid(True, alpha=0.3)
    return {"fig6": _save(fig, d / "fig6_Q2_startup.png", plt)}, []


def _snapshots(folder):
    """[(time, path)] of a run's particle snapshots."""
    import h5py
    out = []
    for p in sorted((Path(folder) / "snapshots").glob("snap_*.h5")):
        try:
            with h5py.File(p, "r") as f:
                out.append((float(f.attrs["time"]), p))
        except (OSError, KeyError):
            continue
    return out


def fig7(d, recs, plt):
    cand = [r for r in recs if r.get("n_rows") and math.isfinite(r.get("gdot", math.nan))]
    if not cand:
        return {}, ["fig7: no run with data: skipped"]
    r = max(cand, key=lambda r: r["gdot"])
    snaps = _snapshots(r["folder"])
    if not snaps:
        return {}, [f"fig7: no snapshots in {r['folder']}/snapshots (run the largest rate with "
                    f"output.snapshot_times = [0.1, 0.3, 0.6, 1, 2, 4]): skipped"]
    import h5py
    dt = r.get("dt", 0.0)
    tol = max(0.51 * dt, 1e-9) if math.isfinite(dt) else 1e-3
    chosen = []
    for target in FIG7_TIMES:
        best = min(snaps, key=lambda s: abs(s[0] - target))
        chosen.append((target, best if abs(best[0] - target) <= tol else None))
    if all(c is None for _, c in chosen):
        return {}, [f"fig7: no snapshot of {r['folder']} at t = {', '.join(map(str, FIG7_TIMES))} "
                    f"(have t = {', '.join(f'{s[0]:.3g}' for s in snaps[:8])}): skipped"]
    data = {}
    for target, s in chosen:
        if s is not None:
            with h5py.File(s[1], "r") as f:
                data[target] = (s[0], f["Q"][()])
    lim = max(float(np.percentile(np.abs(Q[:, :2]), 99.9)) for _, Q in data.values()) * 1.1
    C2, g, dim = r["C2"], r["gdot"], r["dim"]
    fig, axes = plt.subplots(2, 3, figsize=(11, 7.4), sharex=True, sharey=True)
    phi = np.linspace(0, 2 * np.pi, 200)
    notes = []
    for ax, (target, s) in zip(axes.ravel(), chosen):
        ax.set_aspect("equal")
        ax.set_xlim(-lim, lim); ax.set_ylim(-lim, lim)
        ax.grid(True, alpha=0.3)
        if target not in data:
            ax.text(0.5, 0.5, f"no snapshot at t = {target:g}", transform=ax.transAxes, ha="center", va="center")
            ax.set_title(f"t = {target:g}", fontsize=10)
            notes.append(f"fig7: no snapshot at t = {target:g} in {r['folder']}")
            continue
        t, Q = data[target]
        ax.plot(Q[:, 0], Q[:, 1], ".", ms=1.5, color="C0", alpha=0.6, label="particles")
        Axy, Axx, _ = analysis.startup_theory(t, dim, g, C2)
        cov = np.array([[float(Axx), float(Axy)], [float(Axy), C2 ** 2]])
        w, v = np.linalg.eigh(cov)
        ell = v @ (2.0 * np.sqrt(w)[:, None] * np.vstack([np.cos(phi), np.sin(phi)]))
        ax.plot(ell[0], ell[1], "-", color="k", lw=1.3, label=r"theory 2$\sigma$ ellipse (Gaussian, A(t))")
        ax.set_title(f"t = {t:.3g}", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel(r"$Q_x$ [$L_0$]")
    for ax in axes[:, 0]:
        ax.set_ylabel(r"$Q_y$ [$L_0$]")
    handles, labels = [], []
    for ax in axes.ravel():
        h, lab = ax.get_legend_handles_labels()
        if h:
            handles, labels = h, lab
            break
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=9, markerscale=6)
    fig.suptitle(rf"Fig. 7: dumbbell elongations in start-up of shear, $\dot\gamma$ = {g:g} "
                 f"({len(data[next(iter(data))][1])} particles)", fontsize=11)
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    path = d / "fig7_Q_scatter.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {"fig7": str(path)}, notes


# ----------------------------------------------------------------------------- misc
def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _positive(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{s!r} must be a finite number >= 0")
    return v


def print_result(res, d):
    """Print the table, the figure notes and where the files are (analyse(d)'s result)."""
    print(res["table"])
    for n in res["figure_notes"]:
        print(n)
    if res["figures"]:
        print("figures: " + ", ".join(Path(f).name for f in res["figures"].values()) + f" in {d}")
    print(f"table: {Path(d) / 'table.txt'}, {Path(d) / 'table.json'}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                epilog="Reads DIR/gdot_*/timeseries.h5 (or DIR/timeseries.h5).")
    p.add_argument("dir", help="sweep folder (gdot_* run folders inside) or one run folder")
    p.add_argument("--steady-after", type=_positive, default=None, metavar="T",
                   help="average over t >= T (default: each run's output.steady_after)")
    p.add_argument("--block-time", type=_positive, default=None, metavar="T",
                   help="block length for the standard errors (default: each run's output.block_time)")
    p.add_argument("--no-figures", action="store_true", help="table only")
    a = p.parse_args(argv)
    if a.block_time is not None and a.block_time <= 0:
        p.error("--block-time must be positive")
    d = Path(a.dir)
    if not d.is_dir():
        p.error(f"{d} is not a folder")
    try:
        sys.stdout.reconfigure(errors="replace")
    except AttributeError:
        pass
    res = analyse(d, a.steady_after, a.block_time, figures=not a.no_figures)
    if not res["runs"]:
        print(f"parsph analyze: no run folders (gdot_*/ or timeseries.h5) in {d}", file=sys.stderr)
        return 1
    print_result(res, d)
    if res["n_analysed"] == 0:
        return 1
    return 1 if res["n_failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
