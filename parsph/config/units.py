"""From the inputs of the [fluid], [polymer] and [energy] sections to the reduced constants.

fluid.input_units = "si": the physical inputs of the paper's Sec. VII B (T0, rho0, eta_s, c_p,
L0; lambda_H, bead radius, N_d; c_v, conductivity) are converted with v0 = L0/lambda_H,
zeta = 6 pi eta_s a, H = zeta/(4 lambda_H), n0 = N_d/L0^3:
  eta = eta_s/(rho0 L0 v0), c_s = sqrt(c_p T0)/v0, C2 = sqrt(kB T0/(H L0^2)),
  C4 = n0 H L0^2/(rho0 v0^2), c_v* = c_v T0/v0^2, kappa* = kappa T0 lambda_H/(rho0 L0^2 v0^2).
"reduced": eta, c_s, C2, C4 (and c_v_reduced, conductivity_reduced) are given directly.
"""
from __future__ import annotations

import math

from ..errors import ConfigError
from .schema import (K_BOLTZMANN, REDUCED_ENERGY, REDUCED_FLUID, REDUCED_POLYMER, SCHEMA, SI_ENERGY, SI_FLUID,
                     SI_POLYMER, defaults)

# the inputs that each reduced constant comes from, by fluid.input_units (named by range errors)
SOURCES = {
    "si": {"eta": "fluid.eta_s, fluid.rho0, fluid.L0, polymer.lambda_H",
           "c_s": "fluid.c_p, fluid.T0, fluid.L0, polymer.lambda_H",
           "C2": "fluid.T0, fluid.eta_s, polymer.bead_radius, polymer.lambda_H, fluid.L0",
           "C4": "polymer.N_d, fluid.eta_s, polymer.bead_radius, polymer.lambda_H, fluid.rho0, fluid.L0"},
    "reduced": {"eta": "fluid.eta", "c_s": "fluid.c_s", "C2": "polymer.C2", "C4": "polymer.C4"},
}


def in_range(name, formula, inputs, positive=True, strict=True):
    """formula(): a derived constant; ConfigError naming its inputs when it leaves the floating-point range
    (overflow, or underflow to 0 where it must be positive); strict=False: return it anyway."""
    try:
        value = formula()
    except (OverflowError, ZeroDivisionError):
        value = math.inf
    if strict and not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ConfigError(f"{name} = {value:.4g}, from {inputs}, is out of the floating-point range: check them "
                          "for a value off by many orders of magnitude")
    return value


def check_input_units(cfg):
    """Refuse inputs of the other unit system than fluid.input_units (they would be ignored)."""
    fl = cfg["fluid"]
    base = defaults()
    si = fl["input_units"] == "si"
    other = (REDUCED_FLUID, REDUCED_POLYMER, REDUCED_ENERGY) if si else (SI_FLUID, SI_POLYMER, SI_ENERGY)
    changed = [f"{sec}.{k}" for sec, keys in zip(("fluid", "polymer", "energy"), other)
               for k in keys if cfg[sec][k] != base[sec][k]]
    if changed:
        want = "reduced" if si else "si"
        raise ConfigError(f"{', '.join(changed)} given but fluid.input_units = '{fl['input_units']}': "
                          f"set fluid.input_units = '{want}' to use them, or remove them")


def solvent_and_polymer_constants(cfg):
    """(eta, c_s, C2, C4, si, sources): the reduced constants, the SI conversion factors (empty for
    reduced input) and the input names behind each constant."""
    fl, po = cfg["fluid"], cfg["polymer"]
    if fl["input_units"] != "si":
        eta, c_s, C2, C4 = fl["eta"], fl["c_s"], po["C2"], po["C4"]
        for name, value, ok, rule in (("fluid.eta", eta, eta >= 0, "viscosity must be >= 0"),
                                      ("fluid.c_s", c_s, c_s > 0, "sound speed must be positive"),
                                      ("polymer.C2", C2, C2 > 0, "must be positive"),
                                      ("polymer.C4", C4, C4 >= 0, "must be >= 0")):
            if not ok:
                raise ConfigError(f"{name} = {value}: {rule}")
        return eta, c_s, C2, C4, {}, SOURCES["reduced"]
    for key in SI_FLUID:
        if fl[key] <= 0:
            raise ConfigError(f"fluid.{key} = {fl[key]}: must be positive [{SCHEMA['fluid'][key].units}]")
    for key in SI_POLYMER:
        if po[key] < 0 or (key != "N_d" and po[key] == 0):
            raise ConfigError(f"polymer.{key} = {po[key]}: must be positive [{SCHEMA['polymer'][key].units}]")
    T0, rho0_si, eta_s, c_p, L0 = (fl[k] for k in SI_FLUID)
    lam, a_bead, N_d = (po[k] for k in SI_POLYMER)
    v0 = L0 / lam
    zeta = 6.0 * math.pi * eta_s * a_bead
    H = zeta / (4.0 * lam)
    src = SOURCES["si"]
    n0 = in_range("n0 = N_d/L0^3", lambda: N_d / L0 ** 3, "polymer.N_d, fluid.L0", positive=False)
    eta = in_range("the reduced eta", lambda: eta_s / (rho0_si * L0 * v0), src["eta"])
    c_s = in_range("the reduced c_s", lambda: math.sqrt(c_p * T0) / v0, src["c_s"])
    C2 = in_range("C2", lambda: math.sqrt(K_BOLTZMANN * T0 / (H * L0 ** 2)), src["C2"])
    C4 = in_range("C4", lambda: n0 * H * L0 ** 2 / (rho0_si * v0 ** 2), src["C4"], positive=False)
    si = dict(v0=v0, zeta=zeta, H=H, n0=n0, eta_p_si=n0 * K_BOLTZMANN * T0 * lam,
              psi_1_si=2 * n0 * K_BOLTZMANN * T0 * lam ** 2, c_s_si=math.sqrt(c_p * T0))
    return eta, c_s, C2, C4, si, src


def bulk_viscosity(cfg, si):
    """zeta_b in reduced units (fluid.bulk_viscosity is in the units of the viscosity input)."""
    fl = cfg["fluid"]
    if fl["input_units"] == "si":
        return fl["bulk_viscosity"] / (fl["rho0"] * fl["L0"] * si["v0"])
    return fl["bulk_viscosity"]


def energy_constants(cfg, si, strict):
    """(c_v, kappa) reduced; with SI input they are also recorded in si (c_v_reduced, conductivity_reduced).
    strict: refuse values out of the floating-point range (only the energy equation uses them)."""
    fl, po, en = cfg["fluid"], cfg["polymer"], cfg["energy"]
    if fl["input_units"] != "si":
        return en["c_v_reduced"], en["conductivity_reduced"]
    c_v = in_range("the reduced c_v", lambda: en["c_v"] * fl["T0"] / si["v0"] ** 2,
                   "energy.c_v, fluid.T0, fluid.L0, polymer.lambda_H", strict=strict)
    kappa = in_range("the reduced conductivity", lambda: en["conductivity"] * fl["T0"] * po["lambda_H"] / (
        fl["rho0"] * fl["L0"] ** 2 * si["v0"] ** 2),
        "energy.conductivity, fluid.T0, fluid.rho0, fluid.L0, polymer.lambda_H", positive=False, strict=strict)
    si.update(c_v_reduced=c_v, conductivity_reduced=kappa)
    return c_v, kappa
