"""Slab decomposition with periodic and Lees-Edwards boundaries as ghost images (docs/physics.md#lees-edwards-boundaries-and-protocols).

Flow along x, gradient along y. The image above the box (y + Ly) is shifted
by +offset in x and moves with +gdot Ly; offset = (gdot Ly t) mod Lx is
computed from the integer step, never accumulated. Pair kernels then see
plain Euclidean neighbours.

Rank r of P owns the slab bounds[r] <= y < bounds[r+1] (docs/architecture.md#slabs-domainslabdomain).
At every neighbour-list rebuild:
  1. wrap: owned rows leaving the box through y = 0 or Ly get the LE remap
     (x -/+ offset, v_x -/+ gdot Ly), x and z are plainly periodic;
  2. migrate: rows outside the slab go to their owner (any distance);
  3. sort the owned rows by cell;
  4. halo, phase y: rows within w = rc + skin of the slab faces go to the
     rank above / below; messages that cross the global y wrap carry the LE
     image transform (shift and image index), applied by the receiver;
     phase x (and z): local periodic copies of the owned and phase-y rows;
  5. the Verlet list (half list, or in deterministic mode a full list sorted
     by particle id for the gather kernels).
Between rebuilds the halo is refreshed from the stored send lists with the
*current* slide. One rank is the same code with messages to itself, so one
rank and P ranks do the same arithmetic on every image.
"""
import math

import numpy as np

from .config import max_ranks
from .errors import ConfigError
from .kernels import cells, integrate
from .parallel.comm import SelfComm, float_as_ids, ids_as_float
from .solid_rows import SolidRows


def slab_bounds(Ly, P, width, per_row=None):
    """The y bounds of P slabs (P + 1 values, 0 ... Ly): Ly r / P, or with per_row (the particle count of
    each of the lattice's rows along y) on the rows' edges so that every slab holds about the same
    count, each at least `width` (the halo) thick. A pure function of its arguments: every rank places
    the same bounds. With walls and bodies the count per y is uneven (a cylinder's slab holds fewer
    fluid particles and more solid ones, the wall slabs the walls' rows)."""
    uniform = Ly * np.arange(P + 1) / P
    uniform[-1] = Ly
    if per_row is None or P == 1:
        return uniform
    ny = len(per_row)
    dy = Ly / ny
    least = int(math.ceil(width / dy * (1 - 1e-12)))  # rows per slab for the halo
    if P * least > ny:
        return uniform
    total = np.concatenate(([0], np.cumsum(per_row)))
    share = total[-1] * np.arange(P + 1) / P
    above = np.minimum(np.searchsorted(total, share), ny)  # the first edge at or past each share,
    below = np.maximum(above - 1, 0)  # or the one before it when that is nearer
    edges = np.where(share - total[below] < total[above] - share, below, above)
    edges[0], edges[-1] = 0, ny
    for k in range(1, P):  # at least `least` rows from the slab below, and room for the ones above
        edges[k] = min(max(edges[k], edges[k - 1] + least), ny - (P - k) * least)
    bounds = edges * dy
    bounds[-1] = Ly
    return bounds


class LeesEdwardsBox:
    """Box lengths and the Lees-Edwards image transform (pure arithmetic).

    shear: a constant shear rate gdot [1/lambda_H], or a protocols.ShearProtocol
    (time-dependent shear: cessation, oscillatory, step strain). The image
    displacement is Ly * strain(t) with t = step * dt, from closed forms, never
    accumulated, so restarts reproduce it bitwise.
    """

    def __init__(self, lengths, shear, dt):
        self.lengths = np.asarray(lengths, dtype=np.float64)
        self.dim = len(lengths)
        self.dt = float(dt)
        self.protocol = None if isinstance(shear, (int, float)) else shear
        self.shear_rate = float(shear) if self.protocol is None else float(self.protocol.shear_rate)

    def strain(self, step):
        """Imposed strain gamma(t) at integer step [1]."""
        if self.protocol is None:
            return self.shear_rate * (step * self.dt)
        return self.protocol.strain_at_step(step, self.dt)

    def shear_rate_at(self, step):
        """Imposed shear rate gdot(t) at integer step [1/lambda_H]."""
        if self.protocol is None:
            return self.shear_rate
        return self.protocol.shear_rate_at(step * self.dt)

    @property
    def shear_velocity(self):
        """Velocity jump gdot Ly between the box and its upper image at constant shear [v0]."""
        return self.shear_rate * self.lengths[1]

    def shear_velocity_at(self, step):
        """Velocity jump gdot(t) Ly of the upper image at integer step [v0]."""
        if self.protocol is None:
            return self.shear_velocity
        return self.shear_rate_at(step) * self.lengths[1]

    def slide(self, step):
        """Unwrapped image displacement Ly gamma(t) at integer step [L0]."""
        if self.protocol is None:
            return self.shear_velocity * (step * self.dt)
        return self.lengths[1] * self.strain(step)

    def offset(self, step):
        """Lees-Edwards x offset of the upper image, in [0, Lx) [L0]."""
        Lx = self.lengths[0]
        s = self.slide(step)
        return s - math.floor(s / Lx) * Lx


class SlabDomain(SolidRows):
    """Slabs along y over a ring of ranks: ownership, migration, halo, cell-ordered rows, Verlet list.

    comm: a parallel.comm communicator (SelfComm for one rank).
    deterministic: full lists sorted by particle id, for the gather kernels
      (results independent of the decomposition, bitwise).
    """

    def __init__(self, box: LeesEdwardsBox, cutoff, skin, comm=None, deterministic=False, walls=None):
        self.box = box
        # solid boundaries (models/walls.py), or None: then y is periodic (with the Lees-Edwards images)
        self.walls = walls
        self.comm = comm if comm is not None else SelfComm()
        self.deterministic = bool(deterministic)
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.width = self.cutoff + self.skin  # halo width and list radius
        P = self.comm.size
        r = self.comm.rank
        Ly = box.lengths[1]
        most = max_ranks(box.lengths, cutoff, skin)
        if P > most:
            raise ConfigError(
                f"{P} ranks give slabs of {Ly / P:.4g} L0, thinner than the halo width rc + skin = "
                f"{self.width:.4g}: use at most {most} ranks for this box and cutoff")
        self.bounds = slab_bounds(Ly, P, self.width, None if walls is None else walls.particles_per_row())
        self.y_lo = float(self.bounds[r])
        self.y_hi = float(self.bounds[r + 1])
        self.step_build = None
        self.n_builds = 0
        self.crossings_up = 0
        self.crossings_down = 0
        dim = box.dim
        w = self.width
        extent = box.lengths + 2 * w
        extent[1] = (self.y_hi - self.y_lo) + 2 * w
        self.origin = -w * np.ones(dim)
        self.origin[1] = self.y_lo - w
        self.n_cells = np.maximum(1, np.floor(extent / w)).astype(np.int64)
        self.cell_size = extent / self.n_cells
        self.cell_start = np.zeros(int(np.prod(self.n_cells)) + 1, np.int64)
        self.nbr_start = np.zeros(16, np.int64)
        self.nbr_rows = np.zeros(16, np.int32)
        self.nbr_split = np.zeros(16, np.int64)  # per owned row: first ghost entry (half lists)
        self.cell_of = np.zeros(16, np.int64)
        self.cell_rows = np.zeros(16, np.int64)
        self.max_row_length = 0
        # halo (phase y): send lists, and per received row its image shift and y image index
        self.send_up = np.zeros(0, np.int64)
        self.send_down = np.zeros(0, np.int64)
        self.n_from_below = 0
        self.n_halo = 0
        self.halo_shift = np.zeros((0, dim))
        self.halo_iy = np.zeros(0, np.int64)
        # periodic copies (phase x, z): source row and shift of each
        self.copy_src = np.zeros(0, np.int64)
        self.copy_shift = np.zeros((0, dim))
        self.ghost_iy = np.zeros(0, np.int64)  # y image index of every ghost row (tests, diagnostics)
        self._init_solid_rows(dim)

    # --- rebuild decision -------------------------------------------------
    def must_rebuild(self, state, step, pending=None):
        """Verlet criterion in the frame of the imposed shear (exact, see max_peculiar_displacement2).

        A pair not in the list (|x_ij| >= rc + skin at the build) can come within rc
        only if 2 m (1 + |gdot| dt_b) + |gdot| (rc + skin) dt_b > skin, with m the
        largest displacement relative to the affine flow and dt_b the time since
        the build. Without shear this is the usual 2 max|dx| > skin. A collective:
        m is the maximum over all ranks, so every rank takes the same decision.
        pending: the reduction posted a step ahead by start_next_criterion (the
        same value, bitwise), else it is computed and reduced here.
        """
        if pending is not None:  # completed in any case: every started reduction is waited for
            m2 = pending.wait()
        if self.step_build is None:
            return True
        strain = self.box.strain(step) - self.box.strain(self.step_build)
        if pending is None:
            m2 = self.comm.allreduce_max(integrate.max_peculiar_displacement2(
                state.x, state.x_build, state.n_owned, strain, 0.5 * self.box.lengths[1]))
        m = math.sqrt(m2)
        if self.walls is not None:  # a moving wall's particles move as much as the fastest one
            m = max(m, self.walls.max_displacement(step, self.step_build))
        return 2.0 * m * (1.0 + abs(strain)) + abs(strain) * self.width > self.skin

    def start_next_criterion(self, state, step, dt):
        """Post the reduction of the Verlet displacement the next first_half gives (at step + 1).

        Returns a pending max for must_rebuild(state, step + 1, pending); the
        positions must then change only by that first_half.
        """
        strain = self.box.strain(step + 1) - self.box.strain(self.step_build)
        m2 = integrate.next_peculiar_displacement2(state.x, state.v, state.acc, state.x_build, state.n_owned,
                                                   dt, strain, 0.5 * self.box.lengths[1])
        return self.comm.allreduce_max_start(m2)

    # --- rebuild ----------------------------------------------------------
    def rebuild(self, state, step):
        """Wrap, migrate, sort, halo and list at `step` (a collective)."""
        box = self.box
        offset = box.offset(step)
        if self.walls is not None:
            self._check_inside_walls(state, step)
        up, down = integrate.wrap_lees_edwards(state.x, state.v, state.v_pred, state.n_owned,
                                               box.lengths, offset, box.shear_velocity_at(step))
        self.crossings_up += up
        self.crossings_down += down
        self.migrate(state)
        self._sort_owned(state)
        self._build_halo(state, offset, step)
        self._build_list(state)
        n = state.n_owned
        state.x_build[:n] = state.x[:n]
        self.step_build = step
        self.n_builds += 1

    def owner_of(self, y):
        """Rank owning each y (positions inside [0, Ly); edges clamp)."""
        return np.clip(np.searchsorted(self.bounds, y, side="right") - 1, 0, self.comm.size - 1)

    def migrate(self, state, fields=None):
        """Send owned rows outside this slab to their owners (ghosts are dropped); fields default state.fields."""
        fields = state.fields if fields is None else fields
        if self.comm.size == 1:
            state.n_ghost = 0
            return
        n = state.n_owned
        owner = self.owner_of(state.x[:n, 1])
        leave = owner != self.comm.rank
        rows = np.nonzero(leave)[0]
        received = self.comm.route(state.pack_rows(rows, fields), owner[rows])
        state.remove_and_append(~leave, received, fields)

    def reconstruct(self, state, step_build, step):
        """Rebuild the halo and list exactly as they were built at step_build (restart; a collective).

        The rows hold the state at `step` and, in x_build, the positions of the
        build. Ownership, cell order, halo and list are made from x_build with the
        build's offset, without a wrap; then the ghosts are refreshed to `step`.
        On the rank count of the checkpoint (rows in their stored order) this is
        the very list of the interrupted run, so the continuation is bitwise; on
        another rank count, rows first move to the owners of their build positions.
        """
        state.x, state.x_build = state.x_build, state.x  # work on the build positions
        self.migrate(state, state.checkpoint_fields)
        self._sort_owned(state, state.checkpoint_fields)
        self._build_halo(state, self.box.offset(step_build), step_build)
        self._build_list(state)
        state.x, state.x_build = state.x_build, state.x
        self.step_build = step_build
        self.update(state, step)

    def _sort_owned(self, state, fields=None):
        n = state.n_owned
        if len(self.cell_of) < n:
            self.cell_of = np.zeros(int(n * 1.5) + 16, np.int64)
        state.n_ghost = 0
        cells.cell_index(state.x, n, self.origin, self.cell_size, self.n_cells, self.cell_of)
        order = np.argsort(self.cell_of[:n], kind="stable")
        state.permute_owned(order, fields)
        self.cell_of[:n] = self.cell_of[:n][order]  # the owned cells stay valid for _build_list

    def _data_columns(self, state):
        """Columns of the per-row data of a halo message: x, v_pred, rho_pred, aux."""
        return 2 * self.box.dim + 1 + state.aux_width

    def _halo_message(self, state, rows, sign, offset):
        """Build message for `rows`: [x, v_pred, rho_pred, aux | shift | image_y | gid]; sign = LE image crossed."""
        dim = self.box.dim
        L = self.box.lengths
        k = len(rows)
        c = self._data_columns(state)
        msg = np.empty((k, c + dim + 2))
        integrate.pack_halo(state.x, state.v_pred, state.rho_pred, state.aux, rows, msg)
        shift = msg[:, c:c + dim]
        shift[:] = 0.0
        if sign != 0:
            xs = state.x[rows, 0] + sign * offset
            shift[:, 0] = sign * offset - np.floor(xs / L[0]) * L[0]
            shift[:, 1] = sign * L[1]
        msg[:, c + dim] = sign
        msg[:, c + dim + 1] = ids_as_float(state.gid[rows])
        return msg

    def _build_halo(self, state, offset, step):
        """Phase y by messages (LE transform on the wrap), then local x (and z) copies."""
        box = self.box
        dim = box.dim
        L = box.lengths
        w = self.width
        n = state.n_owned
        walled = self.walls is not None and self.walls.channel  # no image across a wall
        self.send_up, self.send_down, self.n_from_below, self.halo_shift, self.halo_iy, halo_gid = \
            self._halo_rows(state, 0, n, offset, step, walled)
        self.n_halo = len(halo_gid)
        state.n_ghost = self.n_halo
        # x phase, then z: periodic copies of owned + halo rows (and of the x copies for z: corners)
        gid = [state.gid[:n], halo_gid]
        iy_all = [np.zeros(n, np.int64), self.halo_iy]
        body_all = [np.full(n, -1, np.int64), np.full(self.n_halo, -1, np.int64)]
        n_rows = n + self.n_halo
        if self.walls is not None:  # this rank's solid rows and its neighbours', then copied like every row
            n_rows = self._place_solids(state, n_rows, offset, step, gid, iy_all, body_all, walled)
        src_all, shift_all = [], []
        for axis in [0] + ([2] if dim == 3 else []):
            pos = state.x[:n_rows, axis]
            iy_rows = np.concatenate(iy_all)
            gid_rows = np.concatenate(gid)
            body_rows = np.concatenate(body_all)
            new_src, new_shift = [], []
            for sign, mask in ((+1, pos < w), (-1, pos >= L[axis] - w)):
                idx = np.nonzero(mask)[0]
                sh = np.zeros((len(idx), dim))
                sh[:, axis] = sign * L[axis]
                new_src.append(idx)
                new_shift.append(sh)
            src = np.concatenate(new_src)
            sh = np.concatenate(new_shift)
            state.reserve(n_rows + len(src))
            integrate.copy_images(state.x, state.v_pred, state.rho_pred, state.aux, n_rows, src, sh)
            src_all.append(src)
            shift_all.append(sh)
            gid.append(gid_rows[src])
            iy_all.append(iy_rows[src])
            body_all.append(body_rows[src])
            n_rows += len(src)
        self.copy_src = np.ascontiguousarray(np.concatenate(src_all))
        self.copy_shift = np.ascontiguousarray(np.concatenate(shift_all))
        state.n_ghost = n_rows - n
        state.gid[n:n_rows] = np.concatenate(gid)[n:]
        self.ghost_iy = np.concatenate(iy_all)[n:]
        self.ghost_body = np.concatenate(body_all)[n:]

    def _halo_rows(self, state, first, n_rows, offset, step, walled):
        """Phase y for rows [first, first + n_rows): those within the halo width of a slab face go to the
        neighbour slab (none across a wall: walled = True keeps the top from sending up and the bottom
        down; a message that crosses the global y wrap carries the LE image transform), and the rows
        received are written from row first + n_rows with theirs (a collective). Returns the send lists
        up and down, the number received from below, and per received row its shift, y image index, id."""
        comm, w, dim = self.comm, self.width, self.box.dim
        y = state.x[first:first + n_rows, 1]
        top, bottom = comm.rank == comm.size - 1, comm.rank == 0
        none = np.zeros(0, np.int64)
        send_up = np.ascontiguousarray(first + np.nonzero(y >= self.y_hi - w)[0] if not (walled and top) else none)
        send_down = np.ascontiguousarray(first + np.nonzero(y < self.y_lo + w)[0] if not (walled and bottom) else none)
        # going up through the top the image lands below the box (sign -1), and vice versa
        from_below, from_above = comm.exchange(self._halo_message(state, send_up, -1 if top else 0, offset),
                                               self._halo_message(state, send_down, +1 if bottom else 0, offset),
                                               kind="halo")
        received = np.vstack([from_below, from_above])
        c = self._data_columns(state)
        shift = np.ascontiguousarray(received[:, c:c + dim])
        iy = np.ascontiguousarray(received[:, c + dim]).astype(np.int64)
        start = first + n_rows
        state.reserve(start + received.shape[0])
        integrate.unpack_halo(np.ascontiguousarray(received[:, :c]), state.x, state.v_pred, state.rho_pred,
                              state.aux, start, shift, iy, 0.0, self.box.shear_velocity_at(step))
        return send_up, send_down, from_below.shape[0], shift, iy, float_as_ids(received[:, c + dim + 1])

    def _post_rows(self, state, send_up, send_down, n_from_below, n_received):
        """Post the exchange of the rows send_up, send_down's x, v_pred, rho_pred, aux (a collective)."""
        ncol = self._data_columns(state)
        msg_up = np.empty((len(send_up), ncol))
        msg_down = np.empty((len(send_down), ncol))
        integrate.pack_halo(state.x, state.v_pred, state.rho_pred, state.aux, send_up, msg_up)
        integrate.pack_halo(state.x, state.v_pred, state.rho_pred, state.aux, send_down, msg_down)
        return self.comm.exchange_start(msg_up, msg_down, (n_from_below, n_received - n_from_below), kind="halo")

    @staticmethod
    def _receive_rows(state, received, start, shift, iy, n_from_below, slide, shear_velocity):
        """Write the rows received from below, then from above, from row `start` with their image transform."""
        from_below, from_above = received
        nb = n_from_below
        integrate.unpack_halo(from_below, state.x, state.v_pred, state.rho_pred, state.aux, start, shift[:nb],
                              iy[:nb], slide, shear_velocity)
        integrate.unpack_halo(from_above, state.x, state.v_pred, state.rho_pred, state.aux, start + nb, shift[nb:],
                              iy[nb:], slide, shear_velocity)

    def update(self, state, step):
        """Refresh the ghost rows (x, v_pred, rho_pred, aux) with the current image transform (a collective)."""
        self.update_finish(state, self.update_start(state), step)

    def update_start(self, state):
        """Post the halo refresh of the owned rows' current x, v_pred, rho_pred, aux (a collective).

        The ghost rows are written only by update_finish: between the two calls
        the owned rows may be read but not changed, the ghosts neither read nor changed.
        """
        return self._post_rows(state, self.send_up, self.send_down, self.n_from_below, self.n_halo)

    def update_finish(self, state, pending, step):
        """Receive the halo posted by update_start and write every ghost row for `step`."""
        slide = self.box.slide(step) - self.box.slide(self.step_build)
        shear_velocity = self.box.shear_velocity_at(step)
        n = state.n_owned
        self._receive_rows(state, pending.wait(), n, self.halo_shift, self.halo_iy, self.n_from_below, slide,
                           shear_velocity)
        self._move_solids(state, step)
        self.copy_images(state)

    def copy_images(self, state):
        """The periodic copies from their source rows (x, v_pred, rho_pred, aux), in creation order (a z copy
        may copy an x copy); also after the solid rows got their extrapolated fields."""
        integrate.copy_images(state.x, state.v_pred, state.rho_pred, state.aux, self.solid_rows_all(state)[1],
                              self.copy_src, self.copy_shift)

    def refresh_density(self, state):
        """Copy rho_pred of owned rows to their ghosts (after a summation-density pass; a collective)."""
        n = state.n_owned
        up = state.rho_pred[self.send_up].reshape(-1, 1)
        down = state.rho_pred[self.send_down].reshape(-1, 1)
        nb = self.n_from_below
        from_below, from_above = self.comm.exchange_start(up, down, (nb, self.n_halo - nb), kind="halo").wait()
        self.comm.complete_sends()  # a blocking refresh: nothing to overlap with
        state.rho_pred[n:n + nb] = from_below[:, 0]
        state.rho_pred[n + nb:n + self.n_halo] = from_above[:, 0]
        # the periodic copies in creation order (a z copy may copy an x copy); x, v, Q come out unchanged
        self.copy_images(state)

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
        if not self.deterministic and len(self.nbr_split) < n:
            self.nbr_split = np.zeros(int(n * 1.5) + 16, np.int64)
        while True:
            args = (state.x, n, self.cell_of, self.owned_start, self.cell_start, ghost_rows, self.n_cells,
                    self.width, self.nbr_start, self.nbr_rows)
            # the half list also writes each row's first ghost entry: the overlapped step's split
            k = (cells.build_full_list_sorted(*args) if self.deterministic else
                 cells.build_half_list_sorted(*args, self.nbr_split))
            if k >= 0:
                break
            self.nbr_rows = np.zeros(-k, np.int32)  # -k: an upper bound (its untouched pages cost no memory)
        widest = max(np.max(np.diff(self.owned_start), initial=0), np.max(np.diff(self.cell_start), initial=0))
        room = int(k * 1.2) + 3 * int(widest) + 16  # an append writes up to a run of 3 cells' candidates ahead
        if len(self.nbr_rows) > 1.5 * room:  # trimmed after a grown list: ~1.2 entries of memory per entry
            self.nbr_rows = self.nbr_rows[:room].copy()
        if self.deterministic:
            cells.sort_rows_by_gid(self.nbr_start, self.nbr_rows, state.gid, n)
        self.max_row_length = int(np.max(np.diff(self.nbr_start[:n + 1]))) if n else 0
        if self.walls is not None:
            self._build_solid_list(state)

