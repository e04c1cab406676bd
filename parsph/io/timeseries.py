"""timeseries.h5: one row per output step, buffered and appended in blocks.

The file is opened, extended and closed at every flush, so other programs can
read it while the run goes on (at most flush_seconds of rows are not yet on
disk). The writer opens it without HDF5 file locking: with locking, a reader
that keeps the file open (h5py, HDFView) would make the next append fail.
A flush that fails keeps its rows and is retried at the next flush; before a
checkpoint the run flushes and checks (runner.py): the rows up to a
checkpoint are on disk before the checkpoint exists, and the checkpoint records
how many there are (`timeseries_rows`) and the step of the last one.

A restart (resume) verifies that the file belongs to the checkpoint's run
(`run_id`) and holds those rows, then cuts the rows written after the checkpoint
by the interrupted run, so the continued series has neither duplicated nor
missing rows. Anything else raises TimeSeriesError before the file is changed.
"""
import sys
import time

import h5py
import numpy as np

from ..version import __version__
from ..errors import CheckpointError
from .schema import SCHEMA_VERSION, TIMESERIES, TIMESERIES_INTEGER, TIMESERIES_WALLS, timeseries_row_shape


class TimeSeriesError(CheckpointError):
    """timeseries.h5 cannot be continued from a checkpoint (missing, damaged, another run's, rows lost)."""

    def __init__(self, reason):
        super().__init__(f"{reason}; restart with --new-timeseries to start a new time series at the checkpoint "
                         f"step (an existing file is kept beside it under another name), or restart into a new --out")
        self.reason = reason


class TimeSeriesWriter:
    """Rank 0's writer of timeseries.h5 (the other ranks contribute through reductions).

    resume: a dict (step, rows, last_step, run_id) of the checkpoint to continue from
    (`rows`/`last_step` None for checkpoints of parsph versions that did not record them).
    `kept` then holds the rows
    kept (a dict of arrays, for the closing summary) and `verified` says whether their
    count was checked against the checkpoint.
    """

    def __init__(self, path, dim, config_toml, derived_attrs, flush_seconds=10.0, root_attrs=None, resume=None,
                 bodies=0):
        self.path = path
        # bodies > 0: the run has walls, and its rows the datasets of TIMESERIES_WALLS
        self.names = dict(TIMESERIES, **(TIMESERIES_WALLS if bodies else {}))
        self.flush_seconds = flush_seconds
        self.rows = []
        self.last_flush = time.monotonic()
        self._warned = False
        self.verified = False
        self.last_row_step = None
        if resume is not None:
            self.kept = self._resume(dim, resume)
            self.rows_on_disk = len(self.kept["step"])
            self.last_row_step = int(self.kept["step"][-1]) if self.rows_on_disk else None
            return
        self.kept = None
        self.rows_on_disk = 0
        with _open(path, "w") as f:
            for k, v in (root_attrs or {}).items():
                f.attrs[k] = v
            f.attrs["schema"] = "parsph.timeseries"
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["parsph_version"] = __version__
            f.attrs["created_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            f.attrs["config"] = config_toml
            par = f.create_group("parameters")
            for k, v in derived_attrs.items():
                par.attrs[k] = v
            for name, (units, desc) in self.names.items():
                shape = timeseries_row_shape(name, dim, bodies)
                dtype = np.int64 if name in TIMESERIES_INTEGER else np.float64
                ds = f.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                                      chunks=(512,) + shape)
                ds.attrs["units"] = units
                ds.attrs["description"] = desc

    def _resume(self, dim, resume):
        """Check the file against the checkpoint, then cut the rows after it; returns the kept rows."""
        step, n_rows, last_step = int(resume["step"]), resume.get("rows"), resume.get("last_step")
        run_id = resume.get("run_id")
        kept = check_resumable(self.path, dim, step, n_rows, last_step, run_id)
        keep = len(kept["step"])
        with _open(self.path, "a") as f:
            for name in self.names:
                f[name].resize(keep, axis=0)
        self.verified = n_rows is not None
        return kept

    def append(self, row: dict):
        self.rows.append(row)
        if time.monotonic() - self.last_flush >= self.flush_seconds:
            self.flush()

    def flush(self, final=False):
        """Append the buffered rows; None when done, else the error (raised when `final`)."""
        if not self.rows:
            return None
        try:
            self._append()
        except OSError as e:
            if final:
                raise
            if not self._warned:
                print(f"parsph: warning: could not append to {self.path} ({e}); keeping the rows and "
                      "retrying at the next flush", file=sys.stderr, flush=True)
                self._warned = True
            self.last_flush = time.monotonic()
            return f"{type(e).__name__}: {e}"
        self.rows_on_disk += len(self.rows)
        self.last_row_step = int(self.rows[-1]["step"])
        self.rows = []
        self.last_flush = time.monotonic()
        return None

    def _append(self):
        with _open(self.path, "a") as f:
            n0 = f["step"].shape[0]
            n1 = n0 + len(self.rows)
            for name in self.names:
                ds = f[name]
                ds.resize(n1, axis=0)
                ds[n0:n1] = np.asarray([r[name] for r in self.rows])
            f.flush()


def check_resumable(path, dim, step, n_rows=None, last_step=None, run_id=None):
    """The rows of timeseries.h5 up to checkpoint `step` (dict of arrays); TimeSeriesError if it cannot be continued.

    n_rows, last_step: the rows the checkpoint says were on disk and the step of the last one
    (None: an older checkpoint; then only the rows with step <= `step` are kept, unverified).
    run_id: the checkpoint's run; a file of another run is refused. Reads only.
    """
    try:
        f = _open(path, "r")
    except FileNotFoundError:
        raise TimeSeriesError(f"{path} does not exist, so the restart cannot continue its time series") \
            from None
    except OSError as e:
        raise TimeSeriesError(f"{path} is not a readable HDF5 file ({e})") from None
    with f:
        if f.attrs.get("schema") != "parsph.timeseries":
            raise TimeSeriesError(f"{path} is not a parsph time series (schema = {f.attrs.get('schema')!r})")
        names = [n for n in TIMESERIES if n in f]
        if sorted(names) != sorted(TIMESERIES) or f["polymer_stress"].shape[1:] != (dim, dim):
            raise TimeSeriesError(f"{path} does not have this parsph's time-series layout in {dim}D "
                                  f"(datasets {sorted(f.keys())})")
        walls = [n for n in TIMESERIES_WALLS if n in f]
        if walls and len(walls) != len(TIMESERIES_WALLS):
            missing = sorted(set(TIMESERIES_WALLS) - set(walls))
            raise TimeSeriesError(f"{path} was written by a parsph without the wall datasets {missing}: this "
                                  f"version cannot continue it (start the run anew)")
        owner = f.attrs.get("run_id")
        if run_id is not None and owner is not None and str(owner) != str(run_id):
            raise TimeSeriesError(f"{path} belongs to run {owner}, the checkpoint to run {run_id}: the restart "
                                  f"would mix two runs")
        try:
            steps = f["step"][()]
            present = [name for name in dict(TIMESERIES, **TIMESERIES_WALLS) if name in f]
            lengths = {f[name].shape[0] for name in present}
        except (OSError, KeyError) as e:
            raise TimeSeriesError(f"{path} is damaged ({e})") from None
        if len(lengths) != 1:
            raise TimeSeriesError(f"{path} is damaged: its datasets have different lengths {sorted(lengths)}")
        if np.any(np.diff(steps) <= 0):
            bad = int(np.argmax(np.diff(steps) <= 0)) + 1
            raise TimeSeriesError(f"{path}: the steps are not increasing at row {bad} (step {int(steps[bad - 1])} "
                                  f"then {int(steps[bad])}): rows of two runs are mixed in it")
        if n_rows is None:
            keep = int(np.searchsorted(steps, step, side="right"))
        else:
            keep = int(n_rows)
            have = int(np.searchsorted(steps, step, side="right"))
            if have >= keep and keep and int(steps[keep - 1]) != int(last_step):
                raise TimeSeriesError(f"{path}: row {keep - 1} is step {int(steps[keep - 1])}, but the checkpoint "
                                      f"says its last row was step {last_step}: the file is not the one the "
                                      f"checkpoint was written with")
            if have < keep:
                after = int(steps[have - 1]) if have else None
                raise TimeSeriesError(
                    f"{path} holds {have} rows up to the checkpoint's step {step}, the checkpoint was written "
                    f"after {keep} (the last at step {last_step}): rows "
                    + (f"after step {after}" if after is not None else "from the start")
                    + f" up to step {last_step} are missing ({keep - have} rows)")
        try:
            kept = {name: f[name][:keep] for name in present}
        except OSError as e:
            raise TimeSeriesError(f"{path} is damaged ({e})") from None
    return kept


def _open(path, mode):
    try:
        return h5py.File(path, mode, locking=False)
    except TypeError:  # h5py < 3.5 has no locking argument
        return h5py.File(path, mode)


def read_timeseries(path):
    """Dict name -> array of every dataset, plus 'attrs' and 'parameters'."""
    out = {}
    with _open(path, "r") as f:
        for name in f:
            if isinstance(f[name], h5py.Dataset):
                out[name] = f[name][()]
        out["attrs"] = dict(f.attrs)
        out["parameters"] = dict(f["parameters"].attrs) if "parameters" in f else {}
    return out
