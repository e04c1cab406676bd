"""The solvent: isothermal (the paper's model) or non-isothermal (energy equation, energy.model).

A solvent declares the particle fields it adds, the time-step limits that apply to it (names of
config/timestep.TIME_STEP_LIMITS), its half-step updates of the energy, the temperature the other
models read, and its sums for the time series (internal energy, temperature, entropy).

Reduced units: E in m_s v0^2 (2D: per unit depth L0), T in T0, c_v in v0^2/T0.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..kernels import integrate
from ..state import ENERGY_FIELDS


class IsothermalSolvent:
    """T = T0 everywhere; Eq. 56's pressure c_s^2 rho (the paper's model)."""
    name = "isothermal"
    fields = ()
    aux_columns = ()
    dt_limits = ("acoustic", "viscous")
    evolves_energy = False

    def __init__(self, d):
        self.d = d

    def temperature(self, state, n):
        """T/T0 of the owned rows [T0]: 1."""
        return state.ones(n)

    def predicted_temperature(self, state, n):
        """T/T0 that the pair terms read [T0]: 1."""
        return state.ones(n)

    def internal_energy(self, state, n):
        return 0.0

    def entropy(self, state, n, theta, Nd, nhat, phi):
        return 0.0


class NonIsothermalSolvent(IsothermalSolvent):
    """Energy equation (work, viscous heating, conduction): T = E/(m c_v); pressure by
    energy.pressure ('isothermal' c_s^2 rho, or 'ideal' rho R T with R T0 = c_s^2)."""
    name = "non_isothermal"
    fields = ENERGY_FIELDS
    aux_columns = ("theta",)
    evolves_energy = True

    @property
    def dt_limits(self):
        return ("acoustic", "viscous", "heat") if self.d.conductivity > 0 else ("acoustic", "viscous")

    def temperature(self, state, n):
        return state.E[:n] / (self.d.mass * self.d.c_v)

    def predicted_temperature(self, state, n):
        return state.E_pred[:n] / (self.d.mass * self.d.c_v)

    def first_half(self, state, n, dt):
        integrate.first_half_scalar(state.E, state.E_pred, state.dEdt, n, dt)

    def second_half(self, state, n, dt):
        integrate.second_half_scalar(state.E, state.dEdt, n, dt)

    def internal_energy(self, state, n):
        return float(np.sum(state.E[:n]))

    def entropy(self, state, n, theta, Nd, nhat, phi):
        """This rank's entropy [m_s v0^2/T0]: the ideal solvent S^s = m c_v ln T - m R ln rho (R T0 = c_s^2)
        and the dumbbells' part of Eq. 44 with the mixing term kB N (1 - ln n) consistent with Eq. 46."""
        d = self.d
        if not n:
            return 0.0
        return float(d.mass * np.sum(d.c_v * np.log(theta) - d.C5 * np.log(state.rho[:n])
                                     + d.C3 * Nd * (1.0 - np.log(nhat) - phi[:n])))


def check_solvent(cfg, c_v, conductivity):
    """The refusals of the solvent model (ConfigError); c_v and conductivity in reduced units."""
    en, fl = cfg["energy"], cfg["fluid"]
    if en["model"] == "non_isothermal":
        if c_v <= 0:
            raise ConfigError(f"energy.c_v = {c_v}: the specific heat must be positive")
        if conductivity < 0:
            raise ConfigError(f"energy.conductivity = {conductivity}: must be >= 0")
        if en["initial_temperature"] <= 0:
            raise ConfigError(f"energy.initial_temperature = {en['initial_temperature']}: must be positive [T0]")
        if en["pressure"] == "ideal" and fl["pressure_offset"] != 0:
            # T = E/(m c_v) and the entropy assume P = rho R T: an offset would put P0 dV into E
            raise ConfigError(f"fluid.pressure_offset = {fl['pressure_offset']} with energy.pressure = 'ideal': the "
                              "ideal solvent has P = rho R T; set the offset to 0, or use energy.pressure = "
                              "'isothermal'")


def solvent_of(d):
    return NonIsothermalSolvent(d) if d.non_isothermal else IsothermalSolvent(d)
