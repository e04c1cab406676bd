"""Collective writing and reading of per-particle HDF5 files (snapshots, checkpoints).

Every rank of a communicator holds some particles (rows, possibly none). A particle file
has one root dataset per field, of shape (N, ...), N the total over the ranks, in rank-block
order: rank r's rows occupy [rank_offsets[r], rank_offsets[r+1]) (docs/output.md#particle-files-snapshots-and-checkpoints).

Checksums: the group /digests holds, for every field, a dataset of the same name, shape
(n_ranks, 16) uint8: row r is the blake2b digest (digest_size=16; group attribute
algorithm = "blake2b-128") of the C-contiguous bytes of writer rank r's rows of that field,
in the dtype stored in the file. The reader hashes the rows it gets back and compares, so
flipped bytes in the raw data are refused at load instead of surfacing as bad physics
later. Files without /digests (older parsph) are read unverified.

Both functions are collective: every rank of `comm` must call them, also a rank with zero
rows, and every rank returns or raises together (no rank is left waiting in MPI).

Write backends:
- "mpio": all ranks write one file through MPI-IO (h5py driver="mpio"). The data is
  written with *collective* H5Dwrite calls, every rank making the same number of calls;
  a rank without rows in a call passes an explicit empty (select_none) selection.
  h5py's high-level `with dset.collective: dset[a:a] = ...` would make no H5Dwrite call
  at all for an empty slice (SimpleSelection.broadcast yields nothing when a count is 0),
  so the other ranks would hang in theirs; that is why the low-level call is used.
- "gather": rank 0 receives the other ranks' rows rank by rank (comm.Send/Recv of raw
  bytes, in pieces of at most max_chunk_bytes) and writes with serial h5py; the other
  ranks never open the file.
- "serial": one rank, plain h5py (the gather backend without messages).
"""
import hashlib
import os

import h5py
import numpy as np
from h5py import h5fd, h5p, h5s

from ..errors import CheckpointError

BACKENDS = ("auto", "mpio", "gather", "serial")
RESERVED_ATTRS = ("ordering", "rank_offsets", "n_ranks", "io_backend", "complete")
_MAX_MPI_BYTES = (1 << 31) - 1  # MPI counts and HDF5/MPI-IO calls are limited to 2 GiB
_TAG = 0x5053  # tag of the gather backend's messages (all received before returning)
DIGESTS = "digests"  # the group of the checksums; not a particle field, so not a field name
DIGEST_ALGORITHM = "blake2b-128"
DIGEST_SIZE = 16
_HASH_PIECE_BYTES = 1 << 26  # verification reads rows it does not hold in pieces of this size


class BrokenFileError(CheckpointError):
    """The file is missing or broken (unreadable, incomplete, inconsistent, failing its
    checksums), as opposed to a request it cannot serve: an earlier file may do instead."""


def h5py_has_mpi() -> bool:
    """True when the installed h5py is built with MPI-IO (driver="mpio" available)."""
    return bool(h5py.get_config().mpi)


def write_particle_file(path, comm, fields, attrs, dataset_attrs=None, backend="auto",
                        max_chunk_bytes=1 << 30) -> str:
    """Write the rows of every rank of `comm` into one HDF5 file at `path`; collective.

    `fields` maps dataset names to this rank's arrays (same names, dtypes and trailing
    shapes on every rank, at least one dimension, the same number of rows within a rank).
    `attrs` become root attributes, `dataset_attrs` (name -> dict) attributes of the
    datasets; both are taken from rank 0. Added root attributes: ordering="rank_blocks",
    rank_offsets (int64, P+1: exclusive prefix sum of the row counts), n_ranks,
    io_backend, and, written last, complete=True. Added group: /digests, the checksum of
    every rank's rows of every field (module docstring), written before `complete`; a
    field may therefore not be called "digests".

    Guarantees:
    - the file is written to `path + ".tmp"` and renamed to `path` (os.replace, by rank 0,
      after every rank has closed it and it has been fsync'ed); on return every rank sees
      the final file;
    - a wrong argument (fields differing between ranks, a reserved attribute name, an
      unknown or unusable backend) raises ValueError/RuntimeError on every rank before
      anything is created; a failure while writing raises OSError on every rank, removes
      the .tmp file and leaves a previous file at `path` untouched;
    - no single MPI message or HDF5 write call exceeds max_chunk_bytes (at least one row,
      and at most 2 GiB - 1).
    Not recoverable: an HDF5 error under "mpio" on only some of the ranks (the others wait
    in the collective call); the arguments are therefore all checked beforehand.

    Returns the backend used ("mpio", "gather" or "serial"), the same on every rank.
    """
    path = str(path)
    tmp = path + ".tmp"
    backend = choose_backend(backend, comm.Get_size())
    if int(max_chunk_bytes) < 1:
        raise ValueError(f"max_chunk_bytes must be positive, got {max_chunk_bytes}")
    max_chunk_bytes = min(int(max_chunk_bytes), _MAX_MPI_BYTES)
    arrays, names, counts = _check_fields(comm, fields)
    attrs, dataset_attrs = comm.bcast(
        (dict(attrs), dict(dataset_attrs or {})) if comm.Get_rank() == 0 else None, root=0)
    reserved = sorted(set(attrs) & set(RESERVED_ATTRS))
    if reserved:
        raise ValueError(f"attrs must not contain {reserved}: write_particle_file sets them itself")
    unknown = sorted(set(dataset_attrs) - set(names))
    if unknown:
        raise ValueError(f"dataset_attrs names {unknown}, which are not in fields {names}")
    if DIGESTS in names:
        raise ValueError(f"a field must not be called {DIGESTS!r}: write_particle_file keeps the "
                         "checksums under that name")

    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    blocks = comm.gather({name: _digest([arrays[name]]) for name in names}, root=0)
    digests = None if blocks is None else {  # rank 0: name -> (P, 16), row r = rank r's rows
        name: np.frombuffer(b"".join(block[name] for block in blocks), np.uint8).reshape(-1, DIGEST_SIZE)
        for name in names}
    layout = _Layout(comm.Get_rank(), names, arrays, offsets, dataset_attrs, max_chunk_bytes,
                     {**attrs, "ordering": "rank_blocks", "rank_offsets": offsets,
                      "n_ranks": comm.Get_size(), "io_backend": backend}, digests)
    failure = None
    try:
        if backend == "mpio":
            _write_mpio(tmp, comm, layout)
        else:
            _write_by_rank0(tmp, comm, layout)
    except Exception as exc:  # collected below so that every rank raises together
        failure = exc
    problems = comm.allgather(None if failure is None else f"{type(failure).__name__}: {failure}")
    problem = next((f"rank {r}: {p}" for r, p in enumerate(problems) if p), None)
    if problem is None and comm.Get_rank() == 0:
        try:
            _publish(tmp, path)
        except OSError as exc:
            problem = f"rank 0: renaming {tmp} to {path} failed: {exc}"
    if problem is not None and comm.Get_rank() == 0:
        try:
            os.remove(tmp)
        except OSError:  # not created, or not removable: the bcast below must still happen
            pass
    problem = comm.bcast(problem, root=0)
    if problem is not None:
        raise OSError(f"writing particle file {path} failed ({problem}); "
                      f"a previous file at that path is unchanged") from failure
    return backend


def read_particle_file(path, comm, names=None, block="even", optional=()) -> tuple[dict, dict]:
    """Read this rank's block of a particle file; collective (every rank of `comm` calls it).

    Every rank opens the file read-only with serial h5py. `names` selects datasets
    (default: every root dataset). `block`:
    - "even": rank r reads rows [r*N//P, (r+1)*N//P) (works for any number of ranks P);
    - "own": rank r reads what rank r wrote, [rank_offsets[r], rank_offsets[r+1]); the
      file's n_ranks must equal comm.Get_size();
    - "all": every rank reads every row.
    `optional`: further datasets read when the file has them (a model's extra fields).

    Every dataset read is verified against the file's checksums (/digests): writer block b
    (rows [rank_offsets[b], rank_offsets[b+1])) is hashed by rank b % P, from the rows that
    rank has read when they contain the block, else read once more from the file; so "own"
    and "all" cost no extra read and "even" one read of the file in total.

    Returns (fields, attrs): name -> numpy array of this rank's rows, and the root attributes.
    Raises CheckpointError on every rank, with a message naming the file, when on any rank
    the file is missing, is not readable HDF5 (truncated, corrupted), was not completely
    written (`complete` missing or false), lacks a requested dataset, has datasets whose
    length disagrees with rank_offsets[-1], or rows that do not match their checksum (all
    these as the subclass BrokenFileError), or when block="own" does not fit the file.
    """
    if block not in ("even", "own", "all"):
        raise ValueError(f"block must be 'even', 'own' or 'all', got {block!r}")
    fields, attrs, _ = _collectively(comm, str(path), names, block, optional)
    return fields, attrs


def verify_particle_file(path, comm) -> bool:
    """Check every dataset of a particle file against its checksums, keeping no rows; collective.

    Returns True when verified, False when the file has no checksums (written by a parsph
    before they existed; nothing to check). Raises CheckpointError on every rank as
    read_particle_file does.
    """
    return _collectively(comm, str(path), None, None, ())[2]


def _collectively(comm, path, names, block, optional):
    """_read_block on every rank; every rank returns, or raises together: BrokenFileError
    when that is the cause on any rank, else CheckpointError (the same class everywhere)."""
    result, problem, broken = ({}, {}, False), None, False
    try:
        result = _read_block(path, comm.Get_rank(), comm.Get_size(), names, block, optional)
    except CheckpointError as exc:
        problem, broken = str(exc), isinstance(exc, BrokenFileError)
    except Exception as exc:  # anything else must not leave the other ranks waiting
        problem, broken = f"particle file {path} could not be read: {type(exc).__name__}: {exc}", True
    problems = comm.allgather((problem, broken))
    first = next((r for r, (p, _) in enumerate(problems) if p), None)
    if first is not None:
        error = BrokenFileError if any(b for _, b in problems) else CheckpointError
        raise error(problem or f"on rank {first}: {problems[first][0]}")
    return result


# ----------------------------------------------------------------------------------------
# writing


class _Layout:
    """What every backend needs: the fields in file order, the rank blocks, the attributes."""

    def __init__(self, rank, names, arrays, offsets, dataset_attrs, max_chunk_bytes, root_attrs,
                 digests):
        self.rank = rank
        self.names = names
        self.arrays = arrays
        self.offsets = offsets
        self.counts = np.diff(offsets)
        self.dataset_attrs = dataset_attrs
        self.max_chunk_bytes = max_chunk_bytes
        self.root_attrs = root_attrs
        self.digests = digests  # rank 0: name -> (P, 16) uint8; None on the other ranks

    def rows_per_piece(self, name):
        """Rows of `name` per message / write call: as many as fit in max_chunk_bytes, >= 1."""
        array = self.arrays[name]
        row_bytes = array.dtype.itemsize * int(np.prod(array.shape[1:], dtype=np.int64))
        return max(1, self.max_chunk_bytes // max(row_bytes, 1))

    def create_datasets(self, f):
        """Create every dataset with its global shape and attributes, and the checksum
        datasets (collective under mpio)."""
        n_total = int(self.offsets[-1])
        for name in self.names:
            array = self.arrays[name]
            dset = f.create_dataset(name, shape=(n_total,) + array.shape[1:], dtype=array.dtype)
            for key, value in self.dataset_attrs.get(name, {}).items():
                dset.attrs[key] = value
        group = f.create_group(DIGESTS)
        group.attrs["algorithm"] = DIGEST_ALGORITHM
        for name in self.names:
            group.create_dataset(name, shape=(len(self.counts), DIGEST_SIZE), dtype=np.uint8)

    def write_root_attrs(self, f):
        """Root attributes, `complete = True` last of all."""
        for key, value in self.root_attrs.items():
            f.attrs[key] = value
        f.flush()
        f.attrs["complete"] = True


def _digest(pieces):
    """The 16-byte blake2b digest of the C-contiguous bytes of the row arrays `pieces`, in order.

    The writer hashes its arrays, whose dtype is the one the dataset is created with, and
    the reader what h5py returns, in that same dtype: the same bytes when the file is intact.
    """
    hasher = hashlib.blake2b(digest_size=DIGEST_SIZE)
    for rows in pieces:
        hasher.update(np.ascontiguousarray(rows).reshape(-1).view(np.uint8))
    return hasher.digest()


def _row_pieces(n_rows, rows_per_piece):
    """[(start, stop), ...] covering range(n_rows) in pieces of at most rows_per_piece rows."""
    return [(a, min(a + rows_per_piece, n_rows)) for a in range(0, int(n_rows), rows_per_piece)]


def choose_backend(backend, size):
    """The backend write_particle_file uses for `backend` on `size` ranks (ValueError if unusable)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return "serial" if size == 1 else ("mpio" if h5py_has_mpi() else "gather")
    if backend == "serial" and size != 1:
        raise ValueError(f"backend 'serial' needs a one-rank communicator, this one has {size} "
                         "ranks; use 'mpio', 'gather' or 'auto'")
    if backend == "mpio" and not h5py_has_mpi():
        raise RuntimeError("backend 'mpio' needs h5py built with MPI-IO, but "
                           "h5py.get_config().mpi is False; use backend 'gather' or 'auto'")
    return backend


def _check_fields(comm, fields):
    """Collective check of the fields; returns (contiguous arrays, names, row count per rank).

    Raises the same ValueError on every rank when any rank's fields are unusable or differ
    from rank 0's (names, dtypes, trailing shapes).
    """
    arrays = {str(name): np.ascontiguousarray(value) for name, value in fields.items()}
    problem, n_rows, first = None, None, None
    for name, array in arrays.items():
        if array.ndim == 0:
            problem = f"field {name!r} is a scalar; every field needs one row per particle"
        elif array.dtype.hasobject:
            problem = f"field {name!r} has dtype {array.dtype}; only fixed-size dtypes can be written"
        elif n_rows is not None and array.shape[0] != n_rows:
            problem = f"field {name!r} has {array.shape[0]} rows but field {first!r} has {n_rows}"
        if problem:
            break
        if n_rows is None:
            n_rows, first = array.shape[0], name
    n_rows = n_rows or 0
    signature = {name: (a.dtype, a.shape[1:]) for name, a in arrays.items()} if not problem else {}
    gathered = comm.allgather((signature, problem, n_rows))
    for rank, (_, rank_problem, _) in enumerate(gathered):
        if rank_problem:
            raise ValueError(f"write_particle_file: on rank {rank}, {rank_problem}")
    reference = gathered[0][0]
    if not reference:
        raise ValueError("write_particle_file: fields is empty on rank 0")
    for rank, (rank_signature, _, _) in enumerate(gathered[1:], start=1):
        for name in list(reference) + sorted(set(rank_signature) - set(reference)):
            if rank_signature.get(name) != reference.get(name):
                raise ValueError(f"write_particle_file: field {name!r} differs between ranks: "
                                 f"rank 0 has {_describe(reference.get(name))}, rank {rank} has "
                                 f"{_describe(rank_signature.get(name))}; every rank must pass "
                                 "the same names, dtypes and trailing shapes")
    return arrays, list(reference), np.array([n for _, _, n in gathered], dtype=np.int64)


def _describe(signature):
    if signature is None:
        return "no such field"
    dtype, trailing = signature
    return f"dtype {dtype}, rows of shape {trailing}"


def _write_mpio(tmp, comm, layout):
    """All ranks write their block with collective H5Dwrite calls, the same number on each."""
    xfer = h5p.create(h5p.DATASET_XFER)
    xfer.set_dxpl_mpio(h5fd.MPIO_COLLECTIVE)
    with h5py.File(tmp, "w", driver="mpio", comm=comm) as f:
        layout.create_datasets(f)
        start = int(layout.offsets[layout.rank])
        for name in layout.names:
            array, dset = layout.arrays[name], f[name]
            rows_per_piece = layout.rows_per_piece(name)
            n_calls = len(_row_pieces(layout.counts.max(initial=0), rows_per_piece))
            mine = _row_pieces(len(array), rows_per_piece)
            for call in range(n_calls):
                a, b = mine[call] if call < len(mine) else (0, 0)
                _write_collective(dset, array[a:b], start + a, xfer)
        nothing = np.empty((0, DIGEST_SIZE), np.uint8)
        for name in layout.names:  # rank 0 writes every rank's checksums, the others nothing
            _write_collective(f[DIGESTS][name], nothing if layout.digests is None
                              else layout.digests[name], 0, xfer)
        layout.write_root_attrs(f)


def _write_collective(dset, piece, row, xfer):
    """One collective H5Dwrite of `piece` at rows [row, row + len(piece)) of `dset`."""
    file_space, memory_space = dset.id.get_space(), h5s.create_simple(piece.shape)
    if piece.size:
        file_space.select_hyperslab((row,) + (0,) * (piece.ndim - 1), piece.shape)
    else:  # this rank takes part in the collective call with nothing to write
        file_space.select_none()
        memory_space.select_none()
    dset.id.write(memory_space, file_space, piece, dxpl=xfer)


def _write_by_rank0(tmp, comm, layout):
    """Rank 0 writes with serial h5py; the other ranks send their rows in bounded pieces.

    Rank 0 receives every piece even after a failure of its own (e.g. a full disk), so no
    sender is left blocked; it raises once everything is received.
    """
    from mpi4py import MPI

    if layout.rank != 0:
        for name in layout.names:
            array = layout.arrays[name]
            for a, b in _row_pieces(len(array), layout.rows_per_piece(name)):
                comm.Send([array[a:b].reshape(-1).view(np.uint8), MPI.BYTE], dest=0, tag=_TAG)
        return
    failure, f = None, None
    try:
        f = h5py.File(tmp, "w")
        layout.create_datasets(f)
    except Exception as exc:
        failure = exc
    for name in layout.names:
        array = layout.arrays[name]
        for source in range(len(layout.counts)):
            for a, b in _row_pieces(layout.counts[source], layout.rows_per_piece(name)):
                if source == 0:
                    piece = array[a:b]
                else:
                    piece = np.empty((b - a,) + array.shape[1:], dtype=array.dtype)
                    comm.Recv([piece.reshape(-1).view(np.uint8), MPI.BYTE], source=source, tag=_TAG)
                if failure is None:
                    try:
                        start = int(layout.offsets[source]) + a
                        f[name][start:start + len(piece)] = piece
                    except Exception as exc:
                        failure = exc
    try:
        if failure is None:
            for name in layout.names:
                f[DIGESTS][name][...] = layout.digests[name]
            layout.write_root_attrs(f)
    except Exception as exc:
        failure = exc
    finally:
        if f is not None:
            f.close()
    if failure is not None:
        raise failure


def _publish(tmp, path):
    """fsync the finished temporary file, rename it to `path`, fsync the folder."""
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    try:
        fd = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot sync a directory
        pass
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------------------
# reading


def _read_block(path, rank, size, names, block, optional=()):
    """One rank's part of read_particle_file: checks, reads and verifies, raising CheckpointError
    (BrokenFileError for a missing or broken file).

    block=None reads no rows (verify_particle_file). Returns (fields, attrs, verified).
    """
    if not os.path.exists(path):
        raise BrokenFileError(f"particle file {path} does not exist; check the path "
                              "(or pick another snapshot/checkpoint)")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise BrokenFileError(f"particle file {path} is not a readable HDF5 file (truncated or "
                              f"corrupted: {exc}); use an earlier file") from exc
    with f:
        attrs = dict(f.attrs)
        if not attrs.get("complete", False):
            raise BrokenFileError(f"particle file {path} was not completely written (its "
                                  "'complete' attribute is missing or false, the writer was "
                                  "interrupted); use an earlier file")
        offsets = np.asarray(attrs.get("rank_offsets", []), dtype=np.int64)
        if offsets.ndim != 1 or len(offsets) < 2 or offsets[0] != 0 or np.any(np.diff(offsets) < 0):
            raise BrokenFileError(f"particle file {path} has no valid 'rank_offsets' attribute "
                                  f"(got {offsets.tolist()}); it is not a parsph particle file")
        n_total = int(offsets[-1])
        if names is None:
            names = [key for key, item in f.items() if isinstance(item, h5py.Dataset)]
        names = list(names) + [k for k in optional if k not in names and isinstance(f.get(k), h5py.Dataset)]
        for name in names:
            if not isinstance(f.get(name), h5py.Dataset):
                raise BrokenFileError(f"particle file {path} has no dataset {name!r} (it has "
                                      f"{sorted(f.keys())}); it was written for another purpose "
                                      "or by another version")
            shape = f[name].shape
            if not shape or shape[0] != n_total:
                raise BrokenFileError(f"particle file {path}: dataset {name!r} has shape {shape} "
                                      f"but rank_offsets says {n_total} rows; the file is damaged")
        if block == "own":
            if int(attrs.get("n_ranks", -1)) != size or len(offsets) != size + 1:
                raise CheckpointError(f"particle file {path} was written by {attrs.get('n_ranks')} "
                                      f"ranks, this run has {size}: block='own' needs the same "
                                      "number; read with block='even' instead")
            lo, hi = int(offsets[rank]), int(offsets[rank + 1])
        elif block == "even":
            lo, hi = rank * n_total // size, (rank + 1) * n_total // size
        elif block == "all":
            lo, hi = 0, n_total
        else:
            lo, hi = 0, 0
        fields = {name: f[name][lo:hi] for name in names}
        verified = _verify(f, path, names, offsets, rank, size, lo, fields)
    return fields, attrs, verified


def _verify(f, path, names, offsets, rank, size, lo, fields):
    """Compare writer blocks rank, rank + size, ... of the datasets `names` with /digests.

    False when the file has no /digests (nothing to compare), True when they match;
    CheckpointError naming the dataset and the rows otherwise. A block inside the rows
    this rank has read ([lo, lo + len(fields[name]))) is hashed from them, else from the file.
    """
    group = f.get(DIGESTS)
    if not isinstance(group, h5py.Group):
        return False
    n_blocks = len(offsets) - 1
    for name in names:
        stored = group.get(name)
        if not isinstance(stored, h5py.Dataset) or stored.shape != (n_blocks, DIGEST_SIZE):
            raise BrokenFileError(f"particle file {path} is corrupted: the checksums of dataset "
                                  f"{name!r} are missing or not of shape ({n_blocks}, {DIGEST_SIZE}); "
                                  "use an earlier file")
        stored, dset, mine = stored[()], f[name], fields[name]
        for b in range(rank, n_blocks, size):
            a, z = int(offsets[b]), int(offsets[b + 1])
            if lo <= a and z <= lo + len(mine):
                digest = _digest([mine[a - lo:z - lo]])
            else:  # read in bounded pieces: the block may be much more than this rank's share
                row_bytes = dset.dtype.itemsize * int(np.prod(dset.shape[1:], dtype=np.int64))
                step = max(1, _HASH_PIECE_BYTES // max(1, row_bytes))
                digest = _digest(dset[c:min(c + step, z)] for c in range(a, z, step))
            if digest != stored[b].tobytes():
                raise BrokenFileError(f"particle file {path} is corrupted: dataset {name!r} rows "
                                      f"[{a}, {z}) (written by rank {b}) do not match their "
                                      "checksum; use an earlier file")
    return True
