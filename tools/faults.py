"""Fault injection: what a run folder holds after the faults of a cluster, and whether the restart is exact.

    ./run python tools/faults.py [--ranks 1,2] [--scenario NAME ...] [--keep DIR]

Each scenario runs the same small sheared box (deterministic pair sums, a checkpoint every
CHECKPOINT_EVERY steps, time-series rows buffered for as long as possible) through the command
line, injects its fault, restarts with --restart where the fault left a checkpoint, and compares
the folder with an uninterrupted run on the same number of ranks:

  kill -9            SIGKILL to the whole job at a random moment after the first checkpoint
  SIGTERM            SIGTERM to the launcher (what schedulers send at the time limit): exit 3 expected
  STOP file          touch OUT/STOP: exit 3 expected
  SIGSTOP/SIGCONT    the job suspended for 2 s and resumed (a preempting scheduler): exit 0 expected
  disk full          the run folder on a small tmpfs that fills up (root only): the run must stop with a
                     message; the folder is then copied to a larger disk and restarted
  concurrent run     a second run into the same folder while the first steps: refused (exit 2)

Columns: the exit code of the faulted run (and of the second run for 'concurrent run'), of the
restart, the reference rows missing from the final time series, rows duplicated or differing
from the reference, and whether the final particle state equals the reference bitwise.
"""
import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETS = ["box.lengths=[1.0, 1.0]", "sph.n_particles=1600", "sph.cutoff=0.09", "sph.skin=0.02",
        "fluid.input_units=reduced", "fluid.c_s=5.0", "polymer.C2=0.1", "polymer.C4=1.0",
        "run.deterministic=true", "run.t_end=6.0", "run.progress_seconds=0.5",
        "output.timeseries_every=0.02", "output.flush_seconds=1e6", "output.checkpoint_every_steps=150"]
SCENARIOS = ("kill -9", "SIGTERM", "STOP file", "SIGSTOP/SIGCONT", "disk full", "concurrent run")
STATE = ("x", "v", "Q", "rho")


def command(ranks, out, *extra):
    py = [sys.executable, "-m", "parsph", "run", "--out", str(out)]
    launcher = [str(Path(sys.executable).parent / "mpiexec"), "-n", str(ranks)] if ranks > 1 else []
    return launcher + py + [a for s in SETS for a in ("--set", s)] + list(extra)


def environment():
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    return dict(env, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")


def start(ranks, out, *extra):
    """The run in its own session (so that the whole job can be signalled), once it steps."""
    proc = subprocess.Popen(command(ranks, out, *extra), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=environment(), start_new_session=True)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.strip().startswith("step "):
            break
    return proc, lines


def finish(proc, lines, timeout=600):
    rest, _ = proc.communicate(timeout=timeout)
    return proc.returncode, "".join(lines) + (rest or "")


def run(ranks, out, *extra):
    r = subprocess.run(command(ranks, out, *extra), capture_output=True, text=True, env=environment(), timeout=900)
    return r.returncode, r.stdout + r.stderr


def wait_for_checkpoint(out, timeout=120):
    latest = Path(out) / "checkpoints" / "LATEST"
    t0 = time.monotonic()
    while not latest.is_file() and time.monotonic() - t0 < timeout:
        time.sleep(0.05)


def restart(ranks, out):
    return run(ranks, out, "--restart")


def compare(out, ref):
    """(rows missing, rows duplicated or differing, final state bitwise equal) against the reference."""
    try:
        with h5py.File(Path(out) / "timeseries.h5", "r") as f, h5py.File(Path(ref) / "timeseries.h5", "r") as g:
            steps, ref_steps = f["step"][()], g["step"][()]
            missing = len(set(ref_steps.tolist()) - set(steps.tolist()))
            bad = len(steps) - len(set(steps.tolist()))
            common = np.intersect1d(steps, ref_steps)
            ia, ib = np.searchsorted(steps, common), np.searchsorted(ref_steps, common)
            if np.all(np.diff(steps) > 0):
                for name in f:
                    if isinstance(f[name], h5py.Dataset) and name != "wall_seconds":
                        a, b = f[name][()][ia], g[name][()][ib]
                        differ = ~np.all(np.equal(a, b) | (np.isnan(a) & np.isnan(b)), axis=tuple(range(1, a.ndim)))
                        bad += int(np.count_nonzero(differ))
    except OSError:
        return "all", "-", "no time series"
    name = (Path(ref) / "checkpoints" / "LATEST").read_text().strip()
    try:
        with h5py.File(Path(out) / "checkpoints" / name, "r") as f, \
                h5py.File(Path(ref) / "checkpoints" / name, "r") as g:
            oa, ob = np.argsort(f["gid"][()]), np.argsort(g["gid"][()])
            same = all(np.array_equal(f[k][()][oa], g[k][()][ob]) for k in STATE)
    except OSError:
        same = None
    return missing, bad, {True: "yes", False: "NO", None: "no final checkpoint"}[same]


def scenario(name, ranks, work, ref):
    out = work / f"{name.replace(' ', '_').replace('/', '_')}_{ranks}"
    note = ""
    if name == "kill -9":
        proc, lines = start(ranks, out)
        wait_for_checkpoint(out)
        time.sleep(random.Random(ranks).uniform(0.2, 1.5))
        os.killpg(proc.pid, signal.SIGKILL)
        code, _ = finish(proc, lines)
    elif name == "SIGTERM":
        proc, lines = start(ranks, out)
        proc.send_signal(signal.SIGTERM)  # to the launcher only, as a scheduler does
        code, _ = finish(proc, lines)
    elif name == "STOP file":
        proc, lines = start(ranks, out)
        (out / "STOP").write_text("")
        code, _ = finish(proc, lines)
    elif name == "SIGSTOP/SIGCONT":
        proc, lines = start(ranks, out)
        os.killpg(proc.pid, signal.SIGSTOP)
        time.sleep(2.0)
        os.killpg(proc.pid, signal.SIGCONT)
        code, _ = finish(proc, lines)
    elif name == "disk full":
        if os.geteuid() != 0:
            return [name, ranks, "-", "-", "-", "-", "skipped (needs root to mount a small tmpfs)"]
        small = work / "small_disk"
        small.mkdir(exist_ok=True)
        if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(small)]).returncode:
            return [name, ranks, "-", "-", "-", "-", "skipped (mount failed)"]
        try:
            code, text = run(ranks, small / "run", "--set", "output.snapshot_every=0.05")
            note = next((ln.split(" in /")[0].strip() for ln in text.splitlines() if "parsph: error" in ln), "")
            shutil.copytree(small / "run", out)
        finally:
            subprocess.run(["umount", str(small)])
        (out / "run.lock").unlink(missing_ok=True)
    elif name == "concurrent run":
        proc, lines = start(ranks, out)
        second, text = run(ranks, out, "--set", "lees_edwards.shear_rate=2")
        code_first, _ = finish(proc, lines)
        code = f"{code_first} / second {second}"
        missing, bad, same = compare(out, ref)
        return [name, ranks, code, "-", missing, bad, same]
    else:
        raise ValueError(name)
    rcode = "-"
    if (out / "checkpoints" / "LATEST").is_file() and name != "SIGSTOP/SIGCONT":
        rcode, text = restart(ranks, out)
        if rcode:
            note = note or text.strip().splitlines()[-1][:90]
    missing, bad, same = compare(out, ref)
    return [name, ranks, code, rcode, missing, bad, same + (f"; {note}" if note else "")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ranks", default="1,2", help="comma-separated rank counts (default 1,2)")
    ap.add_argument("--scenario", action="append", choices=SCENARIOS, help="run only these (repeatable)")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep it (default: a temporary folder)")
    args = ap.parse_args(argv)
    work = Path(args.keep or tempfile.mkdtemp(prefix="parsph-faults-"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.monotonic()
    try:
        for ranks in map(int, args.ranks.split(",")):
            ref = work / f"reference_{ranks}"
            code, text = run(ranks, ref)
            if code:
                sys.exit(f"faults: the reference run on {ranks} rank(s) failed:\n{text}")
            for name in args.scenario or SCENARIOS:
                rows.append(scenario(name, ranks, work, ref))
                print(f"faults: {name} on {ranks} rank(s) done [{time.monotonic() - t0:.0f} s]", file=sys.stderr)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    head = ["scenario", "ranks", "exit code", "restart exit code", "rows missing", "rows duplicated/differing",
            "final state bitwise = uninterrupted run"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(map(str, r)) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
