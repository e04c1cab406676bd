"""Command line: python -m parsph {run, check, defaults, info}."""
import argparse
import os
import sys
from pathlib import Path


def _parser():
    from .config import DISCRETISATIONS
    p = argparse.ArgumentParser(prog="python -m parsph",
                                description="Viscoelastic SPH fluid particles (Ellero, Espanol & Flekkoy 2003)")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run one simulation into a run folder")
    r.add_argument("config", nargs="?", help="TOML configuration (default: the paper's case, Sec. VII B)")
    r.add_argument("--out", default="out", help="run folder (default: out)")
    r.add_argument("--set", dest="assign", action="append", default=[], metavar="KEY=VALUE",
                   help="override a configuration key, e.g. --set lees_edwards.shear_rate=2")
    disc_help = ("smooth (default): the paper's parameters with the conformation tensor, no background pressure, "
                 "summation density, the mean stress taken out, the Wendland kernel and a small conformation "
                 "diffusion: the discretisation that reproduces the paper's results (docs/physics.md); paper: "
                 "Eqs. 56-60 exactly as printed. Sets only keys that CONFIG leaves at their defaults and --set "
                 "does not name")
    r.add_argument("--discretisation", choices=DISCRETISATIONS, default=None, help=disc_help)
    r.add_argument("--restart", nargs="?", const="LATEST", default=None, metavar="FILE",
                   help="continue from a checkpoint (default: the one named by OUT/checkpoints/LATEST); "
                        "without CONFIG the checkpoint's configuration is used, --set may change run.t_end "
                        "and output.*")
    r.add_argument("--overwrite", action="store_true",
                   help="a new run into a folder that holds an earlier run: delete that run's parsph files first "
                        "(without it the run is refused)")
    r.add_argument("--new-timeseries", action="store_true",
                   help="with --restart: start a new timeseries.h5 at the checkpoint step (an existing one is "
                        "renamed, not deleted) instead of continuing it; for a missing or damaged time series")
    c = sub.add_parser("check", help="validate a configuration and print the derived constants")
    c.add_argument("config", nargs="?")
    c.add_argument("--set", dest="assign", action="append", default=[], metavar="KEY=VALUE")
    c.add_argument("--discretisation", choices=DISCRETISATIONS, default=None, help=disc_help)
    sub.add_parser("defaults", help="print a commented configuration with every key and its default")
    sub.add_parser("info", help="versions, MPI library, h5py MPI-IO, numba threading layer")
    for name, text in EXPERIMENTS.items():  # listed for --help; main() hands their arguments on
        sub.add_parser(name, help=text + f" (python -m parsph {name} --help)")
    return p


# experiments on top of single runs: their own command lines (parsph/experiments/)
EXPERIMENTS = {"sweep": "shear-rate sweep with its table and figures (what ./run shear runs)",
               "analyze": "the table and figures of a sweep folder or run folder, again",
               "startup": "start-up of shear against theory, from replicas",
               "stability": "growth rates of lattice-scale modes of the sheared SPH lattice (linearised model)",
               "channel": "start-up of Poiseuille, Couette and Oldroyd-B flow between walls against their solutions",
               "cylinder": "drag of a confined cylinder against the benchmark K = 132.36",
               "profile": "velocity and stress profiles across y from a run's snapshot, against theory in a channel",
               "plot": "figures of one run folder (stress, <Q^2>, energy, shear rate, velocity profile) against theory",
               "xdmf": "(re)write a run folder's particles.xdmf, the snapshots' description for ParaView and VisIt"}
# the commands above whose module is not parsph/experiments/<name>.py
COMMAND_MODULES = {"xdmf": ".io.xdmf"}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in EXPERIMENTS:
        import importlib
        module = COMMAND_MODULES.get(argv[0], f".experiments.{argv[0]}")
        return importlib.import_module(module, __package__).main(argv[1:])
    args = _parser().parse_args(argv)
    from . import config
    from .errors import ParsphError

    try:
        if args.command == "defaults":
            print("# parsph configuration: every key with its default, [units] and meaning.")
            print("# Reduced units of the paper: time lambda_H, length L0, density rho0, velocity L0/lambda_H.")
            print(config.to_toml(config.defaults(), comments=True))
            return 0
        if args.command == "info":
            return _info()
        if args.command == "check":
            cfg = _load_config(args.config, args.assign, args.discretisation)
            d = config.resolve(cfg)
            print(config.describe(d))
            print(config.describe_solvent(cfg, d))
            return 0
        if args.command == "run":
            return _run(args)
    except ParsphError as e:
        # parsph's checks are collective: every rank raises the same error, rank 0 reports it
        if _rank() == 0:
            print(f"parsph: error: {e}", file=sys.stderr)
        return e.exit_code
    return 0


DEFAULT_DISCRETISATION = "smooth"


def _load_config(path, assign, discretisation):
    """The configuration of CONFIG and --set, with the preset of --discretisation (default: smooth) under them."""
    from . import config
    return config.load_discretised(path, assign, discretisation or DEFAULT_DISCRETISATION)


def _rank():
    from .parallel import world_size
    if world_size() == 1:
        return 0
    from mpi4py import MPI
    return MPI.COMM_WORLD.Get_rank()


def _run(args):
    """python -m parsph run: on every rank of COMM_WORLD; an unexpected exception on any rank aborts the job."""
    from . import config
    from .errors import ConfigError
    from .io.runfolder import RunFolder
    from .parallel.comm import make_comm
    from .runner import EXIT_STOPPED
    from .simulation import Simulation
    comm = make_comm()
    folder = None
    try:
        out = Path(args.out)
        restart = None
        if args.new_timeseries and args.restart is None:
            raise ConfigError("--new-timeseries goes with --restart (a new run always starts a new time series)")
        if args.overwrite and args.restart is not None:
            raise ConfigError("--overwrite deletes the run folder's files and --restart continues them: use one")
        if args.restart is not None:
            from .io.checkpoint import latest_checkpoint
            restart = latest_checkpoint(out / "checkpoints") if args.restart == "LATEST" else Path(args.restart)
            _refuse_non_checkpoint(restart, comm)
            if args.config is None:
                if args.discretisation is not None:
                    raise ConfigError("--discretisation with --restart and no CONFIG: the checkpoint's "
                                      "configuration already fixes the discretisation; drop the option")
                cfg = config.load(text=_checkpoint_config(restart, comm), assignments=args.assign)
            else:
                cfg = _load_config(args.config, args.assign, args.discretisation)
        else:
            cfg = _load_config(args.config, args.assign, args.discretisation)
        # the folder before any work: a busy, foreign or unwritable folder is refused at once
        mode = "restart" if restart is not None else ("overwrite" if args.overwrite else "new")
        folder = RunFolder(out, comm, mode)
        sim = Simulation(cfg, out_dir=folder, log=lambda s: print(s, flush=True), comm=comm, restart=restart,
                         new_timeseries=args.new_timeseries)
        try:
            summary = sim.run()
        except KeyboardInterrupt:
            if comm.rank == 0:
                print(f"parsph: interrupted at step {sim.step} (t = {sim.time:.4g}); the time series up to "
                      f"here is in {out}/timeseries.h5", file=sys.stderr)
            return 130
        return EXIT_STOPPED if summary.get("stopped") else 0
    except Exception as e:
        from .errors import ParsphError
        if isinstance(e, ParsphError) or comm.size == 1:
            raise
        import traceback
        traceback.print_exc()
        print(f"parsph: rank {comm.rank} failed; aborting all {comm.size} ranks", file=sys.stderr, flush=True)
        comm.abort(1)
    finally:
        if folder is not None:
            folder.release()


def _refuse_non_checkpoint(path, comm):
    """CheckpointError, on every rank, when --restart names a parsph file that is not a checkpoint."""
    from .errors import CheckpointError
    problem = None
    if comm.rank == 0:
        kind = None
        try:
            import h5py
            with h5py.File(path, "r") as f:
                kind = str(f.attrs.get("schema", ""))
        except (OSError, ValueError):
            pass  # missing or damaged: read_checkpoint says which
        if path.is_dir():
            problem = f"--restart {path} is a folder; give a checkpoint file (FOLDER/checkpoints/ckpt_*.h5), or " \
                      f"--out {path} --restart to use the one named by its checkpoints/LATEST"
        elif kind in ("parsph.timeseries", "parsph.snapshot"):
            what = "time series" if kind == "parsph.timeseries" else "particle snapshot"
            problem = f"--restart {path} is a parsph {what}, not a checkpoint; the checkpoints are in " \
                      f"<run folder>/checkpoints/ckpt_*.h5 (or give --out FOLDER --restart for the latest)"
    problem = comm.bcast(problem)
    if problem:
        raise CheckpointError(problem)


def _checkpoint_config(path, comm):
    """The resolved configuration stored in a checkpoint (read by rank 0, broadcast)."""
    from .errors import CheckpointError
    text = err = None
    if comm.rank == 0:
        try:
            import h5py
            with h5py.File(path, "r") as f:
                text = str(f.attrs["config"])
        except (OSError, KeyError) as e:
            err = f"{path}: cannot read the configuration of this checkpoint ({e}); the file may be truncated " \
                  f"or not a parsph checkpoint"
    text, err = comm.bcast((text, err))
    if err:
        raise CheckpointError(err)
    return text


def _info():
    import platform

    import numba
    import numpy
    from .version import __version__
    print(f"parsph {__version__}, Python {platform.python_version()}, numpy {numpy.__version__}, numba {numba.__version__}")
    try:
        import h5py
        print(f"h5py {h5py.__version__}, HDF5 {h5py.version.hdf5_version}, MPI-IO: {h5py.get_config().mpi}")
    except ImportError as e:
        print(f"h5py: not importable ({e})")
    try:
        from mpi4py import MPI
        lib = MPI.Get_library_version().strip().rstrip("\x00").splitlines()[0]
        print(f"mpi4py {__import__('mpi4py').__version__}, MPI library: {lib}, world size {MPI.COMM_WORLD.Get_size()}")
    except ImportError as e:
        print(f"mpi4py: not importable ({e})")
    try:
        from numba.np.ufunc import parallel as npp
        layer = numba.config.THREADING_LAYER
        print(f"numba threading layer: {layer} (configured), NUMBA_NUM_THREADS={numba.config.NUMBA_NUM_THREADS}")
        print(f"numba SLP vectoriser: {'on' if numba.config.SLP_VECTORIZE else 'off'} (NUMBA_SLP_VECTORIZE; "
              f"docs/architecture.md#compilation)")
    except Exception as e:  # pragma: no cover
        print(f"numba threading layer: unknown ({e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
