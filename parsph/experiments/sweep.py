#!/usr/bin/env python
"""Shear-rate sweep of parsph: the steady-shear experiment of Ellero et al. (2003), Figs. 2-7.

usage: python -m parsph sweep [CONFIG] [--rates R1,R2,...] [--np N] [--jobs J] [--out DIR]
                             [--discretisation smooth|paper] [--set KEY=VALUE ...] [--restart [FILE]]
                             [--status-seconds S] [--dry-run]

Runs one simulation per shear rate,
    python -m parsph run [CONFIG] --out DIR/gdot_<rate> --set lees_edwards.shear_rate=<rate> [--set ...]
as subprocesses (J at once, the largest rates first: they are the slowest), each writing
its output to DIR/gdot_<rate>/run.log. With --np N > 1 every run is launched as
    <repo>/.venv/bin/mpiexec -n N python -m mpi4py -m parsph run ...
(srun -n N ... inside a SLURM allocation); -m mpi4py turns an exception on any rank into
an abort of the job instead of a hang. --restart continues every rate from its
checkpoints/LATEST (--restart FILE: one rate, from FILE); the run folders are kept.
The largest rate also writes the particle snapshots of Fig. 7
(output.snapshot_times = [0.1, 0.3, 0.6, 1, 2, 4]) unless the configuration sets
snapshot_times. Without --restart a previous run in DIR/gdot_<rate> is replaced.

--discretisation smooth (the default) runs the paper's parameters in the discretisation that
reproduces its results: each particle carries the conformation tensor of its dumbbells
(polymer.representation = 'conformation', the K -> infinity limit of the sample dumbbells),
no background pressure (fluid.pressure_offset = c_s^2 rho0), summation density, and the
box-mean stress taken out of the momentum equation (sph.subtract_mean_stress = true: the
uniform part of Pi does nothing to a Lees-Edwards flow but breaks the particle lattice;
only with the conformation tensor: noisy sample dumbbells disorder the particles, and a
disordered arrangement needs the small positive pressure of the lattice). Each of these
four keys is set only where CONFIG leaves it at its default and --set does not name it. --discretisation
paper runs Eqs. 56-60 as printed (one stochastic Q per particle, continuity density, pressure
c_s^2 rho): the particle noise of that discretisation keeps it far from theory (docs/validation.md#the-papers-shear-experiment).

The rates and the configuration (for every rate) are checked before anything starts.
Every ~30 s one status line shows each running rate's last progress line; a failed run
is reported with the last lines of its log. At the end parsph.experiments.analyze analyses
DIR (table.txt, table.json, fig*.png) and its table is printed.

Exit status: 0 when every run succeeded, 1 when a run failed, 2 on bad input, 3 when a
run stopped with a checkpoint for resubmission, 130 when interrupted. (The physics verdict of the table is printed, it does not set the status.)
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # the checkout: its .venv launches the runs
DEFAULT_RATES = (0.1, 0.156, 0.4, 1.0, 2.5, 5.0, 10.0)
FIG7_SNAPSHOTS = "output.snapshot_times=[0.1,0.3,0.6,1.0,2.0,4.0]"
MPIEXEC = Path(sys.executable).parent / "mpiexec"  # the venv's launcher (tools/setup.sh)
# files the solver writes into a run folder (removed before a run replaces an old one)
RUN_FILES = ("timeseries.h5", "summary.json", "config.resolved.toml", "run.log")


class UsageError(Exception):
    """Bad command-line input: the message says what to change."""


# ----------------------------------------------------------------------------- input checks
def parse_rates(text):
    """'0.1,1,10' -> [0.1, 1.0, 10.0]; every rate a finite number > 0, no duplicates."""
    items = [s.strip() for s in str(text).split(",")]
    if not items or any(s == "" for s in items):
        raise UsageError(f"--rates {text!r}: give a comma-separated list of positive shear rates, e.g. --rates 0.1,1,10")
    rates = []
    for s in items:
        try:
            r = float(s)
        except ValueError:
            raise UsageError(f"--rates: {s!r} is not a number (expected positive shear rates, e.g. --rates 0.1,1,10)") from None
        if not math.isfinite(r) or r <= 0:
            raise UsageError(f"--rates: {s!r} is not a positive finite shear rate")
        rates.append(r)
    labels = [rate_label(r) for r in rates]
    dup = sorted({lab for lab in labels if labels.count(lab) > 1})
    if dup:
        raise UsageError(f"--rates: shear rate {', '.join(dup)} given more than once")
    return rates


def rate_label(r):
    return f"{r:g}"


def import_parsph_config():
    from .. import config
    from ..errors import ConfigError
    return config, ConfigError


def check_sets(sets, forbidden=("lees_edwards.shear_rate",), what="--rates"):
    for item in sets:
        if "=" not in item:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE, e.g. --set run.t_end=10")
        key = item.split("=", 1)[0].strip()
        if key in forbidden:
            raise UsageError(f"--set {key}: this tool sets {key} itself; use {what}")


def check_config(config_path, sets, overrides_per_job):
    """Load the configuration once per job (dt limits depend on the rate): ConfigError -> UsageError.

    overrides_per_job: {label: [KEY=VALUE, ...]}. Returns {label: resolved cfg dict}.
    """
    config, ConfigError = import_parsph_config()
    out = {}
    for label, extra in overrides_per_job.items():
        try:
            out[label] = config.load(config_path, list(extra) + list(sets))
        except ConfigError as e:
            raise UsageError(f"configuration ({label}): {e}") from None
    return out


def progress_set(cfg, status_seconds):
    """Progress lines twice per status line, unless the configuration sets run.progress_seconds."""
    config, _ = import_parsph_config()
    if cfg["run"]["progress_seconds"] != config.SCHEMA["run"]["progress_seconds"].default:
        return []
    return [f"run.progress_seconds={max(1.0, 0.5 * status_seconds):g}"]


# the runs of an experiment take no preset of their own: the experiment names its preset's keys with --set
NO_PRESET = ["--discretisation", "paper"]


def launch_prefix(np_):
    if np_ > 1:
        launcher = ["srun", "-n", str(np_)] if os.environ.get("SLURM_JOB_ID") else [str(MPIEXEC), "-n", str(np_)]
        return launcher + [sys.executable, "-m", "mpi4py", "-m", "parsph", "run"]
    return [sys.executable, "-m", "parsph", "run"]


def child_env():
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("NUMBA_NUM_THREADS", "1")
    env["PYTHONUNBUFFERED"] = "1"
    pp = env.get("PYTHONPATH", "")
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + pp if pp else "")
    return env


# ----------------------------------------------------------------------------- running jobs
def _fmt_time(sec):
    """parsph's duration format."""
    from ..runner import format_duration
    return format_duration(sec)


def tail_lines(path, n=20, max_bytes=16384):
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - max_bytes))
            text = f.read().decode(errors="replace")
    except OSError:
        return []
    lines = [s.rstrip() for s in text.splitlines() if s.strip()]
    return lines[-n:]


def last_progress(path):
    """The run's last progress line ('step i/n  t = ...'), else its last line."""
    lines = tail_lines(path, 40)
    for s in reversed(lines):
        if s.strip().startswith("step "):
            return re.sub(r"\s{2,}", "  ", s.strip())
    return re.sub(r"\s+", " ", lines[-1].strip())[:120] if lines else "(no output yet)"


def error_lines(path, limit=5):
    """Lines that state an error (parsph's own message first), deduplicated (one per MPI rank)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return []
    seen, out = set(), []
    # MPI ranks writing at once can put two messages on one line: split before each "parsph: error:"
    pieces = [q for line in text.splitlines() for q in re.split(r"(?=parsph: error:)", line)]
    for s in pieces:
        s = s.strip()
        if ("parsph: error:" in s or s.startswith(("Error", "error:")) or re.match(r"^\w*(Error|Exception):", s)) \
                and s not in seen:
            seen.add(s)
            out.append(s)
    return out[:limit]


class Job:
    def __init__(self, key, cmd, folder, label=None, keep_old=False):
        self.key = key                   # e.g. 10.0 (sort key)
        self.label = label or str(key)   # e.g. "gdot 10"
        self.cmd = cmd
        self.folder = Path(folder)
        self.log = self.folder / "run.log"
        self.proc = None
        self.logf = None
        self.t_start = None
        self.t_stop = None
        self.rc = None
        self.replaced = False
        self.stopped = False             # stopped by the sweep (interrupt), not failed
        self.keep_old = keep_old         # a restart continues the folder's run

    def clean(self):
        """Note whether a previous run is replaced; parsph deletes its files itself (--overwrite), under
        the folder's lock, so that a sweep never deletes the files of a run that still holds the folder."""
        self.replaced = any((self.folder / f).exists() for f in RUN_FILES if f != "run.log")

    def start(self, env):
        self.folder.mkdir(parents=True, exist_ok=True)
        if not self.keep_old:
            self.clean()
        self.logf = open(self.log, "a" if self.keep_old else "w")
        self.logf.write("# " + " ".join(_quote(c) for c in self.cmd) + "\n")
        self.logf.flush()
        self.t_start = time.monotonic()
        self.proc = subprocess.Popen(self.cmd, stdout=self.logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=env)

    def poll(self):
        if self.proc is None or self.rc is not None:
            return self.rc
        rc = self.proc.poll()
        if rc is not None:
            self.rc = rc
            self.t_stop = time.monotonic()
            self.logf.close()
        return rc

    @property
    def elapsed(self):
        if self.t_start is None:
            return 0.0
        return (self.t_stop or time.monotonic()) - self.t_start

    def failed_at_startup(self):
        """True when the run stopped before it wrote any time series (a set-up error)."""
        return self.rc not in (0, None) and not (self.folder / "timeseries.h5").is_file()


def _quote(s):
    s = str(s)
    return s if re.fullmatch(r"[\w@%+=:,./\[\]-]+", s) else "'" + s.replace("'", "'\\''") + "'"


class Interrupted(Exception):
    pass


def run_jobs(jobs, max_parallel, status_seconds=30.0, log=print, poll_seconds=0.5, abort_on_startup_failure=True):
    """Run jobs (in the given order), at most max_parallel at once. Returns (jobs_not_started, interrupted)."""
    env = child_env()
    waiting = list(jobs)
    running = []
    t0 = time.monotonic()
    last_status = time.monotonic()
    n_ok = n_fail = 0
    aborted = []
    old_term = signal.getsignal(signal.SIGTERM)
    old_int = signal.getsignal(signal.SIGINT)

    def on_term(signum, frame):
        raise Interrupted()

    signal.signal(signal.SIGTERM, on_term)
    # a sweep started with & from a script inherits SIGINT ignored: kill -INT would do nothing,
    # and runs stopped by hand would count as failures while the waiting ones start
    signal.signal(signal.SIGINT, on_term)
    try:
        while waiting or running:
            while waiting and len(running) < max_parallel:
                j = waiting.pop(0)
                j.start(env)
                running.append(j)
                log(f"[start {_fmt_time(time.monotonic() - t0)}] {j.label}: log {j.log}"
                    + ("  (replaces the previous run there)" if j.replaced else ""))
            time.sleep(poll_seconds)
            for j in list(running):
                if j.poll() is None:
                    continue
                running.remove(j)
                if j.rc == 0:
                    n_ok += 1
                    log(f"[done  {_fmt_time(time.monotonic() - t0)}] {j.label}: finished in {_fmt_time(j.elapsed)}")
                else:
                    n_fail += 1
                    report_failure(j, log)
                    if abort_on_startup_failure and j.failed_at_startup() and n_ok == 0 and waiting:
                        log(f"  not starting the {len(waiting)} remaining run(s): {j.label} failed at start-up, "
                            f"so they would fail the same way")
                        aborted.extend(waiting)
                        waiting.clear()
            now = time.monotonic()
            if running and now - last_status >= status_seconds:
                last_status = now
                parts = [f"{j.label}: {last_progress(j.log)}" for j in running]
                log(f"[status {_fmt_time(now - t0)}] {len(running)} running, {n_ok} done, {n_fail} failed, "
                    f"{len(waiting)} waiting | " + " | ".join(parts))
    except (KeyboardInterrupt, Interrupted):
        log(f"\ninterrupted: stopping {len(running)} running run(s) "
            f"({len(waiting)} not started); their partial output stays in place")
        stop_all(running)
        aborted.extend(waiting)
        return aborted, True
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
    return aborted, False


def stop_all(running, grace=10.0):
    """Stop the runs: a terminal Ctrl-C reached them already (same process group), so wait a moment,
    then SIGINT (parsph flushes its time series), SIGTERM, SIGKILL."""
    for sig, wait in ((None, 2.0), (signal.SIGINT, grace), (signal.SIGTERM, grace), (signal.SIGKILL, 5.0)):
        alive = [j for j in running if j.poll() is None]
        if not alive:
            break
        if sig is not None:
            for j in alive:
                try:
                    j.proc.send_signal(sig)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(j.poll() is None for j in alive):
            time.sleep(0.2)
    for j in running:
        j.poll()
        j.stopped = True


def report_failure(j, log, n=15):
    log(f"[FAILED] {j.label}: exit status {j.rc} after {_fmt_time(j.elapsed)}; log {j.log}")
    errs = error_lines(j.log)
    for s in errs:
        log(f"  | {s}")
    if errs:
        log("  last lines of the log:")
    for s in tail_lines(j.log, n):
        log(f"  > {s}")


# ----------------------------------------------------------------------------- main
def build_parser():
    p = argparse.ArgumentParser(prog="python -m parsph sweep", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[2:]))
    p.add_argument("config", nargs="?", help="TOML configuration (default: the paper's case)")
    p.add_argument("--rates", default=",".join(rate_label(r) for r in DEFAULT_RATES),
                   help="comma-separated shear rates (default: %(default)s)")
    p.add_argument("--np", dest="np_", type=int, default=1, metavar="N", help="MPI ranks per run (default 1)")
    p.add_argument("--jobs", type=int, default=None, metavar="J",
                   help="runs at once (default: max(1, cpu_count // N))")
    p.add_argument("--out", default="runs/shear", metavar="DIR", help="sweep folder (default: runs/shear)")
    p.add_argument("--discretisation", choices=import_parsph_config()[0].DISCRETISATIONS, default="smooth",
                   help="smooth (default): conformation tensor per particle, no background pressure, summation "
                        "density, mean stress subtracted, Wendland C2 kernel; samples (polymer.representation = samples) get the control-variate stress; paper: Eqs. 56-60 as printed (see the description)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="configuration override passed to every run (repeatable)")
    p.add_argument("--status-seconds", type=float, default=30.0, metavar="S",
                   help="interval of the status lines (default 30)")
    p.add_argument("--restart", nargs="?", const="LATEST", default=None, metavar="FILE",
                   help="continue each rate from DIR/gdot_<rate>/checkpoints/LATEST (FILE: one rate only)")
    p.add_argument("--dry-run", action="store_true", help="check the input and print the commands, run nothing")
    return p


# run.t_end of a smooth sweep [lambda_H] (where CONFIG and --set leave it): its runs are deterministic,
# so 4 blocks of 5 lambda_H after t = 5 resolve the averages to < 0.1 %, and 7 rates end in ~15 min
# on 2 cores; the paper's noisy discretisation keeps the default 40
SMOOTH_T_END = 25.0


def discretisation_sets(config_path, sets, name):
    """The --set items of --discretisation `name` (parsph.config.discretisation_assignments) for the keys
    that CONFIG leaves at their defaults and --set does not name; smooth: also run.t_end = SMOOTH_T_END."""
    if name == "paper":
        return []
    config, ConfigError = import_parsph_config()
    try:  # the preset may be what makes the --set values consistent: validated after it (check_config)
        cfg = config.load(config_path, list(sets), validate=False)
        return config.discretisation_assignments(name, cfg, sets, extra=[("run.t_end", SMOOTH_T_END)])
    except ConfigError as e:
        raise UsageError(f"configuration: {e}") from None


def plan(args):
    """Validate everything and return the job list (largest rate first). Raises UsageError."""
    rates = parse_rates(args.rates)
    if args.np_ < 1:
        raise UsageError(f"--np {args.np_}: need at least 1 rank")
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs {args.jobs}: need at least 1")
    if not (args.status_seconds > 0):
        raise UsageError("--status-seconds must be positive")
    if args.restart not in (None, "LATEST") and len(rates) != 1:
        raise UsageError(f"--restart {args.restart} names one checkpoint: give one rate with --rates")
    if args.np_ > 1 and not os.access(MPIEXEC, os.X_OK) and not os.environ.get("SLURM_JOB_ID"):
        raise UsageError(f"--np {args.np_} needs {MPIEXEC} (run ./run setup)")
    check_sets(args.sets)
    config_path = str(Path(args.config).resolve()) if args.config else None
    if args.config and not Path(args.config).is_file():
        raise UsageError(f"configuration file {args.config} not found")
    # the discretisation's keys go first, so that CONFIG-independent --set items still win; per rate, since
    # a preset value may depend on it (the background pressure of noisy samples below gdot = 1)
    rates = sorted(rates, reverse=True)
    user_sets = list(args.sets)
    presets = {r: discretisation_sets(config_path, user_sets + [f"lees_edwards.shear_rate={r!r}"],
                                      args.discretisation) for r in rates}
    args.preset = presets[rates[0]]
    args.preset_by_rate = {r: p for r, p in presets.items() if p != args.preset}
    args.sets = args.preset + user_sets
    top = rate_label(rates[0])
    base = check_config(config_path, args.sets, {f"gdot = {top}": [f"lees_edwards.shear_rate={rates[0]!r}"]})
    cfg0 = base[f"gdot = {top}"]
    config, _ = import_parsph_config()
    d0 = config.resolve(cfg0)
    most = config.max_ranks(d0.lengths, d0.cutoff, d0.skin)
    if args.np_ > most:
        raise UsageError(f"--np {args.np_}: the slabs would be thinner than rc + skin = {d0.cutoff + d0.skin:g}; "
                         f"use at most {most} ranks for this box and cutoff")
    user_snapshots = bool(cfg0["output"]["snapshot_times"])
    per_job = {}
    for r in rates:
        extra = [f"lees_edwards.shear_rate={r!r}"] + progress_set(cfg0, args.status_seconds)
        if r == rates[0] and not user_snapshots:
            extra.append(FIG7_SNAPSHOTS)
        per_job[r] = extra
    for r in rates:
        check_config(config_path, presets[r] + user_sets, {f"gdot = {rate_label(r)}": per_job[r]})
    out = Path(args.out).resolve()
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {args.out}: exists and is not a folder")
    jobs = []
    for r in rates:
        folder = out / f"gdot_{rate_label(r)}"
        cmd = launch_prefix(args.np_) + ([config_path] if config_path else []) + ["--out", str(folder)]
        if args.restart is None or config_path:
            cmd += NO_PRESET  # the sweep applies its preset itself, as the --set items it prints
        if args.restart is not None:
            cmd += ["--restart"] + ([str(Path(args.restart).resolve())] if args.restart != "LATEST" else [])
        else:
            cmd += ["--overwrite"]  # "without --restart a previous run in DIR/gdot_<rate> is replaced"
        for s in per_job[r] + presets[r] + user_sets:
            cmd += ["--set", s]
        jobs.append(Job(r, cmd, folder, label=f"gdot {rate_label(r)}", keep_old=args.restart is not None))
    n_jobs = args.jobs if args.jobs is not None else max(1, (os.cpu_count() or 1) // args.np_)
    return jobs, min(n_jobs, len(jobs)), out


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        jobs, n_jobs, out = plan(args)
    except UsageError as e:
        print(f"sweep: error: {e}", file=sys.stderr)
        return 2
    try:
        sys.stdout.reconfigure(line_buffering=True, errors="replace")
    except AttributeError:
        pass
    print(f"sweep: {len(jobs)} shear rate(s) {', '.join(rate_label(j.key) for j in jobs)} into {out}, "
          f"{n_jobs} at once, {args.np_} rank(s) each")
    preset = args.preset
    print(f"sweep: discretisation {args.discretisation}" + (f" ({', '.join(preset)})" if preset else
                                                           " (the configuration's own)"))
    for rate, items in args.preset_by_rate.items():
        print(f"sweep: gdot {rate_label(rate)}: " + ", ".join(s for s in items if s not in preset))
    if args.dry_run:
        for j in jobs:
            print(" ".join(_quote(c) for c in j.cmd) + f"  > {j.log}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    aborted, interrupted = run_jobs(jobs, n_jobs, args.status_seconds)
    resumable = [j for j in jobs if j.rc == 3]  # parsph stopped for resubmission, checkpoint written
    failed = [j for j in jobs if j.rc not in (0, 3, None) and not j.stopped]
    stopped = [j for j in jobs if j.stopped]
    record = {"argv": sys.argv, "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t0)),
              "wall_seconds": time.time() - t0, "np": args.np_, "jobs": n_jobs,
              "runs": [{"shear_rate": j.key, "folder": str(j.folder), "command": j.cmd, "exit_status": j.rc, "stopped": j.stopped,
                        "wall_seconds": j.elapsed, "started": j.t_start is not None} for j in jobs]}
    (out / "sweep.json").write_text(json.dumps(record, indent=2) + "\n")

    print()
    if any((j.folder / "timeseries.h5").is_file() for j in jobs):
        try:
            from . import analyze as analyze_sweep
            analyze_sweep.print_result(analyze_sweep.analyse(out), out)
        except Exception as e:  # the runs' outcome matters more than a plotting problem
            import traceback
            traceback.print_exc()
            print(f"sweep: the analysis failed ({type(e).__name__}: {e}); rerun python -m parsph analyze {out}")
            if not failed and not interrupted:
                return 1
    else:
        print("sweep: no run wrote a time series: nothing to analyse")
    print()
    ok = [j for j in jobs if j.rc == 0]
    msg = f"sweep: {len(ok)} of {len(jobs)} runs finished in {_fmt_time(time.time() - t0)}"
    if failed:
        msg += f"; FAILED: {', '.join(j.label for j in failed)} (see run.log in each folder)"
    if stopped:
        msg += f"; stopped: {', '.join(j.label for j in stopped)}"
    if resumable:
        msg += (f"; stopped with a checkpoint (signal, STOP file or run.max_wall_hours): "
                f"{', '.join(j.label for j in resumable)}; continue with the same command and --restart")
    if aborted:
        msg += f"; not run: {', '.join(j.label for j in aborted)}"
    print(msg)
    if interrupted:
        return 130
    if failed or aborted:
        return 1
    return 3 if resumable else 0


if __name__ == "__main__":
    sys.exit(main())
