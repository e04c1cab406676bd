"""Checkpoints: checkpoints/ckpt_<step>.h5 with everything a bitwise continuation needs.

Layout (root of the file, rank blocks; see io/particles.py):
  datasets  ParticleState.checkpoint_fields: gid, x, v, v_pred, Q (N, K, D), rho, rho_pred, acc, drhodt,
            gradv, aux, x_build, and E, E_pred, dEdt (energy equation) and Nd, Nd_pred, dNddt (diffusion)
            (the particle state, the rates of the last
            step and the positions of the last neighbour-list build)
  attrs     schema = "parsph.checkpoint", checkpoint_version, step, time, dt,
            seed, step_build, n_builds, crossings_up, crossings_down,
            le_offset, n_particles, dim, config (resolved TOML), run_id,
            parsph_version, and from the writer: rank_offsets, n_ranks,
            io_backend, complete.
  group     digests: per field and writer rank a blake2b-128 checksum of its rows
            (io/particles.py), verified on reading. Checkpoints written before it
            existed have no such group and are read unverified (the format version
            stays 2: the group is an addition older readers ignore).
Writing goes to a temporary name and is renamed when complete; then rank 0
replaces checkpoints/LATEST (one line: the file name) and deletes all but the
newest `keep` checkpoints. A job killed at any moment leaves the last good
checkpoint and LATEST intact.

Reading refuses a damaged checkpoint (missing, truncated, incomplete, rows that do not
match their checksum) with a message that names the newest older checkpoint of the same
folder that verifies: the one to restart from.
"""
import os
import re
from pathlib import Path

from ..version import __version__
from ..errors import CheckpointError
from .particles import BrokenFileError, read_particle_file, verify_particle_file, write_particle_file

CHECKPOINT_SCHEMA = "parsph.checkpoint"
CHECKPOINT_VERSION = 2  # 2: Q (N, K, D), E, N^d and aux per particle (issue 4)
LATEST = "LATEST"


def checkpoint_name(step):
    return f"ckpt_{step:012d}.h5"


def write_checkpoint(folder, comm, fields, attrs, keep=2, backend="auto"):
    """Write one checkpoint collectively; returns its path (every rank calls this)."""
    folder = Path(folder)
    if comm.Get_rank() == 0:
        folder.mkdir(parents=True, exist_ok=True)
    comm.Barrier()
    path = folder / checkpoint_name(int(attrs["step"]))
    full = dict(attrs, schema=CHECKPOINT_SCHEMA, checkpoint_version=CHECKPOINT_VERSION,
                parsph_version=__version__)
    used = write_particle_file(path, comm, fields, full, backend=backend)
    if comm.Get_rank() == 0:
        tmp = folder / (LATEST + ".tmp")
        tmp.write_text(path.name + "\n")
        os.replace(tmp, folder / LATEST)
        # rotation: only this run's checkpoints (a file of another run, or one that cannot be read, stays)
        ours = [p for p in sorted(folder.glob("ckpt_*.h5")) if run_id_of(p) == str(attrs.get("run_id", ""))]
        for p in ours[:-keep]:
            if p != path:
                p.unlink(missing_ok=True)
    comm.Barrier()
    return path, used


def run_id_of(path):
    """The run_id attribute of a parsph file, or None when it cannot be read."""
    import h5py
    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs.get("run_id", ""))
    except (OSError, ValueError):
        return None


def latest_checkpoint(folder):
    """Path named by folder/LATEST; CheckpointError when there is none."""
    folder = Path(folder)
    pointer = folder / LATEST
    if not pointer.is_file():
        found = sorted(folder.glob("ckpt_*.h5"))
        hint = f" (found {found[-1].name}: pass it with --restart FILE)" if found else ""
        raise CheckpointError(f"no checkpoint to restart from: {pointer} does not exist{hint}")
    name = pointer.read_text(errors="replace").strip()
    if not name:
        found = sorted(folder.glob("ckpt_*.h5"))
        hint = (f"the newest checkpoint there is {found[-1].name}: pass it with --restart {found[-1]}" if found
                else "there is no checkpoint in that folder")
        raise CheckpointError(f"{pointer} is empty (it should name the newest checkpoint): {hint}")
    path = folder / name
    if not path.is_file():
        raise CheckpointError(f"{pointer} names {path.name}, which does not exist: pass a checkpoint with "
                              f"--restart FILE")
    return path


def read_checkpoint(path, comm, block, names=None):
    """(fields, attrs) of this rank's block (`names`: which datasets, default all); collective.

    CheckpointError on every rank for a file that is not a parsph checkpoint or cannot serve
    `block`; BrokenFileError (a CheckpointError) for one that is missing, cannot be read or
    fails its checksums, then naming the previous good checkpoint.
    """
    try:
        fields, attrs = read_particle_file(path, comm, names=names, block=block)
    except BrokenFileError as exc:
        hint = previous_good_checkpoint(path, comm)
        raise BrokenFileError(f"{exc}. {hint}" if hint else str(exc)) from exc
    if attrs.get("schema") != CHECKPOINT_SCHEMA:
        raise CheckpointError(f"{path} is not a parsph checkpoint (schema = {attrs.get('schema')!r})")
    version = int(attrs.get("checkpoint_version", -1))
    if version != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path} has checkpoint format version {version}; this parsph reads version "
                              f"{CHECKPOINT_VERSION}")
    return fields, attrs


def previous_good_checkpoint(path, comm):
    """A sentence naming the newest ckpt_*.h5 beside `path` of an earlier step that verifies,
    or saying there is none; "" when `path` is not named ckpt_<step>.h5. Collective; every
    candidate is checked completely, so this is for the error path only."""
    path = Path(path)
    step = _step_of(path)
    if step is None:
        return ""
    older = None
    if comm.Get_rank() == 0:  # one listing for every rank
        steps = {p: _step_of(p) for p in path.parent.glob("ckpt_*.h5")}
        older = sorted((p for p, s in steps.items() if s is not None and s < step), key=steps.get, reverse=True)
    for candidate in comm.bcast(older, root=0):
        try:
            verified = verify_particle_file(candidate, comm)
        except CheckpointError:
            continue
        unchecked = "" if verified else " (written without checksums, so not verified)"
        return f"The previous good checkpoint is {candidate}{unchecked}: restart from it with --restart FILE"
    return f"No earlier checkpoint in {path.parent} is intact: there is none to restart from"


def _step_of(path):
    """The step of a file named ckpt_<step>.h5, else None."""
    match = re.fullmatch(r"ckpt_(\d+)\.h5", Path(path).name)
    return None if match is None else int(match[1])
