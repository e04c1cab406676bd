"""Particle snapshots: snapshots/snap_<step>.h5 with id, r, v, Q, rho, temperature, dumbbell_number, dumbbell_density.

Written collectively by all ranks (io/particles.py); the caller hands every
rank the particles of a contiguous id range, in id order, so the file is sorted
by id whatever the number of ranks. Like every particle file a snapshot carries
the group /digests, a blake2b-128 checksum per field and writer rank (io/particles.py),
which read_snapshot verifies.
"""
import numpy as np

from ..version import __version__
from .particles import read_particle_file, write_particle_file
from .schema import SCHEMA_VERSION, SNAPSHOT, SNAPSHOT_OPTIONAL


def write_snapshot(path, comm, fields, attrs, backend="auto"):
    """Collective write of this rank's rows (already in global id order); returns the backend used.

    fields: the SNAPSHOT datasets (id, r, v, Q, rho, temperature, dumbbell_number, dumbbell_density)."""
    missing = [k for k in SNAPSHOT if k not in fields]
    if missing:
        raise ValueError(f"snapshot fields missing: {missing}")
    meta = {"schema": "parsph.snapshot", "schema_version": SCHEMA_VERSION, "parsph_version": __version__,
            **attrs}
    ds_attrs = {name: {"units": units, "description": desc}
                for name, (units, desc) in {**SNAPSHOT, **SNAPSHOT_OPTIONAL}.items() if name in fields}
    return write_particle_file(path, comm, fields, meta, dataset_attrs=ds_attrs, backend=backend)


def write_sorted_snapshot(path, comm, fields, n_particles, attrs, backend="auto"):
    """Collective snapshot of every rank's rows (any order): the rows are routed to ranks by id range
    (parallel.comm.route) and sorted there, so the file is sorted by id whatever the decomposition.

    comm: a parallel.comm object; fields: this rank's SNAPSHOT arrays (id first); n_particles: the
    global count. Refused with OSError(ENOSPC) before HDF5 starts when the disk has no room."""
    from .runfolder import require_room
    n = len(fields["id"])
    names = list(fields)
    shapes = {k: fields[k].shape[1:] for k in names}
    widths = {k: int(np.prod(shapes[k], dtype=np.int64)) for k in names}  # explicit: n may be 0
    dtypes = {k: fields[k].dtype for k in names}  # the columns travel as float64; integers come back
    cols = [fields["id"].view(np.float64).reshape(n, 1)] + [fields[k].reshape(n, widths[k]) for k in names[1:]]
    packed = np.hstack(cols)
    P = comm.size
    dest = np.minimum((fields["id"] * P) // max(1, n_particles), P - 1).astype(np.int64)
    got = comm.route(packed, dest)
    order = np.argsort(np.ascontiguousarray(got[:, 0]).view(np.int64), kind="stable")
    got = got[order]
    m = got.shape[0]
    out = {"id": np.ascontiguousarray(got[:, 0]).view(np.int64).copy()}
    col = 1
    for k in names[1:]:
        out[k] = got[:, col:col + widths[k]].reshape((m,) + shapes[k]).astype(dtypes[k])
        col += widths[k]
    require_room(comm, path, sum(a.nbytes for a in out.values()))
    return write_snapshot(path, comm.mpi, out, attrs, backend=backend)


def read_snapshot(path, comm=None):
    """All rows of a snapshot, sorted by id, plus 'attrs' (serial read when comm is None).

    CheckpointError, naming the file, when it is broken or its rows do not match their
    checksums (each rank verifies its share of the writer blocks; snapshots of older
    parsph without checksums are read unverified)."""
    if comm is None:
        from mpi4py import MPI
        comm = MPI.COMM_SELF
    fields, attrs = read_particle_file(path, comm, names=list(SNAPSHOT), block="all", optional=list(SNAPSHOT_OPTIONAL))
    order = np.argsort(fields["id"], kind="stable")
    out = {k: v[order] for k, v in fields.items()}
    out["attrs"] = attrs
    return out
