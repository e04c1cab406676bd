"""Solid boundaries (walls.kind, walls.cylinders): where the solid particles are, how they move, which body
each belongs to.

A solid particle is a row of the state that the fluid's pair terms read like a ghost and that nothing
integrates: the domain places the rows at every list build from the closed forms here (so they need
no checkpoint), the rates give them the velocity, density and polymer stress extrapolated from the
fluid (pairs.extrapolate_solid_rows), and the force the fluid exerts on each body is summed from the
same pair terms (Rates.wall_forces). docs/physics.md#walls.

Bodies, in this order: the channel's walls (walls.kind = 'channel': 'bottom', 'top'), then the
cylinders ('cylinder 0', ...). Every solid particle sits on a site of the fluid's lattice (continued
beyond y = 0 and Ly for the walls), so the solid and the fluid share one spacing.

Reduced units: positions L0, velocities v0, time lambda_H.
"""
from __future__ import annotations

import numpy as np

from ..config.lattice import inside_cylinders, lattice_positions


class Solids:
    """The solid particles of a configuration: per particle its position at t = 0, id, body, velocity (the
    body's; walls move along x, cylinders are fixed) and body surface (for the extrapolation)."""

    def __init__(self, d, cfg):
        w = cfg["walls"]
        self.dim = D = d.dim
        self.lengths = np.asarray(d.lengths, float)
        self.dt = d.dt
        self.cutoff = d.cutoff
        spacing = np.asarray(d.spacing, float)
        names, xs, velocities, surfaces = [], [], [], []
        if d.walls == "channel":
            columns = [(np.arange(k) + 0.5) * s for k, s in zip(d.lattice, spacing)]
            rows = (np.arange(d.wall_layers) + 0.5) * spacing[1]
            speeds = (w["velocity_bottom"], w["velocity_top"])
            for body, ys in enumerate((-rows, self.lengths[1] + rows)):
                axes = list(columns)
                axes[1] = ys
                grids = np.meshgrid(*axes, indexing="ij")
                xs.append(np.stack([g.ravel() for g in grids], axis=1))
                names.append(("bottom", "top")[body])
                velocities.append(np.eye(D)[0] * speeds[body])
                # phi = n.x - offset > 0 in the fluid: bottom phi = y, top phi = Ly - y
                surface = np.zeros(2 * D + 2)
                surface[1] = 1.0 if body == 0 else -1.0
                surface[D] = 0.0 if body == 0 else -self.lengths[1]
                surfaces.append(surface)
        sites = lattice_positions(d.lattice, d.lengths) if d.cylinders else None
        for k, (cx, cy, R) in enumerate(d.cylinders):
            inside = inside_cylinders(sites, ((cx, cy, R),), d.lengths)
            # the sites within rc of the surface (deeper ones have no fluid neighbour)
            deep = inside_cylinders(sites, ((cx, cy, R - d.cutoff),), d.lengths) if R > d.cutoff else np.zeros_like(inside)
            xs.append(sites[inside & ~deep])
            names.append(f"cylinder {k}")
            velocities.append(np.zeros(D))
            surface = np.zeros(2 * D + 2)
            surface[D + 1:D + 3] = (cx, cy)
            surface[2 * D + 1] = R
            surfaces.append(surface)
        self.body_names = tuple(names)
        counts = [len(x) for x in xs]
        self.x0 = np.vstack(xs) if xs else np.zeros((0, D))  # at t = 0
        self.n_solid = self.x0.shape[0]
        self.body = np.repeat(np.arange(len(names)), counts).astype(np.int64)
        self.gid_base = d.n_particles  # solid ids follow the fluid's
        self.gid = self.gid_base + np.arange(self.n_solid, dtype=np.int64)
        self.velocity = np.array(velocities).reshape(-1, D)[self.body] if names else np.zeros((0, D))
        # per solid particle its body's temperature [T0], NaN for an adiabatic body (walls.temperature = [])
        temperatures = [float(t) for t in w.get("temperature", [])] or [np.nan] * len(names)
        self.temperature = np.array(temperatures)[self.body] if names else np.zeros(0)
        self.surface = np.array(surfaces).reshape(-1, 2 * D + 2)[self.body] if names else np.zeros((0, 2 * D + 2))
        self.wall_speed = float(np.max(np.abs(self.velocity[:, 0]))) if self.n_solid else 0.0
        self.channel = d.walls == "channel"
        self.cylinders = d.cylinders
        self.wetted = [self._area(name) for name in names]
        # per body the axis (x, y) of its torque: a cylinder's centre; a plane wall has none
        self.axis = np.array([(0.0, 0.0)] * (2 * self.channel) + [(cx, cy) for cx, cy, _ in d.cylinders]).reshape(-1, 2)
        self.has_axis = np.array([False] * (2 * self.channel) + [True] * len(d.cylinders), bool)
        self.half_spacing = 0.5 * float(np.min(spacing))
        self.lattice = tuple(d.lattice)

    def particles_per_row(self):
        """Per lattice row along y (rows j with j dy <= y < (j + 1) dy, dy = Ly / lattice[1]) the number of
        particles a slab holding it carries at the start: the fluid's lattice sites outside the bodies and
        the solid particles (the walls' rows beyond 0 and Ly counted in the first and last row). A solid
        particle costs about what a fluid one does per step (its extrapolation over its fluid neighbours,
        0.59 us against 0.58 us per fluid particle's whole step, measured with a cylinder at 16 spacings
        per radius), so the count is the slab's load."""
        ny = int(self.lattice[1])
        dy = self.lengths[1] / ny
        sites = lattice_positions(self.lattice, self.lengths)
        if self.cylinders:
            sites = sites[~inside_cylinders(sites, self.cylinders, self.lengths)]
        y = np.concatenate((sites[:, 1], self.x0[:, 1]))
        row = np.clip(np.floor(y / dy).astype(np.int64), 0, ny - 1)
        return np.bincount(row, minlength=ny)

    @property
    def n_bodies(self):
        return len(self.body_names)

    def _area(self, name):
        """The wetted area of a body [L0^(D-1)] (2D: per unit depth L0): a wall's Lx (Lz), a cylinder's 2 pi R (Lz)."""
        depth = float(np.prod(self.lengths[2:]))
        if name in ("bottom", "top"):
            return float(self.lengths[0]) * depth
        R = self.cylinders[int(name.split()[1])][2]
        return 2.0 * np.pi * R * depth

    def owned_by(self, bounds, step):
        """Per solid particle the rank whose slab bounds[r] <= y < bounds[r + 1] holds it (the walls' rows
        beyond 0 and Ly belong to the first and last slab), and the positions at `step`."""
        x = self.positions(step)
        owner = np.clip(np.searchsorted(bounds, x[:, 1], side="right") - 1, 0, len(bounds) - 2)
        return owner, x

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
        return self.wall_speed * abs(step - step_build) * self.dt

    def fluid_inside(self, x):
        """Which fluid positions x (N, D) have crossed into a solid: more than half a lattice spacing beyond
        a body's surface (y = 0 or Ly of a channel, a cylinder's radius), i.e. onto or past its outermost
        solid particles (the surface itself lies half a spacing from them, and a fluid particle sliding
        along a curved one may dip below it)."""
        tolerance = self.half_spacing
        bad = np.zeros(len(x), bool)
        if self.channel:
            bad |= (x[:, 1] < -tolerance) | (x[:, 1] >= self.lengths[1] + tolerance)
        if self.cylinders:
            bad |= inside_cylinders(x, tuple((cx, cy, R - tolerance) for cx, cy, R in self.cylinders), self.lengths)
        return bad


def walls_of(d, cfg):
    """The solid boundaries of cfg, or None (no walls, no cylinders)."""
    return Solids(d, cfg) if d.walls == "channel" or d.cylinders else None
