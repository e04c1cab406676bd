#!/bin/bash
# parsph on a Slurm cluster: one run on N ranks that checkpoints before the time limit and resubmits
# itself until the run has finished (docs/cluster.md).
#
#   sbatch --ntasks=64 --time=24:00:00 tools/slurm/parsph.sbatch case.toml out [--set KEY=VALUE ...]
#
# Arguments: CONFIG (a TOML file, or "-" for the built-in paper's case), the run folder, then any
# further `python -m parsph run` options (kept for every resubmission). The first job starts the run;
# each later one continues it from OUT/checkpoints/LATEST. 300 s before the time limit Slurm sends
# SIGUSR1 to this script (--signal below), which hands it to the launcher; the ranks then write a
# checkpoint and exit 3, and this script submits itself again. Exit codes of parsph (docs/reliability.md):
# 0 finished, 3 stopped with a checkpoint (resubmitted here), 2 refused (bad input), 1 failed.
#
# Environment (optional): PARSPH_PYTHON (default: python), PARSPH_LAUNCH (default: srun; e.g.
# "mpirun -n $SLURM_NTASKS"), PARSPH_MAX_JOBS (default 50: the most jobs of one run, a guard against
# a run that never progresses), PARSPH_MAX_WALL_HOURS (run.max_wall_hours of each job: a second stop,
# without any signal, e.g. 23.5 for a 24 h limit).
#SBATCH --job-name=parsph
#SBATCH --signal=B:USR1@300
#SBATCH --open-mode=append
set -u
if [ $# -lt 2 ]; then
    echo "usage: sbatch [options] $0 CONFIG|- RUN_DIR [python -m parsph run options]" >&2
    exit 2
fi
config=$1; out=$2; shift 2
python=${PARSPH_PYTHON:-python}
launch=${PARSPH_LAUNCH:-srun}
max_jobs=${PARSPH_MAX_JOBS:-50}
job=${PARSPH_JOB_INDEX:-1}
args=(run --out "$out")
[ "$config" != "-" ] && args+=("$config")
[ -f "$out/checkpoints/LATEST" ] && args+=(--restart)
[ -n "${PARSPH_MAX_WALL_HOURS:-}" ] && args+=(--set "run.max_wall_hours=$PARSPH_MAX_WALL_HOURS")
echo "parsph.sbatch: job $job of at most $max_jobs, $(date -u +%Y-%m-%dT%H:%M:%SZ): $launch $python -m mpi4py -m parsph ${args[*]} $*"
# shellcheck disable=SC2086  # $launch may hold a command with its own arguments
$launch "$python" -m mpi4py -m parsph "${args[@]}" "$@" &
pid=$!
# the early warning (and a TERM to this shell) goes to the launcher as SIGUSR1: the ranks checkpoint
trap 'echo "parsph.sbatch: signal: asking the run to checkpoint and stop"; kill -USR1 "$pid" 2>/dev/null' USR1 TERM
while true; do
    wait "$pid"
    rc=$?
    kill -0 "$pid" 2>/dev/null || break  # a signal ended the wait, not the run: wait again
done
echo "parsph.sbatch: the run exited with $rc"
if [ "$rc" -eq 3 ]; then
    if [ "$job" -ge "$max_jobs" ]; then
        echo "parsph.sbatch: $max_jobs jobs reached (PARSPH_MAX_JOBS): not resubmitting" >&2
        exit 3
    fi
    PARSPH_JOB_INDEX=$((job + 1)) sbatch --export=ALL "$0" "$config" "$out" "$@" || exit 1
    echo "parsph.sbatch: resubmitted (job $((job + 1)))"
    exit 0
fi
exit "$rc"
