"""tools/slurm/parsph.sbatch driven with stand-ins for Slurm: `srun` is the repository's mpiexec on 2
ranks, `sbatch` runs the resubmitted script at once (as the next job). The early-warning signal
(SIGUSR1 to the batch shell, what `#SBATCH --signal=B:USR1@300` sends) arrives mid-run: the run
checkpoints and exits 3, the script resubmits itself, the next job continues from the checkpoint to
the end. The time series is then contiguous: every output step once, in order, from 0 to t_end."""
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

import parsph

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tools" / "slurm" / "parsph.sbatch"
MPIEXEC = ROOT / ".venv" / "bin" / "mpiexec"


def stand_ins(folder):
    folder.mkdir()
    (folder / "srun").write_text(f"#!/bin/bash\nexec {MPIEXEC} -n 2 \"$@\"\n")
    (folder / "sbatch").write_text(textwrap.dedent(f"""\
        #!/bin/bash
        # a stand-in for sbatch: note the submission, then run the script as the next job, now
        echo "$@" >> {folder}/submissions
        while [[ "$1" == --* ]]; do shift; done
        bash "$@" > {folder}/next_job.log 2>&1 &
        """))
    for name in ("srun", "sbatch"):
        (folder / name).chmod(0o755)


def test_the_job_script_checkpoints_on_the_signal_and_resubmits_itself(tmp_path):
    bin_dir, out = tmp_path / "bin", tmp_path / "out"
    stand_ins(bin_dir)
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}", PARSPH_PYTHON=sys.executable)
    sets = ["run.t_end=4", "output.timeseries_every=0.02", "output.flush_seconds=0.2", "run.progress_seconds=0",
            "box.lengths=[0.6, 0.6]", "sph.n_particles=900", "sph.cutoff=0.08"]
    cmd = ["bash", str(SCRIPT), "-", str(out), *[a for s in sets for a in ("--set", s)]]
    job = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rows = 0
    deadline = time.monotonic() + 180
    while rows < 5 and time.monotonic() < deadline and job.poll() is None:
        time.sleep(0.2)
        try:
            rows = len(parsph.open_run(out).timeseries["step"])
        except Exception:  # not written yet
            rows = 0
    assert rows >= 5 and job.poll() is None, "the first job should be running and writing"
    job.send_signal(signal.SIGUSR1)  # Slurm's early warning to the batch shell
    first_log, _ = job.communicate(timeout=180)
    assert job.returncode == 0, first_log  # stopped with a checkpoint and resubmitted
    assert "exited with 3" in first_log and "resubmitted (job 2)" in first_log, first_log
    submissions = (bin_dir / "submissions").read_text().splitlines()
    assert len(submissions) == 1 and str(out) in submissions[0]
    deadline = time.monotonic() + 300  # the next job runs in the background, as a real one would

    def next_log():
        path = bin_dir / "next_job.log"
        return path.read_text() if path.exists() else ""
    # the script reports the run's exit after the run has written its summary: wait for both
    while "the run exited with" not in next_log() and time.monotonic() < deadline:
        time.sleep(0.5)
    next_log = next_log()
    run = parsph.open_run(out)
    assert run.summary is not None, next_log
    assert "job 2" in next_log and "--restart" in next_log and "exited with 0" in next_log, next_log
    ts = run.timeseries
    steps = ts["step"]
    every = int(round(0.02 / run.parameters["dt"]))
    gaps = np.diff(steps)
    # every output step once, in order; the last row is the run's final step (off the output grid)
    assert steps[0] == 0 and np.all(gaps[:-1] == every) and 0 < gaps[-1] <= every, "rows missing or repeated"
    assert steps[-1] == run.parameters["n_steps"]
    assert len(list((out / "checkpoints").glob("ckpt_*.h5"))) >= 1
