"""Particle snapshots: snapshots/snap_<step>.h5 with id, r, v, Q, rho sorted by id."""
import h5py
import numpy as np

from .. import __version__
from .schema import SCHEMA_VERSION, SNAPSHOT


def write_snapshot(path, gid, r, v, Q, rho, attrs):
    order = np.argsort(gid, kind="stable")
    data = {"id": gid[order], "r": r[order], "v": v[order], "Q": Q[order], "rho": rho[order]}
    tmp = str(path) + ".tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs["schema"] = "parsph.snapshot"
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["parsph_version"] = __version__
        for k, val in attrs.items():
            f.attrs[k] = val
        for name, (units, desc) in SNAPSHOT.items():
            ds = f.create_dataset(name, data=data[name])
            ds.attrs["units"] = units
            ds.attrs["description"] = desc
    import os
    os.replace(tmp, path)


def read_snapshot(path):
    with h5py.File(path, "r") as f:
        out = {k: f[k][()] for k in SNAPSHOT}
        out["attrs"] = dict(f.attrs)
    return out
