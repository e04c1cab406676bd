"""The communicator of the slab decomposition: the only place where the domain talks MPI.

Ranks are arranged on a 1-D periodic ring along the gradient axis y: rank r owns
the slab [bounds[r], bounds[r+1]) and exchanges halo rows with the rank above
(r+1 mod P) and the rank below (r-1 mod P). Every method is a collective of the
whole ring and must be called by every rank in the same order, also by a rank
that holds no particles (its messages are simply empty).

Two implementations with one interface:
- `SelfComm`: one rank, no mpi4py import (serial runs and the one-rank tests);
  the messages to "the rank above/below" are local copies.
- `MPIComm`: an mpi4py communicator wrapped in a periodic Cartesian topology.
The domain code is the same for both, so one rank and P ranks do the same
arithmetic.

Non-blocking forms (`exchange_start`, `allreduce_max_start`) return a pending
operation whose `wait()` gives the result: the step posts the halo refresh and
the next rebuild decision early and computes meanwhile, so a rank that is late
by a little (the jitter of a shared node) does not stall its neighbours. The
same rule holds: every rank starts them in the same order.

Messages are float64 matrices (rows x columns); integer ids travel bit-exact
as float64 views (`ids_as_float`, `float_as_ids`).
"""
import time
from fractions import Fraction

import numpy as np

from ..kernels.reduce import FRACTION_LIMBS, LIMB_BITS, VALUE_BOUND, limb_sums


def ids_as_float(ids):
    """int64 ids reinterpreted (not converted) as float64, to travel in a float message."""
    return np.ascontiguousarray(ids, dtype=np.int64).view(np.float64)


def float_as_ids(col):
    """Inverse of ids_as_float."""
    return np.ascontiguousarray(col).view(np.int64)


class _Timed:
    """Accumulates the wall time spent in halo and migration messages (for tools/bench)."""

    def __init__(self):
        self.seconds = {"halo": 0.0, "migrate": 0.0, "reduce": 0.0}

    def reset_timers(self):
        for k in self.seconds:
            self.seconds[k] = 0.0


class _Done:
    """A pending operation that completed when it was started (one rank)."""

    def __init__(self, *result):
        self._result = result[0] if len(result) == 1 else result

    def wait(self):
        return self._result


class _Pending:
    """A started MPI operation: wait() completes its requests and returns the result."""

    def __init__(self, comm, requests, result, kind, keep=None, value=None):
        self._comm = comm
        self._requests = requests
        self._result = result
        self._kind = kind
        self._keep = keep  # a send buffer that must live until the requests complete
        self._value = value

    def wait(self):
        t0 = time.perf_counter()
        self._comm._MPI.Request.Waitall(self._requests)
        self._comm.seconds[self._kind] += time.perf_counter() - t0
        self._keep = None
        return self._value(self._result) if self._value is not None else self._result


class SelfComm(_Timed):
    """The ring of one rank: rank 0 is its own upper and lower neighbour."""

    size = 1
    rank = 0

    @property
    def mpi(self):
        """MPI.COMM_SELF, imported only when a caller (the parallel HDF5 writer) needs a real communicator."""
        from mpi4py import MPI
        return MPI.COMM_SELF

    def allreduce_sum(self, values):
        return np.array(values, dtype=np.float64, copy=True)

    def allreduce_max(self, value):
        return value

    def allreduce_min(self, value):
        return value

    def any(self, flag):
        return bool(flag)

    def sum_int(self, value):
        return int(value)

    def allreduce_sum_int64(self, values):
        return np.array(values, dtype=np.int64, copy=True)

    def bcast(self, obj):
        return obj

    def gather(self, obj):
        return [obj]

    def barrier(self):
        pass

    def exchange(self, send_up, send_down, kind="halo"):
        """Send a matrix up and one down; return (received from below, received from above)."""
        return send_up, send_down

    def exchange_start(self, send_up, send_down, recv_rows, kind="halo"):
        """Non-blocking exchange: .wait() gives (received from below, received from above)."""
        return _Done(send_up, send_down)

    def allreduce_max_start(self, value):
        """Non-blocking allreduce_max: .wait() gives the maximum."""
        return _Done(value)

    def complete_sends(self):
        pass

    def route(self, rows, dest):
        """Send each row to rank dest[row] (any distance); return the rows received."""
        return rows

    def abort(self, code=1):
        raise SystemExit(code)


class MPIComm(_Timed):
    """A periodic 1-D Cartesian ring over an mpi4py communicator."""

    def __init__(self, base=None):
        super().__init__()
        from mpi4py import MPI
        self._MPI = MPI
        base = MPI.COMM_WORLD if base is None else base
        self.mpi = base.Create_cart([base.Get_size()], periods=[True], reorder=False)
        self.size = self.mpi.Get_size()
        self.rank = self.mpi.Get_rank()
        self.below, self.above = self.mpi.Shift(0, 1)
        self._sends = []  # Isend requests of the last exchange_start
        self._send_buffers = None

    def _sum_array(self, values, dtype):
        t0 = time.perf_counter()
        send = np.ascontiguousarray(values, dtype=dtype)
        out = np.empty_like(send)
        self.mpi.Allreduce(send, out, op=self._MPI.SUM)
        self.seconds["reduce"] += time.perf_counter() - t0
        return out

    def allreduce_sum(self, values):
        return self._sum_array(values, np.float64)

    def allreduce_max(self, value):
        t0 = time.perf_counter()
        out = self.mpi.allreduce(value, op=self._MPI.MAX)
        self.seconds["reduce"] += time.perf_counter() - t0
        return out

    def allreduce_min(self, value):
        return self.mpi.allreduce(value, op=self._MPI.MIN)

    def any(self, flag):
        return bool(self.mpi.allreduce(bool(flag), op=self._MPI.LOR))

    def sum_int(self, value):
        return int(self.mpi.allreduce(int(value), op=self._MPI.SUM))

    def allreduce_sum_int64(self, values):
        return self._sum_array(values, np.int64)  # integers: exact in any order

    def bcast(self, obj):
        return self.mpi.bcast(obj, root=0)

    def gather(self, obj):
        return self.mpi.gather(obj, root=0)

    def barrier(self):
        self.mpi.Barrier()

    def _sendrecv(self, send, dest, source, ncol, tag):
        counts = np.array([send.shape[0]], np.int64)  # the receiver does not know the size: it goes first
        recv_count = np.empty(1, np.int64)
        self.mpi.Sendrecv(counts, dest=dest, sendtag=tag, recvbuf=recv_count, source=source, recvtag=tag)
        recv = np.empty((int(recv_count[0]), ncol))
        self.mpi.Sendrecv(np.ascontiguousarray(send), dest=dest, sendtag=tag + 1, recvbuf=recv, source=source,
                          recvtag=tag + 1)
        return recv

    def exchange(self, send_up, send_down, kind="halo"):
        """Send a matrix up and one down; return (received from below, received from above).

        Two Sendrecv phases (up, then down), each sending the row count first (a
        rebuild: the receiver does not know it). Refreshes between rebuilds, where it
        is known, use exchange_start.
        """
        t0 = time.perf_counter()
        ncol = send_up.shape[1]
        from_below = self._sendrecv(send_up, self.above, self.below, ncol, 10)
        from_above = self._sendrecv(send_down, self.below, self.above, ncol, 20)
        self.seconds[kind] += time.perf_counter() - t0
        return from_below, from_above

    def exchange_start(self, send_up, send_down, recv_rows, kind="halo"):
        """Non-blocking exchange of matrices whose received row counts are known.

        .wait() waits for the two receives only and returns (received from below,
        received from above). The sends are completed later (complete_sends, or the
        next exchange_start): waiting for them here would wait for the neighbour to
        take the data, which is the coupling this form exists to avoid.
        """
        t0 = time.perf_counter()
        self.complete_sends()
        ncol = send_up.shape[1]
        from_below = np.empty((recv_rows[0], ncol))
        from_above = np.empty((recv_rows[1], ncol))
        recvs = [self.mpi.Irecv(from_below, source=self.below, tag=31),
                 self.mpi.Irecv(from_above, source=self.above, tag=41)]
        up = np.ascontiguousarray(send_up)
        down = np.ascontiguousarray(send_down)
        self._sends = [self.mpi.Isend(up, dest=self.above, tag=31), self.mpi.Isend(down, dest=self.below, tag=41)]
        self._send_buffers = (up, down)  # alive until the sends complete
        self.seconds[kind] += time.perf_counter() - t0
        return _Pending(self, recvs, (from_below, from_above), kind)

    def complete_sends(self):
        """Wait for the sends of the last exchange_start (their buffers may then be dropped)."""
        if self._sends:
            self._MPI.Request.Waitall(self._sends)
        self._sends = []
        self._send_buffers = None

    def allreduce_max_start(self, value):
        """Non-blocking allreduce_max of one float: .wait() gives the maximum over ranks."""
        t0 = time.perf_counter()
        send = np.array([value], np.float64)
        out = np.empty(1)
        request = self.mpi.Iallreduce(send, out, op=self._MPI.MAX)
        self.seconds["reduce"] += time.perf_counter() - t0
        return _Pending(self, [request], out, "reduce", keep=send, value=lambda a: float(a[0]))

    def route(self, rows, dest):
        """Send each row to rank dest[row] (any distance) with one Alltoallv; return the rows received."""
        t0 = time.perf_counter()
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        ncol = rows.shape[1]
        order = np.argsort(dest, kind="stable")
        rows = np.ascontiguousarray(rows[order])
        send_counts = np.bincount(dest, minlength=self.size).astype(np.int64)
        recv_counts = np.empty(self.size, np.int64)
        self.mpi.Alltoall(send_counts, recv_counts)
        recv = np.empty((int(recv_counts.sum()), ncol))
        sc = send_counts * ncol
        rcnt = recv_counts * ncol
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rcnt)[:-1]])
        self.mpi.Alltoallv([rows, (sc, sd), self._MPI.DOUBLE], [recv, (rcnt, rd), self._MPI.DOUBLE])
        self.seconds["migrate"] += time.perf_counter() - t0
        return recv

    def abort(self, code=1):
        self.mpi.Abort(code)


def make_comm(mpi_comm=None):
    """The ring communicator for mpi_comm: an mpi4py communicator, a SelfComm/MPIComm (returned
    as it is), or None (COMM_WORLD when launched by mpiexec with > 1 rank). SelfComm for one rank."""
    if isinstance(mpi_comm, (SelfComm, MPIComm)):
        return mpi_comm
    if mpi_comm is None:
        from . import world_size
        if world_size() == 1:
            return SelfComm()
        return MPIComm()
    if mpi_comm.Get_size() == 1:
        return SelfComm()
    return MPIComm(mpi_comm)


def reproducible_sums(comm, values, n):
    """Column sums of values[:n] over all ranks, bitwise the same for any decomposition and row order.

    A collective (every rank calls it, also with n = 0). The limbs of
    kernels/reduce.py are added as integers over the ranks and the exact total is
    rounded once to float64. Raises ValueError on every rank when any rank holds a
    value that is not finite or exceeds the limb range, so that no rank is left
    waiting in the next collective.
    """
    values = np.asarray(values, dtype=np.float64)
    limbs = np.zeros((values.shape[1], FRACTION_LIMBS + 2), np.int64)
    limb_sums(values, n, limbs)
    limbs = comm.allreduce_sum_int64(limbs)
    if limbs[:, 0].any():
        raise ValueError(f"{int(limbs[:, 0].sum())} value(s) not finite or beyond +-{VALUE_BOUND:g} in a reproducible sum")
    out = np.empty(values.shape[1])
    for k in range(values.shape[1]):
        total = Fraction(int(limbs[k, 1]))
        for c in range(FRACTION_LIMBS):
            total += Fraction(int(limbs[k, 2 + c]), 1 << (LIMB_BITS * (c + 1)))
        out[k] = float(total)  # Fraction -> float rounds correctly
    return out
