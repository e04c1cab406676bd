"""The run folder: held by one run at a time, never mixed with another run's files.

A run folder holds the files of one run (one run_id) and of its restarts:

  run.lock               the lock (below); it carries no data and may be left behind
  config.resolved.toml   timeseries.h5   summary.json   particles.xdmf (derived: io/xdmf.py)
  checkpoints/           ckpt_<step>.h5, LATEST
  snapshots/             snap_<step>.h5, diagnostic_<step>.h5

Rules, applied by rank 0 before the run writes anything (every rank raises together):
- a run holds its folder exclusively for its lifetime; a second run into a held folder is
  refused, naming the holder (host, pid, start time);
- a new run refuses a folder that holds another run's files unless `overwrite` is given,
  which deletes the parsph files above first (and nothing else);
- stale temporary files (`*.tmp`) of an interrupted writer are removed: the folder's holder
  is the only writer, so any of them is left over from a killed run.

The lock. By default `flock` on run.lock: the kernel releases it when the holder ends in any
way (kill -9 included), and on a shared file system (NFS with its lock manager, GPFS, Lustre
mounted with -o flock) it excludes runs on other nodes too. Where the file system refuses
flock (e.g. Lustre without -o flock), or with PARSPH_LOCK=file (for NFS mounted with
`local_lock` or `nolock`, where flock is node-local), the fallback is a lock *file*: created
exclusively, holding the holder's host and pid, and touched every HEARTBEAT_SECONDS by the
holder; it is stale once the holder is dead on this host or has not touched it for
STALE_SECONDS, and a stale lock is taken over with a warning.
"""
import errno
import json
import os
import socket
import threading
import time
from pathlib import Path

from ..errors import ParsphError

LOCK_NAME = "run.lock"
HEARTBEAT_SECONDS = 30.0
STALE_SECONDS = 300.0
RUN_FILES = ("config.resolved.toml", "timeseries.h5", "summary.json", "STOP")
CHECKPOINT_GLOBS = ("ckpt_*.h5", "LATEST")
SNAPSHOT_GLOBS = ("snap_*.h5", "diagnostic_*.h5")
_UNSUPPORTED = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.ENOSYS, errno.EINVAL}


def free_bytes(folder):
    """Bytes available to this user on the file system of `folder` (None when it cannot be told)."""
    folder = Path(folder)
    while not folder.exists() and folder != folder.parent:  # a folder not made yet: the disk it will be on
        folder = folder.parent
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


class RunFolderError(ParsphError):
    """The run folder cannot be used: held by another run, holding another run's files, not writable."""


def require_room(comm, path, local_bytes):
    """OSError(ENOSPC), on every rank, when the disk of `path` has no room for a file of the ranks'
    local_bytes together (with a margin for HDF5's metadata); comm: a parallel.comm object (a collective).

    Checked before HDF5 starts: an HDF5 write that runs out of space mid-file has been seen to leave
    the library in a state where a later close or garbage collection crashes the process.
    """
    import numpy as np
    need = 1.1 * float(comm.allreduce_sum(np.array([float(local_bytes)]))[0]) + (1 << 20)
    free = free_bytes(Path(path).parent) if comm.rank == 0 else None
    free = comm.bcast(free)
    if free is not None and free < need:
        raise OSError(errno.ENOSPC, f"No space left on device: {Path(path).name} needs about "
                                    f"{need / 2**20:.1f} MiB, {free / 2**20:.1f} MiB are free")


def _holder_record(run_id=None):
    return {"host": socket.gethostname(), "pid": os.getpid(),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "run_id": run_id}


def _describe_holder(text):
    try:
        h = json.loads(text)
        return f"host {h['host']}, pid {h['pid']}, started {h['started_utc']}"
    except (ValueError, KeyError, TypeError):
        return "a run that did not say who it is"


class FolderLock:
    """An exclusive lock on `folder` (see the module docstring); `release()` gives it up."""

    def __init__(self, folder, mode=None):
        self.path = Path(folder) / LOCK_NAME
        self.mode = mode or os.environ.get("PARSPH_LOCK", "flock")
        if self.mode not in ("flock", "file"):
            raise RunFolderError(f"PARSPH_LOCK = {self.mode!r}: use 'flock' (default) or 'file'")
        self.fd = None
        self.warning = None
        self._stop = threading.Event()
        self._thread = None
        if self.mode == "flock":
            try:
                self._acquire_flock()
                return
            except OSError as e:
                if e.errno not in _UNSUPPORTED:
                    raise
                self.warning = (f"{self.path.parent} does not support flock ({os.strerror(e.errno)}): using the "
                                f"lock-file fallback (PARSPH_LOCK=file)")
                self.mode = "file"
        self._acquire_file()

    def _acquire_flock(self):
        import fcntl
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunFolderError(self._busy(self.path.read_text(errors="replace"))) from None
            raise
        self.fd = fd
        self._write_record(_holder_record())

    def _acquire_file(self):
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                text = self.path.read_text(errors="replace")
                why = self._stale(text)
                if why is None:
                    raise RunFolderError(self._busy(text)) from None
                self.warning = f"took over the stale lock {self.path} ({why})"
                # a unique rename, so that of two runs judging it stale only one removes it
                aside = self.path.with_name(f"{LOCK_NAME}.stale.{os.getpid()}")
                try:
                    os.rename(self.path, aside)
                    os.unlink(aside)
                except FileNotFoundError:
                    pass
                continue
            self.fd = fd
            self._write_record(_holder_record())
            self._thread = threading.Thread(target=self._heartbeat, daemon=True, name="parsph-lock-heartbeat")
            self._thread.start()
            return
        raise RunFolderError(f"could not take the lock {self.path}: another run took it at the same moment")

    def _stale(self, text):
        """Why a fallback lock file is stale, or None while its holder may be alive."""
        try:
            h = json.loads(text)
            host, pid = h["host"], int(h["pid"])
        except (ValueError, KeyError, TypeError):
            host, pid = None, None
        if host == socket.gethostname() and pid is not None:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return f"its holder, pid {pid} on this host, has ended"
            except PermissionError:
                pass
            return None
        try:
            age = time.time() - self.path.stat().st_mtime
        except FileNotFoundError:
            return "it was just removed"
        if age > STALE_SECONDS:
            return f"not touched for {age:.0f} s > {STALE_SECONDS:.0f} s"
        return None

    def _busy(self, text):
        extra = ""
        if self.mode == "file":
            extra = (f"; if that run has ended without removing it (a node failure), the lock becomes stale "
                     f"{STALE_SECONDS:.0f} s after its last heartbeat, or delete {self.path}")
        return (f"run folder {self.path.parent} is in use by another parsph run ({_describe_holder(text)}); "
                f"wait for it to end, stop it (touch {self.path.parent / 'STOP'}), or choose another --out{extra}")

    def _write_record(self, record):
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, (json.dumps(record) + "\n").encode(), 0)
        os.fsync(self.fd)

    def _heartbeat(self):
        while not self._stop.wait(HEARTBEAT_SECONDS):
            try:
                os.utime(self.path)
            except OSError:
                pass

    def set_run_id(self, run_id):
        """Record the run's id in the lock (shown to a refused second run)."""
        if self.fd is not None:
            record = json.loads(os.pread(self.fd, 4096, 0).decode() or "{}") or _holder_record()
            record["run_id"] = run_id
            self._write_record(record)

    def release(self):
        if self.fd is None:
            return
        self._stop.set()
        if self.mode == "file":
            try:
                os.unlink(self.path)
            except OSError:
                pass
        else:
            # flock: truncating and unlocking leaves no race (deleting the file would let a run that
            # opened it just before lock an unlinked inode)
            try:
                os.ftruncate(self.fd, 0)
            except OSError:
                pass
        os.close(self.fd)  # releases the flock
        self.fd = None


class RunFolder:
    """The run folder of one run (collective: every rank constructs it; rank 0 owns the lock).

    mode: 'new' (a new run), 'overwrite' (a new run that first deletes the folder's parsph
    files) or 'restart' (continuing a run: its files are kept).
    Raises RunFolderError on every rank, before anything is written, when the folder is not
    usable; `warnings` lists what the run should print (stale files removed, lock fallback).
    """

    def __init__(self, path, comm, mode="new"):
        if mode not in ("new", "overwrite", "restart"):
            raise ValueError(f"mode must be 'new', 'overwrite' or 'restart', got {mode!r}")
        self.path = Path(path)
        self.comm = comm
        self.mode = mode
        self.lock = None
        self.warnings = []
        problem = None
        if comm.rank == 0:
            try:
                self._open()
            except RunFolderError as e:
                problem = str(e)
            except OSError as e:
                problem = f"run folder {self.path}: {e.strerror or e} ({type(e).__name__})"
        problem = comm.bcast(problem)
        if problem:
            self.release()
            raise RunFolderError(problem)
        self.warnings = comm.bcast(self.warnings)

    # ------------------------------------------------------------------ rank 0
    def _open(self):
        p = self.path
        if p.exists() and not p.is_dir():
            raise RunFolderError(f"--out {p} is an existing file, not a folder: choose another name")
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RunFolderError(f"cannot create the run folder {p}: {e.strerror}") from None
        if not os.access(p, os.W_OK | os.X_OK):
            raise RunFolderError(f"the run folder {p} is not writable by this user: choose another --out")
        probe = p / f".parsph-write-test.{os.getpid()}"
        try:
            probe.write_bytes(b"x")
            probe.unlink()
        except OSError as e:
            raise RunFolderError(f"cannot write into the run folder {p} ({e.strerror}): choose another --out") \
                from None
        self.lock = FolderLock(p)
        if self.lock.warning:
            self.warnings.append(self.lock.warning)
        try:
            self._check_contents()
        except BaseException:
            self.lock.release()
            self.lock = None
            raise

    def run_files(self):
        """The parsph files in this folder (paths that exist)."""
        p = self.path
        found = [p / n for n in RUN_FILES if (p / n).exists()]
        for sub, globs in (("checkpoints", CHECKPOINT_GLOBS), ("snapshots", SNAPSHOT_GLOBS)):
            for g in globs:
                found += sorted((p / sub).glob(g))
        return found

    def _check_contents(self):
        self._remove_stale_temporaries()
        files = self.run_files()
        if self.mode == "restart" or not files:
            return
        if self.mode == "new":
            names = ", ".join(str(f.relative_to(self.path)) for f in files[:4]) + (" ..." if len(files) > 4 else "")
            raise RunFolderError(f"run folder {self.path} already holds a run ({names}): continue it with "
                                 f"--restart, choose another --out, or pass --overwrite to delete its parsph "
                                 f"files first")
        for f in files:
            f.unlink()
        self.warnings.append(f"--overwrite: deleted {len(files)} parsph file(s) of the previous run in {self.path}")

    def _remove_stale_temporaries(self):
        removed = []
        for sub in ("", "checkpoints", "snapshots"):
            for f in (self.path / sub).glob("*.tmp"):
                try:
                    f.unlink()
                    removed.append(f.name)
                except OSError:
                    pass
        if removed:
            self.warnings.append(f"removed {len(removed)} temporary file(s) left by an interrupted run: "
                                 f"{', '.join(sorted(removed)[:4])}{' ...' if len(removed) > 4 else ''}")

    # ------------------------------------------------------------------ any rank
    def set_run_id(self, run_id):
        if self.lock is not None:
            self.lock.set_run_id(run_id)

    def release(self):
        """Give up the folder (rank 0 releases the lock; the other ranks have nothing to do)."""
        if self.lock is not None:
            self.lock.release()
            self.lock = None
