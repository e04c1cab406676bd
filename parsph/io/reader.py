"""parsph.open_run(DIR): a run folder's results for notebooks and scripts, read-only, usable while the
run is still writing.

    run = parsph.open_run("out")
    ts = run.timeseries                      # re-read from the file on every access
    ts["time"], ts["polymer_stress"][:, 0, 1], ts.units["polymer_stress"]
    snap = run.snapshot(time=10.0)           # the nearest snapshot: arrays sorted by particle id
    snap["r"], snap["Q2"], snap.time, snap.step
    [s.time for s in run.snapshots]          # every snapshot, loaded only when indexed
    run.config["polymer"]["C2"], run.parameters["dt"], run.summary   # summary: None until the run ends

Only h5py, json and tomllib: no MPI, no numba. Units are those of docs/output.md (reduced units).
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import h5py
import numpy as np

from ..errors import ParsphError
from .xdmf import snapshot_files


class RunFolderError(ParsphError):
    """The folder is not a parsph run folder, or the file asked for is not (yet) there."""


class TimeSeries(dict):
    """name -> array of timeseries.h5 (every row on disk when it was read), with .units[name] and
    .description[name] (the datasets' attributes) and .attrs (the file's root attributes)."""

    def __init__(self, arrays, units, description, attrs):
        super().__init__(arrays)
        self.units = units
        self.description = description
        self.attrs = attrs


class Snapshot(dict):
    """name -> array of one snapshot, rows sorted by particle id; .step, .time, .attrs."""

    def __init__(self, arrays, attrs):
        super().__init__(arrays)
        self.attrs = attrs
        self.step = int(attrs["step"])
        self.time = float(attrs["time"])


class SnapshotFile:
    """One snapshot file, not yet read: .path, .step, .time; .load() reads it (checksums verified)."""

    def __init__(self, path):
        self.path = Path(path)
        with h5py.File(self.path, "r", locking=False) as f:
            self.step = int(f.attrs["step"])
            self.time = float(f.attrs["time"])

    def load(self):
        from .snapshot import read_snapshot
        data = read_snapshot(self.path)
        attrs = data.pop("attrs")
        return Snapshot(data, attrs)

    def __repr__(self):
        return f"SnapshotFile(step={self.step}, time={self.time:g}, path='{self.path}')"


class Run:
    """The results of the run folder `folder` (see the module docstring)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        if not (self.folder / "config.resolved.toml").is_file():
            raise RunFolderError(f"{self.folder} is not a parsph run folder (no config.resolved.toml)")

    @property
    def config(self):
        """The resolved configuration (dict of sections) the run was started with."""
        with open(self.folder / "config.resolved.toml", "rb") as f:
            return tomllib.load(f)

    def _timeseries_file(self):
        path = self.folder / "timeseries.h5"
        if not path.is_file():
            raise RunFolderError(f"{path} does not exist (yet)")
        return h5py.File(path, "r", locking=False)  # the writer closes it between flushes

    @property
    def timeseries(self):
        """Every row of timeseries.h5 on disk now (TimeSeries); rows the run still buffers come later."""
        with self._timeseries_file() as f:
            datasets = [k for k in f if isinstance(f[k], h5py.Dataset)]
            rows = min(f[k].shape[0] for k in datasets)  # a row being appended shows in all of them at once
            arrays = {k: f[k][:rows] for k in datasets}
            units = {k: str(f[k].attrs.get("units", "")) for k in datasets}
            description = {k: str(f[k].attrs.get("description", "")) for k in datasets}
            attrs = dict(f.attrs)
        return TimeSeries(arrays, units, description, attrs)

    @property
    def parameters(self):
        """The run's derived constants (dt, mass, C1 ... C5, eta_p, ...): the time series' `parameters`."""
        with self._timeseries_file() as f:
            return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f["parameters"].attrs.items()}

    @property
    def summary(self):
        """summary.json (steady-state averages against theory, speed, ...), or None while the run goes on."""
        path = self.folder / "summary.json"
        return json.loads(path.read_text()) if path.is_file() else None

    @property
    def snapshots(self):
        """The snapshot files in step order (SnapshotFile: read with .load())."""
        return [SnapshotFile(p) for p in snapshot_files(self.folder)]

    def snapshot(self, time=None, step=None):
        """The snapshot at `step`, or the one nearest to `time` (default: the last), read (Snapshot)."""
        files = self.snapshots
        if not files:
            raise RunFolderError(f"{self.folder} has no snapshots (set output.snapshot_every or snapshot_times)")
        if step is not None:
            match = [s for s in files if s.step == int(step)]
            if not match:
                raise RunFolderError(f"{self.folder} has no snapshot at step {step} (steps "
                                     f"{', '.join(str(s.step) for s in files)})")
            return match[0].load()
        if time is None:
            return files[-1].load()
        return min(files, key=lambda s: abs(s.time - float(time))).load()

    def __repr__(self):
        return f"parsph.open_run('{self.folder}')"


def open_run(folder):
    """The results of a run folder (Run): timeseries, snapshots, snapshot(time or step), config,
    parameters, summary."""
    return Run(folder)
