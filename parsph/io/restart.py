"""Restarts: reading a checkpoint for a run, after checking that it matches the run's configuration.

A restart may change only RESTART_MAY_CHANGE (and the number of ranks); everything else is physics
and must equal the checkpoint's. The checkpoint is read in the writer's rank blocks when the rank
count is the same (a bitwise continuation), else in even blocks (the domain redistributes them).
"""
from ..errors import CheckpointError
from .checkpoint import read_checkpoint

# configuration keys a restart may change (everything else is physics and must match the checkpoint)
RESTART_MAY_CHANGE = {"run": ("t_end", "progress_seconds", "max_wall_hours"), "output": ("*",)}


def read_restart(path, comm, cfg, d):
    """(fields, attrs) of this rank's block of checkpoint `path` for configuration cfg (resolved: d);
    collective; CheckpointError on every rank, before the particles are read, when they do not match."""
    _, attrs = read_checkpoint(path, comm, block="even", names=[])
    check_compatible(path, attrs, cfg, d)
    same_layout = int(attrs["n_ranks"]) == comm.Get_size()
    return read_checkpoint(path, comm, block="own" if same_layout else "even")


def restore_state(path, comm, cfg, d, state, domain):
    """Read checkpoint `path` into state and the domain's bookkeeping (collective; CheckpointError if
    unusable); returns its attrs. When it was written after the first list build, that build is
    reconstructed (domain.reconstruct), so the run continues bitwise."""
    fields, attrs = read_restart(path, comm.mpi, cfg, d)
    n = len(fields["gid"])
    state.reserve(n)
    state.n_owned = n
    state.n_ghost = 0
    for f in state.checkpoint_fields:
        getattr(state, f)[:n] = fields[f]
    domain.n_builds = int(attrs["n_builds"])
    domain.crossings_up = int(attrs["crossings_up"])
    domain.crossings_down = int(attrs["crossings_down"])
    step_build = int(attrs["step_build"])
    if step_build >= 0:  # else written before the first step's list existed: the run starts afresh
        domain.reconstruct(state, step_build, int(attrs["step"]))
    return attrs


def check_compatible(path, attrs, cfg, d):
    """CheckpointError naming every physics setting in which the checkpoint differs from cfg."""
    import tomllib
    if not attrs.get("complete", False):
        raise CheckpointError(f"{path} was not completely written: restart from an earlier checkpoint")
    try:
        saved = tomllib.loads(str(attrs["config"]))
    except (KeyError, tomllib.TOMLDecodeError) as e:
        raise CheckpointError(f"{path} holds no readable configuration ({e}): it is not a parsph checkpoint")
    diffs = []
    for section, keys in cfg.items():
        allowed = RESTART_MAY_CHANGE.get(section, ())
        if "*" in allowed:
            continue
        for key, value in keys.items():
            if key in allowed:
                continue
            old = saved.get(section, {}).get(key, "<absent>")
            if old != value and not (isinstance(old, (int, float)) and isinstance(value, (int, float))
                                     and float(old) == float(value)):
                diffs.append(f"{section}.{key} = {old!r} in the checkpoint, {value!r} now")
    if int(attrs.get("dim", -1)) != d.dim and not any(s.startswith("box.dim") for s in diffs):
        diffs.append(f"dimension {attrs.get('dim')} in the checkpoint, {d.dim} now")
    if int(attrs.get("n_particles", -1)) != d.n_particles or int(attrs["rank_offsets"][-1]) != d.n_particles:
        if not any(s.startswith("sph.n_particles") for s in diffs):
            diffs.append(f"{int(attrs['rank_offsets'][-1])} particles in the checkpoint, {d.n_particles} now")
    if abs(float(attrs.get("dt", d.dt)) - d.dt) > 1e-15 * d.dt and not any(s.startswith("run.dt") for s in diffs):
        diffs.append(f"time step {float(attrs['dt'])!r} in the checkpoint, {d.dt!r} now")
    if diffs:
        may = ", ".join(f"{sec}.{k}" for sec, keys in RESTART_MAY_CHANGE.items() for k in keys)
        raise CheckpointError(f"{path} does not match this configuration: " + "; ".join(diffs)
                              + f". Only {may} and the number of ranks may change on a restart; start a new "
                              "run for other changes")
