"""The solid particles of walls and cylinders in the slabs (`SlabDomain`'s part for them).

A rank holds its own solid rows (the solid particles in its slab) after the fluid halo, then the solid
rows of the neighbour slabs within the halo width, received like the fluid's halo, all placed at every
build before the periodic copies (which copy them too). Their fields are extrapolated from the fluid
before every pair pass (`Rates.fill_solids`) and then sent to the neighbours' copies (`refresh_solids`).
Each own solid row has a list of its fluid neighbours within rc + skin in particle-id order, so that the
extrapolation's sums are those of any decomposition.

SolidRows is a base class of SlabDomain and uses its halo machinery (_halo_rows, _post_rows,
_receive_rows, copy_images) and attributes (walls, comm, box, bounds, width, the cell arrays).
"""
import numpy as np

from .errors import RuntimeGuardError
from .kernels import cells


class SolidRows:
    """Solid rows of a slab domain: placement, refresh, fluid-neighbour list, the wall guard."""

    def _init_solid_rows(self, dim):
        # solid rows (walls, cylinders): this rank's own, rows [n_owned + n_halo, + n_solid) (the solid
        # particles in its slab), then n_solid_halo received from the neighbour slabs like the fluid's
        # halo, all placed at every build, before the periodic copies (which copy them too); per ghost
        # row its body (-1: fluid); per own solid row its fluid neighbours within rc + skin (solid_start,
        # solid_rows: a full list in particle-id order)
        self.n_solid = 0
        self.n_solid_halo = 0
        self.n_solid_from_below = 0
        self.solid_send_up = np.zeros(0, np.int64)
        self.solid_send_down = np.zeros(0, np.int64)
        self.solid_halo_shift = np.zeros((0, dim))
        self.solid_halo_iy = np.zeros(0, np.int64)
        self.solid_x_build = np.zeros((0, dim))  # every solid row (own, then received): at the build,
        self.solid_velocity = np.zeros((0, dim))  # and its body's velocity
        self.solid_surface = np.zeros((0, 2 * dim + 2))  # own solid rows: their body's surface
        self.solid_temperature = np.zeros(0)  # and temperature (NaN: adiabatic)
        self.ghost_body = np.zeros(0, np.int64)
        self.solid_start = np.zeros(1, np.int64)
        self.solid_rows = np.zeros(0, np.int32)

    def _check_inside_walls(self, state, step):
        """RuntimeGuardError on every rank when an owned fluid particle has left 0 <= y < Ly through a
        wall (a collective), naming the particles."""
        n = state.n_owned
        y = state.x[:n, 1]
        out = np.nonzero(self.walls.fluid_inside(state.x[:n]))[0]
        found = [(int(state.gid[i]), float(y[i])) for i in out[:5]]
        gathered = self.comm.gather((len(out), found))
        message = None
        if self.comm.rank == 0:
            total = sum(k for k, _ in gathered)
            if total:
                named = ", ".join(f"{g} (y = {yy:.4g})" for _, f in gathered for g, yy in f)
                message = (f"{total} fluid particle(s) entered a solid body by step {step} (t = {step * self.box.dt:.4g}), "
                           f"ids {named}: the flow is too fast for the wall's pressure (raise fluid.c_s or reduce "
                           f"the driving) or the time step too large")
        message = self.comm.bcast(message)
        if message:
            raise RuntimeGuardError(message)

    def _place_solids(self, state, first, offset, step, gid, iy_all, body_all, walled):
        """The solid particles of this slab as rows from `first`, then those of the neighbour slabs within
        the halo width (a collective); returns the next free row."""
        walls = self.walls
        owner, x = walls.owned_by(self.bounds, step)
        mine = np.nonzero(owner == self.comm.rank)[0]
        self.n_solid = len(mine)
        self.solid_surface = walls.surface[mine]
        self.solid_temperature = walls.temperature[mine]
        state.reserve(first + self.n_solid)
        rows = slice(first, first + self.n_solid)
        state.x[rows] = x[mine]
        state.v_pred[rows] = walls.velocity[mine]
        state.rho_pred[rows] = 1.0
        state.aux[rows] = 0.0
        state.gid[rows] = walls.gid[mine]  # the halo messages carry them
        (self.solid_send_up, self.solid_send_down, self.n_solid_from_below, self.solid_halo_shift,
         self.solid_halo_iy, halo_gid) = self._halo_rows(state, first, self.n_solid, offset, step, walled)
        self.n_solid_halo = len(halo_gid)
        end = first + self.n_solid + self.n_solid_halo
        self.solid_x_build = state.x[first:end].copy()
        index = np.concatenate([mine, halo_gid - walls.gid_base]).astype(np.int64)  # of every solid row
        self.solid_velocity = walls.velocity[index]
        gid.append(walls.gid[index])
        iy_all.append(np.concatenate([np.zeros(self.n_solid, np.int64), self.solid_halo_iy]))
        body_all.append(walls.body[index])
        return end

    def refresh_solids(self, state):
        """Send the own solid rows' current fields (after their extrapolation) to the neighbour slabs' solid
        ghosts, then make the periodic copies (a collective)."""
        pending = self._post_rows(state, self.solid_send_up, self.solid_send_down, self.n_solid_from_below,
                                  self.n_solid_halo)
        self._receive_rows(state, pending.wait(), self.solid_range(state)[1], self.solid_halo_shift,
                           self.solid_halo_iy, self.n_solid_from_below, 0.0, 0.0)
        self.comm.complete_sends()
        self.copy_images(state)

    def solid_range(self, state):
        """(first, end): the rows of this rank's solid particles (not their periodic copies)."""
        first = state.n_owned + self.n_halo
        return first, first + self.n_solid

    def solid_rows_all(self, state):
        """(first, end): the rows of every solid particle placed at the build, own and received (the periodic
        copies follow them)."""
        first = state.n_owned + self.n_halo
        return first, first + self.n_solid + self.n_solid_halo

    def _move_solids(self, state, step):
        """The solid rows' positions at `step` in closed form, x0 + U t from the build (walls that move)."""
        first, end = self.solid_rows_all(state)
        if end > first:
            state.x[first:end] = self.solid_x_build + self.solid_velocity * ((step - self.step_build) * self.box.dt)

    def _build_solid_list(self, state):
        """solid_start, solid_rows: every fluid row (owned or ghost) within rc + skin of each solid row, in
        particle-id order (the extrapolation's sums are then those of any decomposition, bitwise)."""
        n = state.n_owned
        first, end = self.solid_range(state)
        if len(self.solid_start) < self.n_solid + 1:
            self.solid_start = np.zeros(self.n_solid + 1, np.int64)
        fluid_ghosts = np.nonzero(self.ghost_body < 0)[0]
        n_cells_total = len(self.cell_start) - 1
        fluid_start = np.zeros(n_cells_total + 1, np.int64)
        order = np.zeros(len(fluid_ghosts), np.int64)
        cells.bin_rows(self.cell_of[n + fluid_ghosts], len(fluid_ghosts), n_cells_total, fluid_start, order)
        fluid_rows = fluid_ghosts[order] + n
        while True:
            k = cells.build_full_list_sorted(state.x, end, self.cell_of, self.owned_start, fluid_start, fluid_rows,
                                             self.n_cells, self.width, self.solid_start, self.solid_rows, first)
            if k >= 0:
                break
            self.solid_rows = np.zeros(-k, np.int32)
        cells.sort_rows_by_gid(self.solid_start, self.solid_rows, state.gid, self.n_solid)

    def row_body(self, state):
        """Per row of the state (owned and ghost): the body of a solid row (also of its copies), else -1."""
        body = np.full(state.n_total, -1, np.int64)
        body[state.n_owned:] = self.ghost_body
        return body
