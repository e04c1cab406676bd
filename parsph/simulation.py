"""Simulation: wires state, boundaries, kernels, integrator and output.

Time integration (one rate evaluation per step; Eqs. 56-60, docs/physics.md#time-integration):
  1. v <- v + dt/2 a^n;  x <- x + dt v;  rho <- rho + dt/2 drho^n        (kick-drift)
     the pair terms of the new step read the predicted v + dt/2 a^n and
     rho + dt/2 drho^n (velocity-Verlet with a DPD-style predictor, because
     the friction and continuity terms depend on v);
  2. Q <- Strang(Q; grad v^n): advection dt/2, exact OU step dt, advection dt/2,
     deviates keyed by (seed, step, gid) -- the exact OU step has no
     Euler-Maruyama variance bias (docs/validation.md#dumbbells);
  3. ghosts refreshed, or the list rebuilt when the displacement relative to the
     imposed shear could have brought a new pair within rc (domain.must_rebuild);
  4. rates a, drho, grad v at the new positions;  v <- v + dt/2 a;  rho <- rho + dt/2 drho.
Forces are pairwise antisymmetric, so total momentum is conserved to round-off
in a periodic box whatever dt.

Parallel runs: every rank runs this same driver on its slab (domain.SlabDomain);
observables are reduced over ranks; rank 0 writes the time series and logs.
With run.deterministic the pair sums run over full lists in particle-id order
(gather kernels), so the state does not depend on the number of ranks.
"""
import math
import time
from pathlib import Path

import numpy as np

from . import config as config_mod
from .domain import LeesEdwardsBox, SlabDomain
from .errors import ConfigError, RuntimeGuardError
from .initial import make_initial
from .kernels import conformation, dumbbells, forces, integrate, pairs
from .kernels.sph import KERNEL_IDS, kernel_norm
from .parallel.comm import make_comm, reproducible_sums
from .state import ParticleState

MODEL_SUMS = ("internal_energy", "temperature", "entropy", "dumbbell_number", "fene_acts")  # observables' order
# a weakly compressible solvent stays within a few % of rho0 (|drho/rho| ~ Mach^2): a density outside
# [1/DENSITY_GUARD, DENSITY_GUARD] rho0 means the SPH solution has broken down, finite or not
DENSITY_GUARD = 5.0


class Simulation:
    """One simulation on the ranks of `comm`.

    comm: an mpi4py communicator, a parallel.comm object, or None (COMM_WORLD when
      launched by mpiexec with > 1 rank, else one rank without MPI).
    initial: optional (gid, x, v, Q, rho) of all particles instead of the lattice start
      (every rank passes the same arrays; each keeps its slab's rows).
    restart: a checkpoint file to continue from (check_compatible says what may differ).
    out_dir: the run folder (a path; or an io.runfolder.RunFolder already held, as the CLI
      does before any work); run() holds it for its duration (io/runfolder.py).
    overwrite: a new run may delete the parsph files of an earlier run in out_dir (else refused).
    new_timeseries: a restart starts a new timeseries.h5 at the checkpoint step (the old one, if
      any, is renamed, not deleted) instead of continuing it.
    """

    def __init__(self, cfg: dict, out_dir=None, log=print, comm=None, initial=None, restart=None,
                 overwrite=False, new_timeseries=False):
        self.cfg = cfg
        self.d = config_mod.resolve(cfg)
        self.comm = make_comm(comm)
        self.rank = self.comm.rank
        self.log = log if self.rank == 0 else (lambda *a, **k: None)
        d = self.d
        self.dim = d.dim
        self.dt = d.dt
        self.seed = np.uint64(cfg["run"]["seed"])
        self.evolve_rho = cfg["sph"]["density"] == "continuity"
        # polymer stress (C4) and osmotic pressure (C3) in the momentum equation; 0 and 0 leave the
        # dumbbells passive (polymer.stress_feedback = false: advected by the flow, no force on it)
        feedback = cfg['polymer']['stress_feedback']
        self.C4_momentum = d.C4 if feedback else 0.0
        self.C3_momentum = d.C3 if feedback else 0.0
        self.kernel_id = KERNEL_IDS[cfg['sph']['kernel']]
        self.cw = kernel_norm(cfg['sph']['kernel'], d.dim, d.cutoff)
        self.K = d.dumbbells_per_particle
        # the paper's model (isothermal, Hookean, one Q per particle): tau = Q Q straight into aux
        self._hookean_single = (d.spring_id == dumbbells.HOOKEAN and self.K == 1 and not d.non_isothermal
                                and not d.conformation)
        # polymer.representation = 'conformation': c_i = <Q Q> carries the stress, Q are passive tracers
        self.conformation = d.conformation
        # full model: energy equation and/or dumbbell diffusion (flags of the pairs.py loops)
        self.full_model = d.non_isothermal or d.diffusion
        self.spring_term = bool(cfg["polymer"]["diffusion_spring_term"]) and d.diffusion
        self.fene_counts = np.zeros(2, np.int64)  # [explicit predictor reached Q0, sample updates] (this rank)
        self.body_force_id = forces.BODY_FORCE_IDS[cfg["body_force"]["kind"]]
        self.body_force = cfg["body_force"]["magnitude"]
        self.protocol = config_mod.shear_protocol(cfg)
        self.shifting = cfg["sph"]["shifting"]
        # sph.subtract_mean_stress: the box mean of Pi is taken out of the momentum equation;
        # <rho> and <tau> of the last rate evaluation, and the stress kernel's constants from them
        self.subtract_mean_stress = bool(cfg["sph"]["subtract_mean_stress"])
        self._rho_mean = 0.0
        self._tau_mean = np.zeros(d.dim * d.dim)
        self._pressure_const = self.C3_momentum - d.pressure_offset
        self._grad_c = np.zeros((0, d.dim))
        # polymer.conformation_diffusivity: lap(c) of the owned rows at the last rate evaluation
        self.conformation_diffusivity = d.conformation_diffusivity
        # the independent components of the symmetric c (aux columns) and their packed rows
        self._conf_columns = np.array([a * d.dim + b for a in range(d.dim) for b in range(a, d.dim)], np.int64)
        self._lap_conf = np.zeros((0, len(self._conf_columns)))
        self._lap_rows = np.zeros((0, d.dim + 1 + len(self._conf_columns)))
        self._rows_in = np.empty((0, 8))   # packed-row scratch of the 2D rate kernel
        self._rows_out = np.empty((0, 8))
        self._rows_self = np.empty((0, 8))
        self.deterministic = bool(cfg["run"]["deterministic"])
        steady = self.protocol.kind == "steady"
        self.box = LeesEdwardsBox(d.lengths, d.shear_rate if steady else self.protocol, d.dt)
        self.domain = SlabDomain(self.box, d.cutoff, d.skin, self.comm, self.deterministic)
        # the overlapped step (2D paper model, half lists, continuity density): the halo refresh and
        # the next rebuild decision travel while the owned pairs are summed; bitwise the same result
        self.overlap = (d.dim == 2 and not self.deterministic and not self.full_model and self.evolve_rho)
        D2 = d.dim * d.dim
        self.state = ParticleState(d.dim, capacity=int(d.n_particles / self.comm.size * 1.6) + 16,
                                   dumbbells_per_particle=self.K, aux_width=D2 + 3 if self.full_model else D2,
                                   energy=d.non_isothermal, dumbbell_number=d.diffusion,
                                   conformation=d.conformation)
        self._scratch = {}
        self.step = 0
        from .io.runfolder import RunFolder
        self.folder = out_dir if isinstance(out_dir, RunFolder) else None
        self.out_dir = (out_dir.path if self.folder else Path(out_dir)) if out_dir else None
        self.overwrite = overwrite
        self.new_timeseries = new_timeseries
        self.restart_path = Path(restart) if restart is not None else None
        self.timeseries_position = (0, None)  # rows of timeseries.h5 on disk, step of the last (for checkpoints)
        self._started = False
        self._t_wall0 = time.monotonic()
        self.run_id = None
        self.restart_attrs = None
        if restart is not None:
            self._load_checkpoint(Path(restart))
        else:
            init = make_initial(d, cfg) if initial is None else initial
            if not isinstance(init, dict):
                init = dict(zip(("gid", "x", "v", "Q", "rho"), init))
            mine = self.domain.owner_of(np.asarray(init["x"])[:, 1]) == self.rank
            n_all = len(init["gid"])
            theta = np.broadcast_to(np.asarray(init.get("temperature", d.initial_temperature), float), (n_all,))
            Nd = np.broadcast_to(np.asarray(init.get("dumbbell_number", 1.0), float), (n_all,))
            Q = np.asarray(init["Q"]).reshape(n_all, self.K, d.dim)
            if d.spring_id == dumbbells.FENE and np.any(np.einsum("ika,ika->ik", Q, Q) >= d.Q0sq):
                raise ConfigError(f"initial dumbbells reach the FENE limit |Q| >= Q0 = {math.sqrt(d.Q0sq):.4g} L0: "
                                  f"give initial Q inside the ball (or raise polymer.fene_b)")
            self.state.set_owned(init["gid"][mine], init["x"][mine], init["v"][mine], Q[mine], init["rho"][mine],
                                 E=d.mass * d.c_v * theta[mine], Nd=Nd[mine])
            if d.conformation:  # equilibrium c = C2^2 1 (or a given initial "conformation", or zero like Q)
                conf = init.get("conformation")
                if conf is None:
                    zero = cfg["polymer"]["initial_Q"] == "zero"
                    conf = np.broadcast_to((0.0 if zero else d.conformation_equilibrium) * np.eye(d.dim),
                                           (n_all, d.dim, d.dim))
                self.state.conf[:self.state.n_owned] = np.asarray(conf)[mine]
            self._fill_aux()

    # ------------------------------------------------------------------ core
    @property
    def time(self):
        return self.step * self.dt

    def _neighbours(self):
        st, dom = self.state, self.domain
        if dom.must_rebuild(st, self.step):
            dom.rebuild(st, self.step)
        else:
            dom.update(st, self.step)

    def _buffer(self, name, shape):
        """Scratch array of at least shape[0] rows, grown with the state (not reallocated every step)."""
        buf = self._scratch.get(name)
        if buf is None or buf.shape[0] < shape[0]:
            buf = np.zeros((max(shape[0], self.state.capacity),) + tuple(shape[1:]))
            self._scratch[name] = buf
        return buf

    def temperature(self, rows=None):
        """T/T0 of owned rows: E/(m c_v) in the non-isothermal model, 1 otherwise."""
        st, d = self.state, self.d
        n = st.n_owned if rows is None else rows
        if not d.non_isothermal:
            return self._ones(n)
        return st.E[:n] / (d.mass * d.c_v)

    def _ones(self, n):
        """n ones (T/T0 of the isothermal model, N^d without diffusion), read-only, not allocated per step."""
        ones = self._scratch.get("ones")
        if ones is None or ones.shape[0] < n:
            ones = np.ones(max(n, self.state.capacity))
            self._scratch["ones"] = ones
        return ones[:n]

    def dumbbell_number(self):
        """N_i^d/N0 of owned rows: evolved with polymer diffusion, 1 otherwise."""
        st = self.state
        return st.Nd[:st.n_owned] if self.d.diffusion else self._ones(st.n_owned)

    def _fill_aux(self):
        """aux of the owned rows from their Q, E_pred and N^d_pred: what the ghosts of these rows carry."""
        st, d = self.state, self.d
        n = st.n_owned
        D = self.dim
        D2 = D * D
        if self.conformation:  # isothermal Hookean: tau = c
            conformation.conformation_stress(st.conf, n, d.constitutive_id, d.constitutive_parameter, st.aux)
            return
        if self._hookean_single and not self.full_model:
            integrate.outer_into(st.Q, n, st.aux)  # tau = Q Q (the paper's model, no scratch)
            return
        tau = self._buffer("tau", (n, D, D))
        phi = self._buffer("phi", (n,))
        theta = st.E_pred[:n] / (d.mass * d.c_v) if d.non_isothermal else self._ones(n)
        dumbbells.polymer_tensor(st.Q, n, d.spring_id, d.Q0sq, d.C2, theta, tau, phi)
        st.aux[:n, :D2] = tau[:n].reshape(n, D2)
        if self.full_model:
            st.aux[:n, D2] = theta
            st.aux[:n, D2 + 1] = st.Nd_pred[:n] if d.diffusion else 1.0
            st.aux[:n, D2 + 2] = phi[:n] if self.spring_term else 0.0

    # The run loop's hook: virials_at(step) is True when the time series observes `step`; the rate
    # evaluation of that step then also sums the pair virials, and observables() reads them instead
    # of a second pass (without the hook it makes that pass: the same loop, the same sums).
    virials_at = None
    _virials_step = None  # the step whose rate evaluation left its virials in _virials_buffer()

    def _rates(self, halo=None):
        """acc, drho/dt, grad v (and dE/dt, dN^d/dt) of the owned rows at the current state.

        halo: a ghost refresh posted by domain.update_start (the overlapped step, Simulation.overlap),
        received by the 2D pass between its owned and ghost parts; None when the ghosts are current.
        The pair virials too when virials_at(step) says the step is observed (not with particle
        shifting: it moves the particles after the rates, and the virials are taken after it).
        """
        st, d, dom = self.state, self.d, self.domain
        if not self.evolve_rho:
            density = pairs.compute_density_sum_gather if self.deterministic else pairs.compute_density_sum
            density(st.x, st.n_owned, dom.nbr_start, dom.nbr_rows, d.cutoff, self.cw, self.kernel_id, d.mass, st.rho)
            st.rho_pred[:st.n_owned] = st.rho[:st.n_owned]
            dom.refresh_density(st)
        observed = self.virials_at is not None and self.shifting == 0.0 and self.virials_at(self.step)
        virials = self._virials_buffer() if observed else None
        if self.full_model:
            self._rates_full(virials)
        else:
            self._rates_isothermal(halo, virials)
        self._virials_step = self.step if observed else None
        if self.body_force_id:
            forces.add_body_force(st.x, st.acc, st.n_owned, self.body_force_id, self.body_force, d.lengths[1])
        if self.conformation_diffusivity > 0.0 and (self.full_model or self.dim != 2 or self.deterministic):
            self._conformation_laplacian()  # else _rates_2d summed it with the rates

    def _virials_buffer(self):
        """(2, D, D): the conservative and friction pair virials of the last pass that summed them."""
        vir = self._scratch.get("virials")
        if vir is None:
            vir = self._scratch["virials"] = np.zeros((2, self.dim, self.dim))
        return vir

    def _conformation_laplacian(self):
        """lap(c) of the owned rows from the current positions, densities and ghost conformations (aux)."""
        st, d, dom = self.state, self.d, self.domain
        if self._lap_conf.shape[0] < st.capacity:
            self._lap_conf = np.zeros((st.capacity, self._lap_conf.shape[1]))
        if self._lap_rows.shape[0] < st.capacity:  # (_grow_rows_2d grows _lap_conf alone)
            self._lap_rows = np.zeros((st.capacity, self._lap_rows.shape[1]))
        pairs.pack_laplacian_rows(st.x, st.rho_pred, st.aux, self._conf_columns, st.n_total, self._lap_rows)
        args = (st.n_owned, dom.nbr_start, dom.nbr_rows, d.cutoff, self.cw, self.kernel_id, d.mass, self._lap_conf)
        if self.deterministic:
            pairs.compute_field_laplacian_gather(self._lap_rows, self.dim, *args)
        elif self.dim == 2:
            pairs.compute_field_laplacian_2d3(self._lap_rows, *args)
        else:
            pairs.compute_field_laplacian(self._lap_rows, self.dim, *args)

    def _stress(self):
        """Pi/rho^2 of every row (owned and ghost) from rho_pred and aux; full model: also theta, nhat, chem."""
        st, d = self.state, self.d
        nt = st.n_total
        if not self.full_model:
            self._stress_isothermal(0, nt)
            return None
        theta = self._buffer("theta_rows", (nt,))
        nhat = self._buffer("nhat_rows", (nt,))
        chem = self._buffer("chem_rows", (nt,))
        pairs.compute_stress_rho2_full(st.rho_pred, st.aux, nt, d.C5, d.ideal_pressure, d.pressure_offset,
                                       self.C3_momentum, self.C4_momentum, d.particle_number_density,
                                       st.stress_rho2, theta, nhat, chem)
        return theta, nhat, chem

    def _stress_isothermal(self, lo, hi):
        """Pi/rho^2 (Eq. 60) of rows [lo, hi) from rho_pred and aux (isothermal model)."""
        st, d = self.state, self.d
        pairs.compute_stress_rho2(st.rho_pred[lo:], st.aux[lo:], hi - lo, d.C5, self._pressure_const,
                                  self.C4_momentum, self._tau_mean, st.stress_rho2[lo:])

    def _update_mean_stress(self):
        """<rho> and <tau> over all particles (a collective; deterministic mode: bitwise the same on any
        decomposition).

        With these, Pi_i - <Pi> = c_s^2 (rho_i - <rho>) 1 - C4 (tau_i - <tau>): the osmotic C3 and
        any pressure offset drop out.
        """
        st, d = self.state, self.d
        n, D2 = st.n_owned, self.dim * self.dim
        if self.deterministic:  # bitwise the same on any decomposition (integer limbs; 8 % of a 4e4 2D step)
            cols = self._buffer("mean_stress_columns", (n, 1 + D2))
            cols[:n, 0] = st.rho_pred[:n]
            cols[:n, 1:] = st.aux[:n, :D2]
            try:
                mean = reproducible_sums(self.comm, cols, n) / d.n_particles
            except ValueError as err:  # raised on every rank alike
                raise RuntimeGuardError(f"mean stress at step {self.step} (t = {self.time:.4g}): {err} of density "
                                        f"or polymer stress: the SPH solution has broken down; reduce run.dt "
                                        f"(now {self.dt:.4g}) or the shear rate") from None
        else:  # a float sum: the same to round-off (the run's NaN guard catches a broken state)
            local = np.empty(1 + D2)
            local[0] = st.rho_pred[:n].sum()
            integrate.column_sums(st.aux, n, D2, local[1:])  # = st.aux[:n, :D2].sum(axis=0), bitwise
            mean = self.comm.allreduce_sum(local) / d.n_particles
        self._rho_mean = mean[0]
        self._tau_mean[:] = mean[1:]
        self._pressure_const = -d.C5 * mean[0]

    def _left_out_stress(self):
        """The box-mean stress <Pi> that the momentum equation left out (sph.subtract_mean_stress), else 0."""
        if not self.subtract_mean_stress:
            return 0.0
        d, D = self.d, self.dim
        return ((d.C5 * self._rho_mean + self.C3_momentum - d.pressure_offset) * np.eye(D)
                - self.C4_momentum * self._tau_mean.reshape(D, D))

    def _rates_full(self, virials=None):
        st, d = self.state, self.d
        theta, nhat, chem = self._stress()
        self._pair_pass(st.acc, st.drhodt, st.gradv, virials, theta, nhat, chem,
                        st.dEdt if d.non_isothermal else None, st.dNddt if d.diffusion else None)

    def _rates_isothermal(self, halo=None, virials=None):
        if self.subtract_mean_stress:
            self._update_mean_stress()
        if self.dim == 2 and not self.deterministic:
            self._rates_2d(halo, virials)
            return
        assert halo is None, "only the 2D half-list pass receives the halo between its parts"
        self._stress()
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

    def _rates_2d(self, halo, virials=None):
        """The 2D rates of the paper's model in two parts: owned entries, then (halo in) ghost entries.

        halo: a refresh posted by domain.update_start, received between the parts,
        or None when the ghosts are current. Either way the sums are bitwise those
        of one pass (pairs.pair_pass_2d).
        """
        st, d = self.state, self.d
        n = st.n_owned
        self._grow_rows_2d()
        # conformation diffusion: lap(c) from the same x, rho_pred and aux, in the same pass (bitwise)
        field, lap = (st.aux, self._lap_conf) if self.conformation_diffusivity > 0.0 else (None, None)
        self._stress_isothermal(0, n)
        pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, 0, n, self._rows_in, field)
        self._pass_2d(False, virials, lap)
        if halo is not None:
            self.domain.update_finish(st, halo, self.step)
        nt = st.n_total
        self._stress_isothermal(n, nt)
        pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, n, nt, self._rows_in, field)
        self._pass_2d(True, virials, lap)
        pairs.finish_rates_2d(self._rows_out, self._rows_self, st.rho_pred, d.mass, n, st.acc, st.drhodt,
                              st.gradv)

    def _grow_rows_2d(self):
        st = self.state
        if self._rows_in.shape[0] < st.capacity:  # grows with the state, not at every rebuild
            self._rows_in = np.empty((st.capacity, 11 if self.conformation_diffusivity > 0.0 else 8))
            lap = np.zeros((st.capacity, self._lap_conf.shape[1]))
            lap[:self._lap_conf.shape[0]] = self._lap_conf  # the next step still reads lap(c)
            self._lap_conf = lap
            self._rows_out = np.empty((st.capacity, 8))
            self._rows_self = np.empty((st.capacity, 8))

    def _pass_2d(self, ghosts, virials, lap=None):
        """pair_pass_2d over the owned entries of every row (ghosts False: the sums start from zero), or over
        its ghost entries (True: they continue)."""
        st, d, dom = self.state, self.d, self.domain
        n = st.n_owned
        start, split = dom.nbr_start, dom.nbr_split
        begin, end = (split[:n], start[1:n + 1]) if ghosts else (start[:n], split[:n])
        pairs.pair_pass_2d(self._rows_in, self._rows_out, self._rows_self, dom.nbr_rows, begin, end, n, ghosts,
                           d.cutoff, self.cw, self.kernel_id, d.mass, d.visc_a, d.visc_ab, dom.max_row_length,
                           virials, lap)

    def _pair_virials(self):
        """The pair virials of the current list and rate inputs (x, v_pred, rho_pred and Pi/rho^2 of the last
        rate evaluation), by the pass the step runs (so the same sums as a step that summed them); the
        integrator's acc, drhodt, gradv are left alone."""
        st = self.state
        n, D = st.n_owned, self.dim
        virials = self._virials_buffer()
        if self.dim == 2 and not self.deterministic and not self.full_model:
            self._grow_rows_2d()
            pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, 0, st.n_total, self._rows_in)
            self._pass_2d(False, virials)
            self._pass_2d(True, virials)
        else:
            self._pair_pass(self._buffer("acc_obs", (n, D)), self._buffer("drhodt_obs", (n,)),
                            self._buffer("gradv_obs", (n, D, D)), virials)
        return virials

    def _shift(self):
        """Particle shifting (sph.shifting > 0): nudge owned rows away from crowded places."""
        st, d, dom = self.state, self.d, self.domain
        n = st.n_owned
        if self._grad_c.shape[0] < n:
            self._grad_c = np.zeros((st.capacity, self.dim))
        grad_c = (pairs.compute_concentration_gradient_gather if self.deterministic
                  else pairs.compute_concentration_gradient)
        grad_c(st.x, st.rho_pred, n, dom.nbr_start, dom.nbr_rows, d.cutoff, self.cw, self.kernel_id, d.mass,
               self._grad_c)
        integrate.shift_particles(st.x, st.v, st.gradv, self._grad_c, n, self.shifting, d.cutoff)

    def start(self):
        """Neighbour list and rates of the initial state (a^0, drho^0, grad v^0)."""
        if self._started:
            return
        self._fill_aux()  # the owned rows' Q, E, N^d may have been set after construction
        self._neighbours()
        self._rates()
        self._started = True

    def advance(self, n_steps):
        """Take n_steps steps without output (the hot loop: numba calls only)."""
        self.start()
        st, d, dom = self.state, self.d, self.domain
        step_strain = self.protocol.kind == "step"
        pending_criterion = None  # the rebuild decision's reduction, posted a step ahead
        for k in range(n_steps):
            n = st.n_owned
            integrate.first_half(st.x, st.v, st.v_pred, st.rho, st.rho_pred, st.acc, st.drhodt, n,
                                 self.dt, self.evolve_rho)
            if d.non_isothermal:
                integrate.first_half_scalar(st.E, st.E_pred, st.dEdt, n, self.dt)
            if d.diffusion:
                integrate.first_half_scalar(st.Nd, st.Nd_pred, st.dNddt, n, self.dt)
            # K = 1 Hookean at T0 is bitwise the paper's update (tests/test_dumbbells.py)
            dumbbells.update_dumbbells_k(st.Q, st.gradv, st.gid, self.temperature(), n, self.dt, d.C2,
                                         d.spring_id, d.Q0sq, self.seed, np.uint64(self.step), self.fene_counts)
            if self.conformation:
                if self.conformation_diffusivity > 0.0:  # explicit Euler with lap(c^n), before the update of c^n
                    dumbbells.add_symmetric_rows(st.conf, self._lap_conf, n, self.dt * self.conformation_diffusivity)
                conformation.update_conformation(st.conf, st.gradv, self.temperature(), n, self.dt, d.C2,
                                                 d.constitutive_id, d.constitutive_parameter)
            if step_strain:
                jump = self.protocol.strain_jump(self.step, self.step + 1, self.dt)
                if jump != 0.0:  # impulsive affine deformation of particles and dumbbells
                    integrate.strain_particles(st.x, st.Q, n, jump, 0.5 * d.lengths[1])
                    if self.conformation:  # c <- F c F^T, F = 1 + jump e_x e_y
                        F = np.eye(self.dim)
                        F[0, 1] = jump
                        st.conf[:n] = np.einsum("ab,ibc,dc->iad", F, st.conf[:n], F)
            self.step += 1
            self._fill_aux()
            if dom.must_rebuild(st, self.step, pending_criterion):
                dom.rebuild(st, self.step)
                halo = None
            elif self.overlap:
                halo = dom.update_start(st)
            else:
                dom.update(st, self.step)
                halo = None
            self._rates(halo)
            n = st.n_owned  # n changes on migration
            integrate.second_half(st.v, st.rho, st.acc, st.drhodt, n, self.dt, self.evolve_rho)
            if d.non_isothermal:
                integrate.second_half_scalar(st.E, st.dEdt, n, self.dt)
            if d.diffusion:
                integrate.second_half_scalar(st.Nd, st.dNddt, n, self.dt)
            if self.shifting > 0.0:
                self._shift()
            # the next decision can be reduced now when only first_half moves the particles before it
            # (not across a call: the caller may change the state; not with step strain: it jumps x)
            pending_criterion = (dom.start_next_criterion(st, self.step, self.dt)
                                 if self.overlap and k + 1 < n_steps and not step_strain else None)
        self.comm.complete_sends()

    # ------------------------------------------------------------ observables
    def observables(self):
        """One time-series row: local partial sums reduced over all ranks (a collective)."""
        self.start()  # the virials read the list and the rates of the current state
        st, d = self.state, self.d
        n = st.n_owned
        D = self.dim
        gdot_now = self.box.shear_rate_at(self.step)
        s = integrate.local_sums(st.x, st.v, st.Q, d.mass, n, gdot_now, 0.5 * d.lengths[1], st.gradv)
        if self.conformation:  # QQ_mean and Q2_mean are those of the conformation tensors, not the tracers
            conf_sum = st.conf[:n].sum(axis=0)
            s[:D * D] = conf_sum.ravel()
            s[D * D] = np.trace(conf_sum)
        s = np.concatenate([s, self._model_sums()])
        # pair virials of the last rate evaluation: summed by it when the step is observed (virials_at),
        # else now, by the same pass on the same inputs
        vir = self._virials_buffer() if self._virials_step == self.step else self._pair_virials()
        total = self.comm.allreduce_sum(np.concatenate([s, vir[0].ravel(), vir[1].ravel(), [n]]))
        s = total[:len(s)]
        n_model = len(MODEL_SUMS) + D * D
        model = dict(zip(MODEL_SUMS, s[len(s) - n_model:]))
        stress_sum = s[len(s) - D * D:].reshape(D, D)
        vir_c = total[len(s):len(s) + D * D].reshape(D, D)
        vir_v = total[len(s) + D * D:len(s) + 2 * D * D].reshape(D, D)
        n_global = int(round(total[-1]))
        rho = st.rho[:n]
        rho_min = self.comm.allreduce_min(float(rho.min()) if n else math.inf)
        rho_max = self.comm.allreduce_max(float(rho.max()) if n else -math.inf)
        N = d.n_particles
        D2 = D * D
        QQ = s[:D2].reshape(D, D) / N
        momentum = s[D2 + 2:D2 + 2 + D].copy()
        grad_mean = s[D2 + 2 + D:2 * D2 + 2 + D].reshape(D, D) / N
        kin = s[2 * D2 + 2 + D:3 * D2 + 2 + D].reshape(D, D)  # sum m u u
        V = d.volume
        internal = model["internal_energy"]
        return {
            "step": self.step, "time": self.time, "strain": self.box.strain(self.step),
            "shear_rate": gdot_now, "le_offset": self.box.offset(self.step),
            "polymer_stress": stress_sum / N, "QQ_mean": QQ, "Q2_mean": s[D2] / N,
            "temperature_mean": model["temperature"] / N, "internal_energy": internal,
            "total_energy": s[D2 + 1] + internal, "entropy": model["entropy"] if d.non_isothermal else math.nan,
            "dumbbell_number": model["dumbbell_number"], "fene_scheme_acts": model["fene_acts"],
            "shear_rate_sph": grad_mean[1, 0],
            "kinetic_energy": s[D2 + 1], "kinetic_energy_peculiar": 0.5 * np.trace(kin),
            "momentum": momentum,
            # the conservative virial of the forces, plus the box-mean stress that the momentum
            # equation left out (sph.subtract_mean_stress; 0 otherwise): the stress of the whole fluid
            "pressure_kinetic": kin / V, "pressure_conservative": vir_c / V + self._left_out_stress(),
            "pressure_friction": vir_v / V,
            "density_min": rho_min, "density_max": rho_max,
            "n_particles": n_global, "wall_seconds": time.monotonic() - self._t_wall0,
        }

    def _model_sums(self):
        """This rank's sums of MODEL_SUMS, then sum_i of the particle's polymer pressure tensor (D*D):
        C3 theta nhat 1 - C4 nhat tau (Eq. 50 with Eq. 16's osmotic part; nhat = 1, theta = 1 in the
        paper's isothermal model, where this is C3 1 - C4 <Q Q>)."""
        st, d = self.state, self.d
        n = st.n_owned
        D = self.dim
        D2 = D * D
        theta = self.temperature()
        phi = self._buffer("phi_obs", (n,))
        if self.conformation:  # the law's tau (c, or f c for FENE-P), as the momentum equation reads it
            flat = self._buffer("tau_obs_flat", (n, D2))
            conformation.conformation_stress(st.conf, n, d.constitutive_id, d.constitutive_parameter, flat)
            tau = flat[:n].reshape(n, D, D)
        else:
            tau = self._buffer("tau_obs", (n, D, D))
            dumbbells.polymer_tensor(st.Q, n, d.spring_id, d.Q0sq, d.C2, theta, tau, phi)
        Nd = self.dumbbell_number()
        nhat = Nd * st.rho[:n] if d.particle_number_density else self._ones(n)
        stress = (-d.C4 * np.einsum("i,iab->ab", nhat, tau[:n]) + d.C3 * np.sum(theta * nhat) * np.eye(D))
        entropy = 0.0
        if d.non_isothermal and n:
            # ideal solvent S^s = m c_v ln T - m R ln rho (R T0 = c_s^2) and the dumbbells' part of Eq. 44
            # with the mixing term kB N (1 - ln n) consistent with Eq. 46: units m_s v0^2 / T0
            entropy = float(d.mass * np.sum(d.c_v * np.log(theta) - d.C5 * np.log(st.rho[:n])
                                            + d.C3 * Nd * (1.0 - np.log(nhat) - phi[:n])))
        vals = {"internal_energy": float(np.sum(st.E[:n])) if d.non_isothermal else 0.0,
                "temperature": float(np.sum(theta)), "entropy": entropy,
                "dumbbell_number": float(np.sum(Nd)), "fene_acts": float(self.fene_counts[0])}
        return np.concatenate([[vals[k] for k in MODEL_SUMS], stress.reshape(D2)])

    # --------------------------------------------------------------- guards
    def check_state(self):
        """Global particle count and finite fields (collectives); RuntimeGuardError on every rank."""
        st = self.state
        n = st.n_owned
        problems = []
        for name in [f for f in ("x", "v", "Q", "rho", "E", "Nd") if f in st.fields]:
            arr = getattr(st, name)[:n]
            if not np.all(np.isfinite(arr)):
                bad = np.nonzero(~np.isfinite(arr.reshape(n, -1)).all(axis=1))[0][:5]
                problems.append(f"non-finite {name} at step {self.step} (t = {self.time:.4g}) on rank {self.rank} "
                                f"for particle ids {st.gid[bad].tolist()}: the time step may be too large "
                                f"(run.dt = {self.dt:.4g})")
        rho = st.rho[:n]
        wild = np.nonzero(np.isfinite(rho) & ((rho > DENSITY_GUARD) | (rho < 1.0 / DENSITY_GUARD)))[0]
        if len(wild):
            bad = wild[:5]
            problems.append(f"density outside [{1 / DENSITY_GUARD:g}, {DENSITY_GUARD:g}] rho0 at step {self.step} "
                            f"(t = {self.time:.4g}) on rank {self.rank} for particle ids {st.gid[bad].tolist()} "
                            f"(rho {np.round(rho[bad], 4).tolist()}): the SPH solution has broken down; reduce "
                            f"run.dt (now {self.dt:.4g}) or the shear rate, or raise fluid.c_s")
        # physical ranges of the full model: no silent clipping, the run stops and says where
        for name, arr, what in (("temperature", self.temperature() if self.d.non_isothermal else None, "T <= 0"),
                                ("dumbbell_number", st.Nd[:n] if self.d.diffusion else None, "N^d <= 0")):
            if arr is not None and np.any(arr <= 0):
                bad = np.nonzero(arr <= 0)[0][:5]
                hint = (" (polymer.diffusion_spring_term makes N^d stiff with few dumbbells per particle: "
                        "use polymer.dumbbells_per_particle >= 8 or switch the term off)"
                        if name == "dumbbell_number" and self.spring_term else "")
                problems.append(f"{what} at step {self.step} on rank {self.rank} for particle ids "
                                f"{st.gid[bad].tolist()} ({name} {arr[bad].tolist()}): reduce run.dt, or the "
                                f"conductivity/diffusivity (their stability limits are printed at start){hint}")
        n_global = self.comm.sum_int(n)
        if n_global != self.d.n_particles:
            problems += self._lost_particles_report(n_global)
        gathered = self.comm.gather(problems)
        message = "; ".join(p for ps in gathered for p in ps) if self.rank == 0 else None
        message = self.comm.bcast(message)
        if message:
            self.failure = message
            raise RuntimeGuardError(message)
        # where every owned particle was at this (good) check: a later loss can name the last place
        self._last_seen = (st.gid[:n].copy(), st.x[:n].copy(), self.step)

    def _lost_particles_report(self, n_global):
        """This rank's part of 'lost particles: expected N, found M' (collective): the headline
        on rank 0, and from every rank the duplicated ids it holds and where it last saw the
        missing ones (at the previous check)."""
        N = self.d.n_particles
        st = self.state
        gids = st.gid[:st.n_owned]
        counts = np.bincount(gids[(gids >= 0) & (gids < N)], minlength=N).astype(np.float64)
        counts = self.comm.allreduce_sum(counts)
        missing = np.nonzero(counts == 0)[0][:10]
        out = []
        if self.rank == 0:
            out.append(f"lost particles: expected {N}, found {n_global} at step {self.step}; "
                       f"missing ids {missing.tolist()}")
        for g in np.nonzero(counts > 1)[0][:10]:
            for k in np.nonzero(gids == g)[0][:1]:
                out.append(f"id {g} duplicated, at {st.x[k].round(6).tolist()} on rank {self.rank}")
        seen = getattr(self, "_last_seen", None)
        if seen is not None:
            for g in missing:
                for k in np.nonzero(seen[0] == g)[0][:1]:
                    out.append(f"id {g} was last at {seen[1][k].round(6).tolist()} on rank {self.rank} "
                               f"(step {seen[2]})")
        return out

    def _all_finite(self):
        st = self.state
        n = st.n_owned
        ok = all(np.all(np.isfinite(getattr(st, f)[:n])) for f in st.checkpoint_fields if f != "gid")
        return not self.comm.any(not ok)

    # ---------------------------------------------------------------- files
    def snapshot_arrays(self):
        """Owned rows with positions wrapped into the box (Lees-Edwards remap applied), as a dict of SNAPSHOT fields."""
        st, d = self.state, self.d
        n = st.n_owned
        x = st.x[:n].copy()
        v = st.v[:n].copy()
        vp = v.copy()
        integrate.wrap_lees_edwards(x, v, vp, n, self.box.lengths, self.box.offset(self.step),
                                    self.box.shear_velocity_at(self.step))
        Q = st.Q[:n].copy()
        Nd = self.dumbbell_number()
        out = {"id": st.gid[:n].copy(), "r": x, "v": v, "Q": Q.reshape(n, self.dim) if self.K == 1 else Q,
               "rho": st.rho[:n].copy(), "temperature": self.temperature().copy(), "dumbbell_number": Nd.copy(),
               "dumbbell_density": Nd * st.rho[:n] if d.particle_number_density else np.ones(n)}
        if self.conformation:
            out["conformation"] = st.conf[:n].copy()
        return out

    def write_snapshot(self, path):
        """Collective snapshot: rows routed to ranks by id range, so the file is sorted by id."""
        from .io.snapshot import write_snapshot
        fields = self.snapshot_arrays()
        n = len(fields["id"])
        names = list(fields)
        shapes = {k: fields[k].shape[1:] for k in names}
        widths = {k: int(np.prod(shapes[k], dtype=np.int64)) for k in names}  # explicit: n may be 0
        cols = [fields["id"].view(np.float64).reshape(n, 1)] + [fields[k].reshape(n, widths[k]) for k in names[1:]]
        packed = np.hstack(cols)
        P = self.comm.size
        dest = np.minimum((fields["id"] * P) // max(1, self.d.n_particles), P - 1).astype(np.int64)
        got = self.comm.route(packed, dest)
        order = np.argsort(np.ascontiguousarray(got[:, 0]).view(np.int64), kind="stable")
        got = got[order]
        m = got.shape[0]
        out = {"id": np.ascontiguousarray(got[:, 0]).view(np.int64).copy()}
        col = 1
        for k in names[1:]:
            out[k] = got[:, col:col + widths[k]].reshape((m,) + shapes[k]).copy()
            col += widths[k]
        attrs = {"step": self.step, "time": self.time, "strain": self.box.strain(self.step),
                 "le_offset": self.box.offset(self.step), "config": config_mod.to_toml(self.cfg)}
        if self.run_id:
            attrs["run_id"] = self.run_id
        self._require_room(path, sum(a.nbytes for a in out.values()))
        return write_snapshot(path, self.comm.mpi, out, attrs, backend=self.cfg["output"]["io_backend"])

    def _require_room(self, path, local_bytes):
        """OSError(ENOSPC), on every rank, when the disk of `path` has no room for a file of the ranks'
        local_bytes together (with a margin for HDF5's metadata).

        Checked before HDF5 starts: an HDF5 write that runs out of space mid-file has been seen to leave
        the library in a state where a later close or garbage collection crashes the process.
        """
        from .io.runfolder import free_bytes
        need = 1.1 * float(self.comm.allreduce_sum(np.array([float(local_bytes)]))[0]) + (1 << 20)
        free = free_bytes(Path(path).parent) if self.rank == 0 else None
        free = self.comm.bcast(free)
        if free is not None and free < need:
            import errno
            raise OSError(errno.ENOSPC, f"No space left on device: {Path(path).name} needs about "
                                        f"{need / 2**20:.1f} MiB, {free / 2**20:.1f} MiB are free")

    def checkpoint_attrs(self):
        dom = self.domain
        return {"step": self.step, "time": self.time, "dt": self.dt, "seed": int(self.seed),
                "step_build": -1 if dom.step_build is None else dom.step_build, "n_builds": dom.n_builds,
                "crossings_up": dom.crossings_up, "crossings_down": dom.crossings_down,
                "le_offset": self.box.offset(self.step), "n_particles": self.d.n_particles, "dim": self.dim,
                "lengths": np.asarray(self.d.lengths), "deterministic": self.deterministic,
                "config": config_mod.to_toml(self.cfg), "run_id": self.run_id or "",
                "fene_counts": self.comm.allreduce_sum(self.fene_counts.astype(np.float64)),
                "format_fields": ",".join(self.state.checkpoint_fields),
                # the time series on disk when this checkpoint was written: a restart checks it is all there
                "timeseries_rows": self.timeseries_position[0],
                "timeseries_last_step": -1 if self.timeseries_position[1] is None else self.timeseries_position[1]}

    def write_checkpoint(self, folder):
        """Collective checkpoint into folder (atomic; refused for a state holding NaN or Inf)."""
        from .io.checkpoint import checkpoint_name, write_checkpoint
        self.start()
        if not self._all_finite():
            raise RuntimeGuardError(f"state at step {self.step} holds NaN or Inf: no checkpoint written "
                                    f"(the last good checkpoint in {folder} is kept)")
        n = self.state.n_owned
        fields = {f: getattr(self.state, f)[:n] for f in self.state.checkpoint_fields}
        self._require_room(Path(folder) / checkpoint_name(self.step), sum(a.nbytes for a in fields.values()))
        keep = self.cfg["output"]["checkpoint_keep"]
        path, backend = write_checkpoint(folder, self.comm.mpi, fields, self.checkpoint_attrs(), keep=keep,
                                         backend=self.cfg["output"]["io_backend"])
        return path

    def _load_checkpoint(self, path):
        """State, step and domain bookkeeping from a checkpoint (collective; CheckpointError if unusable)."""
        from .io.restart import read_restart
        fields, attrs = read_restart(path, self.comm.mpi, self.cfg, self.d)
        st = self.state
        n = len(fields["gid"])
        st.reserve(n)
        st.n_owned = n
        st.n_ghost = 0
        for f in st.checkpoint_fields:
            getattr(st, f)[:n] = fields[f]
        self.step = int(attrs["step"])
        if self.rank == 0:  # the global count continues on rank 0 (the time series reports the sum)
            self.fene_counts[:] = np.asarray(attrs.get("fene_counts", [0, 0]), dtype=np.float64).astype(np.int64)
        self.run_id = str(attrs.get("run_id", "")) or None
        self.restart_attrs = attrs
        dom = self.domain
        dom.n_builds = int(attrs["n_builds"])
        dom.crossings_up = int(attrs["crossings_up"])
        dom.crossings_down = int(attrs["crossings_down"])
        step_build = int(attrs["step_build"])
        if step_build < 0:  # written before the first step's list existed: start afresh
            return
        dom.reconstruct(st, step_build, self.step)
        self._stress()
        if self.conformation_diffusivity > 0.0:  # not checkpointed: bitwise again on the reconstructed list
            self._conformation_laplacian()
        self._started = True  # the rates of the last step come from the checkpoint

    # ------------------------------------------------------------------- run
    def run(self):
        """Run to run.t_end with output, checkpoints, progress and the closing summary (collective;
        parsph/runner.py).

        Holds the run folder for its duration (io/runfolder.py: a second run into it is refused,
        a new run does not overwrite an earlier one unless `overwrite`). Returns the summary
        dict; summary["stopped"] names the reason when the run stopped early for resubmission
        (signal, STOP file, run.max_wall_hours), after writing a checkpoint;
        summary["nothing_to_run"] is True for a restart already at run.t_end.
        """
        from .io.runfolder import RunFolder
        from .runner import Runner
        folder = self.folder
        if folder is None:
            mode = "restart" if self.restart_attrs is not None else ("overwrite" if self.overwrite else "new")
            folder = RunFolder(self.out_dir, self.comm, mode)
        try:
            return Runner(self, folder).run()
        finally:
            if self.folder is None:
                folder.release()

    def mark_wall_start(self):
        """The time series' wall_seconds count from here (the start of the run)."""
        self._t_wall0 = time.monotonic()
