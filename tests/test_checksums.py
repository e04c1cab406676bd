"""Checksums of particle files (issue 12, item 6): flipped bytes in a checkpoint or snapshot
are refused at load, on every rank, with a message naming the file, the dataset and the
rows, and for a checkpoint the previous good one; intact files load bitwise as before.

Tests taking the `ranks` fixture run on one rank (COMM_SELF, 1-rank stage) and on every
rank of COMM_WORLD (the 2- and 3-rank stages).
"""
import hashlib
import re

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from parsph.errors import CheckpointError
from parsph.io import particles
from parsph.io.particles import read_particle_file, write_particle_file

HAS_MPIO = h5py.get_config().mpi
BACKENDS = ["auto", "gather", pytest.param("mpio", marks=pytest.mark.skipif(not HAS_MPIO, reason="no MPI-IO"))]
on_mpi_stages = [pytest.mark.mpi(min_size=2), pytest.mark.mpi3]
N_FLIPPED = 400


@pytest.fixture(params=[pytest.param("self", id="1rank"), pytest.param("world", id="world", marks=on_mpi_stages)])
def ranks(request, comm):
    return MPI.COMM_SELF if request.param == "self" else comm


def checkpoint_like(ids):
    """Fields shaped like a 2D checkpoint's (int64 ids, vectors, (K, D) Q, tensors, scalars)."""
    ids = np.asarray(ids, dtype=np.int64)
    t = ids.astype(np.float64)
    return {"gid": ids, "x": np.stack([0.5 * t, -t], axis=1), "v": np.stack([np.sin(t), np.cos(t)], axis=1),
            "Q": (t[:, None, None] * np.array([[[1.0, -2.0]]])), "rho": 1.0 + 0.01 * t,
            "gradv": t[:, None, None] * np.arange(4.0).reshape(1, 2, 2), "E": 2.0 + t ** 0.5}


def counts_of(size, zero_rank):
    """Rows per rank: all different, none on rank `zero_rank` (modulo size; None: no empty rank)."""
    zero = None if zero_rank is None else zero_rank % size
    return [0 if r == zero else 60 + 17 * r for r in range(size)]


def my_rows(comm, counts):
    start = sum(counts[:comm.Get_rank()])
    return checkpoint_like(np.arange(start, start + counts[comm.Get_rank()]) + 1000)


def flip_bytes(comm, path, name, row=0):
    """Rank 0 inverts N_FLIPPED bytes of dataset `name`'s raw data from row `row` on, as a disk
    or a copy would; returns the writer block [a, b) holding them (every rank)."""
    block = None
    if comm.Get_rank() == 0:
        with h5py.File(path, "r") as f:
            dset = f[name]
            row_bytes = dset.dtype.itemsize * int(np.prod(dset.shape[1:]))
            start = dset.id.get_offset() + row * row_bytes
            assert (row * row_bytes + N_FLIPPED) <= dset.id.get_storage_size(), "too few rows to flip"
            offsets = f.attrs["rank_offsets"]
        b = int(np.searchsorted(offsets, row, side="right")) - 1
        block = (int(offsets[b]), int(offsets[b + 1]))
        with open(path, "r+b") as raw:
            raw.seek(start)
            data = np.frombuffer(raw.read(N_FLIPPED), np.uint8)
            raw.seek(start)
            raw.write((data ^ 0xFF).tobytes())
    return comm.bcast(block, root=0)


def assert_refused(comm, path, name, block, read):
    """read() raises CheckpointError on this rank, naming the file, the dataset and its rows."""
    with pytest.raises(CheckpointError, match=re.escape(str(path))) as error:
        read()
    message = str(error.value)
    assert f"dataset {name!r} rows [{block[0]}, {block[1]}) (written by rank" in message, message
    assert "do not match their checksum" in message
    return message


def assert_fields_equal(got, expected):
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert got[name].dtype == expected[name].dtype and got[name].shape == expected[name].shape, name
        assert np.array_equal(got[name], expected[name]), name


# ----------------------------------------------------------------------------------------
# particle files


@pytest.mark.parametrize("zero_rank", [None, 0, -1], ids=["none_empty", "rank0_empty", "last_empty"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_flipped_bytes_are_refused_on_every_rank_in_every_read_mode(ranks, shared_tmp_path, backend, zero_rank):
    size = ranks.Get_size()
    if size == 1 and zero_rank is not None:
        pytest.skip("one rank holding no rows needs several ranks")
    counts = counts_of(size, zero_rank)
    mine = my_rows(ranks, counts)
    path = shared_tmp_path / "ckpt.h5"
    write_particle_file(path, ranks, mine, {"step": 3}, backend=backend)
    last = max(r for r in range(size) if counts[r])  # corrupt the last block holding rows
    block = flip_bytes(ranks, path, "x", row=sum(counts[:last]))
    assert block == (sum(counts[:last]), sum(counts[:last + 1]))
    for mode in ("even", "own", "all"):
        assert_refused(ranks, path, "x", block, lambda: read_particle_file(path, ranks, block=mode))
    # the untouched datasets still read (only the requested ones are verified)
    fine, _ = read_particle_file(path, ranks, names=["gid", "rho"], block="own")
    assert_fields_equal(fine, {k: mine[k] for k in ("gid", "rho")})


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
def test_a_block_larger_than_the_readers_share_is_verified_from_the_file(comm, shared_tmp_path, monkeypatch):
    """One writer, several readers ('even'): rank 0 hashes the whole block, read in pieces."""
    monkeypatch.setattr(particles, "_HASH_PIECE_BYTES", 100, raising=False)
    path = shared_tmp_path / "one_writer.h5"
    rows = checkpoint_like(np.arange(300))
    if comm.Get_rank() == 0:
        write_particle_file(path, MPI.COMM_SELF, rows, {}, backend="serial")
    comm.Barrier()
    even, _ = read_particle_file(path, comm, block="even")
    whole = {k: np.concatenate([part[k] for part in comm.allgather(even)]) for k in even}
    assert_fields_equal(whole, rows)
    block = flip_bytes(comm, path, "rho", row=250)
    assert block == (0, 300)
    message = assert_refused(comm, path, "rho", block, lambda: read_particle_file(path, comm, block="even"))
    assert comm.Get_rank() == 0 or message.startswith("on rank 0: ")


@pytest.mark.parametrize("backend", BACKENDS)
def test_intact_file_loads_bitwise_and_carries_the_checksums(ranks, shared_tmp_path, backend):
    size = ranks.Get_size()
    counts = counts_of(size, 0 if size > 1 else None)
    mine = my_rows(ranks, counts)
    path = shared_tmp_path / "intact.h5"
    write_particle_file(path, ranks, mine, {"step": 3}, backend=backend)
    own, attrs = read_particle_file(path, ranks, block="own")
    assert_fields_equal(own, mine)  # names=None: the fields only, not the checksums
    everything = {k: np.concatenate([part[k] for part in ranks.allgather(mine)]) for k in mine}
    assert_fields_equal(read_particle_file(path, ranks, block="all")[0], everything)
    even, _ = read_particle_file(path, ranks, block="even")
    assert_fields_equal({k: np.concatenate([p[k] for p in ranks.allgather(even)]) for k in even}, everything)
    with h5py.File(path, "r") as f:  # the layout of the module docstring
        assert f["digests"].attrs["algorithm"] == "blake2b-128"
        assert sorted(f["digests"]) == sorted(mine)
        for name in mine:
            assert f["digests"][name].shape == (size, 16) and f["digests"][name].dtype == np.uint8
            for r in range(size):
                rows = f[name][attrs["rank_offsets"][r]:attrs["rank_offsets"][r + 1]]
                expected = hashlib.blake2b(rows.tobytes(), digest_size=16).digest()
                assert f["digests"][name][r].tobytes() == expected, (name, r)
    from parsph.io.particles import verify_particle_file

    assert verify_particle_file(path, ranks) is True
    # a file of an older parsph (no checksums) still loads, unverified
    if ranks.Get_rank() == 0:
        with h5py.File(path, "a") as f:
            del f["digests"]
    ranks.Barrier()
    assert_fields_equal(read_particle_file(path, ranks, block="own")[0], mine)
    assert verify_particle_file(path, ranks) is False
    with pytest.raises(ValueError, match="'digests'"):
        write_particle_file(shared_tmp_path / "other.h5", ranks, {**mine, "digests": mine["rho"]}, {})


# ----------------------------------------------------------------------------------------
# snapshots and checkpoints


def snapshot_rows(ids):
    ids = np.asarray(ids, dtype=np.int64)
    t = ids.astype(np.float64)
    two = np.stack([t, -t], axis=1)
    return {"id": ids, "r": 0.01 * two, "v": two, "Q": 0.1 * two, "rho": 1 + 0.001 * t,
            "temperature": np.ones(len(t)), "dumbbell_number": np.ones(len(t)), "dumbbell_density": 1 + 0.001 * t}


def test_snapshot_with_flipped_bytes_is_refused(ranks, shared_tmp_path):
    from parsph.io.snapshot import read_snapshot, write_snapshot

    size, rank = ranks.Get_size(), ranks.Get_rank()
    counts = counts_of(size, -1 if size > 1 else None)
    start = sum(counts[:rank])
    path = shared_tmp_path / "snap_000000010.h5"
    write_snapshot(path, ranks, snapshot_rows(np.arange(start, start + counts[rank])), {"step": 10})
    intact = read_snapshot(path, ranks)
    assert_fields_equal({k: v for k, v in intact.items() if k != "attrs"}, snapshot_rows(np.arange(sum(counts))))
    block = flip_bytes(ranks, path, "rho", row=0)
    assert block == (0, counts[0])
    assert_refused(ranks, path, "rho", block, lambda: read_snapshot(path, ranks))


def checkpoint_rows(comm, step):
    mine = my_rows(comm, counts_of(comm.Get_size(), 0 if comm.Get_size() > 1 else None))
    mine["rho"] = mine["rho"] + step
    return mine


def write_checkpoints(comm, folder, steps, keep=3):
    from parsph.io.checkpoint import write_checkpoint

    return [write_checkpoint(folder, comm, checkpoint_rows(comm, step), {"step": step, "time": 0.01 * step},
                             keep=keep)[0] for step in steps]


def test_corrupted_checkpoint_names_the_previous_good_one(ranks, shared_tmp_path):
    from parsph.io.checkpoint import read_checkpoint

    folder = shared_tmp_path / "checkpoints"
    c30, c40, c50 = write_checkpoints(ranks, folder, [30, 40, 50])
    block = flip_bytes(ranks, c50, "gradv")
    message = assert_refused(ranks, c50, "gradv", block, lambda: read_checkpoint(c50, ranks, "even"))
    assert f"previous good checkpoint is {c40}: restart from it with --restart FILE" in message
    c55 = folder / "ckpt_000000000055.h5"  # a truncated one gets the hint too, past the broken c50
    if ranks.Get_rank() == 0:
        c55.write_bytes(c40.read_bytes()[:3000])
    ranks.Barrier()
    with pytest.raises(CheckpointError, match=re.escape(f"previous good checkpoint is {c40}: restart")):
        read_checkpoint(c55, ranks, "even")
    flip_bytes(ranks, c40, "x", row=10)  # the previous one is broken too: the one before it
    message = assert_refused(ranks, c50, "gradv", block, lambda: read_checkpoint(c50, ranks, "own"))
    assert f"previous good checkpoint is {c30}: restart" in message and str(c40) not in message
    flip_bytes(ranks, c30, "E")
    message = assert_refused(ranks, c50, "gradv", block, lambda: read_checkpoint(c50, ranks, "all"))
    assert f"No earlier checkpoint in {folder} is intact" in message
    # an intact checkpoint still loads, bitwise
    fields, attrs = read_checkpoint(write_checkpoints(ranks, folder, [60], keep=4)[0], ranks, "own")
    assert attrs["step"] == 60
    assert_fields_equal(fields, checkpoint_rows(ranks, 60))


def test_restart_from_a_corrupted_checkpoint_names_the_older_one(ranks, shared_tmp_path):
    """End to end: a run writes checkpoints at steps 10 and 20; the newest is corrupted; the
    restart is refused naming it, the dataset and the one of step 10, which still restarts."""
    from parsph.simulation import Simulation
    from util import reduced_config

    def config(steps):
        return reduced_config(n_side=20, shear_rate=2.0, C2=0.3, C4=3.0,
                              extra=["run.dt=0.004", f"run.t_end={(steps + 0.25) * 0.004}", "run.deterministic=true",
                                     "output.timeseries_every=0.04", "output.checkpoint_wall_hours=0",
                                     "output.checkpoint_every_steps=10"])
    quiet = dict(log=lambda *a: None)
    out = shared_tmp_path / "run"
    Simulation(config(20), out_dir=out, comm=ranks, **quiet).run()
    older, newest = out / "checkpoints" / "ckpt_000000000010.h5", out / "checkpoints" / "ckpt_000000000020.h5"
    block = flip_bytes(ranks, newest, "v")
    message = assert_refused(ranks, newest, "v", block,
                             lambda: Simulation(config(40), out_dir=out, comm=ranks, restart=newest, **quiet))
    assert f"previous good checkpoint is {older}" in message
    assert Simulation(config(40), out_dir=out, comm=ranks, restart=older, **quiet).step == 10
