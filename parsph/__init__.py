"""parsph: viscoelastic SPH fluid particles (Ellero, Espanol & Flekkoy, PRE 68, 041504, 2003)."""
__version__ = "0.1.0"
