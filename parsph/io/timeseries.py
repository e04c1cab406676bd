"""timeseries.h5: one row per output step, buffered and appended in blocks.

The file is opened, extended and closed at every flush, so other programs can
read it while the run goes on (at most flush_seconds of rows are not yet on
disk). The writer opens it without HDF5 file locking: with locking, a reader
that keeps the file open (h5py, HDFView) would make the next append fail.
A flush that still fails keeps its rows and is retried at the next flush.
"""
import sys
import time

import h5py
import numpy as np

from .. import __version__
from .schema import SCHEMA_VERSION, TIMESERIES, TIMESERIES_INTEGER, timeseries_row_shape


class TimeSeriesWriter:
    """Rank 0's writer of timeseries.h5 (the other ranks contribute through reductions).

    resume_step: continue an existing file after a restart: rows with step >
    resume_step (written after the checkpoint by the interrupted run) are cut,
    so the continued series has neither duplicated nor missing rows.
    """

    def __init__(self, path, dim, config_toml, derived_attrs, flush_seconds=10.0, resume_step=None,
                 root_attrs=None):
        self.path = path
        self.flush_seconds = flush_seconds
        self.rows = []
        self.last_flush = time.monotonic()
        self._warned = False
        if resume_step is not None:
            self.kept = self._resume(dim, int(resume_step))
            return
        self.kept = None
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
            for name, (units, desc) in TIMESERIES.items():
                shape = timeseries_row_shape(name, dim)
                dtype = np.int64 if name in TIMESERIES_INTEGER else np.float64
                ds = f.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                                      chunks=(512,) + shape)
                ds.attrs["units"] = units
                ds.attrs["description"] = desc

    def _resume(self, dim, step):
        """Cut rows after `step`; returns the kept rows as a dict of arrays (for the closing summary)."""
        from ..errors import CheckpointError
        try:
            f = _open(self.path, "a")
        except (OSError, FileNotFoundError) as e:
            raise CheckpointError(f"cannot continue {self.path} ({e}): the restart needs the run folder's "
                                  f"time series; restart with --out pointing to the original run folder")
        with f:
            names = [n for n in TIMESERIES if n in f]
            if sorted(names) != sorted(TIMESERIES) or f["polymer_stress"].shape[1:] != (dim, dim):
                raise CheckpointError(f"{self.path} does not have this parsph's time-series layout in {dim}D "
                                      f"(datasets {sorted(f.keys())}): continue in a new run folder")
            steps = f["step"][()]
            keep = int(np.searchsorted(steps, step, side="right"))
            kept = {}
            for name in TIMESERIES:
                f[name].resize(keep, axis=0)
                kept[name] = f[name][()]
        return kept

    def append(self, row: dict):
        self.rows.append(row)
        if time.monotonic() - self.last_flush >= self.flush_seconds:
            self.flush()

    def flush(self, final=False):
        if not self.rows:
            return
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
            return
        self.rows = []
        self.last_flush = time.monotonic()

    def _append(self):
        with _open(self.path, "a") as f:
            n0 = f["step"].shape[0]
            n1 = n0 + len(self.rows)
            for name in TIMESERIES:
                ds = f[name]
                ds.resize(n1, axis=0)
                ds[n0:n1] = np.asarray([r[name] for r in self.rows])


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
