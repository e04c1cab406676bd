"""The dumbbell number N_i^d per particle: uniform (the paper) or evolved by polymer diffusion
(polymer.diffusion, Eq. 54's number flux, optionally with the spring term).

Reduced units: N^d in N0 = n0 m/rho0 (1 = uniform), D_p in L0^2/lambda_H.
"""
from __future__ import annotations

from ..errors import ConfigError
from ..kernels import integrate
from ..state import NUMBER_FIELDS


class UniformNumber:
    """N_i^d = N0 for every particle, for ever."""
    name = "uniform"
    fields = ()
    aux_columns = ()
    dt_limits = ()
    evolves_number = False
    spring_term = False

    def dumbbell_number(self, state, n):
        """N^d/N0 of the owned rows [1]."""
        return state.ones(n)

    def predicted_number(self, state, n):
        return 1.0


class NumberDiffusion(UniformNumber):
    """dN_i^d/dt from the pair flux of Eq. 54 (diffusivity D_p, and with polymer.diffusion_spring_term
    the flux driven by the spring potential phi too)."""
    name = "diffusion"
    fields = NUMBER_FIELDS
    aux_columns = ("Nd_pred", "phi")
    dt_limits = ("diffusion",)
    evolves_number = True

    def __init__(self, spring_term):
        self.spring_term = bool(spring_term)

    def dumbbell_number(self, state, n):
        return state.Nd[:n]

    def predicted_number(self, state, n):
        return state.Nd_pred[:n]

    def first_half(self, state, n, dt):
        integrate.first_half_scalar(state.Nd, state.Nd_pred, state.dNddt, n, dt)

    def second_half(self, state, n, dt):
        integrate.second_half_scalar(state.Nd, state.dNddt, n, dt)


def check_number(cfg):
    """The refusals of the number diffusion (ConfigError)."""
    po = cfg["polymer"]
    if po["diffusivity"] < 0:
        raise ConfigError(f"polymer.diffusivity = {po['diffusivity']}: must be >= 0 (0 = Eq. 54, C2^2/4)")


def number_of(d, cfg):
    return NumberDiffusion(cfg["polymer"]["diffusion_spring_term"]) if d.diffusion else UniformNumber()
