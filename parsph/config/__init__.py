"""Configuration: a TOML file with one section per concern, one table of keys (SCHEMA).

  schema.py    every key: type, default, units, meaning (drives validation, `parsph defaults`, the docs)
  loading.py   defaults <- TOML file <- --set, checked against SCHEMA; TOML output
  lattice.py   particle lattice, cutoff and neighbour checks, with suggestions that pass them all
  units.py     SI inputs -> the paper's reduced constants
  timestep.py  the table of time-step limits
  resolve.py   resolve(cfg) -> Derived, the numbers the solver uses, one resolver per concern
  presets.py   --discretisation presets, as data
  describe.py  the derived constants in words
"""
from ..errors import ConfigError
from .describe import describe, describe_solvent
from .lattice import lattice_shape, max_ranks
from .loading import _toml_value, load, merge, parse_set, to_toml, validated
from .presets import (DISCRETISATIONS, PRESETS, SMOOTH_CONFORMATION_DIFFUSION_NUMBER,
                      discretisation_assignments, load_discretised, preset_values)
from .resolve import Derived, resolve, shear_protocol
from .schema import (INT_RANGES, K_BOLTZMANN, MAX_OUTPUTS, MAX_PARTICLES, MAX_STEPS, REDUCED_ENERGY, REDUCED_FLUID,
                     REDUCED_POLYMER, SCHEMA, SI_ENERGY, SI_FLUID, SI_POLYMER, Param, defaults)
from ..models.springs import SPRING_IDS
from .timestep import TIME_STEP_LIMITS

__all__ = ["ConfigError", "Derived", "DISCRETISATIONS", "INT_RANGES", "K_BOLTZMANN", "MAX_OUTPUTS", "MAX_PARTICLES",
           "MAX_STEPS", "PRESETS", "Param", "REDUCED_ENERGY", "REDUCED_FLUID", "REDUCED_POLYMER", "SI_ENERGY",
           "SI_FLUID", "SI_POLYMER", "SCHEMA", "SMOOTH_CONFORMATION_DIFFUSION_NUMBER",
           "SPRING_IDS", "TIME_STEP_LIMITS", "_toml_value", "defaults", "describe", "describe_solvent",
           "discretisation_assignments", "lattice_shape", "load", "load_discretised", "max_ranks", "merge",
           "parse_set", "preset_values", "resolve", "shear_protocol", "to_toml", "validated"]
