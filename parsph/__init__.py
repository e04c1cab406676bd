"""parsph: viscoelastic SPH fluid particles (Ellero, Espanol & Flekkoy, PRE 68, 041504, 2003).

    import parsph
    cfg = parsph.load_config("my.toml", ["lees_edwards.shear_rate=2"])
    sim = parsph.Simulation(cfg, out_dir="out")
    summary = sim.run()

    run = parsph.open_run("out")             # the results: docs/output.md#reading-a-run-in-python
    run.timeseries["polymer_stress"], run.snapshot(time=10.0)["Q2"]
"""
import os as _os
import sys as _sys

from .version import __version__

# LLVM's SLP vectoriser packs the independent scalar operations of a loop body (the components of a
# pair's force, velocity gradient and Laplacian) into vector instructions: the 2D pair pass is ~20 %
# faster with it, every result bitwise the same (IEEE operations are not reordered; the bitwise harness
# and tests/test_bitwise_harness.py check it). numba has left it off by default since 0.57, after
# miscompilations in the LLVM of that time. A NUMBA_SLP_VECTORIZE set by the user wins (0 = off).
# It must be set before numba compiles anything; numba reads it at import, or from its config later.
_os.environ.setdefault("NUMBA_SLP_VECTORIZE", "1")
if "numba" in _sys.modules:
    _sys.modules["numba"].config.SLP_VECTORIZE = int(_os.environ["NUMBA_SLP_VECTORIZE"])


def load_config(path=None, assignments=None, discretisation="smooth"):
    """Defaults <- TOML file <- 'section.key=VALUE' assignments, validated, with the preset of
    `discretisation` under them: "smooth" (default, the validated discretisation) or "paper" (Eqs. 56-60
    exactly as printed); see docs/physics.md. parsph.config.load applies no preset."""
    from .config import load_discretised
    return load_discretised(path, assignments or (), discretisation)


def open_run(folder):
    """The results of a run folder (parsph.io.reader.Run): timeseries (arrays with .units), snapshots,
    snapshot(time or step), config, parameters, summary; usable while the run is still writing."""
    from .io.reader import open_run as _open_run
    return _open_run(folder)


def __getattr__(name):
    # Simulation pulls in numba; import it on first use so `import parsph` stays light
    if name == "Simulation":
        from .simulation import Simulation
        return Simulation
    raise AttributeError(f"module 'parsph' has no attribute {name!r}")


__all__ = ["Simulation", "load_config", "open_run", "__version__"]
