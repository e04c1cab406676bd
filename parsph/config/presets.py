"""Discretisation presets (--discretisation): data applied under the user's configuration.

A preset sets the keys that the configuration leaves at their defaults and that the user's
--set items do not name (a key named with --set stays the user's, even at its default value).

'paper': nothing (Eqs. 56-60 as printed).
'smooth': the paper's parameters with the conformation tensor per particle, no background pressure
(fluid.pressure_offset = c_s^2 rho0 of the configuration), summation density, the box-mean stress
taken out, the Wendland C2 kernel and a small conformation diffusion D_c = 0.15625 rc^2/lambda_H (the sheared lattice is linearly
unstable at gdot = 10 with the Lucy kernel, and with Wendland through the polymer without the
diffusion): docs/physics.md. The same solvent for sample dumbbells (polymer.representation =
'samples'), whose stress is then the control-variate estimate (its noise would disorder the
particles, which the mean-stress subtraction leaves without the lattice's restoring pressure); the
diffusion acts on the conformation tensor (of the conformation representation, or the control variate's
closed moment). The sample noise stays independent (polymer.sample_noise): measured with FENE b = 50,
K = 8, shared noise keeps the lattice exact but leaves the box with 8 realisations (3 SE of 10-30 % over
80 lambda_H), while independent noise disorders the lattice from Wi ~ 5 without a background pressure and
is within 0.4 % of Brownian dynamics at Wi = 1, 5, 10 with the min(0.03 gdot lambda_H, 0.1) c_s^2 rho0 the
preset keeps for it (docs/validation.md#sample-dumbbells-that-push-on-the-flow).
Keys a model refuses are left out: the mean-stress subtraction and the control variate with the
energy equation, polymer diffusion or walls; the pressure offset with the ideal solvent. Next to walls,
sample dumbbells keep a tenth of the background pressure (SAMPLES_BACKGROUND_FRACTION), and noisy sample
dumbbells in steady Lees-Edwards shear without a body force keep min(0.03 gdot lambda_H, 0.1) of it
(sph.background_pressure, which pins a weakly driven arrangement; not the Hookean control variate, which is
the conformation tensor).
"""
from __future__ import annotations

from ..errors import ConfigError
from .loading import _toml_value, load, merge, validated
from .resolve import resolve
from .schema import SCHEMA

DISCRETISATIONS = ("paper", "smooth")
# D_c of the smooth preset in units of the kernel support, D_c lambda_H/rc^2: a stabilisation that vanishes
# as rc -> 0. The sheared Wendland lattice is linearly stable at gdot = 10 from D_c ~ 1e-3 L0^2/lambda_H at
# rc = 0.08 (python -m parsph stability; 1e-4 is not): 0.15625 rc^2 is that 1e-3, exactly, at the paper's rc
# (Schmidt number eta_s/(rho0 D_c) = 10 there); the mode it damps has a wavelength ~2 rc, so its damping
# rate D_c k^2 stays the same under refinement at a fixed number of neighbours
SMOOTH_CONFORMATION_DIFFUSION_NUMBER = 0.15625
# the value that stands for "SMOOTH_CONFORMATION_DIFFUSION_NUMBER rc^2 of the configuration"
KERNEL_SCALED_DIFFUSIVITY = object()
# the value that stands for "c_s^2 rho0 of the configuration as the preset makes it"
NO_BACKGROUND_PRESSURE = object()
# sample dumbbells whose stress carries noise keep a background pressure of this fraction of c_s^2 rho0:
# without one the noise disorders the particles. Next to walls (K = 8, independent noise, Oldroyd-B
# Poiseuille flow at 40 x 40) a particle crossed the wall at t = 2.9; with the whole c_s^2 rho0 the transient
# is 2 % off (the conformation tensor too), with 0.1 of it 0.95 % (conformation tensor), measured. In a
# sheared box (FENE b = 50, K = 8, Wi = 10, the mean stress taken out) the lattice disordered from t ~ 1.5
# (eta_p +147 %); with 0.1 c_s^2 rho0 kept it stays ordered (eta_p within 0.1 % of Brownian dynamics), but
# the slowly sheared lattice is unstable with so much (SHEAR_SAMPLES_BACKGROUND_FRACTION below)
SAMPLES_BACKGROUND_FRACTION = 0.1
# in a sheared box with the mean stress taken out (sph.background_pressure): this fraction times |gdot|
# lambda_H, at most SHEAR_SAMPLES_BACKGROUND_CAP. Enough to keep FENE samples' lattice ordered at Wi = 10
# (0.01 is not: eta_p +3.5 %; 0.03 leaves the identity 0.5 % off at 100^2, 0.1 0.25 %), small enough to
# leave the sheared lattice stable. Too much makes it unstable (`python -m parsph stability --passive`, a
# band of modes across the rows; paper's lattice): at gdot = 1 from 0.05-0.07 (0.1 grows at 4.0 per
# lambda_H, and a seeded Newtonian run's peculiar energy 400-fold), at gdot = 0.3 from 0.01-0.03, at 0.1
# from 0.003-0.01; stable at gdot = 3 with 0.3 and at 10 with 0.1. So about half the limit at every rate
SHEAR_SAMPLES_BACKGROUND_FRACTION = 0.03
SHEAR_SAMPLES_BACKGROUND_CAP = 0.1
WALL_SAMPLES_BACKGROUND_PRESSURE = object()  # fluid.pressure_offset: (1 - the fraction) c_s^2 rho0
SAMPLES_BACKGROUND_PRESSURE = object()  # sph.background_pressure: min(fraction |gdot|, cap) c_s^2 rho0
PRESETS = {
    "paper": {},
    "smooth": {"polymer.representation": "conformation", "fluid.pressure_offset": NO_BACKGROUND_PRESSURE,
               "sph.density": "summation", "sph.subtract_mean_stress": True, "sph.kernel": "wendland_c2",
               "polymer.conformation_diffusivity": KERNEL_SCALED_DIFFUSIVITY,
               "polymer.stress_estimator": "control_variate",
               "sph.background_pressure": SAMPLES_BACKGROUND_PRESSURE},
}


def _applicable(values, cfg):
    """The preset values that the configuration's models accept (see the module docstring)."""
    def final(key):
        sec, k = key.split(".")
        return values.get(key, cfg[sec][k])
    drop = set()
    if final("polymer.representation") == "conformation":
        drop.add("polymer.stress_estimator")  # no sample noise to reduce
    solids = cfg.get("walls", {})
    walls = solids.get("kind", "none") != "none" or bool(solids.get("cylinders"))
    if final("energy.model") != "isothermal" or final("polymer.diffusion") or walls:
        drop |= {"sph.subtract_mean_stress", "polymer.stress_estimator"}
    if walls and final("polymer.representation") == "samples" and "fluid.pressure_offset" in values:
        values = {**values, "fluid.pressure_offset": WALL_SAMPLES_BACKGROUND_PRESSURE}
    if final("energy.model") != "isothermal" and final("energy.pressure") == "ideal":
        drop.add("fluid.pressure_offset")  # the ideal solvent's P = rho R T has no offset
    estimator = "sample_mean" if "polymer.stress_estimator" in drop else final("polymer.stress_estimator")
    if not (final("polymer.representation") == "conformation" or estimator == "control_variate"):
        drop.add("polymer.conformation_diffusivity")
    # the background pressure where the momentum equation reads a noisy sample stress (not the conformation
    # tensor, nor the Hookean control variate, which is the conformation tensor), with the mean stress out
    # in steady Lees-Edwards shear only: it pins a slowly driven arrangement (a body-force flow stays at rest)
    noiseless = (final("polymer.representation") == "conformation"
                 or (final("polymer.spring") == "hookean" and estimator == "control_variate"))
    if (noiseless or "sph.subtract_mean_stress" in drop or not final("sph.subtract_mean_stress")
            or final("body_force.kind") != "none" or final("lees_edwards.protocol") != "steady"):
        drop.add("sph.background_pressure")
    return {k: v for k, v in values.items() if k not in drop}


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
    values = _applicable({k: v for k, v in wanted.items() if k not in named and at_default(k)}, cfg)
    if values.get("polymer.conformation_diffusivity") is KERNEL_SCALED_DIFFUSIVITY:
        rc = values.get("sph.cutoff", cfg["sph"]["cutoff"])
        values["polymer.conformation_diffusivity"] = SMOOTH_CONFORMATION_DIFFUSION_NUMBER * rc ** 2
    # the sheared box's share grows with the rate (the sheared lattice's stability limit does), up to the cap
    sheared = min(SHEAR_SAMPLES_BACKGROUND_FRACTION * abs(cfg["lees_edwards"]["shear_rate"]),
                  SHEAR_SAMPLES_BACKGROUND_CAP)
    fraction = {NO_BACKGROUND_PRESSURE: 1.0, WALL_SAMPLES_BACKGROUND_PRESSURE: 1.0 - SAMPLES_BACKGROUND_FRACTION,
                SAMPLES_BACKGROUND_PRESSURE: sheared}
    pending = [k for k in ("fluid.pressure_offset", "sph.background_pressure") if values.get(k) in fraction]
    if pending:  # fractions of c_s^2 rho0 (rho0 = 1) of the configuration with the rest of the preset
        others = {k: v for k, v in values.items() if k not in pending}
        C5 = resolve(merge(cfg, _nested(others), "the preset")).C5
        for k in pending:
            values[k] = fraction[values[k]] * C5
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
