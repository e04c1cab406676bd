"""Spring laws of the sample dumbbells (polymer.representation = 'samples', polymer.spring).

A spring law is one class here plus its branch in the three dispatches of kernels/dumbbells.py
(the Q update, the polymer tensor tau = f(Q) Q Q with the potential phi, the equilibrium draw),
keyed by `spring_id`. The class declares its name (the value of polymer.spring), the kernel id,
the maximum extension Q0^2 its kernels read, its refusals and its time-step bound.

Reduced units: Q in L0, Q0^2 in L0^2, the Hookean equilibrium <Q_a Q_b> = C2^2 delta_ab.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError


class Hookean:
    """F = -H Q (Eq. 59): f(Q) = 1."""
    name = "hookean"
    spring_id = 0
    description = "'hookean' (Eq. 59)"
    # the closed moment equation of the control variate's shadow samples (constitutive.LAWS)
    control_law = "oldroyd_b"

    def max_extension2(self, cfg, C2):
        return math.inf

    def equilibrium_second_moment(self, cfg, C2, dim):
        """<Q_a Q_a> (no sum) at rest and T0 [L0^2]: C2^2."""
        return C2 ** 2

    def check(self, cfg):
        pass

    def check_time_step(self, dt, max_rate):
        pass

    def check_initial(self, Q, Q0sq):
        pass


class Fene:
    """F = -H Q/(1 - Q^2/Q0^2), Q0^2 = b C2^2 (polymer.fene_b, at T0)."""
    name = "fene"
    spring_id = 1
    description = "'fene' (F = -H Q/(1 - Q^2/Q0^2))"
    control_law = "fene_p"  # shadow samples with the Peterlin factor of their own second moment

    def max_extension2(self, cfg, C2):
        return cfg["polymer"]["fene_b"] * C2 ** 2

    def equilibrium_second_moment(self, cfg, C2, dim):
        """<Q_a Q_a> (no sum) at rest and T0 [L0^2]: C2^2 b/(b + D + 2), from P(Q) ~ (1 - Q^2/Q0^2)^(b/2)."""
        b = cfg["polymer"]["fene_b"]
        return C2 ** 2 * b / (b + dim + 2.0)

    def check(self, cfg):
        if cfg["polymer"]["fene_b"] <= 0:
            raise ConfigError(f"polymer.fene_b = {cfg['polymer']['fene_b']}: the FENE extensibility b must be "
                              "positive (e.g. 50)")

    def check_time_step(self, dt, max_rate):
        # the semi-implicit FENE step stays bounded but loses the stretched state when dt gdot ~ 0.2
        # (measured at Wi = 20, b = 50: unstable at dt = 0.02, converged at dt = 0.01)
        if dt * max(max_rate, 1.0) > 0.1:
            raise ConfigError(f"run.dt = {dt:.4g} is too large for FENE springs at shear rate {max_rate:g}: "
                              f"use run.dt <= {0.1 / max(max_rate, 1.0):.4g}")

    def check_initial(self, Q, Q0sq):
        """Given initial samples Q (n, K, D) must lie inside the ball |Q| < Q0."""
        if np.any(np.einsum("ika,ika->ik", Q, Q) >= Q0sq):
            raise ConfigError(f"initial dumbbells reach the FENE limit |Q| >= Q0 = {math.sqrt(Q0sq):.4g} L0: "
                              f"give initial Q inside the ball (or raise polymer.fene_b)")


SPRINGS = {spring.name: spring for spring in (Hookean(), Fene())}
SPRING_IDS = {name: spring.spring_id for name, spring in SPRINGS.items()}


def spring_of(cfg):
    """The spring law of cfg (polymer.spring)."""
    return SPRINGS[cfg["polymer"]["spring"]]
