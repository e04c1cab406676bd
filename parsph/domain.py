"""Periodic and Lees-Edwards boundaries as ghost images (PHYSICS.md sec. 6).

Flow along x, gradient along y. The image above the box (y + Ly) is shifted
by +offset in x and moves with +gdot Ly; offset = (gdot Ly t) mod Lx is
computed from the integer step, never accumulated. Pair kernels then see
plain Euclidean neighbours. Ghost rows are rebuilt at every neighbour-list
rebuild and refreshed in place between rebuilds with the *current* offset.

This is the one-rank domain: the y images are local copies. The
multi-rank slab decomposition replaces the y phase by halo messages.
"""
import math

import numpy as np

from .kernels import cells, integrate


class LeesEdwardsBox:
    """Box lengths and the Lees-Edwards image transform (pure arithmetic)."""

    def __init__(self, lengths, shear_rate, dt):
        self.lengths = np.asarray(lengths, dtype=np.float64)
        self.dim = len(lengths)
        self.shear_rate = float(shear_rate)
        self.dt = float(dt)

    @property
    def shear_velocity(self):
        """Velocity jump gdot Ly between the box and its upper image [v0]."""
        return self.shear_rate * self.lengths[1]

    def slide(self, step):
        """Unwrapped image displacement gdot Ly t at integer step [L0]."""
        return self.shear_velocity * (step * self.dt)

    def offset(self, step):
        """Lees-Edwards x offset of the upper image, in [0, Lx) [L0]."""
        Lx = self.lengths[0]
        s = self.slide(step)
        return s - math.floor(s / Lx) * Lx


class SerialDomain:
    """Ghost images, cell-ordered owned rows and the Verlet list on one rank."""

    def __init__(self, box: LeesEdwardsBox, cutoff, skin):
        self.box = box
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.width = self.cutoff + self.skin  # halo width and list radius
        self.step_build = None
        self.n_builds = 0
        self.crossings_up = 0
        self.crossings_down = 0
        dim = box.dim
        self.n_cells = np.maximum(1, np.floor((box.lengths + 2 * self.width) / self.width)).astype(np.int64)
        self.cell_size = (box.lengths + 2 * self.width) / self.n_cells
        self.origin = -self.width * np.ones(dim)
        self.cell_start = np.zeros(int(np.prod(self.n_cells)) + 1, np.int64)
        self.nbr_start = np.zeros(16, np.int64)
        self.nbr_rows = np.zeros(16, np.int32)
        self.cell_of = np.zeros(16, np.int64)
        self.cell_rows = np.zeros(16, np.int64)
        self.ghost_src = np.zeros(0, np.int64)
        self.ghost_shift = np.zeros((0, dim))
        self.ghost_iy = np.zeros(0, np.int64)

    # --- rebuild decision -------------------------------------------------
    def must_rebuild(self, state, step):
        """Verlet criterion in the frame of the imposed shear (exact, see max_peculiar_displacement2).

        A pair not in the list (|x_ij| >= rc + skin at the build) can come within rc
        only if 2 m (1 + |gdot| dt_b) + |gdot| (rc + skin) dt_b > skin, with m the
        largest displacement relative to the affine flow and dt_b the time since
        the build. Without shear this is the usual 2 max|dx| > skin.
        """
        if self.step_build is None:
            return True
        strain = self.box.shear_rate * (step - self.step_build) * self.box.dt
        m = math.sqrt(integrate.max_peculiar_displacement2(state.x, state.x_build, state.n_owned, strain,
                                                           0.5 * self.box.lengths[1]))
        return 2.0 * m * (1.0 + abs(strain)) + abs(strain) * self.width > self.skin

    # --- rebuild ----------------------------------------------------------
    def rebuild(self, state, step):
        box = self.box
        offset = box.offset(step)
        up, down = integrate.wrap_lees_edwards(state.x, state.v, state.v_pred, state.n_owned,
                                               box.lengths, offset, box.shear_velocity)
        self.crossings_up += up
        self.crossings_down += down
        self._sort_owned(state)
        self._build_ghosts(state, offset)
        self._build_list(state)
        n = state.n_owned
        state.x_build[:n] = state.x[:n]
        self.step_build = step
        self.n_builds += 1

    def _sort_owned(self, state):
        n = state.n_owned
        if len(self.cell_of) < n:
            self.cell_of = np.zeros(int(n * 1.5) + 16, np.int64)
        state.n_ghost = 0
        cells.cell_index(state.x, n, self.origin, self.cell_size, self.n_cells, self.cell_of)
        order = np.argsort(self.cell_of[:n], kind="stable")
        state.permute_owned(order)
        self.cell_of[:n] = self.cell_of[:n][order]  # the owned cells stay valid for _build_list

    def _build_ghosts(self, state, offset):
        """Images: y phase (with the LE shift), then x (and z) over owned and y images."""
        box = self.box
        L = box.lengths
        w = self.width
        n = state.n_owned
        x = state.x[:n]
        src = [np.arange(n)]
        shift = [np.zeros((n, box.dim))]
        iy = [np.zeros(n, np.int64)]
        # y phase: rows near the bottom go to the upper image, rows near the top to the lower
        for sign, mask in ((+1, x[:, 1] < w), (-1, x[:, 1] >= L[1] - w)):
            idx = np.nonzero(mask)[0]
            sh = np.zeros((len(idx), box.dim))
            sh[:, 1] = sign * L[1]
            xs = x[idx, 0] + sign * offset
            sh[:, 0] = sign * offset - np.floor(xs / L[0]) * L[0]
            src.append(idx)
            shift.append(sh)
            iy.append(np.full(len(idx), sign, np.int64))
        src = np.concatenate(src)
        shift = np.concatenate(shift)
        iy = np.concatenate(iy)
        # x phase, then z: periodic copies of everything so far (covers corners)
        for axis in [0] + ([2] if box.dim == 3 else []):
            pos = state.x[src, axis] + shift[:, axis]
            new_src, new_shift, new_iy = [src], [shift], [iy]
            for sign, mask in ((+1, pos < w), (-1, pos >= L[axis] - w)):
                idx = np.nonzero(mask)[0]
                sh = shift[idx].copy()
                sh[:, axis] += sign * L[axis]
                new_src.append(src[idx])
                new_shift.append(sh)
                new_iy.append(iy[idx])
            src = np.concatenate(new_src)
            shift = np.concatenate(new_shift)
            iy = np.concatenate(new_iy)
        self.ghost_src = np.ascontiguousarray(src[n:])
        self.ghost_shift = np.ascontiguousarray(shift[n:])
        self.ghost_iy = np.ascontiguousarray(iy[n:])
        ng = len(self.ghost_src)
        state.reserve(n + ng)
        state.n_ghost = ng
        state.gid[n:n + ng] = state.gid[self.ghost_src]
        self._refresh(state, 0.0)

    def update(self, state, step):
        """Refresh ghost rows (x, v_pred, rho_pred, Q) with the current image transform."""
        self._refresh(state, self.box.slide(step) - self.box.slide(self.step_build))

    def _refresh(self, state, slide):
        integrate.update_ghosts(state.x, state.v_pred, state.rho_pred, state.Q, state.n_owned,
                                state.n_ghost, self.ghost_src, self.ghost_shift, self.ghost_iy,
                                slide, self.box.shear_velocity)

    def refresh_density(self, state):
        """Copy rho_pred of owned rows to their ghosts (after a summation-density pass)."""
        n = state.n_owned
        state.rho_pred[n:n + state.n_ghost] = state.rho_pred[self.ghost_src]

    def _build_list(self, state):
        n = state.n_owned
        nt = state.n_total
        n_cells_total = len(self.cell_start) - 1
        if len(self.cell_of) < nt:  # keep the owned cells of _sort_owned
            grown = np.zeros(int(nt * 1.5) + 16, np.int64)
            grown[:n] = self.cell_of[:n]
            self.cell_of = grown
        if len(self.cell_rows) < nt:
            self.cell_rows = np.zeros(int(nt * 1.5) + 16, np.int64)
        if len(self.nbr_start) < n + 1:
            self.nbr_start = np.zeros(int(n * 1.5) + 16, np.int64)
        # owned cells come sorted from _sort_owned (their ranges are contiguous); ghosts are binned apart
        cells.cell_index(state.x[n:nt], nt - n, self.origin, self.cell_size, self.n_cells, self.cell_of[n:nt])
        counts = np.bincount(self.cell_of[:n], minlength=n_cells_total)
        self.owned_start = np.zeros(n_cells_total + 1, np.int64)
        np.cumsum(counts, out=self.owned_start[1:])
        ghost_cells = self.cell_of[n:nt]
        cells.bin_rows(ghost_cells, nt - n, n_cells_total, self.cell_start, self.cell_rows)
        ghost_rows = self.cell_rows[:nt - n] + n
        while True:
            k = cells.build_half_list_sorted(state.x, n, self.cell_of, self.owned_start, self.cell_start,
                                             ghost_rows, self.n_cells, self.width, self.nbr_start, self.nbr_rows)
            if k >= 0:
                break
            self.nbr_rows = np.zeros(int(-k * 1.2) + 16, np.int32)
        self.max_row_length = int(np.max(np.diff(self.nbr_start[:n + 1]))) if n else 0
