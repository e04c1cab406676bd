"""pytest set-up shared by all of parsph's tests: MPI-aware reporting and MPI fixtures.

Under ``mpiexec -n N python -m pytest --with-mpi`` every rank runs the whole session.
This file makes such a run read like one run:

- ranks > 0 write their terminal output to ``.pytest-rank<N>.log`` (in the current
  folder, or in the temp folder when that is not writable), so only rank 0 reports;
- at the end of the session rank 0 gathers the failed reports of the other ranks and shows
  them in its FAILURES section and short summary with a `` [rank N]`` suffix, and counts
  them in its closing line;
- every rank exits with the worst exit status of all ranks.

It assumes that every rank reaches the end of the session; a hung rank is ended by
pytest-timeout (``--timeout-method=thread``) and the outer ``timeout`` of ``./run test``.

With one process (plain ``python -m pytest``) none of this happens, and mpi4py is imported
only when a test asks for the ``comm`` or ``shared_tmp_path`` fixture.

Markers (``./run test`` runs three stages):

- unmarked tests run on one rank: ``-m "not mpi and not mpi3"``;
- ``@pytest.mark.mpi(min_size=2)`` (pytest-mpi) tests run on two ranks: ``--with-mpi -m mpi``;
- ``@pytest.mark.mpi3`` tests also run on three ranks (uneven slabs): ``--with-mpi -m mpi3``.
  Mark a test with both to run it on 2 and on 3 ranks.
"""

from __future__ import annotations

import os
import pathlib
import re
import sys
import tempfile

import pytest

# Variables that the launchers set in each rank's environment (Open MPI, MPICH/hydra, PMIx).
_LAUNCHER_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMI_RANK", "PMIX_RANK", "MPI_LOCALNRANKS")

# pytest exit codes from harmless to worst: ok, no tests, failed, interrupted, usage, internal.
_SEVERITY = {0: 0, 5: 1, 1: 2, 2: 3, 4: 4, 3: 5}


class _MPISession:
    """What this conftest keeps about a session that runs on more than one rank."""

    def __init__(self, comm, log_path=None):
        self.comm = comm
        self.rank = comm.Get_rank()
        self.size = comm.Get_size()
        self.log_path = log_path
        self.failed = []          # this rank's failed test reports
        self.other_logs = []      # rank 0: (rank, log path) of the other ranks


_ACTIVE: list[_MPISession] = []  # the session's _MPISession when it runs on several ranks


def _active():
    return _ACTIVE[0] if _ACTIVE else None


def _launched_by_mpiexec() -> bool:
    return any(name in os.environ for name in _LAUNCHER_VARS)


def _multi_rank_world():
    """COMM_WORLD when this process is one of several MPI ranks, else None."""
    if not _launched_by_mpiexec():
        return None
    try:
        from mpi4py import MPI
    except Exception:  # mpi4py missing or broken: report as a single process
        return None
    comm = MPI.COMM_WORLD
    return comm if comm.Get_size() > 1 else None


class _NulFreeStream:
    """A text stream that drops NUL characters: Open MPI's library version string ends in
    one, and pytest-mpi prints it into the report (and so into CI logs)."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        return self._stream.write(text.replace("\0", ""))

    def __getattr__(self, name):  # flush, isatty, encoding, ...
        return getattr(self._stream, name)


def _open_rank_log(rank: int):
    name = f".pytest-rank{rank}.log"
    for folder in (os.getcwd(), tempfile.gettempdir()):
        path = os.path.join(folder, name)
        try:
            return path, open(path, "w", encoding="utf-8", buffering=1)
        except OSError:
            continue
    return None, open(os.devnull, "w", encoding="utf-8")


@pytest.hookimpl(trylast=True)  # after the terminal reporter exists
def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "mpi3: also run this test on 3 ranks in the 3-rank stage of ./run test "
        "(combine with @pytest.mark.mpi(min_size=2) to run it on 2 ranks too)",
    )
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    comm = _multi_rank_world()
    state = _MPISession(comm) if comm is not None else None
    stream = None
    if state is not None and state.rank > 0:
        state.log_path, stream = _open_rank_log(state.rank)
        config.add_cleanup(stream.close)
    elif state is not None or _option(config, "--with-mpi") or _option(config, "--only-mpi"):
        stream = sys.stdout
    if reporter is not None and stream is not None:
        from _pytest.config import create_terminal_writer

        reporter._tw = create_terminal_writer(config, _NulFreeStream(stream))
        reporter.hasmarkup = reporter._tw.hasmarkup
    if state is not None:
        _ACTIVE[:] = [state]


def _option(config, name):
    try:
        return bool(config.getoption(name))
    except ValueError:  # pytest-mpi not installed
        return False


def pytest_unconfigure(config):
    _ACTIVE.clear()


def pytest_runtest_logreport(report):
    state = _active()
    if state is not None and report.failed:
        state.failed.append(report)


def pytest_sessionfinish(session, exitstatus):
    """Rank 0 takes the other ranks' failures into its report; all exit with the worst."""
    config = session.config
    state = _active()
    if state is None:
        return
    mine = [config.hook.pytest_report_to_serializable(config=config, report=r) for r in state.failed]
    gathered = state.comm.gather((state.rank, int(exitstatus), mine, state.log_path), root=0)
    worst = None
    if state.rank == 0:
        worst = max((status for _, status, _, _ in gathered), key=lambda s: _SEVERITY.get(s, 6))
        reporter = config.pluginmanager.get_plugin("terminalreporter")
        for rank, _status, reports, log_path in gathered[1:]:
            state.other_logs.append((rank, log_path))
            for data in reports:
                rep = config.hook.pytest_report_from_serializable(config=config, data=data)
                if rep is None:
                    continue
                suffix = f" [rank {rank}]"
                rep.nodeid += suffix
                if rep.location is not None:
                    fspath, lineno, domain = rep.location
                    rep.location = (fspath, lineno, f"{domain}{suffix}")
                if reporter is not None:
                    category = config.hook.pytest_report_teststatus(report=rep, config=config)[0]
                    reporter.stats.setdefault(category, []).append(rep)
    worst = state.comm.bcast(worst, root=0)
    if worst != int(exitstatus):
        session.exitstatus = pytest.ExitCode(worst) if worst in _SEVERITY else worst


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    state = _active()
    if state is None or state.rank != 0 or not state.other_logs:
        return
    logs = ", ".join(path or f"(rank {rank}: no log)" for rank, path in state.other_logs)
    terminalreporter.write_line(f"{state.size} MPI ranks; the other ranks' output: {logs}")


# --------------------------------------------------------------------------------------
# Fixtures


@pytest.fixture(scope="session")
def comm():
    """``MPI.COMM_WORLD`` (size 1 when the tests run without mpiexec)."""
    from mpi4py import MPI

    return MPI.COMM_WORLD


@pytest.fixture
def shared_tmp_path(comm, request, tmp_path_factory) -> pathlib.Path:
    """A fresh folder that all ranks share: rank 0 makes it and broadcasts its path."""
    path = None
    if comm.Get_rank() == 0:
        name = re.sub(r"[\W]", "_", request.node.name)[:30]
        path = str(tmp_path_factory.mktemp(name, numbered=True))
    return pathlib.Path(comm.bcast(path, root=0))
