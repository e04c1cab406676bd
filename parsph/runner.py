"""The run: a Simulation stepped to run.t_end with output handlers, each owning its cadence.

  TimeSeriesOutput   a row every output.timeseries_every (and at the last step) into timeseries.h5
  SnapshotOutput     particle snapshots at output.snapshot_times and every output.snapshot_every
  CheckpointOutput   every output.checkpoint_every_steps, every output.checkpoint_wall_hours, when
                     stopped, and at the end; the time series is flushed first (rows before checkpoints)
  ProgressOutput     a progress line every run.progress_seconds of wall time
  StopConditions     SIGTERM/SIGUSR1, a STOP file in the run folder, run.max_wall_hours

The loop steps to the next step some handler needs, polling the stop conditions every POLL_STEPS
steps, then checks the state and lets each handler act. Everything here is collective: every rank
runs it; rank 0 writes the time series and the logs. The run folder (io/runfolder.py) is held by
the caller.
"""
import json
import math
import signal
import time
import uuid
from pathlib import Path

import numpy as np

from . import analysis, config as config_mod
from .errors import CheckpointError, OutputError, RuntimeGuardError
from .io.xdmf import XDMF_NAME, XdmfDescription
from .kernels import dumbbells
from .models.constitutive import summary_theory
from .version import __version__

EXIT_STOPPED = 3  # exit code of a run stopped for resubmission (signal, STOP file, max_wall_hours)
POLL_STEPS = 100  # steps between polls of signals, STOP file and wall clock (one small allreduce)
# the time-series datasets the closing summary averages
SUMMARY_DATASETS = ("time", "polymer_stress", "Q2_mean", "shear_rate_sph", "kinetic_energy_peculiar",
                    "pressure_conservative")


class TimeSeriesOutput:
    """timeseries.h5: a new one, or the folder's continued after the checkpoint (rank 0 writes)."""

    def __init__(self, sim):
        self.sim = sim
        self.every = sim.d.timeseries_every
        self.n_end = sim.d.n_steps
        self.writer = None
        self.rows = {k: [] for k in SUMMARY_DATASETS}
        self.new_series = True
        self.warnings = []

    def open(self, toml_text):
        """Rank 0: open or continue the file (raises CheckpointError before changing any file)."""
        from .io.timeseries import TimeSeriesError, TimeSeriesWriter, check_resumable
        sim, d = self.sim, self.sim.d
        path = sim.out_dir / "timeseries.h5"
        attrs = {k: (np.asarray(v) if isinstance(v, tuple) else v) for k, v in d.as_dict().items()
                 if k != "si" and v is not None}
        flush = sim.cfg["output"]["flush_seconds"]
        root = {"run_id": sim.run_id, "n_ranks": sim.comm.size}
        bodies = sim.walls.n_bodies if sim.walls is not None else 0
        if sim.restart_attrs is not None:
            a = sim.restart_attrs
            n_rows = int(a["timeseries_rows"]) if "timeseries_rows" in a else None
            last_step = int(a.get("timeseries_last_step", -1))
            own_folder = sim.restart_path is not None and \
                sim.restart_path.resolve().parent.parent == sim.out_dir.resolve()
            start_new = sim.new_timeseries or (not path.exists() and not own_folder)
            if not start_new:
                self.writer = TimeSeriesWriter(path, sim.dim, toml_text, attrs, flush,
                                               resume={"step": sim.step, "rows": n_rows, "run_id": sim.run_id,
                                                       "last_step": last_step}, bodies=bodies)
                self.new_series = False
                for k in self.rows:
                    self.rows[k] = list(self.writer.kept[k])
                return
            if path.exists():
                try:
                    check_resumable(path, sim.dim, sim.step, n_rows, last_step, sim.run_id)
                    why = "it could have been continued"
                except TimeSeriesError as e:
                    why = e.reason
                aside = unused_name(sim.out_dir / f"timeseries.before_step_{sim.step}.h5")
                path.rename(aside)
                self.warnings.append(f"--new-timeseries: {path.name} renamed to {aside.name} ({why})")
            self.warnings.append(f"this restart starts a new time series at step {sim.step} (t = {sim.time:.6g}); "
                                 f"the rows before it are in the time series of the checkpoint's run {sim.run_id}")
            root["first_step"] = sim.step
        self.writer = TimeSeriesWriter(path, sim.dim, toml_text, attrs, flush, root_attrs=root, bodies=bodies)

    def position(self):
        """(rows on disk, step of the last) for the checkpoint, or the restart's (other ranks: None)."""
        w = self.writer
        return (w.rows_on_disk, w.last_row_step) if w is not None else None

    def steps(self):
        return set(range(self.every, self.n_end + 1, self.every)) | {self.n_end}

    def due(self, step):
        return step % self.every == 0 or step == self.n_end

    def write(self):
        row = self.sim.observables()  # collective
        if self.writer is not None:
            self.writer.append(row)
            for k in self.rows:
                self.rows[k].append(row[k])

    def flush(self):
        """Rank 0: write the buffered rows; the error, or None."""
        return self.writer.flush() if self.writer is not None else None


class SnapshotOutput:
    def __init__(self, sim):
        self.sim = sim
        o, dt = sim.cfg["output"], sim.dt
        self.every = int(round(o["snapshot_every"] / dt)) if o["snapshot_every"] > 0 else 0
        self.at = {int(round(t / dt)) for t in o["snapshot_times"]}
        # the last multiple of snapshot_every within the run may fall beyond its last step once the interval
        # is rounded to whole steps (0.5 as 1056 steps of a 52786-step run to t = 25): it is then taken there
        n_end = sim.d.n_steps
        if self.every and int(math.floor(n_end * dt / o["snapshot_every"] + 1e-9)) * self.every > n_end:
            self.at.add(n_end)
        self.xdmf = None  # rank 0: particles.xdmf (io/xdmf.py), from the first snapshot on

    def steps(self):
        n_end = self.sim.d.n_steps
        wanted = {s for s in self.at if 0 < s <= n_end}
        return wanted | (set(range(self.every, n_end + 1, self.every)) if self.every else set())

    def due(self, step):
        return step in self.at or bool(self.every and step % self.every == 0)

    def write(self):
        sim = self.sim
        try:
            path = sim.out_dir / "snapshots" / f"snap_{sim.step:09d}.h5"
            sim.write_snapshot(path)
        except OSError as e:  # collective: every rank raises
            raise OutputError(cannot_write(sim.out_dir, f"the snapshot at step {sim.step}", e)) from None
        if sim.comm.rank == 0:  # the XDMF description of all snapshots so far (a derived file: a failure warns)
            try:
                if self.xdmf is None:  # the folder's snapshots read once (with this one), then one by one
                    self.xdmf = XdmfDescription(sim.out_dir)
                    self.xdmf.write()
                else:
                    self.xdmf.add(path)
            except OSError as e:
                sim.log(f"warning: could not update {sim.out_dir / XDMF_NAME} ({e}); "
                        f"`python -m parsph xdmf {sim.out_dir}` writes it again")


class CheckpointOutput:
    def __init__(self, sim, timeseries):
        self.sim = sim
        self.timeseries = timeseries
        o = sim.cfg["output"]
        self.every = o["checkpoint_every_steps"]
        self.wall_seconds = 3600 * o["checkpoint_wall_hours"]
        self.t_last = time.monotonic()

    def steps(self):
        n_end = self.sim.d.n_steps
        return set(range(self.every, n_end + 1, self.every)) if self.every else set()

    def due(self, step):
        wall_due = self.wall_seconds > 0 and time.monotonic() - self.t_last >= self.wall_seconds
        return bool(self.every and step % self.every == 0) | self.sim.comm.any(wall_due)  # collective

    def write(self):
        """Flush the time series, then write the checkpoint (collective): a checkpoint records the rows on
        disk, so a restart can check that none is lost; if the rows cannot be written (a full disk), no
        checkpoint is written (the previous one and its rows stay consistent): OutputError."""
        sim = self.sim
        problem = self.timeseries.flush()
        problem, position = sim.comm.bcast((problem, self.timeseries.position()))
        sim.timeseries_position = position
        if problem:
            raise OutputError(cannot_write(sim.out_dir, f"the time series before the checkpoint at step {sim.step} "
                                                        f"(so no checkpoint was written)", problem))
        try:
            sim.write_checkpoint(sim.out_dir / "checkpoints")
        except OSError as e:  # collective: every rank raises
            raise OutputError(cannot_write(sim.out_dir, f"the checkpoint at step {sim.step}", e)) from None
        self.t_last = time.monotonic()


class ProgressOutput:
    def __init__(self, sim):
        self.sim = sim
        self.seconds = sim.cfg["run"]["progress_seconds"]
        self.t_last = self.t0 = time.monotonic()
        self.step0 = sim.step

    def write(self):
        sim, d = self.sim, self.sim.d
        now = time.monotonic()
        if self.seconds <= 0 or now - self.t_last < self.seconds:
            return
        self.t_last = now
        rate = (sim.step - self.step0) * d.n_particles / (now - self.t0)
        left = (d.n_steps - sim.step) * d.n_particles / rate
        sim.log(f"  step {sim.step}/{d.n_steps}  t = {sim.time:.3f}/{d.n_steps * sim.dt:.3f}  "
                f"{rate:.3g} particle-steps/s  {format_duration(left)} left")


class StopConditions:
    """SIGTERM/SIGUSR1, a STOP file in the run folder and run.max_wall_hours, polled collectively."""

    def __init__(self, out_dir, comm, max_wall_hours):
        self.comm = comm
        self.stop_file = Path(out_dir) / "STOP"
        self.deadline = time.monotonic() + 3600 * max_wall_hours if max_wall_hours > 0 else None
        self.signalled = None
        self.previous = {}
        try:
            for sig in (signal.SIGTERM, signal.SIGUSR1):
                self.previous[sig] = signal.signal(sig, self._on_signal)
        except ValueError:  # not the main thread (e.g. a test runner thread): no handlers
            self.previous = {}

    def _on_signal(self, signum, frame):
        self.signalled = signal.Signals(signum).name

    def restore(self):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous = {}

    def poll(self):
        """None, or why to stop (the same answer on every rank)."""
        reasons = []
        if self.signalled:
            reasons.append(f"received {self.signalled}")
        if self.comm.rank == 0 and self.stop_file.exists():
            reasons.append(f"found {self.stop_file}")
            try:
                self.stop_file.unlink()
            except OSError:
                pass
        if self.deadline is not None and time.monotonic() >= self.deadline:
            reasons.append("reached run.max_wall_hours")
        stop = self.comm.any(bool(reasons))
        if not stop:
            return None
        gathered = self.comm.gather(reasons)
        text = "; ".join(sorted({r for rs in gathered for r in rs})) if self.comm.rank == 0 else None
        return self.comm.bcast(text)


class Runner:
    """Runs `sim` to run.t_end in the run folder `folder` (held by the caller); run() returns the summary."""

    def __init__(self, sim, folder):
        self.sim = sim
        self.folder = folder
        self.timeseries = TimeSeriesOutput(sim)
        self.snapshots = SnapshotOutput(sim)
        self.checkpoints = CheckpointOutput(sim, self.timeseries)
        self.progress = None  # made when the loop starts: it measures the speed from there
        # the rate evaluation of an observed step also sums the pair virials (no second pass on output steps)
        sim.stepper.virials_at = self.timeseries.due

    def run(self):
        sim, comm = self.sim, self.sim.comm
        if sim.run_id is None:
            sim.run_id = comm.bcast(uuid.uuid4().hex if comm.rank == 0 else None)
        self.folder.set_run_id(sim.run_id)
        for w in self.folder.warnings:
            sim.log(f"parsph: warning: {w}")
        restarted = sim.restart_attrs is not None
        if restarted and sim.step >= sim.d.n_steps:
            t_end = sim.cfg["run"]["t_end"]
            sim.log(f"parsph: nothing to run: the checkpoint is at step {sim.step} (t = {sim.time:.6g}), and "
                    f"run.t_end = {t_end:g} is step {sim.d.n_steps}; raise it to continue, e.g. "
                    f"--set run.t_end={2 * max(t_end, sim.time):g}. No file was changed.")
            return {"stopped": None, "nothing_to_run": True, "steps": sim.step}
        self._open_folder_files()
        self._log_header(restarted)
        sim.mark_wall_start()
        t_compile = time.monotonic()
        sim.start()
        sim.log(f"  initial rates (includes numba compilation or cache load): {time.monotonic() - t_compile:.2f} s")
        if not restarted or self.timeseries.new_series:
            self._output()
        self.progress = ProgressOutput(sim)
        stopped = self._loop()
        return self._summary(stopped)

    def _open_folder_files(self):
        """Rank 0: the time series first (a refused restart must leave every file as it was), then the
        resolved configuration; collective refusal."""
        sim = self.sim
        toml_text = config_mod.to_toml(sim.cfg)
        failure = None
        if sim.comm.rank == 0:
            try:
                self.timeseries.open(toml_text)
                for w in self.timeseries.warnings:
                    sim.log(f"parsph: warning: {w}")
                w = self.timeseries.writer
                if w.kept is not None:
                    sim.timeseries_position = (w.rows_on_disk, w.last_row_step)
                    sim.log(f"  time series: {w.rows_on_disk} rows up to step {sim.step} kept"
                            + (" (checked against the checkpoint: complete)" if w.verified else
                               " (a checkpoint of an older parsph: the row count could not be checked)"))
                (sim.out_dir / "snapshots").mkdir(exist_ok=True)
                (sim.out_dir / "config.resolved.toml").write_text(toml_text)
            except CheckpointError as e:
                failure = str(e)
            except OSError as e:
                failure = f"cannot write the run folder {sim.out_dir}: {e}"
            except Exception as e:  # a bug: every rank must stop, not wait for rank 0 at the bcast
                failure = e
        failure, self.timeseries.new_series = sim.comm.bcast((failure, self.timeseries.new_series))
        if isinstance(failure, Exception):
            raise RuntimeError(f"opening the time series failed on rank 0: {type(failure).__name__}: "
                               f"{failure}") from (failure if sim.comm.rank == 0 else None)
        if failure:
            raise CheckpointError(failure)

    def _log_header(self, restarted):
        sim, comm, cfg = self.sim, self.sim.comm, self.sim.cfg
        sim.log(f"parsph {__version__}: run folder {sim.out_dir}, {comm.size} rank{'s' if comm.size > 1 else ''}"
                f"{', deterministic pair sums' if sim.deterministic else ''}")
        sim.log(f"  particle files (snapshots, checkpoints): "
                f"{describe_io_backend(cfg['output']['io_backend'], comm.size)}")
        if restarted:
            sim.log(f"  restarted at step {sim.step} (t = {sim.time:.6g}) from a checkpoint written on "
                    f"{int(sim.restart_attrs['n_ranks'])} rank(s)")
        sim.log(config_mod.describe(sim.d))
        sim.log(config_mod.describe_solvent(cfg, sim.d))

    def _output(self):
        step = self.sim.step
        if self.timeseries.due(step):
            self.timeseries.write()
        if self.snapshots.due(step):
            self.snapshots.write()

    def _loop(self):
        """Step to every step a handler needs; the reason for a stop, or None at run.t_end."""
        sim = self.sim
        n_end = sim.d.n_steps
        stops = sorted(s for s in self.timeseries.steps() | self.snapshots.steps() | self.checkpoints.steps()
                       if s > sim.step)
        stopper = StopConditions(sim.out_dir, sim.comm, sim.cfg["run"]["max_wall_hours"])
        self.t_loop0, self.step_loop0 = time.monotonic(), sim.step
        stopped = None
        try:
            for target in stops:
                while sim.step < target and stopped is None:
                    sim.advance(min(target - sim.step, POLL_STEPS))
                    stopped = stopper.poll()
                sim.check_state()
                self._output()
                if stopped or self.checkpoints.due(sim.step):
                    self.checkpoints.write()
                if stopped:
                    break
                self.progress.write()
            if stopped is None:
                assert sim.step == n_end
                self.checkpoints.write()
        except RuntimeGuardError:
            self._diagnostic_snapshot()
            raise
        except OutputError:
            # a full disk: no further HDF5 writes (HDF5 has been seen to crash on them after ENOSPC);
            # the rows after the last checkpoint are computed again by the restart
            self.timeseries.writer = None
            raise
        finally:
            stopper.restore()
            unwritten = self.timeseries.flush()
        if sim.comm.bcast(unwritten):
            raise OutputError(cannot_write(sim.out_dir, f"the last rows of {sim.out_dir / 'timeseries.h5'}",
                                           unwritten))
        return stopped

    def _summary(self, stopped):
        sim, d, comm = self.sim, self.sim.d, self.sim.comm
        o = sim.cfg["output"]
        wall = time.monotonic() - self.t_loop0
        rate = (sim.step - self.step_loop0) * d.n_particles / max(wall, 1e-9)
        fene = comm.allreduce_sum(sim.fene_counts.astype(np.float64))  # [predictor reached Q0, updates]
        summary = {"particle_steps_per_second": rate, "wall_seconds": wall, "steps": sim.step,
                   "fene_scheme_acts": int(fene[0]), "fene_sample_updates": int(fene[1]),
                   "neighbour_rebuilds": sim.domain.n_builds, "dt": sim.dt, "n_ranks": comm.size,
                   "lees_edwards_crossings": [sim.domain.crossings_up, sim.domain.crossings_down],
                   "stopped": stopped}
        if stopped:
            sim.log(f"stopped at step {sim.step} (t = {sim.time:.6g}): {stopped}; checkpoint written, "
                    f"continue with --restart")
            return summary
        if comm.rank == 0:
            rows = {k: np.asarray(v) for k, v in self.timeseries.rows.items()}
            law_theory = None if d.constitutive_id == 0 else summary_theory(sim.cfg, sim.dim, d.shear_rate, d.C2, d.C4)
            summary.update(analysis.steady_summary(rows, sim.dim, d.shear_rate, d.C2, d.C4,
                                                   o["steady_after"], o["block_time"], theory=law_theory))
            summary.update(analysis.noise_summary(rows, d, o["steady_after"], o["block_time"]))
            (sim.out_dir / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
        sim.log(f"done: {sim.step} steps in {format_duration(wall)} ({rate:.3g} particle-steps/s, "
                f"{sim.domain.n_builds} list rebuilds)")
        if d.spring_id == dumbbells.FENE:
            sim.log(f"  FENE: the explicit predictor reached Q0 in {int(fene[0])} of {int(fene[1])} sample updates "
                    f"(this run; the semi-implicit corrector kept |Q| < Q0)")
        if comm.rank == 0:
            sim.log(analysis.format_summary(summary))
            if d.spring_id != dumbbells.HOOKEAN or sim.protocol.kind != "steady":
                sim.log("  (the theory column is Hookean steady shear: for FENE springs compare with "
                        "tools/fene_bd.py, for other protocols with parsph.theory.hookean_moments)")
            noise = analysis.format_noise(summary)
            if noise:
                sim.log(noise)
        return summary

    def _diagnostic_snapshot(self):
        """After a failed guard: write the state (as it is) to snapshots/diagnostic_<step>.h5 (collective)."""
        sim = self.sim
        path = sim.out_dir / "snapshots" / f"diagnostic_{sim.step:09d}.h5"
        try:
            sim.write_snapshot(path)
            sim.log(f"parsph: diagnostic snapshot written to {path}")
        except Exception as e:  # the guard's message matters more than this file
            sim.log(f"parsph: could not write the diagnostic snapshot {path}: {e}")


def cannot_write(out_dir, what, why):
    """The message of an OutputError: what failed and where the run can continue from."""
    latest = Path(out_dir) / "checkpoints" / "LATEST"
    last = latest.read_text().strip() if latest.is_file() else ""
    where = (f"the last good checkpoint is checkpoints/{last}: make room and continue with --restart"
             if last else "no checkpoint exists yet: make room and run again")
    return f"could not write {what} in {out_dir} ({why}); the run stops here, {where}"


def describe_io_backend(requested, n_ranks):
    """Which writer the particle files will use, in words (printed at the start of a run)."""
    from .io.particles import choose_backend
    used = choose_backend(requested, n_ranks)
    if used == "serial":
        return "serial HDF5 (one rank)"
    if used == "gather":
        why = "requested" if requested == "gather" else "h5py has no MPI-IO"
        return f"gather through rank 0 in pieces of <= 1 GiB ({why})"
    return "parallel HDF5 (h5py mpio driver, one file, each rank its block)"


def unused_name(path):
    """path, or path with .1, .2, ... before the suffix: a name no file has yet."""
    k, candidate = 0, path
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.stem}.{k}{path.suffix}")
    return candidate


def format_duration(sec):
    """Seconds as 1h02m03s or 2m03s (progress lines of runs and sweeps)."""
    sec = max(0, int(sec))
    h, r = divmod(sec, 3600)
    m, s = divmod(r, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def jsonable(o):
    if isinstance(o, dict):
        return {k: jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o
