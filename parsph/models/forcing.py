"""External forcing of the fluid: a body force per unit mass (body_force.kind, body_force.magnitude).

Reduced units: the acceleration g in v0/lambda_H (L0/lambda_H^2).
"""
from __future__ import annotations

from ..kernels import forces


class BodyForce:
    """g(y) along x: 'uniform' (g), 'sinusoidal' (g sin(2 pi y/Ly)), ... (kernels/forces.py)."""

    def __init__(self, kind, magnitude, box_height):
        self.kind = kind
        self.kind_id = forces.BODY_FORCE_IDS[kind]
        self.magnitude = magnitude
        self.box_height = box_height

    def add_acceleration(self, state, n):
        forces.add_body_force(state.x, state.acc, n, self.kind_id, self.magnitude, self.box_height)

    def acceleration_at(self, x, out):
        """out += g at the positions x (rows, D): what a particle there would feel (the walls' hydrostatic term)."""
        forces.add_body_force(x, out, x.shape[0], self.kind_id, self.magnitude, self.box_height)


def forcing_of(d, cfg):
    """The body forces of cfg (a tuple; empty without one)."""
    bf = cfg["body_force"]
    if not forces.BODY_FORCE_IDS[bf["kind"]]:
        return ()
    return (BodyForce(bf["kind"], bf["magnitude"], d.lengths[1]),)
