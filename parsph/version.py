"""The version of parsph (its own module: files written by parsph record it; importing it is cheap)."""
__version__ = "0.1.0"
