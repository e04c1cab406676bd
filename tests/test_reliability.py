"""Run folders that cannot be mixed up, time series that survive kill -9, clean refusals (issue 12).

Every test drives the command line as a user (or a job script) would, in subprocesses, and
checks what is on disk afterwards.
"""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from util import launcher_env

SMALL = ["box.lengths=[1.0, 1.0]", "sph.n_particles=256", "sph.cutoff=0.25", "sph.skin=0.05",
         "fluid.input_units=reduced", "fluid.c_s=5.0", "polymer.C2=0.1", "polymer.C4=1.0",
         "run.progress_seconds=0", "run.deterministic=true", "output.timeseries_every=0.02"]
# long enough to be caught while it steps (it prints a progress line every 0.2 s)
LONG = ["sph.n_particles=1600", "sph.cutoff=0.09", "run.t_end=40", "run.progress_seconds=0.2"]
ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def sets(*items):
    return [a for s in items for a in ("--set", s)]


def parsph(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "parsph", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env or ENV)


def start(args, launcher=(), env=None):
    """A run in the background, returned once it prints its first progress line."""
    proc = subprocess.Popen([*launcher, sys.executable, "-m", "parsph", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env or ENV)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.strip().startswith("step "):
            return proc, lines
    raise AssertionError("the run ended before stepping:\n" + "".join(lines))


def steps_of(folder):
    with h5py.File(Path(folder) / "timeseries.h5", "r") as f:
        return f["step"][()].tolist()


def series(folder):
    with h5py.File(Path(folder) / "timeseries.h5", "r") as f:
        return {k: f[k][()] for k in f if isinstance(f[k], h5py.Dataset)}, dict(f.attrs)


def folder_bytes(folder):
    """Every file of a folder tree (path -> bytes): to show that a refused command changed none."""
    return {p: p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file() and p.name != "run.lock"}


def run_id_of(path):
    with h5py.File(path, "r") as f:
        return str(f.attrs["run_id"])


@pytest.fixture
def finished_run(tmp_path):
    """A run of 36 steps (checkpoints at 18 and 36, the last one the restart point)."""
    out = tmp_path / "first"
    r = parsph("run", "--out", out, *sets(*SMALL, "run.t_end=0.41", "output.checkpoint_every_steps=18"))
    assert r.returncode == 0, r.stdout + r.stderr
    return out


# ------------------------------------------------------------------ the folder is held by one run
@pytest.mark.parametrize("lock", ["flock", "file"])
def test_a_second_run_into_a_held_folder_is_refused_naming_the_holder(tmp_path, lock):
    out = tmp_path / "same"
    env = dict(ENV, PARSPH_LOCK=lock)
    first, lines = start(["run", "--out", out, *sets(*SMALL, *LONG)], env=env)
    try:
        second = parsph("run", "--out", out, *sets(*SMALL, *LONG, "lees_edwards.shear_rate=2"), env=env)
        assert second.returncode == 2, second.stdout + second.stderr
        assert "is in use by another parsph run" in second.stderr
        assert f"host {socket.gethostname()}, pid {first.pid}, started " in second.stderr
        assert "initial rates" not in second.stdout  # refused before any work
    finally:
        (out / "STOP").write_text("")
        rest, _ = first.communicate(timeout=120)
    assert first.returncode == 3, "".join(lines) + rest
    data, attrs = series(out)
    assert np.all(np.diff(data["step"]) > 0) and np.all(data["shear_rate"] == 1.0)  # one run's rows only
    ckpts = sorted((out / "checkpoints").glob("ckpt_*.h5"))
    assert ckpts and {run_id_of(p) for p in ckpts} == {str(attrs["run_id"])}


def test_a_stale_fallback_lock_is_taken_over_and_a_live_one_is_not(tmp_path):
    from parsph.io.runfolder import LOCK_NAME, STALE_SECONDS
    out = tmp_path / "r"
    out.mkdir()
    env = dict(ENV, PARSPH_LOCK="file")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock = out / LOCK_NAME
    # a live holder on another node (fresh heartbeat): refused
    lock.write_text(json.dumps({"host": "node-17", "pid": 4242, "started_utc": "2026-01-01T00:00:00Z"}))
    r = parsph("run", "--out", out, *sets(*SMALL, "run.t_end=0.1"), env=env)
    assert r.returncode == 2 and "host node-17, pid 4242" in r.stderr, r.stderr
    # the same holder without a heartbeat for longer than STALE_SECONDS: taken over
    old = time.time() - 2 * STALE_SECONDS
    os.utime(lock, (old, old))
    r = parsph("run", "--out", out, *sets(*SMALL, "run.t_end=0.1"), env=env)
    assert r.returncode == 0 and "took over the stale lock" in r.stdout, r.stdout + r.stderr
    # a holder on this host whose process has ended: taken over at once
    lock.write_text(json.dumps({"host": socket.gethostname(), "pid": dead.pid, "started_utc": "x"}))
    r = parsph("run", "--out", out, "--restart", *sets("run.t_end=0.2"), env=env)
    assert r.returncode == 0 and f"pid {dead.pid} on this host, has ended" in r.stdout, r.stdout + r.stderr
    assert not lock.exists()  # the fallback lock is removed when the run ends


def test_a_new_run_into_a_used_folder_is_refused_and_overwrite_clears_it(finished_run):
    out = finished_run
    before = folder_bytes(out)
    r = parsph("run", "--out", out, *sets(*SMALL, "run.t_end=0.2", "lees_edwards.shear_rate=2"))
    assert r.returncode == 2 and "already holds a run" in r.stderr and "--overwrite" in r.stderr
    assert folder_bytes(out) == before
    r = parsph("run", "--out", out, "--overwrite", *sets(*SMALL, "run.t_end=0.2", "lees_edwards.shear_rate=2"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "--overwrite: deleted" in r.stdout
    data, attrs = series(out)
    assert np.all(data["shear_rate"] == 2.0) and data["step"][0] == 0
    ckpts = sorted((out / "checkpoints").glob("ckpt_*.h5"))
    assert len(ckpts) == 1 and run_id_of(ckpts[0]) == str(attrs["run_id"])  # the old run's two are gone


def test_rotation_deletes_only_this_runs_checkpoints(finished_run, tmp_path):
    other = tmp_path / "other"
    r = parsph("run", "--out", other, *sets(*SMALL, "run.t_end=0.1"))
    assert r.returncode == 0, r.stderr
    foreign = finished_run / "checkpoints" / "ckpt_000000000001.h5"  # older by name than all of this run's
    foreign.write_bytes(next((other / "checkpoints").glob("ckpt_*.h5")).read_bytes())
    r = parsph("run", "--out", finished_run, "--restart",
               *sets("run.t_end=1.0", "output.checkpoint_every_steps=18", "output.checkpoint_keep=1"))
    assert r.returncode == 0, r.stdout + r.stderr
    names = sorted(p.name for p in (finished_run / "checkpoints").glob("ckpt_*.h5"))
    assert names == ["ckpt_000000000001.h5", "ckpt_000000000088.h5"]


# ------------------------------------------------------------------ the time series and kill -9
KILL_AFTER_CHECKPOINT = """
import os, signal, sys
from parsph import simulation, __main__ as cli
write = simulation.Simulation.write_checkpoint
def write_then_die(self, folder):
    path = write(self, folder)
    if self.step >= 40:
        os.kill(os.getpid(), signal.SIGKILL)   # kill -9 just after the checkpoint counts
    return path
simulation.Simulation.write_checkpoint = write_then_die
sys.exit(cli.main(sys.argv[1:]))
"""


def test_kill_9_after_a_checkpoint_loses_no_rows_and_the_restart_is_bitwise(tmp_path):
    cfg = sets(*SMALL, "run.t_end=1.0", "output.checkpoint_every_steps=20", "output.flush_seconds=1e6")
    ref = parsph("run", "--out", tmp_path / "ref", *cfg)
    assert ref.returncode == 0, ref.stderr
    script = tmp_path / "kill.py"
    script.write_text(KILL_AFTER_CHECKPOINT)
    out = tmp_path / "killed"
    r = subprocess.run([sys.executable, str(script), "run", "--out", str(out), *cfg], capture_output=True,
                       text=True, env=ENV, timeout=300)
    assert r.returncode == -signal.SIGKILL, r.stdout + r.stderr
    assert (out / "checkpoints" / "LATEST").read_text().strip() == "ckpt_000000000040.h5"
    assert steps_of(out)[-1] == 40  # the buffered rows were written before the checkpoint
    r = parsph("run", "--out", out, "--restart")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "rows up to step 40 kept (checked against the checkpoint: complete)" in r.stdout
    a, _ = series(tmp_path / "ref")
    b, _ = series(out)
    assert b["step"].tolist() == a["step"].tolist()
    for k in a:
        if k != "wall_seconds":
            assert np.array_equal(a[k], b[k], equal_nan=True), k
    with h5py.File(tmp_path / "ref" / "checkpoints" / "ckpt_000000000088.h5") as fa, \
            h5py.File(out / "checkpoints" / "ckpt_000000000088.h5") as fb:
        for k in ("x", "v", "Q", "rho"):
            assert np.array_equal(fa[k][()], fb[k][()]), k


def test_a_restart_refuses_a_time_series_with_missing_rows(finished_run):
    out = finished_run
    with h5py.File(out / "timeseries.h5", "a") as f:  # lose the rows after step 18
        keep = int(np.searchsorted(f["step"][()], 18, side="right"))
        for k in f:
            if isinstance(f[k], h5py.Dataset):
                f[k].resize(keep, axis=0)
    before = folder_bytes(out)
    r = parsph("run", "--out", out, "--restart", *sets("run.t_end=0.6"))
    assert r.returncode == 2, r.stdout + r.stderr
    assert "rows after step 18 up to step 36 are missing (9 rows)" in r.stderr and "--new-timeseries" in r.stderr
    assert folder_bytes(out) == before
    r = parsph("run", "--out", out, "--restart", "--new-timeseries", *sets("run.t_end=0.6"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "starts a new time series at step 36" in r.stdout
    kept = out / "timeseries.before_step_36.h5"
    assert kept.read_bytes() == before[out / "timeseries.h5"]  # renamed, not changed
    data, attrs = series(out)
    assert data["step"][0] == 36 and attrs["first_step"] == 36 and data["step"][-1] == 53


@pytest.mark.parametrize("damage", ["missing", "truncated"])
def test_a_restart_without_a_usable_time_series(finished_run, tmp_path, damage):
    """Same folder: refused, no file changed. New folder: a new series at the checkpoint step."""
    out = finished_run
    ts = out / "timeseries.h5"
    if damage == "missing":
        ts.unlink()
    else:
        ts.write_bytes(ts.read_bytes()[:2000])
    before = folder_bytes(out)
    r = parsph("run", "--out", out, "--restart", *sets("run.t_end=0.6"))
    says = "does not exist" if damage == "missing" else "is not a readable HDF5 file"
    assert r.returncode == 2 and says in r.stderr and "--new-timeseries" in r.stderr, r.stderr
    assert folder_bytes(out) == before and ts.exists() == (damage == "truncated")
    new = tmp_path / "continued"
    r = parsph("run", "--out", new, "--restart", out / "checkpoints" / "ckpt_000000000036.h5", *sets("run.t_end=0.6"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "warning: this restart starts a new time series at step 36" in r.stdout
    assert steps_of(new)[0] == 36 and steps_of(new)[-1] == 53
    assert folder_bytes(out) == before  # the original folder is only read


def test_sigterm_to_mpiexec_checkpoints_and_exits_3(tmp_path):
    """What a scheduler does at the time limit: SIGTERM to the launcher; the job must exit 3 (resubmit)."""
    mpiexec = Path(sys.executable).parent / "mpiexec"
    out = tmp_path / "job"
    proc, lines = start(["run", "--out", out, *sets(*SMALL, *LONG)], launcher=(str(mpiexec), "-n", "2"),
                        env=dict(launcher_env(), PYTHONUNBUFFERED="1"))
    proc.send_signal(signal.SIGTERM)
    rest, _ = proc.communicate(timeout=120)
    assert proc.returncode == 3, "".join(lines) + rest
    assert "checkpoint written" in rest
    latest = out / "checkpoints" / (out / "checkpoints" / "LATEST").read_text().strip()
    with h5py.File(latest, "r") as f:
        stopped_at, t = int(f.attrs["step"]), float(f.attrs["time"])
    assert steps_of(out)[-1] == stopped_at
    r = parsph("run", "--out", out, "--restart", *sets(f"run.t_end={t + 0.1}"))
    assert r.returncode == 0 and f"rows up to step {stopped_at} kept" in r.stdout, r.stdout + r.stderr


# ------------------------------------------------------------------ refusals that say what is the case
def test_an_unusable_out_is_refused_before_any_work(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, says in ((a_file, "is an existing file, not a folder"), (a_file / "sub", "cannot create the run folder")):
        r = parsph("run", "--out", out, *sets(*SMALL, "run.t_end=0.1"))
        assert r.returncode == 2 and says in r.stderr, r.stdout + r.stderr
        assert "Traceback" not in r.stderr and "initial rates" not in r.stdout
    if os.geteuid() != 0:
        ro = tmp_path / "read_only"
        ro.mkdir()
        ro.chmod(0o500)
        r = parsph("run", "--out", ro, *sets(*SMALL, "run.t_end=0.1"))
        assert r.returncode == 2 and "not writable" in r.stderr and "initial rates" not in r.stdout, r.stderr


def test_an_unusable_out_on_a_read_only_file_system(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = os.geteuid() == 0 and subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)],
                                                   capture_output=True).returncode == 0
    if not mounted:
        pytest.skip("needs root to mount a read-only tmpfs (the chmod case is in the test above)")
    try:
        r = parsph("run", "--out", ro / "run", *sets(*SMALL, "run.t_end=0.1"))
        assert r.returncode == 2 and "Read-only file system" in r.stderr, r.stdout + r.stderr
        assert "initial rates" not in r.stdout and "Traceback" not in r.stderr
    finally:
        subprocess.run(["umount", str(ro)])


def test_restart_refusals_say_what_is_really_the_case(finished_run):
    out = finished_run
    r = parsph("run", "--out", out, "--restart", out / "timeseries.h5")
    assert r.returncode == 2 and "is a parsph time series, not a checkpoint" in r.stderr, r.stderr
    r = parsph("run", "--out", out, "--restart", out / "checkpoints")
    assert r.returncode == 2 and "is a folder" in r.stderr, r.stderr
    before = folder_bytes(out)
    r = parsph("run", "--out", out, "--restart")  # run.t_end of the checkpoint is reached
    assert r.returncode == 0 and "nothing to run: the checkpoint is at step 36" in r.stdout, r.stdout + r.stderr
    assert "done:" not in r.stdout and folder_bytes(out) == before
    (out / "checkpoints" / "LATEST").write_text("")
    r = parsph("run", "--out", out, "--restart")
    assert r.returncode == 2 and "is empty" in r.stderr and "ckpt_000000000036.h5" in r.stderr, r.stderr


def test_stale_temporary_files_are_removed_when_the_run_starts(finished_run):
    out = finished_run
    stale = [out / "checkpoints" / "ckpt_000000000054.h5.tmp", out / "checkpoints" / "LATEST.tmp",
             out / "snapshots" / "snap_000000054.h5.tmp"]
    for p in stale:
        p.write_bytes(b"half written")
    r = parsph("run", "--out", out, "--restart", *sets("run.t_end=0.6"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "removed 3 temporary file(s) left by an interrupted run" in r.stdout
    assert not any(p.exists() for p in stale)


def test_snapshot_every_keeps_the_last_step():
    """output.snapshot_every = 0.5 with a dt whose rounded interval (1056 steps) does not divide the run
    (52786 steps to t = 25): the snapshot at t_end is still taken, as the time series takes its last row."""
    from types import SimpleNamespace
    from parsph.runner import SnapshotOutput
    dt = 25.0 / 52786
    sim = SimpleNamespace(cfg={"output": {"snapshot_every": 0.5, "snapshot_times": []}}, dt=dt,
                          d=SimpleNamespace(n_steps=52786))
    out = SnapshotOutput(sim)
    steps = out.steps()
    assert out.every == 1056 and 52786 % 1056 != 0
    assert max(steps) == 52786 and out.due(52786) and out.due(1056) and not out.due(1057)
    assert len(steps) == 50  # 49 whole intervals and the end
