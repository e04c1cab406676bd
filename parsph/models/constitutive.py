"""Constitutive laws of the conformation tensor (polymer.representation = 'conformation').

A law is one class here plus one branch of the kernel dispatch in kernels/conformation.py. The
class declares: its name (the value of polymer.constitutive), the kernel's law id, the
configuration keys it adds to [polymer], the one number its kernel reads (`parameter`), its
refusals, its equilibrium and its steady-shear theory (for the run summary and the tests).

Reduced units: lambda_H = 1, c in L0^2 with the Hookean equilibrium C2^2 1, eta_p0 = C3 = C4 C2^2,
Wi = gdot lambda_H. Steady shear v_x = gdot y in D = 2 or 3 dimensions; the polymer shear stress
is C4 tau_xy = eta_p gdot and the normal stress differences are C4 (tau_xx - tau_yy) = Psi_1 gdot^2,
C4 (tau_yy - tau_zz) = Psi_2 gdot^2.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError


class OldroydB:
    """Hookean dumbbells: dc/dt = G^T c + c G - (c - C2^2 1); tau = c (the paper's model)."""
    name = "oldroyd_b"
    law_id = 0
    keys: dict = {}

    def parameter(self, cfg, C2):
        return 0.0

    def check(self, cfg):
        pass

    def equilibrium(self, cfg, C2, dim):
        """c at rest: a multiple of the unit tensor [L0^2]."""
        return C2 ** 2

    def steady_shear(self, cfg, rate, C2, C3, dim):
        """eta_p, Psi_1, Psi_2 and <Q^2> = tr c of steady shear at `rate` (1/lambda_H)."""
        from ..analysis import hookean_theory
        th = hookean_theory(dim, rate, C2, C3 / C2 ** 2)
        return {"eta_p": th["eta_p"], "psi_1": th["psi_1"], "psi_2": 0.0, "Q2": th["Q2_ratio"] * th["Q2_eq"]}


class FeneP:
    """FENE-P (Peterlin closure of FENE springs): dc/dt = G^T c + c G - (f c - C2^2 1),
    f = 1/(1 - tr c/Q0^2), Q0^2 = b C2^2 (polymer.fene_b); tau = f c.

    Steady shear: c_yy = C2^2/f, c_xy = Wi C2^2/f^2, c_xx = C2^2/f + 2 Wi^2 C2^2/f^3, and f is the
    real root > 1 of the cubic f^3 - (1 + D/b) f^2 - 2 Wi^2/b = 0, so eta_p = C3/f,
    Psi_1 = 2 C3/f^2, Psi_2 = 0; at rest f = 1 + D/b and c = C2^2 b/(b + D) 1.
    """
    name = "fene_p"
    law_id = 1
    keys: dict = {}

    def parameter(self, cfg, C2):
        return cfg["polymer"]["fene_b"] * C2 ** 2  # Q0^2 [L0^2]

    def check(self, cfg):
        if cfg["polymer"]["fene_b"] <= 0:
            raise ConfigError(f"polymer.fene_b = {cfg['polymer']['fene_b']}: the FENE-P extensibility b must be "
                              "positive (e.g. 50)")

    def equilibrium(self, cfg, C2, dim):
        b = cfg["polymer"]["fene_b"]
        return C2 ** 2 * b / (b + dim)

    def peterlin_factor(self, cfg, rate, dim):
        b = cfg["polymer"]["fene_b"]
        roots = np.roots([1.0, -(1.0 + dim / b), 0.0, -2.0 * rate ** 2 / b])
        return max(r.real for r in roots if abs(r.imag) <= 1e-9 * abs(r))

    def steady_shear(self, cfg, rate, C2, C3, dim):
        f = self.peterlin_factor(cfg, rate, dim)
        return {"eta_p": C3 / f, "psi_1": 2.0 * C3 / f ** 2, "psi_2": 0.0,
                "Q2": C2 ** 2 * (dim / f + 2.0 * rate ** 2 / f ** 3)}


class Giesekus:
    """Giesekus (anisotropic drag, mobility alpha = polymer.giesekus_alpha):
    dc/dt = G^T c + c G - (d + (alpha/C2^2) d d), d = c - C2^2 1; tau = c.

    Steady shear (Giesekus 1982; Bird, Armstrong & Hassager, Dynamics of Polymeric Liquids 1, 1987):
    Lambda^2 = (sqrt(1 + 16 alpha (1 - alpha) Wi^2) - 1)/(8 alpha (1 - alpha) Wi^2),
    g = (1 - Lambda)/(1 + (1 - 2 alpha) Lambda), and
    eta_p = C3 (1 - g)^2/(1 + (1 - 2 alpha) g), Psi_1 = 2 C3 g (1 - alpha g)/(alpha Wi^2 (1 - g)),
    Psi_2 = -C3 g/Wi^2; alpha -> 0 is Oldroyd-B (Psi_2 -> -alpha C3 at low Wi).
    """
    name = "giesekus"
    law_id = 2
    keys = {"giesekus_alpha": (0.0, float, "1", "Giesekus mobility alpha, 0 <= alpha < 1 (0.5 and below are "
                                                 "the physical range; polymer.constitutive = 'giesekus')")}

    def parameter(self, cfg, C2):
        return cfg["polymer"]["giesekus_alpha"]

    def check(self, cfg):
        alpha = cfg["polymer"]["giesekus_alpha"]
        if not 0.0 <= alpha < 1.0:
            raise ConfigError(f"polymer.giesekus_alpha = {alpha}: the Giesekus mobility must be in [0, 1) "
                              "(0 is Oldroyd-B; 0 < alpha <= 0.5 is the usual range)")

    def equilibrium(self, cfg, C2, dim):
        return C2 ** 2

    def steady_shear(self, cfg, rate, C2, C3, dim):
        alpha = cfg["polymer"]["giesekus_alpha"]
        x = 16.0 * alpha * (1.0 - alpha) * rate ** 2
        if x < 1e-12:  # Oldroyd-B to first order in alpha: Psi_2 = -alpha C3
            return dict(LAWS["oldroyd_b"].steady_shear(cfg, rate, C2, C3, dim), psi_2=-alpha * C3)
        lam = math.sqrt((math.sqrt(1.0 + x) - 1.0) / (0.5 * x))
        g = (1.0 - lam) / (1.0 + (1.0 - 2.0 * alpha) * lam)
        psi_1 = 2.0 * C3 * g * (1.0 - alpha * g) / (alpha * rate ** 2 * (1.0 - g))
        psi_2 = -C3 * g / rate ** 2
        # tr c/C2^2 = D + (c_xx - c_yy)/C2^2 + 2 (c_yy - C2^2)/C2^2, c_zz = C2^2
        return {"eta_p": C3 * (1.0 - g) ** 2 / (1.0 + (1.0 - 2.0 * alpha) * g), "psi_1": psi_1, "psi_2": psi_2,
                "Q2": C2 ** 2 * (dim + (psi_1 + 2.0 * psi_2) * rate ** 2 / C3)}


LAWS = {law.name: law for law in (OldroydB(), FeneP(), Giesekus())}


def summary_theory(cfg, dim, rate, C2, C4):
    """The reference values of the run summary (the keys of analysis.hookean_theory) for cfg's law in
    steady shear at `rate`, in the pressure-tensor sign (tau_xy = -eta_p gdot)."""
    law = law_of(cfg)
    C3 = C4 * C2 ** 2
    th = law.steady_shear(cfg, rate, C2, C3, dim)
    q2_eq = dim * law.equilibrium(cfg, C2, dim)
    return {"tau_xy": -th["eta_p"] * rate, "N1": th["psi_1"] * rate * rate, "eta_p": th["eta_p"],
            "psi_1": th["psi_1"], "Q2_ratio": th["Q2"] / q2_eq, "Q2_eq": q2_eq}


def law_of(cfg):
    """The constitutive law of cfg (polymer.constitutive)."""
    return LAWS[cfg["polymer"]["constitutive"]]
