"""The rate evaluation of a step: the pair passes over the neighbour list of one rank.

Rates.evaluate(step) gives acc, drho/dt, grad v (and dE/dt, dN^d/dt) of the owned rows at the current
positions and predicted fields, in this order: the summation density (sph.density = 'summation') and
its halo refresh; the box-mean stress (sph.subtract_mean_stress, a collective); Pi/rho^2 of every row
(Eq. 60); the pair pass (kernels/pairs.py: the 2D half list in packed rows in two parts, owned and
ghost entries, so that a halo refresh can travel meanwhile; the 3D or full-model half list; the
gather loops in deterministic mode); the body forces; the conformation Laplacian (D_c > 0).
The pair virials ride in the pass of an observed step (virials_at).
"""
from __future__ import annotations

import numpy as np

from .errors import RuntimeGuardError
from .kernels import integrate, pairs
from .kernels.sph import KERNEL_IDS, kernel_norm
from .parallel.comm import reproducible_sums


class Rates:
    """Pair passes of one configuration on the ranks' slabs (state, domain, models given)."""

    def __init__(self, d, cfg, state, domain, models, comm):
        self.d, self.state, self.domain, self.models, self.comm = d, state, domain, models, comm
        self.dim = d.dim
        self.deterministic = bool(cfg["run"]["deterministic"])
        self.evolve_rho = cfg["sph"]["density"] == "continuity"
        self._continuity = True if self.evolve_rho else None  # pair_pass_2d's flag (None: drho/dt not summed)
        # polymer stress (C4) and osmotic pressure (C3) in the momentum equation; 0 and 0 leave the
        # dumbbells passive (polymer.stress_feedback = false: advected by the flow, no force on it)
        feedback = cfg['polymer']['stress_feedback']
        self.C4_momentum = d.C4 if feedback else 0.0
        self.C3_momentum = d.C3 if feedback else 0.0
        self.kernel_id = KERNEL_IDS[cfg['sph']['kernel']]
        self.cw = kernel_norm(cfg['sph']['kernel'], d.dim, d.cutoff)
        self.full_model = models.extended_aux  # the pair loops with the energy and number terms
        self.shifting = cfg["sph"]["shifting"]
        # sph.subtract_mean_stress: the box mean of Pi is taken out of the momentum equation;
        # <rho> and <tau> of the last rate evaluation, and the stress kernel's constants from them
        self.subtract_mean_stress = bool(cfg["sph"]["subtract_mean_stress"])
        self._rho_mean = 0.0
        self._tau_mean = np.zeros(d.dim * d.dim)
        self._pressure_const = self.C3_momentum - d.pressure_offset
        # polymer.conformation_diffusivity: lap(c) of the owned rows at the last rate evaluation
        self.conformation_diffusivity = d.conformation_diffusivity
        # the independent components of the symmetric c (aux columns) and their packed rows
        # (the polymer's diffused tensor starts at aux column `laplacian_offset`: 0 where tau is c itself)
        self._conf_offset = models.polymer.laplacian_offset
        self._conf_columns = np.array([self._conf_offset + a * d.dim + b for a in range(d.dim)
                                       for b in range(a, d.dim)], np.int64)
        self.conformation_laplacian = np.zeros((0, len(self._conf_columns)))
        # the 2D half-list pass in packed rows (paper's model and smooth preset); else _pair_pass
        self.packed_2d = d.dim == 2 and not self.deterministic and not self.full_model
        # lap(c) rides in the packed 2D pass (the same x, rho_pred and aux, bitwise the separate pass);
        # the other passes are followed by a Laplacian pass of their own
        diffusion = self.conformation_diffusivity > 0.0
        # the Laplacian leaves the solid neighbours out (a weight 0 on their terms), so no conformation
        # diffuses through a wall: with their extrapolated c in it the walls fed 11 % of the fluid's polymer
        # stretch next to a cylinder (Oldroyd-B drag +13 % at Wi = 0.47, measured)
        self.no_wall_flux = diffusion and domain.walls is not None
        self._solid_rows = (None, None)  # (list build, the solid rows of the state, their copies too)
        self._lap_weight = (None, None)  # (list build, per row 1 (fluid) or 0 (solid)) of the fused pass
        self.fused_laplacian = diffusion and self.packed_2d
        self.separate_laplacian = diffusion and not self.packed_2d
        self._density = (None if self.evolve_rho else
                         pairs.compute_density_sum_gather if self.deterministic else pairs.compute_density_sum)
        # the pass of this configuration, and the box-mean stress before it (the full model refuses it)
        self._pass = (self._rates_full if self.full_model else self._rates_2d if self.packed_2d
                      else self._rates_half_list)
        self._mean_stress = self._update_mean_stress if self.subtract_mean_stress else None
        # the 2D summation density keeps each row's entries within rc (pairs.compute_density_sum), and the
        # packed pass of the same evaluation reads them instead of the whole list (the same pairs, order)
        self.near_list = self.packed_2d and self._density is pairs.compute_density_sum
        self._near_rows = np.zeros(0, np.uint32)
        self._near_mid = np.zeros(0, np.int64)
        self._near_end = np.zeros(0, np.int64)
        self.virials = np.zeros((2, d.dim, d.dim))  # conservative and friction pair virials of virials_step
        # walls: the solid rows' fields from the fluid before every pass; g at the walls (the hydrostatic
        # term of their pressure) from the body forces
        self.walls = domain.walls
        self._wall_gravity = (None, None)  # (list build, g at the own solid rows): it depends on y only
        self.virials_step = None  # the step whose rate evaluation left its virials in self.virials

    def column_sums(self, values, n):
        """Column sums of values[:n] over all ranks (a collective): exact and decomposition-independent in
        deterministic mode, a float allreduce otherwise."""
        if self.deterministic:
            return reproducible_sums(self.comm, values, n)
        local = np.empty(values.shape[1])
        integrate.column_sums(values, n, values.shape[1], local)
        return self.comm.allreduce_sum(local)

    def fill_aux(self):
        """aux of the owned rows (what their ghosts carry): the models' stress, temperature, number."""
        self.models.fill_aux(self.state, self.state.scratch, self.column_sums)

    def evaluate(self, step, halo=None, observed=False):
        """acc, drho/dt, grad v (and dE/dt, dN^d/dt) of the owned rows at the current state.

        halo: a ghost refresh posted by domain.update_start (the overlapped step), received by the 2D
        pass between its owned and ghost parts; None when the ghosts are current.
        observed: also sum the pair virials into self.virials (not with particle shifting: it moves
        the particles after the rates, and the virials are taken after it).
        """
        st = self.state
        near = None
        if self._density is not None:  # summation density at the new positions, then the ghosts' rho
            near = self.summation_density()
        if self.walls is not None:
            self.fill_solids()
        observed = observed and self.shifting == 0.0
        virials = self.virials if observed else None
        if self._mean_stress is not None:
            self._mean_stress(step)
        self._pass(step, halo, virials, near)
        self.virials_step = step if observed else None
        for force in self.models.forcing:
            force.add_acceleration(st, st.n_owned)
        if self.separate_laplacian:
            self.laplacian()

    def summation_density(self):
        """rho (= rho_pred) of the owned rows by the summation density at the current positions, then the
        ghosts' rho; returns the rows' entries within rc (near_list: (rows, mid, end), the `near` of
        _rates_2d, valid until x or the list changes), else None."""
        st, d, dom = self.state, self.d, self.domain
        n = st.n_owned
        near = None
        if self.near_list:
            if self._near_rows.shape[0] < dom.nbr_rows.shape[0]:  # grows with the list
                self._near_rows = np.zeros(dom.nbr_rows.shape[0], np.uint32)
            if self._near_mid.shape[0] < n:
                self._near_mid = np.zeros(st.capacity, np.int64)
                self._near_end = np.zeros(st.capacity, np.int64)
            near = (self._near_rows, self._near_mid, self._near_end)
        self._density(st.x, n, dom.nbr_start, dom.nbr_rows, d.cutoff, self.cw, self.kernel_id, d.mass, st.rho,
                      *(near or ()))
        st.rho_pred[:n] = st.rho[:n]
        dom.refresh_density(st)
        return near

    def fill_solids(self):
        """v_pred, rho_pred and the stress columns of aux of this rank's solid rows, extrapolated from the
        current fluid rows (pairs.extrapolate_solid_rows), then of their copies in the neighbour slabs and
        the periodic copies (a collective)."""
        st, d, dom = self.state, self.d, self.domain
        first, end = dom.solid_range(st)
        if self._wall_gravity[0] != dom.n_builds:  # g(y) at each solid row: the forcing's acceleration there
            gravity = np.zeros((end - first, self.dim))
            for force in self.models.forcing:
                force.acceleration_at(st.x[first:end], gravity)
            self._wall_gravity = (dom.n_builds, gravity)
        pairs.extrapolate_solid_rows(st.x, st.v_pred, st.rho_pred, st.aux, first, end, dom.solid_start,
                                     dom.solid_rows, dom.solid_velocity[:dom.n_solid], dom.solid_surface,
                                     self._wall_gravity[1], d.cutoff, self.cw, self.kernel_id, d.mass, 1.0 / d.C5,
                                     d.rho0, st.aux_width, self.walls.half_spacing,
                                     d.dim ** 2 if d.non_isothermal else -1, dom.solid_temperature)
        dom.refresh_solids(st)

    def wall_forces(self, stress_rho2=None, friction=True):
        """(forces (n_bodies, D) [M L T^-2], torques (n_bodies,) [M L^2 T^-2]) of the fluid on each body at the
        last rate evaluation (2D: per unit depth; a collective). The force on a solid particle is the sum
        of the gather pair terms (the step's) with its fluid neighbours (the list of the extrapolation),
        f_sf = -f_fs bitwise; a body's force is the sum over its particles, and its torque is the z component
        of sum_s (x_s - c) x F_s about the cylinder's axis c (NaN for a plane wall: a periodic plane has no
        lever arm). The sums are column_sums: exact and decomposition-independent in deterministic mode.
        stress_rho2 (rows, D, D) in place of the state's Pi/rho^2, friction False: the parts of the force
        (the cylinder tool's split into pressure, friction and polymer)."""
        st, d, dom = self.state, self.d, self.domain
        first, end = dom.solid_range(st)
        n_solid, B, D = end - first, self.walls.n_bodies, self.dim
        # the own solid rows first, then every row of the state: the gather's rows are [0, n_solid)
        shift = np.int32(n_solid)
        x = np.concatenate((st.x[first:end], st.x[:st.n_total]))
        v = np.concatenate((st.v_pred[first:end], st.v_pred[:st.n_total]))
        rho = np.concatenate((st.rho_pred[first:end], st.rho_pred[:st.n_total]))
        S = st.stress_rho2 if stress_rho2 is None else stress_rho2
        stress = np.concatenate((S[first:end], S[:st.n_total]))
        rows = dom.solid_rows[:dom.solid_start[n_solid]] + shift
        acc = np.zeros((n_solid, D))
        visc_a, visc_ab = (d.visc_a, d.visc_ab) if friction else (0.0, 0.0)
        pairs.compute_rates_gather(x, v, rho, stress, n_solid, dom.solid_start[:n_solid + 1], rows, d.cutoff,
                                   self.cw, self.kernel_id, d.mass, visc_a, visc_ab, acc, np.zeros(n_solid),
                                   np.zeros((n_solid, D, D)))
        force = d.mass * acc
        body = dom.ghost_body[first - st.n_owned:end - st.n_owned]
        lever = st.x[first:end, :2] - self.walls.axis[body]
        lever[:, 0] -= np.round(lever[:, 0] / self.walls.lengths[0]) * self.walls.lengths[0]  # periodic along x
        per_row = np.zeros((n_solid, B, D + 1))
        per_row[np.arange(n_solid), body, :D] = force
        per_row[np.arange(n_solid), body, D] = lever[:, 0] * force[:, 1] - lever[:, 1] * force[:, 0]
        totals = self.column_sums(per_row.reshape(n_solid, B * (D + 1)), n_solid).reshape(B, D + 1)
        torques = np.where(self.walls.has_axis, totals[:, D], np.nan)
        return totals[:, :D], torques

    def laplacian(self):
        """lap(c) of the owned rows from the current positions, densities and ghost conformations (aux)."""
        st, d, dom = self.state, self.d, self.domain
        rows = st.scratch("laplacian_rows", (st.capacity, self.dim + 1 + len(self._conf_columns)))
        pairs.pack_laplacian_rows(st.x, st.rho_pred, st.aux, self._conf_columns, st.n_total, rows)
        if self.no_wall_flux:
            rows[self.solid_rows(), self.dim] = 0.0
        args = (st.n_owned, dom.nbr_start, dom.nbr_rows, d.cutoff, self.cw, self.kernel_id, d.mass,
                self._laplacian_out())
        if self.deterministic:
            pairs.compute_field_laplacian_gather(rows, self.dim, *args)
        elif self.dim == 2:
            pairs.compute_field_laplacian_2d3(rows, *args)
        else:
            pairs.compute_field_laplacian(rows, self.dim, *args)

    def solid_rows(self):
        """The rows of the state that are solid particles or their copies (valid until the next list build)."""
        dom = self.domain
        if self._solid_rows[0] != dom.n_builds:
            self._solid_rows = (dom.n_builds, np.nonzero(dom.row_body(self.state) >= 0)[0])
        return self._solid_rows[1]

    def laplacian_weight(self):
        """Per row of the state the factor of its terms in the conformation Laplacian: 0 for solid rows (no
        flux through a wall) when there are walls, else None (all 1)."""
        if not self.no_wall_flux:
            return None
        if self._lap_weight[0] != self.domain.n_builds:
            weight = np.ones(self.state.n_total)
            weight[self.solid_rows()] = 0.0
            self._lap_weight = (self.domain.n_builds, weight)
        return self._lap_weight[1]

    def _laplacian_out(self):
        """conformation_laplacian with a row for every row of the state: grown with it, keeping its values
        (the next step's conformation update reads them)."""
        lap, capacity = self.conformation_laplacian, self.state.capacity
        if lap.shape[0] < capacity:
            grown = np.zeros((capacity, lap.shape[1]))
            grown[:lap.shape[0]] = lap
            self.conformation_laplacian = lap = grown
        return lap

    def stress(self):
        """Pi/rho^2 of every row (owned and ghost) from rho_pred and aux; full model: also theta, nhat, chem."""
        st, d = self.state, self.d
        nt = st.n_total
        if not self.full_model:
            self._stress_isothermal(0, nt)
            return None
        theta = st.scratch("theta_rows", (nt,))
        nhat = st.scratch("nhat_rows", (nt,))
        chem = st.scratch("chem_rows", (nt,))
        pairs.compute_stress_rho2_full(st.rho_pred, st.aux, nt, d.C5, d.ideal_pressure, d.pressure_offset,
                                       self.C3_momentum, self.C4_momentum, d.particle_number_density,
                                       st.stress_rho2, theta, nhat, chem)
        return theta, nhat, chem

    def _stress_isothermal(self, lo, hi):
        """Pi/rho^2 (Eq. 60) of rows [lo, hi) from rho_pred and aux (isothermal model)."""
        st, d = self.state, self.d
        pairs.compute_stress_rho2(st.rho_pred[lo:], st.aux[lo:], hi - lo, d.C5, self._pressure_const,
                                  self.C4_momentum, self._tau_mean, st.stress_rho2[lo:])

    def _update_mean_stress(self, step):
        """<rho> and <tau> over all particles (a collective; deterministic mode: bitwise the same on any
        decomposition).

        With these, Pi_i - <Pi> + p_b 1 = [c_s^2 (rho_i - <rho>) + p_b] 1 - C4 (tau_i - <tau>): the osmotic C3
        and any pressure offset drop out; p_b = sph.background_pressure (0 unless set) stays.
        """
        st, d = self.state, self.d
        n, D2 = st.n_owned, self.dim * self.dim
        if self.deterministic:  # bitwise the same on any decomposition (integer limbs; 8 % of a 4e4 2D step)
            cols = st.scratch("mean_stress_columns", (n, 1 + D2))
            cols[:n, 0] = st.rho_pred[:n]
            cols[:n, 1:] = st.aux[:n, :D2]
            try:
                mean = self.column_sums(cols, n) / d.n_particles
            except ValueError as err:  # raised on every rank alike
                raise RuntimeGuardError(f"mean stress at step {step} (t = {step * d.dt:.4g}): {err} of density "
                                        f"or polymer stress: the SPH solution has broken down; reduce run.dt "
                                        f"(now {d.dt:.4g}) or the shear rate") from None
        else:  # a float sum: the same to round-off (the run's NaN guard catches a broken state)
            local = np.empty(1 + D2)
            local[0] = st.rho_pred[:n].sum()
            integrate.column_sums(st.aux, n, D2, local[1:])  # = st.aux[:n, :D2].sum(axis=0), bitwise
            mean = self.comm.allreduce_sum(local) / d.n_particles
        self._rho_mean = mean[0]
        self._tau_mean[:] = mean[1:]
        self._pressure_const = -d.C5 * mean[0] + d.background_pressure  # (sph.background_pressure kept)

    def left_out_stress(self):
        """The box-mean stress <Pi> - p_b 1 that the momentum equation left out (sph.subtract_mean_stress; p_b
        = sph.background_pressure, which it keeps), else 0."""
        if not self.subtract_mean_stress:
            return 0.0
        d, D = self.d, self.dim
        return ((d.C5 * self._rho_mean + self.C3_momentum - d.pressure_offset - d.background_pressure) * np.eye(D)
                - self.C4_momentum * self._tau_mean.reshape(D, D))

    def _rates_full(self, step, halo, virials=None, near=None):
        st, d = self.state, self.d
        theta, nhat, chem = self.stress()
        self._pair_pass(st.acc, st.drhodt, st.gradv, virials, theta, nhat, chem,
                        st.dEdt if d.non_isothermal else None, st.dNddt if d.diffusion else None)

    def _rates_half_list(self, step, halo=None, virials=None, near=None):
        """The isothermal rates by compute_rates_3d (3D half list) or the gather loop (deterministic mode)."""
        assert halo is None, "only the 2D half-list pass receives the halo between its parts"
        self.stress()
        st = self.state
        self._pair_pass(st.acc, st.drhodt, st.gradv, virials)

    def _pair_pass(self, acc, drhodt, gradv, virials, theta=None, nhat=None, chem=None, dEdt=None, dNdt=None):
        """The rate loop of this configuration over the current list and rate inputs, into the given outputs
        (None: not computed), except the 2D isothermal half-list pass (_rates_2d): deterministic mode the
        gather loop, else the half list, any D with the full model, D = 3 for the isothermal one."""
        st, d, dom = self.state, self.d, self.domain
        args = (st.x, st.v_pred, st.rho_pred, st.stress_rho2, st.n_owned, dom.nbr_start, dom.nbr_rows, d.cutoff,
                self.cw, self.kernel_id, d.mass, d.visc_a, d.visc_ab, acc, drhodt, gradv, virials)
        if self.deterministic:
            pairs.compute_rates_gather(*args, theta, nhat, chem, d.conductivity, d.diffusivity, dEdt, dNdt)
        elif self.full_model:
            pairs.compute_rates(*args, theta, nhat, chem, d.conductivity, d.diffusivity, dEdt, dNdt)
        else:
            pairs.compute_rates_3d(*args)

    def _rates_2d(self, step, halo, virials=None, near=None):
        """The 2D rates of the paper's model: one pass over every row's entries, or, while a halo refresh is
        in flight, two: the owned entries, then (halo in) the ghost entries.

        halo: a refresh posted by domain.update_start, received between the parts, or None when the
        ghosts are current (then one pass: each row's second part costs its set-up again, and the rows
        next to a wall or a slab edge are many). Either way the sums are bitwise those of one pass
        (pairs.pair_pass_2d), except the virials, which each part adds to the totals row by row: with
        virials the pass keeps its two parts, so that the time series is the same to the last bit.
        near: the rows' entries within rc at the current x (summation_density), read in place of the list,
        or None.
        """
        st, d = self.state, self.d
        n, nt = st.n_owned, st.n_total
        rows_in = self._packed_rows()[0]
        # conformation diffusion: lap(c) from the same x, rho_pred and aux, in the same pass (bitwise)
        field, lap = ((st.aux[:, self._conf_offset:] if self._conf_offset else st.aux, self._laplacian_out())
                      if self.fused_laplacian else (None, None))
        if halo is None and virials is None:  # one pass; the last pass finishes each row (acc, drho/dt, grad v)
            self._stress_isothermal(0, nt)
            pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, 0, nt, rows_in, field)
            self._pass_2d("whole", virials, lap, near, finish=True)
            return
        self._stress_isothermal(0, n)
        pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, 0, n, rows_in, field)
        self._pass_2d("owned", virials, lap, near, finish=True)  # the rows without ghost entries
        if halo is not None:
            self.domain.update_finish(st, halo, step)
        nt = st.n_total
        self._stress_isothermal(n, nt)
        pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, n, nt, rows_in, field)
        self._pass_2d("ghosts", virials, lap, near, finish=True)

    def _packed_rows(self):
        """The scratch of the 2D pass (pack_rows_2d's rows; the Newton's-third-law sums O and a row's own
        sums S), one row per row of the state; wider with the fused Laplacian (its field, 1/rho, sums)."""
        st, wide = self.state, self.fused_laplacian
        return (st.scratch("rows_in_2d", (st.capacity, 12 if wide else 9)),
                st.scratch("rows_out_2d", (st.capacity, 11 if wide else 8)),
                st.scratch("rows_self_2d", (st.capacity, 8)))

    def _pass_2d(self, part, virials, lap=None, near=None, finish=False):
        """pair_pass_2d over every row's entries of `part`: "owned" (the sums start from zero), "ghosts" (they
        continue) or "whole" (from zero); of the list, or of near = (rows, mid, end), the entries within rc
        (summation_density). finish (both parts of a split, or a pass over whole rows): the pass also writes
        acc, drho/dt and grad v, each row as its entries end (pairs.finish_row_2d)."""
        st, d, dom = self.state, self.d, self.domain
        n = st.n_owned
        if near is None:
            entries, split, stop = dom.nbr_rows, dom.nbr_split, dom.nbr_start[1:]
        else:
            entries, split, stop = near
        begin = split[:n] if part == "ghosts" else dom.nbr_start[:n]
        end = split[:n] if part == "owned" else stop[:n]
        pairs.pair_pass_2d(*self._packed_rows(), entries, begin, end, n, part == "ghosts",
                           d.cutoff, self.cw, self.kernel_id, d.mass, d.visc_a, d.visc_ab, dom.max_row_length,
                           virials, lap, self._continuity, self.laplacian_weight() if lap is not None else None,
                           *((st.acc, st.drhodt, st.gradv) if finish else (None, None, None)),
                           stop[:n] if part == "owned" else None)

    def pair_virials(self):
        """The pair virials of the current list and rate inputs (x, v_pred, rho_pred and Pi/rho^2 of the last
        rate evaluation), by the pass the step runs (so the same sums as a step that summed them); the
        integrator's acc, drhodt, gradv are left alone."""
        st = self.state
        n, D = st.n_owned, self.dim
        virials = self.virials
        if self.packed_2d:
            pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, 0, st.n_total, self._packed_rows()[0])
            self._pass_2d("owned", virials)  # in the two parts of an observed step's pass (_rates_2d)
            self._pass_2d("ghosts", virials)
        else:
            self._pair_pass(st.scratch("acc_obs", (n, D)), st.scratch("drhodt_obs", (n,)),
                            st.scratch("gradv_obs", (n, D, D)), virials)
        return virials

    def shift(self):
        """Particle shifting (sph.shifting > 0): nudge owned rows away from crowded places."""
        st, d, dom = self.state, self.d, self.domain
        n = st.n_owned
        grad_c = st.scratch("concentration_gradient", (st.capacity, self.dim))
        kernel = (pairs.compute_concentration_gradient_gather if self.deterministic
                  else pairs.compute_concentration_gradient)
        kernel(st.x, st.rho_pred, n, dom.nbr_start, dom.nbr_rows, d.cutoff, self.cw, self.kernel_id, d.mass, grad_c)
        integrate.shift_particles(st.x, st.v, st.gradv, grad_c, n, self.shifting, d.cutoff)
