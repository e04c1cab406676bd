"""The command line: run, check, defaults, info; errors exit non-zero with a message; runtime guards."""
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from parsph.errors import RuntimeGuardError
from parsph.simulation import Simulation
from util import launcher_env, reduced_config

SMALL = ["box.lengths=[1.0, 1.0]", "sph.n_particles=256", "sph.cutoff=0.25", "sph.skin=0.05",
         "fluid.input_units=reduced", "fluid.c_s=5.0", "polymer.C2=0.1", "polymer.C4=1.0",
         "run.t_end=0.2", "run.progress_seconds=0"]


def parsph(*args, env=None):
    return subprocess.run([sys.executable, "-m", "parsph", *args], capture_output=True, text=True, timeout=300,
                          env=env)


def test_run_writes_a_run_folder(tmp_path):
    sets = [a for s in SMALL for a in ("--set", s)]
    r = parsph("run", "--out", str(tmp_path / "r"), *sets)
    assert r.returncode == 0, r.stderr
    assert "C2 = " in r.stdout and "steady state" in r.stdout  # constants at start, summary at the end
    for name in ("timeseries.h5", "summary.json", "config.resolved.toml"):
        assert (tmp_path / "r" / name).is_file()


def test_bad_key_exits_2_before_any_work(tmp_path):
    r = parsph("run", "--out", str(tmp_path / "r"), "--set", "sph.cutof=0.1")
    assert r.returncode == 2
    assert "did you mean 'sph.cutoff'" in r.stderr
    assert not (tmp_path / "r").exists()


def test_defaults_and_check():
    r = parsph("defaults")
    assert r.returncode == 0
    data = tomllib.loads(r.stdout)
    assert data["sph"]["n_particles"] == 2500 and data["sph"]["cutoff"] == 0.08
    r = parsph("check")
    assert r.returncode == 0 and "C4 = 188.5" in r.stdout


def test_discretisation_preset_for_single_runs(tmp_path):
    """--discretisation smooth (the default, as for ./run shear) sets the solvent keys; the resolved file
    records them; a key named with --set stays the user's; --discretisation paper is the model as printed."""
    r = parsph("check", "--discretisation", "paper")
    assert "continuity density" in r.stdout and "mean stress" not in r.stdout
    assert parsph("check").stdout == parsph("check", "--discretisation", "smooth").stdout
    r = parsph("check", "--discretisation", "smooth")
    assert r.returncode == 0, r.stderr
    assert "summation density" in r.stdout and "background pressure c_s^2 rho0 - offset = 0 " in r.stdout
    assert "box-mean stress subtracted" in r.stdout and "conformation tensor per particle" in r.stdout
    r = parsph("check", "--discretisation", "smooth", "--set", "sph.density=continuity")
    assert "continuity density" in r.stdout and "box-mean stress subtracted" in r.stdout
    sets = [a for s in SMALL for a in ("--set", s)]
    r = parsph("run", "--out", str(tmp_path / "r"), "--discretisation", "smooth", *sets)
    assert r.returncode == 0, r.stderr
    resolved = tomllib.loads((tmp_path / "r" / "config.resolved.toml").read_text())
    assert resolved["sph"]["subtract_mean_stress"] is True and resolved["polymer"]["representation"] == "conformation"
    assert resolved["fluid"]["pressure_offset"] == 25.0  # c_s^2 rho0 of the SMALL box
    r = parsph("run", "--out", str(tmp_path / "r"), "--discretisation", "smooth", "--restart")
    assert r.returncode == 2 and "drop the option" in r.stderr


def test_info():
    r = parsph("info")
    assert r.returncode == 0 and "h5py" in r.stdout and "MPI-IO" in r.stdout and "numba" in r.stdout
    assert "numba SLP vectoriser: on" in r.stdout  # parsph's default (parsph/__init__.py)
    off = parsph("info", env=dict(os.environ, NUMBA_SLP_VECTORIZE="0"))
    assert off.returncode == 0 and "numba SLP vectoriser: off" in off.stdout  # the user's setting wins


def test_non_finite_state_stops_the_run():
    sim = Simulation(reduced_config(n_side=16, t_end=1.0))
    sim.advance(2)
    sim.state.v[3, 0] = np.nan
    with pytest.raises(RuntimeGuardError, match="non-finite v"):
        sim.check_state()
    sim.state.n_owned -= 1
    with pytest.raises(RuntimeGuardError, match="lost particles: expected 256, found 255"):
        sim.check_state()


def test_mpirun_two_ranks_then_restart_on_one(tmp_path):
    """mpiexec -n 2 python -m mpi4py -m parsph run ..., then --restart on one rank through the CLI."""
    from pathlib import Path

    from parsph.io.timeseries import read_timeseries
    mpiexec = Path(sys.executable).parent / "mpiexec"
    out = tmp_path / "r"
    sets = [a for s in SMALL + ["output.checkpoint_every_steps=40", "output.timeseries_every=0.01"]
            for a in ("--set", s)]
    r = subprocess.run([str(mpiexec), "-n", "2", sys.executable, "-m", "mpi4py", "-m", "parsph", "run", "--out",
                        str(out), *sets], capture_output=True, text=True, timeout=300, env=launcher_env())
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 ranks" in r.stdout and "particle files (snapshots, checkpoints): parallel HDF5" in r.stdout
    first = read_timeseries(out / "timeseries.h5")
    latest = (out / "checkpoints" / "LATEST").read_text().strip()
    r = parsph("run", "--out", str(out), "--restart", "--set", "run.t_end=0.4")
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"restarted at step {int(latest[5:17])}" in r.stdout and "written on 2 rank(s)" in r.stdout
    ts = read_timeseries(out / "timeseries.h5")
    steps = ts["step"].tolist()
    assert steps[:len(first["step"])] == first["step"].tolist() and steps == sorted(set(steps))
    assert np.all(ts["n_particles"] == 256) and ts["time"][-1] == pytest.approx(0.4, abs=ts["time"][1])


def test_too_many_ranks_is_refused_with_the_largest_that_works(tmp_path):
    from pathlib import Path
    mpiexec = Path(sys.executable).parent / "mpiexec"
    sets = [a for s in SMALL[:1] + ["sph.n_particles=256", "sph.cutoff=0.3", "sph.skin=0.05", "fluid.input_units=reduced",
                                    "fluid.c_s=5.0", "run.t_end=0.1"] for a in ("--set", s)]
    r = subprocess.run([str(mpiexec), "--oversubscribe", "-n", "3", sys.executable, "-m", "mpi4py", "-m", "parsph",
                        "run", "--out", str(tmp_path / "r"), *sets], capture_output=True, text=True, timeout=300,
                       env=launcher_env())
    assert r.returncode != 0
    assert "use at most 2 ranks for this box and cutoff" in r.stderr
    assert r.stderr.count("parsph: error:") == 1  # reported once (by rank 0), not once per rank


def test_exception_on_one_rank_aborts_the_job_instead_of_hanging(tmp_path):
    """An unexpected error on rank 1 only (rank 0 waits in a collective) must end the whole job."""
    import time
    from pathlib import Path
    mpiexec = Path(sys.executable).parent / "mpiexec"
    script = tmp_path / "fail_on_rank1.py"
    script.write_text(
        "import sys\n"
        "from parsph import simulation, __main__ as cli\n"
        "advance = simulation.Simulation.advance\n"
        "def failing(self, n):\n"
        "    if self.rank == 1 and self.step > 20:\n"
        "        raise ValueError('injected failure on rank 1')\n"
        "    return advance(self, n)\n"
        "simulation.Simulation.advance = failing\n"
        f"sys.exit(cli.main(['run', '--out', {str(tmp_path / 'r')!r}] + sys.argv[1:]))\n")
    sets = [a for s in SMALL + ["run.t_end=5"] for a in ("--set", s)]
    t0 = time.monotonic()
    r = subprocess.run([str(mpiexec), "-n", "2", sys.executable, str(script), *sets], capture_output=True, text=True,
                       timeout=120, env=launcher_env())
    assert r.returncode != 0
    assert "injected failure on rank 1" in r.stderr and "aborting all 2 ranks" in r.stderr
    assert time.monotonic() - t0 < 60


def test_a_wild_but_finite_density_stops_the_run():
    """A density far from rho0 is a broken solution even while every number is finite."""
    sim = Simulation(reduced_config(n_side=16, t_end=0.1), log=lambda *a: None)
    sim.state.rho[3] = 7.5
    with pytest.raises(RuntimeGuardError, match=r"density outside \[0.2, 5\] rho0 .*particle ids \[\d+\].*7.5"):
        sim.check_state()


def test_summary_of_a_run_too_short_for_averages_says_so():
    from parsph import analysis
    s = {"t_min": 5.0, "block_time": 5.0, "n_blocks": 0, "theory": {}, "eta_p": float("nan")}
    text = analysis.format_summary(s)
    assert "too short for the steady-state averages" in text and "run.t_end" in text
    assert "nan" not in text
