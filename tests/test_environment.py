"""Checks of the installed environment (tools/setup.sh): MPI, parallel HDF5, numba.

In CI (CI=true) MPI-IO is required: the MPI-IO tests of the I/O layer must never be
skipped silently there.
"""

import os

import numpy as np
import pytest

IN_CI = os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def _h5py_has_mpi() -> bool:
    import h5py

    return bool(h5py.get_config().mpi)


def test_ci_has_parallel_hdf5():
    """CI must have h5py with MPI (driver='mpio'), so that no MPI-IO test is skipped there."""
    if IN_CI:
        assert _h5py_has_mpi(), (
            "CI=true but h5py.get_config().mpi is False: the MPI-IO tests would be skipped. "
            "CI must set up the parallel path (tools/setup.sh as root with apt-get)."
        )
    elif not _h5py_has_mpi():
        pytest.skip("h5py without MPI (serial set-up); allowed outside CI only")


@pytest.mark.mpi_skip  # a single-process check: skipped under --with-mpi
def test_mpi4py_single_process(comm):
    """Without mpiexec, mpi4py starts as a singleton: one rank."""
    assert comm.Get_size() == 1
    assert comm.allreduce(7) == 7


def test_numba_compiles():
    numba = pytest.importorskip("numba")

    @numba.njit(cache=False)
    def pair_sum(x):
        s = 0.0
        for i in range(x.size):
            for j in range(i + 1, x.size):
                s += x[i] * x[j]
        return s

    x = np.arange(1.0, 5.0)
    assert pair_sum(x) == pytest.approx(sum(x[i] * x[j] for i in range(4) for j in range(i + 1, 4)))


@pytest.mark.mpi(min_size=2)
def test_allreduce_and_collective_hdf5(comm, shared_tmp_path):
    """An allreduce, then per-rank blocks of uneven size written collectively into one
    file with driver='mpio', read back by other ranks and serially by rank 0."""
    from mpi4py import MPI

    rank, size = comm.Get_rank(), comm.Get_size()
    assert comm.allreduce(rank + 1, op=MPI.SUM) == size * (size + 1) // 2
    assert comm.allreduce(rank, op=MPI.MAX) == size - 1

    import h5py

    if not h5py.get_config().mpi:
        if IN_CI:
            pytest.fail("CI=true but h5py was built without MPI: MPI-IO cannot be tested")
        pytest.skip("h5py built without MPI (serial set-up)")

    counts = [3 + r for r in range(size)]          # uneven blocks
    offsets = np.concatenate([[0], np.cumsum(counts)])
    total = int(offsets[-1])
    lo, hi = int(offsets[rank]), int(offsets[rank + 1])

    def block(a, b):
        i = np.arange(a, b, dtype=np.float64)
        return np.stack([i * 10.0 + c for c in range(3)], axis=1)

    path = shared_tmp_path / "blocks.h5"
    with h5py.File(path, "w", driver="mpio", comm=comm) as f:
        dset = f.create_dataset("x", shape=(total, 3), dtype="f8")
        with dset.collective:
            dset[lo:hi] = block(lo, hi)
        f.attrs["nranks"] = size                    # same value on every rank
    comm.Barrier()

    # Every rank checks, and all agree before asserting: a rank that raised alone would
    # leave the others waiting in the next collective (docs/install.md#hangs-under-mpi).
    other = (rank + 1) % size
    olo, ohi = int(offsets[other]), int(offsets[other + 1])
    with h5py.File(path, "r", driver="mpio", comm=comm) as f:
        attr_ok = bool(f.attrs["nranks"] == size)
        dset = f["x"]
        with dset.collective:
            got = dset[olo:ohi]
    read_ok = comm.allgather(attr_ok and np.array_equal(got, block(olo, ohi)))

    comm.Barrier()
    serial_ok = None
    if rank == 0:
        with h5py.File(path, "r") as f:
            serial_ok = bool(np.array_equal(f["x"][...], block(0, total)))
    serial_ok = comm.bcast(serial_ok, root=0)

    assert all(read_ok), f"ranks whose mpio read of the next rank's block was wrong: " \
        f"{[r for r, ok in enumerate(read_ok) if not ok]}"
    assert serial_ok, "rank 0's serial read of the whole file differs from what was written"
