"""timeseries.h5: one row per output step, buffered and appended in blocks.

The file is opened, extended and closed at every flush, so other programs can
read it while the run goes on (between flushes; at most flush_seconds of rows
are not yet on disk).
"""
import time

import h5py
import numpy as np

from .. import __version__
from .schema import SCHEMA_VERSION, TIMESERIES


class TimeSeriesWriter:
    def __init__(self, path, dim, config_toml, derived_attrs, flush_seconds=10.0):
        self.path = path
        self.dim = dim
        self.flush_seconds = flush_seconds
        self.rows = []
        self.last_flush = time.monotonic()
        with h5py.File(path, "w") as f:
            f.attrs["schema"] = "parsph.timeseries"
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["parsph_version"] = __version__
            f.attrs["created_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            f.attrs["config"] = config_toml
            par = f.create_group("parameters")
            for k, v in derived_attrs.items():
                par.attrs[k] = v
            for name, (units, desc) in TIMESERIES.items():
                shape = self._row_shape(name)
                dtype = np.int64 if name in ("step", "n_particles") else np.float64
                ds = f.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                                      chunks=(512,) + shape)
                ds.attrs["units"] = units
                ds.attrs["description"] = desc

    def _row_shape(self, name):
        d = self.dim
        if name in ("polymer_stress", "QQ_mean", "pressure_kinetic", "pressure_conservative", "pressure_friction"):
            return (d, d)
        if name == "momentum":
            return (d,)
        return ()

    def append(self, row: dict):
        self.rows.append(row)
        if time.monotonic() - self.last_flush >= self.flush_seconds:
            self.flush()

    def flush(self):
        if not self.rows:
            return
        with h5py.File(self.path, "a") as f:
            n0 = f["step"].shape[0]
            n1 = n0 + len(self.rows)
            for name in TIMESERIES:
                ds = f[name]
                ds.resize(n1, axis=0)
                ds[n0:n1] = np.asarray([r[name] for r in self.rows])
        self.rows = []
        self.last_flush = time.monotonic()


def read_timeseries(path):
    """Dict name -> array of every dataset, plus 'attrs' and 'parameters'."""
    out = {}
    with h5py.File(path, "r") as f:
        for name in f:
            if isinstance(f[name], h5py.Dataset):
                out[name] = f[name][()]
        out["attrs"] = dict(f.attrs)
        out["parameters"] = dict(f["parameters"].attrs) if "parameters" in f else {}
    return out
