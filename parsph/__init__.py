"""parsph: viscoelastic SPH fluid particles (Ellero, Espanol & Flekkoy, PRE 68, 041504, 2003).

    import parsph
    cfg = parsph.load_config("my.toml", ["lees_edwards.shear_rate=2"])
    sim = parsph.Simulation(cfg, out_dir="out")
    summary = sim.run()

    run = parsph.open_run("out")             # the results: docs/output.md#reading-a-run-in-python
    run.timeseries["polymer_stress"], run.snapshot(time=10.0)["Q2"]
"""
from .version import __version__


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
