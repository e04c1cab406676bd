"""Command line: python -m parsph {run, check, defaults, info}."""
import argparse
import os
import sys
from pathlib import Path


def _parser():
    p = argparse.ArgumentParser(prog="python -m parsph",
                                description="Viscoelastic SPH fluid particles (Ellero, Espanol & Flekkoy 2003)")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run one simulation into a run folder")
    r.add_argument("config", nargs="?", help="TOML configuration (default: the paper's case)")
    r.add_argument("--out", default="out", help="run folder (default: out)")
    r.add_argument("--set", dest="assign", action="append", default=[], metavar="KEY=VALUE",
                   help="override a configuration key, e.g. --set lees_edwards.shear_rate=2")
    c = sub.add_parser("check", help="validate a configuration and print the derived constants")
    c.add_argument("config", nargs="?")
    c.add_argument("--set", dest="assign", action="append", default=[], metavar="KEY=VALUE")
    sub.add_parser("defaults", help="print a commented configuration with every key and its default")
    sub.add_parser("info", help="versions, MPI library, h5py MPI-IO, numba threading layer")
    return p


def main(argv=None):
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
        cfg = config.load(args.config, args.assign)
        if args.command == "check":
            print(config.describe(config.resolve(cfg)))
            return 0
        if args.command == "run":
            from .parallel import world_size
            if world_size() > 1:
                raise ParsphError("this build runs on one MPI rank per simulation; the slab domain "
                                  "decomposition is not there yet: launch without mpiexec, or run "
                                  "several shear rates at once with ./run shear --jobs N")
            from .simulation import Simulation
            sim = Simulation(cfg, out_dir=Path(args.out), log=lambda s: print(s, flush=True))
            try:
                sim.run()
            except KeyboardInterrupt:
                # the time series was flushed by run()'s finally clause
                print(f"parsph: interrupted at step {sim.step} (t = {sim.time:.4g}); "
                      f"the time series up to here is in {args.out}/timeseries.h5", file=sys.stderr)
                return 130
            return 0
    except ParsphError as e:
        print(f"parsph: error: {e}", file=sys.stderr)
        return 2
    return 0


def _info():
    import platform

    import numba
    import numpy
    from . import __version__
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
    except Exception as e:  # pragma: no cover
        print(f"numba threading layer: unknown ({e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
