"""parsph.open_run: the reader API against the files read directly with h5py, json and tomllib, and while
a run (a separate process) is still writing."""
import json
import os
import subprocess
import sys
import time
import tomllib

import h5py
import numpy as np
import pytest

import parsph
from parsph.io.reader import RunFolderError
from parsph.io.schema import TIMESERIES


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reader") / "run"
    cfg = parsph.load_config(None, ["box.lengths=[0.6, 0.6]", "sph.n_particles=900", "sph.cutoff=0.08",
                                    "run.t_end=0.1", "output.snapshot_times=[0.02, 0.05, 0.1]",
                                    "run.progress_seconds=0"])
    sim = parsph.Simulation(cfg, out_dir=folder, log=lambda *a: None)
    sim.run()
    return folder, sim


def test_timeseries_config_parameters_and_summary(finished):
    folder, sim = finished
    run = parsph.open_run(folder)
    ts = run.timeseries
    parameters = run.parameters
    with h5py.File(folder / "timeseries.h5", "r", locking=False) as f:
        assert set(ts) == {k for k in f if isinstance(f[k], h5py.Dataset)}
        for name in f:
            if isinstance(f[name], h5py.Dataset):
                assert np.array_equal(ts[name], f[name][()], equal_nan=True)
        assert parameters["dt"] == f["parameters"].attrs["dt"] == sim.dt
    assert all(ts.units[name] == units for name, (units, _) in TIMESERIES.items())
    assert ts["time"][-1] == pytest.approx(0.1, abs=sim.dt)
    with open(folder / "config.resolved.toml", "rb") as f:
        assert run.config == tomllib.load(f)
    assert run.config["sph"]["n_particles"] == 900
    assert run.summary == json.loads((folder / "summary.json").read_text())


def test_snapshots_by_time_and_step(finished):
    folder, sim = finished
    run = parsph.open_run(folder)
    files = run.snapshots
    steps = [s.step for s in files]
    assert steps == sorted(steps) and len(files) == 3  # the three snapshot_times
    near = run.snapshot(time=0.045)
    assert near.step == files[1].step and near.time == pytest.approx(0.05, abs=sim.dt)
    exact = run.snapshot(step=files[0].step)
    assert exact.time == files[0].time and np.array_equal(exact["id"], np.arange(900))
    last = run.snapshot()
    with h5py.File(files[-1].path, "r", locking=False) as f:
        order = np.argsort(f["id"][()])
        assert np.array_equal(last["Q2"], f["Q2"][()][order]) and np.array_equal(last["r"], f["r"][()][order])
    with pytest.raises(RunFolderError, match="no snapshot at step 7"):
        run.snapshot(step=7)


def test_not_a_run_folder(tmp_path):
    with pytest.raises(RunFolderError, match="not a parsph run folder"):
        parsph.open_run(tmp_path)


def test_reading_while_the_run_writes(tmp_path):
    """A run in another process, flushing rows every 0.2 s: the reader sees a growing time series and no
    summary while it goes on; stopped (SIGTERM: checkpoint, exit 3), every row it had seen is still there."""
    folder = tmp_path / "live"
    cmd = [sys.executable, "-m", "parsph", "run", "--out", str(folder), "--set", "run.t_end=1000",
           "--set", "output.flush_seconds=0.2", "--set", "run.progress_seconds=0", "--set", "box.lengths=[0.6, 0.6]",
           "--set", "sph.n_particles=900", "--set", "sph.cutoff=0.08"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        deadline = time.monotonic() + 120
        while len(seen) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.3)
            try:
                run = parsph.open_run(folder)
                rows = len(run.timeseries["step"])
            except (RunFolderError, OSError, KeyError):
                continue
            if rows and (not seen or rows > seen[-1]):
                seen.append(rows)
                assert run.summary is None
        assert len(seen) == 3, (seen, proc.poll())
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, err
    run = parsph.open_run(folder)
    assert len(run.timeseries["step"]) >= seen[-1]
    assert os.path.exists(folder / "checkpoints" / "LATEST")
