"""Collective particle files (parsph.io.particles): round trips on 1, 2 and 3 ranks with
uneven and empty ranks, every backend, bounded pieces, atomic replacement, broken files.

Tests that take the `ranks` fixture run twice: once on one rank (COMM_SELF, the 1-rank
stage) and once on every rank of COMM_WORLD (the 2- and 3-rank stages).
"""
import math
import os
import re

import h5py
import numpy as np
import pytest

from parsph.errors import CheckpointError
from parsph.io import particles
from parsph.io.particles import read_particle_file, write_particle_file

HAS_MPIO = h5py.get_config().mpi
needs_mpio = pytest.mark.skipif(not HAS_MPIO, reason="h5py built without MPI-IO")
on_2_and_3_ranks = [pytest.mark.mpi(min_size=2), pytest.mark.mpi3]

ATTRS = {"step": 120, "time": 0.25, "schema": "parsph.checkpoint",
         "lengths": np.array([1.0, 2.0]), "config": "[run]\nseed = 7\n"}
DATASET_ATTRS = {"x": {"units": "L", "description": "position"},
                 "gradv": {"units": "T^-1", "description": "velocity gradient"}}


@pytest.fixture(params=[pytest.param("self", id="1rank"),
                        pytest.param("world", id="world", marks=on_2_and_3_ranks)])
def ranks(request, comm):
    """COMM_SELF in the 1-rank stage, COMM_WORLD (2 or 3 ranks) in the MPI stages."""
    from mpi4py import MPI

    return MPI.COMM_SELF if request.param == "self" else comm


def self_comm():
    from mpi4py import MPI

    return MPI.COMM_SELF


def rows_of(ids):
    """The fields of the particles `ids`: every value is a function of the id alone."""
    ids = np.asarray(ids, dtype=np.int64)
    t = ids.astype(np.float64)
    return {"id": ids, "rho": 1.0 + 0.01 * t, "x": np.stack([0.5 * t, -t], axis=1),
            "gradv": t[:, None, None] * np.arange(9.0).reshape(1, 3, 3)}


def uneven_counts(size, zero_rank):
    """Row counts per rank, all different, and zero on rank `zero_rank` (modulo size; None:
    no empty rank, so that on 2 ranks two blocks hold rows)."""
    zero = None if zero_rank is None else zero_rank % size
    return [0 if r == zero else 3 + 4 * r for r in range(size)]


def my_rows(comm, counts):
    """This rank's rows: a shuffled share of ids 100..100+N, the same shuffle on every rank."""
    ids = np.random.default_rng(5).permutation(sum(counts)) + 100
    start = sum(counts[:comm.Get_rank()])
    return rows_of(ids[start:start + counts[comm.Get_rank()]])


def by_id(fields):
    order = np.argsort(fields["id"], kind="stable")
    return {k: v[order] for k, v in fields.items()}


def assert_fields_equal(got, expected):
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert got[name].dtype == expected[name].dtype, name
        assert got[name].shape == expected[name].shape, name
        np.testing.assert_array_equal(got[name], expected[name], err_msg=name)


def assert_user_attrs(attrs):
    for key, value in ATTRS.items():
        np.testing.assert_array_equal(attrs[key], value, err_msg=key)


def assert_dataset_attrs(path):
    with h5py.File(path, "r") as f:
        for name, expected in DATASET_ATTRS.items():
            assert dict(f[name].attrs) == expected


def allgather_concat(comm, fields):
    parts = comm.allgather(fields)
    return {k: np.concatenate([p[k] for p in parts]) for k in fields}


# ----------------------------------------------------------------------------------------
# 1. one rank


@pytest.mark.parametrize("backend, used", [("serial", "serial"), ("auto", "serial"),
                                           ("gather", "gather"),
                                           pytest.param("mpio", "mpio", marks=needs_mpio)])
def test_one_rank_round_trip(tmp_path, backend, used):
    comm = self_comm()
    mine = rows_of([7, 3, 11, 5, 2])
    mine["id"] = mine["id"].astype(np.int64)
    path = tmp_path / "snap.h5"
    assert write_particle_file(path, comm, mine, ATTRS, DATASET_ATTRS, backend=backend) == used
    assert not os.path.exists(str(path) + ".tmp")

    for block in ("even", "own", "all"):
        got, attrs = read_particle_file(path, comm, block=block)
        assert_fields_equal(got, mine)  # the order of the rows is kept
    assert got["gradv"].shape == (5, 3, 3) and got["id"].dtype == np.int64
    assert_user_attrs(attrs)
    assert attrs["ordering"] == "rank_blocks" and attrs["n_ranks"] == 1
    assert attrs["io_backend"] == used and bool(attrs["complete"]) is True
    np.testing.assert_array_equal(attrs["rank_offsets"], [0, 5])
    assert attrs["rank_offsets"].dtype == np.int64
    assert_dataset_attrs(path)

    some, _ = read_particle_file(path, comm, names=["x", "id"])
    assert sorted(some) == ["id", "x"]


def test_backend_choice_and_errors(tmp_path, monkeypatch):
    comm, mine = self_comm(), rows_of([1, 2])
    with pytest.raises(ValueError, match="backend"):
        write_particle_file(tmp_path / "a.h5", comm, mine, {}, backend="parallel")
    with pytest.raises(ValueError, match="complete"):
        write_particle_file(tmp_path / "a.h5", comm, mine, {"complete": False})
    with pytest.raises(ValueError, match="'rho'"):
        write_particle_file(tmp_path / "a.h5", comm, {"id": np.arange(3), "rho": np.ones(2)}, {})
    monkeypatch.setattr(particles, "h5py_has_mpi", lambda: False)
    with pytest.raises(RuntimeError, match="MPI-IO"):
        write_particle_file(tmp_path / "a.h5", comm, mine, {}, backend="mpio")
    assert not os.listdir(tmp_path)


@pytest.mark.mpi(min_size=2)
def test_backend_choice_on_several_ranks(comm, shared_tmp_path, monkeypatch):
    mine = my_rows(comm, uneven_counts(comm.Get_size(), 0))
    with pytest.raises(ValueError, match="one-rank"):
        write_particle_file(shared_tmp_path / "a.h5", comm, mine, {}, backend="serial")
    expected = "mpio" if HAS_MPIO else "gather"
    assert write_particle_file(shared_tmp_path / "a.h5", comm, mine, {}) == expected
    monkeypatch.setattr(particles, "h5py_has_mpi", lambda: False)
    assert write_particle_file(shared_tmp_path / "b.h5", comm, mine, {}) == "gather"


# ----------------------------------------------------------------------------------------
# 2. several ranks, uneven, one of them empty


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("zero_rank", [0, -1, None],
                         ids=["rank0_empty", "last_empty", "none_empty"])
@pytest.mark.parametrize("max_chunk_bytes", [1 << 30, 100], ids=["1GiB", "100B"])
@pytest.mark.parametrize("backend", [pytest.param("mpio", marks=needs_mpio), "gather"])
def test_uneven_ranks_round_trip(comm, shared_tmp_path, backend, max_chunk_bytes, zero_rank):
    rank, size = comm.Get_rank(), comm.Get_size()
    counts = uneven_counts(size, zero_rank)
    mine = my_rows(comm, counts)
    path, reference = shared_tmp_path / "ckpt.h5", shared_tmp_path / "reference.h5"
    used = write_particle_file(path, comm, mine, ATTRS, DATASET_ATTRS, backend=backend,
                               max_chunk_bytes=max_chunk_bytes)
    assert used == backend
    everything = comm.gather(mine, root=0)
    if rank == 0:
        joined = {k: np.concatenate([part[k] for part in everything]) for k in mine}
        write_particle_file(reference, self_comm(), joined, ATTRS, DATASET_ATTRS, backend="serial")
    comm.Barrier()

    whole, attrs = read_particle_file(path, comm, block="all")
    expected, _ = read_particle_file(reference, self_comm(), block="all")
    assert_fields_equal(by_id(whole), by_id(expected))
    assert_user_attrs(attrs)
    np.testing.assert_array_equal(attrs["rank_offsets"], np.concatenate([[0], np.cumsum(counts)]))
    assert attrs["n_ranks"] == size and attrs["io_backend"] == backend
    assert attrs["ordering"] == "rank_blocks" and bool(attrs["complete"])
    assert_dataset_attrs(path)

    own, _ = read_particle_file(path, comm, block="own")
    assert_fields_equal(own, mine)

    even, _ = read_particle_file(path, comm, block="even")
    n = sum(counts)
    assert len(even["id"]) == (rank + 1) * n // size - rank * n // size
    assert_fields_equal(allgather_concat(comm, even), whole)


class CountingComm:
    """A communicator that counts this rank's Send calls and forwards everything else."""

    def __init__(self, comm):
        self._comm = comm
        self.sends = 0

    def Send(self, *args, **kwargs):
        self.sends += 1
        return self._comm.Send(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._comm, name)


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("max_chunk_bytes", [1 << 30, 100])
def test_gather_sends_pieces_of_at_most_max_chunk_bytes(comm, shared_tmp_path, max_chunk_bytes):
    counts = uneven_counts(comm.Get_size(), -1)
    mine = my_rows(comm, counts)
    counting = CountingComm(comm)
    write_particle_file(shared_tmp_path / "p.h5", counting, mine, {}, backend="gather",
                        max_chunk_bytes=max_chunk_bytes)
    n = len(mine["id"])
    row_bytes = {k: v[:1].nbytes if n else 0 for k, v in mine.items()}
    expected = sum(math.ceil(n / max(1, max_chunk_bytes // b)) for b in row_bytes.values() if n)
    assert counting.sends == (0 if comm.Get_rank() == 0 else expected)
    if max_chunk_bytes == 100 and n:
        assert expected > len(mine)  # several pieces per field really happened
    fields, _ = read_particle_file(shared_tmp_path / "p.h5", comm, block="own")
    assert_fields_equal(fields, mine)


# ----------------------------------------------------------------------------------------
# 3. no particles at all


@pytest.mark.parametrize("backend", ["auto", "gather", pytest.param("mpio", marks=needs_mpio)])
def test_no_particles_anywhere(ranks, shared_tmp_path, backend):
    empty = rows_of([])
    path = shared_tmp_path / "empty.h5"
    write_particle_file(path, ranks, empty, ATTRS, DATASET_ATTRS, backend=backend)
    for block in ("even", "own", "all"):
        got, attrs = read_particle_file(path, ranks, block=block)
        assert_fields_equal(got, empty)
    assert got["gradv"].shape == (0, 3, 3)
    np.testing.assert_array_equal(attrs["rank_offsets"], np.zeros(ranks.Get_size() + 1))


# ----------------------------------------------------------------------------------------
# 4. a failed write leaves the previous file as it was


def assert_old_file_intact(comm, path, old):
    got, attrs = read_particle_file(path, comm, block="own")
    assert_fields_equal(got, old)
    assert attrs["step"] == ATTRS["step"]
    assert not os.path.exists(str(path) + ".tmp")


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("backend", [pytest.param("mpio", marks=needs_mpio), "gather"])
def test_fields_differing_between_ranks_are_refused(comm, shared_tmp_path, backend):
    path = shared_tmp_path / "ckpt.h5"
    old = my_rows(comm, uneven_counts(comm.Get_size(), 0))
    write_particle_file(path, comm, old, ATTRS, backend=backend)
    bad = my_rows(comm, uneven_counts(comm.Get_size(), 1))
    if comm.Get_rank() == comm.Get_size() - 1:
        bad["x"] = np.zeros((len(bad["x"]), 3))  # (n, 3) here, (n, 2) elsewhere
    with pytest.raises(ValueError, match=r"'x'.*differs between ranks"):
        write_particle_file(path, comm, bad, ATTRS, backend=backend)
    assert_old_file_intact(comm, path, old)


@pytest.mark.parametrize("backend", ["auto", "gather", pytest.param("mpio", marks=needs_mpio)])
def test_failure_while_writing_keeps_previous_file(ranks, shared_tmp_path, backend):
    """The attribute cannot be stored in HDF5: the write fails after the .tmp file exists."""
    path = shared_tmp_path / "ckpt.h5"
    old = my_rows(ranks, uneven_counts(ranks.Get_size(), 0))
    write_particle_file(path, ranks, old, ATTRS, backend=backend)
    new = my_rows(ranks, uneven_counts(ranks.Get_size(), -1))
    with pytest.raises(OSError, match=re.escape(str(path))):
        write_particle_file(path, ranks, new, {**ATTRS, "step": 999, "bad": object()},
                            backend=backend)
    assert_old_file_intact(ranks, path, old)


# ----------------------------------------------------------------------------------------
# 5. broken files are refused with a message naming the file, on every rank


def make_file(comm, folder, case):
    """The file of `case` (rank 0 makes it, every rank gets its path) and names to read."""
    path = folder / f"{case}.h5"
    names = None
    if comm.Get_rank() == 0:
        good = folder / "good.h5"
        write_particle_file(good, self_comm(), rows_of(range(50)), ATTRS, backend="serial")
        data = good.read_bytes()
        if case == "truncated":
            path.write_bytes(data[:len(data) // 2])
        elif case == "random_bytes":
            path.write_bytes(np.random.default_rng(1).bytes(len(data)))
        elif case != "missing":
            path.write_bytes(data)
            with h5py.File(path, "a") as f:
                if case == "no_complete":
                    del f.attrs["complete"]
                elif case == "complete_false":
                    f.attrs["complete"] = False
                elif case == "wrong_length":
                    f["extra"] = np.zeros(49)
    if case == "no_dataset":
        names = ["id", "Q"]
    comm.Barrier()
    return path, names


@pytest.mark.parametrize("case, says", [
    ("missing", "does not exist"), ("truncated", "not a readable HDF5"),
    ("random_bytes", "not a readable HDF5"), ("no_complete", "not completely written"),
    ("complete_false", "not completely written"), ("no_dataset", "no dataset 'Q'"),
    ("wrong_length", "'extra' has shape"),
])
def test_broken_file_is_refused_on_every_rank(ranks, shared_tmp_path, case, says):
    path, names = make_file(ranks, shared_tmp_path, case)
    with pytest.raises(CheckpointError, match=re.escape(str(path))) as error:
        read_particle_file(path, ranks, names=names)
    assert says in str(error.value)


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
def test_one_rank_failing_makes_every_rank_raise(comm, shared_tmp_path):
    good, _ = make_file(comm, shared_tmp_path, "good")
    missing = shared_tmp_path / "missing.h5"
    path = good if comm.Get_rank() == 0 else missing
    with pytest.raises(CheckpointError, match=re.escape(str(missing))):
        read_particle_file(path, comm)


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
def test_own_blocks_need_the_writers_number_of_ranks(comm, shared_tmp_path):
    path, _ = make_file(comm, shared_tmp_path, "good")  # written by one rank
    with pytest.raises(CheckpointError, match="block='even'"):
        read_particle_file(path, comm, block="own")
    even, _ = read_particle_file(path, comm, block="even")
    assert_fields_equal(allgather_concat(comm, even), rows_of(range(50)))
