"""Discretisation presets (--discretisation): data applied under the user's configuration.

A preset sets the keys that the configuration leaves at their defaults and that the user's
--set items do not name (a key named with --set stays the user's, even at its default value).

'paper': nothing (Eqs. 56-60 as printed).
'smooth': the paper's parameters with the conformation tensor per particle, no background pressure
(fluid.pressure_offset = c_s^2 rho0 of the configuration), summation density and, with the
conformation tensor only, the box-mean stress taken out (sample dumbbells disorder the particles,
and a disordered arrangement needs the lattice's small positive pressure), the Wendland C2 kernel
and a small conformation diffusion (the sheared lattice is linearly unstable at gdot = 10 with the
Lucy kernel, and with Wendland through the polymer without the diffusion): docs/physics.md.
"""
from __future__ import annotations

from ..errors import ConfigError
from .loading import _toml_value, load, merge, validated
from .resolve import resolve
from .schema import SCHEMA

DISCRETISATIONS = ("paper", "smooth")
# D_c of the smooth preset [L0^2/lambda_H]: the sheared Wendland lattice is linearly stable at gdot = 10
# from D_c ~ 1e-3 (python -m parsph stability; 1e-4 is not), Schmidt number eta_s/(rho0 D_c) = 10
SMOOTH_CONFORMATION_DIFFUSIVITY = 1e-3
# the value that stands for "c_s^2 rho0 of the configuration as the preset makes it"
NO_BACKGROUND_PRESSURE = object()
PRESETS = {
    "paper": {},
    "smooth": {"polymer.representation": "conformation", "fluid.pressure_offset": NO_BACKGROUND_PRESSURE,
               "sph.density": "summation", "sph.subtract_mean_stress": True, "sph.kernel": "wendland_c2",
               "polymer.conformation_diffusivity": SMOOTH_CONFORMATION_DIFFUSIVITY},
}
# the keys that 'smooth' sets with the conformation tensor only (they were measured with it)
SMOOTH_CONFORMATION_ONLY = ("sph.subtract_mean_stress", "sph.kernel", "polymer.conformation_diffusivity")


def preset_values(name: str, cfg: dict, assignments=(), extra=()) -> dict:
    """key -> value of preset `name` that apply to cfg (see the module docstring).

    extra: (key, value) pairs a caller adds to the preset under the same rule (the sweep's run.t_end).
    cfg may be unvalidated (load(validate=False)): the preset may be what makes it consistent.
    """
    if name not in DISCRETISATIONS:
        raise ConfigError(f"discretisation {name!r}: use one of {', '.join(DISCRETISATIONS)}")
    if name == "paper":
        return {}
    named = {a.split("=", 1)[0].strip() for a in assignments}
    wanted = {**PRESETS[name], **dict(extra)}

    def at_default(key):
        sec, k = key.split(".")
        return cfg[sec][k] == SCHEMA[sec][k].default
    values = {k: v for k, v in wanted.items() if k not in named and at_default(k)}
    if not (cfg["polymer"]["representation"] == "conformation" or "polymer.representation" in values):
        values = {k: v for k, v in values.items() if k not in SMOOTH_CONFORMATION_ONLY}
    if values.get("fluid.pressure_offset") is NO_BACKGROUND_PRESSURE:
        others = {k: v for k, v in values.items() if k != "fluid.pressure_offset"}
        values["fluid.pressure_offset"] = resolve(merge(cfg, _nested(others), "the preset")).C5
    return values


def discretisation_assignments(name: str, cfg: dict, assignments=(), extra=()) -> list:
    """preset_values as --set items (strings bare, as a user types them; bools and floats as in TOML):
    what a run prints, and what the sweep hands on to its runs."""
    return [f"{k}={v if isinstance(v, str) else _toml_value(v)}"
            for k, v in preset_values(name, cfg, assignments, extra).items()]


def load_discretised(path=None, assignments=(), discretisation="paper") -> dict:
    """load() of CONFIG and --set with the preset of `discretisation` under them (validated)."""
    cfg = load(path, assignments, validate=discretisation == "paper")
    values = preset_values(discretisation, cfg, assignments)
    if not values:
        return cfg
    # the preset under the file and --set: the user's keys are left out of it above, so merging the
    # preset into the loaded configuration and validating gives the same as loading it first
    return validated(merge(cfg, _nested(values), f"--discretisation {discretisation}"))


def _nested(values):
    out: dict = {}
    for key, value in values.items():
        sec, k = key.split(".")
        out.setdefault(sec, {})[k] = value
    return out
