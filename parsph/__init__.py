"""parsph: viscoelastic SPH fluid particles (Ellero, Espanol & Flekkoy, PRE 68, 041504, 2003).

    import parsph
    cfg = parsph.load_config("my.toml", ["lees_edwards.shear_rate=2"])
    sim = parsph.Simulation(cfg, out_dir="out")
    summary = sim.run()
"""
__version__ = "0.1.0"


def load_config(path=None, assignments=None):
    """Defaults <- TOML file <- 'section.key=VALUE' assignments, validated (see parsph.config)."""
    from .config import load
    return load(path, assignments)


def __getattr__(name):
    # Simulation pulls in numba; import it on first use so `import parsph` stays light
    if name == "Simulation":
        from .simulation import Simulation
        return Simulation
    raise AttributeError(f"module 'parsph' has no attribute {name!r}")


__all__ = ["Simulation", "load_config", "__version__"]
