"""The time step: one table of stability limits, each written once.

Each limit is a bound of the explicit kick-drift-kick scheme on one process. The automatic dt
(run.dt = 0) is the smallest `automatic` value; a given run.dt above the smallest `refused`
value (`refused_factor` x automatic) is refused. The factors (2, or less where the measured
instability is closer) leave a margin below it. The table is printed in docs/configuration.md.
"""
from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class TimeStepLimit:
    name: str              # as messages and docs say it
    automatic: str         # the automatic dt this limit gives, as a formula
    refused_factor: float  # run.dt above refused_factor x automatic is refused
    applies: str           # when the limit exists
    why: str               # where the number comes from


TIME_STEP_LIMITS = (
    TimeStepLimit("acoustic", "cfl rc / (c + |v|max)", 2.0, "always",
                  "sound crossing the kernel; c the (adiabatic) sound speed, |v|max = max shear rate Ly/2, "
                  "sph.cfl = 0.25; x 0.6 for the ideal solvent with summation density (unstable at Courant "
                  "0.25, stable at 0.15, measured)"),
    TimeStepLimit("viscous", "0.05 rc^2 / (a + a b)", 1.4, "always",
                  "friction of Eq. 56: unstable at 0.106 rc^2/(a + a b) with Lucy (stable at 0.1) and at 0.075 "
                  "with Wendland C2 (stable at 0.072; 30^2 lattice, 50 neighbours, measured)"),
    TimeStepLimit("relaxation", "0.1 lambda_H", 1.0, "always", "dumbbell relaxation"),
    TimeStepLimit("heat", "0.015 rc^2 c_v / kappa", 2.0, "energy.model = 'non_isothermal', kappa > 0",
                  "heat conduction: unstable at 0.04 (Wendland C2) and 0.07 (Lucy) rc^2 c_v/kappa, stable at "
                  "0.035 and 0.05 (40^2 lattice, 4 spacings, rho0 = 1, measured)"),
    TimeStepLimit("diffusion", "0.025 rc^2 / D_p", 2.0, "polymer.diffusion = true",
                  "dumbbell-number flux ~ (n_i + n_j): stable at 0.05 rc^2/D_p"),
    TimeStepLimit("conformation diffusion", "0.014 rc^2 / D_c", 2.0, "polymer.conformation_diffusivity > 0",
                  "keeps c positive definite (a convex combination of the c_j) while 2 dt D_c sum_j "
                  "(m/rho_j) F_ij <= 1, i.e. dt <= 0.028 rc^2/D_c (Lucy or Wendland C2 in 2D)"),
)


def automatic_limits(rc, sound_speed, v_max, cfl, friction, c_v, conductivity, diffusivity,
                     conformation_diffusivity, acoustic_factor=1.0):
    """name -> the automatic dt of each limit of TIME_STEP_LIMITS (inf where it does not apply).

    friction = a + a b; conductivity = 0 without the energy equation; diffusivity = D_p (0 without
    number diffusion); conformation_diffusivity = D_c (0 off); acoustic_factor: 0.6 for the ideal
    solvent with summation density.
    """
    acoustic = cfl * rc / (sound_speed + v_max)
    if acoustic_factor != 1.0:
        acoustic *= acoustic_factor
    conformation = 0.028 * rc ** 2 / conformation_diffusivity if conformation_diffusivity > 0 else math.inf
    return {
        "acoustic": acoustic,
        "viscous": 0.05 * rc ** 2 / max(friction, 1e-300),
        "relaxation": 0.1,
        "heat": 0.015 * rc ** 2 * c_v / conductivity if conductivity > 0 else math.inf,
        "diffusion": 0.025 * rc ** 2 / diffusivity if diffusivity > 0 else math.inf,
        "conformation diffusion": 0.5 * conformation,
    }


def refused_limits(automatic):
    """name -> the largest run.dt accepted by each limit."""
    factor = {lim.name: lim.refused_factor for lim in TIME_STEP_LIMITS}
    return {name: factor[name] * dt for name, dt in automatic.items()}


def describe_limits(refused):
    """The limits that apply, for a refusal message."""
    return ", ".join(f"{name} {dt:.3g}" for name, dt in refused.items() if math.isfinite(dt))
