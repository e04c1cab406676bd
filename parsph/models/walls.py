"""Solid boundaries (walls.kind): where the solid particles are, how they move, which body each belongs to.

A solid particle is a row of the state that the fluid's pair terms read like a ghost and that nothing
integrates: the domain places the rows at every list build from the closed forms here (so they need
no checkpoint), the rates give them the velocity, density and polymer stress extrapolated from the
fluid (pairs.extrapolate_solid_rows), and the force the fluid exerts on each body is summed from the
same pair terms (Rates.wall_forces). docs/physics.md#walls.

Reduced units: positions L0, velocities v0, time lambda_H.
"""
from __future__ import annotations

import numpy as np


class ChannelWalls:
    """Plane walls normal to y: `layers` lattice rows below y = 0 (body 0, 'bottom') and above y = Ly
    (body 1, 'top'), continuing the fluid's lattice (the fluid's x (and z) columns, rows at
    y = -(k + 1/2) dy and Ly + (k + 1/2) dy), each wall moving along x at its given speed."""
    kind = "channel"
    body_names = ("bottom", "top")

    def __init__(self, d, cfg):
        w = cfg["walls"]
        self.dim = d.dim
        self.lengths = np.asarray(d.lengths, float)
        self.dt = d.dt
        self.layers = d.wall_layers
        self.gid_base = d.n_particles  # solid ids follow the fluid's
        self.wall_speed = np.array([w["velocity_bottom"], w["velocity_top"]], float)
        spacing = np.asarray(d.spacing, float)
        # one wall's lattice: the fluid's columns (x, z) times `layers` rows
        columns = [(np.arange(k) + 0.5) * s for k, s in zip(d.lattice, spacing)]
        rows = (np.arange(self.layers) + 0.5) * spacing[1]
        body_x = []
        for body, ys in enumerate((-rows, self.lengths[1] + rows)):
            axes = list(columns)
            axes[1] = ys
            grids = np.meshgrid(*axes, indexing="ij")
            body_x.append(np.stack([g.ravel() for g in grids], axis=1))
        self.x0 = np.vstack(body_x)  # at t = 0
        self.n_solid = self.x0.shape[0]
        self.body = np.repeat(np.arange(2), [len(b) for b in body_x]).astype(np.int64)
        self.gid = self.gid_base + np.arange(self.n_solid, dtype=np.int64)
        self.velocity = np.zeros((self.n_solid, self.dim))
        self.velocity[:, 0] = self.wall_speed[self.body]
        # each solid particle's body surface as a plane [n | offset], phi = n.x - offset > 0 in the fluid:
        # bottom phi = y, top phi = Ly - y
        self.surface = np.zeros((self.n_solid, self.dim + 1))
        self.surface[:, 1] = np.where(self.body == 0, 1.0, -1.0)
        self.surface[:, self.dim] = np.where(self.body == 0, 0.0, -self.lengths[1])

    @property
    def n_bodies(self):
        return len(self.body_names)

    @property
    def area(self):
        """The wetted area of each wall [L0^(D-1)] (per unit depth L0 in 2D)."""
        return float(np.prod(self.lengths) / self.lengths[1])

    def rows_of_rank(self, rank, size, step):
        """The solid rows rank `rank` of `size` holds at `step`: (x, gid, body, velocity, surface).

        The bottom wall lies next to the first slab and the top wall next to the last (their particles
        are nearer to no other slab than the halo width, as the slabs are at least that thick)."""
        keep = np.zeros(self.n_solid, bool)
        if rank == 0:
            keep |= self.body == 0
        if rank == size - 1:
            keep |= self.body == 1
        return (self.positions(step)[keep], self.gid[keep], self.body[keep], self.velocity[keep],
                self.surface[keep])

    def positions(self, step):
        """Every solid particle's position at integer step: x0 + U t, x in [0, Lx) (a closed form, never
        accumulated, so restarts and every rank count place them bitwise alike)."""
        x = self.x0.copy()
        Lx = self.lengths[0]
        x[:, 0] += self.velocity[:, 0] * (step * self.dt)
        x[:, 0] -= np.floor(x[:, 0] / Lx) * Lx
        return x

    def max_displacement(self, step, step_build):
        """The largest distance a solid particle moved between two steps [L0]."""
        return float(np.max(np.abs(self.wall_speed))) * abs(step - step_build) * self.dt


def walls_of(d, cfg):
    """The solid boundaries of cfg, or None (walls.kind = 'none')."""
    return ChannelWalls(d, cfg) if d.walls == "channel" else None
