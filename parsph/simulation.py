"""Simulation: assembles one run from its parts and is the API that scripts and the CLI drive.

  config.resolve     the numbers (Derived) from the configuration
  models/            solvent, polymer (samples or conformation tensor), dumbbell number, forcing
  state.py           the particles of this rank (the fields the models need)
  domain.py          Lees-Edwards box, y-slabs, halos, migration, neighbour lists (the MPI layer)
  rates.py           the pair passes of a step; stepper.py the time step with the models' hooks
  observables.py     a time-series row; guards.py the run-time checks
  runner.py          the run loop with its output handlers; io/ every file

Parallel runs: every rank runs this same driver on its slab; observables are reduced over ranks;
rank 0 writes the time series and logs. With run.deterministic the pair sums run over full lists in
particle-id order (gather kernels), so the state does not depend on the number of ranks.
"""
import time
from pathlib import Path

import numpy as np

from . import config as config_mod
from .domain import LeesEdwardsBox, SlabDomain
from .errors import RuntimeGuardError
from .guards import StateGuard
from .initial import make_initial
from .kernels import integrate
from .models import Models
from .models.walls import walls_of
from .observables import observables
from .parallel.comm import make_comm
from .rates import Rates
from .state import ParticleState
from .stepper import Stepper


class Simulation:
    """One simulation on the ranks of `comm`.

    comm: an mpi4py communicator, a parallel.comm object, or None (COMM_WORLD when
      launched by mpiexec with > 1 rank, else one rank without MPI).
    initial: optional (gid, x, v, Q, rho) of all particles instead of the lattice start, or a dict
      with those keys and optionally temperature, dumbbell_number, conformation (every rank passes
      the same arrays; each keeps its slab's rows).
    restart: a checkpoint file to continue from (io/restart.py says what may differ).
    out_dir: the run folder (a path; or an io.runfolder.RunFolder already held, as the CLI
      does before any work); run() holds it for its duration (io/runfolder.py).
    overwrite: a new run may delete the parsph files of an earlier run in out_dir (else refused).
    new_timeseries: a restart starts a new timeseries.h5 at the checkpoint step (the old one, if
      any, is renamed, not deleted) instead of continuing it.
    """

    def __init__(self, cfg: dict, out_dir=None, log=print, comm=None, initial=None, restart=None,
                 overwrite=False, new_timeseries=False):
        self.cfg = cfg
        self.d = d = config_mod.resolve(cfg)
        self.comm = make_comm(comm)
        self.rank = self.comm.rank
        self.log = log if self.rank == 0 else (lambda *a, **k: None)
        self.dim, self.dt = d.dim, d.dt
        self.K = d.dumbbells_per_particle
        self.deterministic = bool(cfg["run"]["deterministic"])
        self.models = Models(d, cfg)
        self.protocol = config_mod.shear_protocol(cfg)
        self.box = LeesEdwardsBox(d.lengths, d.shear_rate if self.protocol.kind == "steady" else self.protocol, d.dt)
        self.walls = walls_of(d, cfg)
        self.domain = SlabDomain(self.box, d.cutoff, d.skin, self.comm, self.deterministic, self.walls)
        self.state = ParticleState(d.dim, capacity=int(d.n_particles / self.comm.size * 1.6) + 16,
                                   dumbbells_per_particle=self.K, aux_width=self.models.aux_width,
                                   optional_fields=self.models.fields)
        self.rates = Rates(d, cfg, self.state, self.domain, self.models, self.comm)
        self.stepper = Stepper(d, cfg, self.state, self.domain, self.rates, self.models, self.box, self.protocol,
                               self.comm)
        self.guard = StateGuard(self.state, self.models, self.comm, d)
        from .io.runfolder import RunFolder
        self.folder = out_dir if isinstance(out_dir, RunFolder) else None
        self.out_dir = (out_dir.path if self.folder else Path(out_dir)) if out_dir else None
        self.overwrite, self.new_timeseries = overwrite, new_timeseries
        self.restart_path = Path(restart) if restart is not None else None
        self.timeseries_position = (0, None)  # rows of timeseries.h5 on disk, step of the last (for checkpoints)
        self._t_wall0 = time.monotonic()
        self.run_id = None
        self.restart_attrs = None
        if restart is not None:
            self._load_checkpoint(Path(restart))
        else:
            self._set_initial(make_initial(d, cfg) if initial is None else initial)

    def _set_initial(self, init):
        """The owned rows of the initial particles (all ranks pass all particles)."""
        d, st = self.d, self.state
        if not isinstance(init, dict):
            init = dict(zip(("gid", "x", "v", "Q", "rho"), init))
        mine = self.domain.owner_of(np.asarray(init["x"])[:, 1]) == self.rank
        n_all = len(init["gid"])
        theta = np.broadcast_to(np.asarray(init.get("temperature", d.initial_temperature), float), (n_all,))
        Nd = np.broadcast_to(np.asarray(init.get("dumbbell_number", 1.0), float), (n_all,))
        Q = np.asarray(init["Q"]).reshape(n_all, self.K, d.dim)
        self.models.polymer.spring.check_initial(Q, d.Q0sq)
        st.set_owned(init["gid"][mine], init["x"][mine], init["v"][mine], Q[mine], init["rho"][mine],
                     E=d.mass * d.c_v * theta[mine], Nd=Nd[mine])
        if "Q_shadow" in st.fields:  # the control variate's shadows start as the samples (E[S S] = c below)
            st.Q_shadow[:st.n_owned] = st.Q[:st.n_owned]
        if d.closed_moment:  # equilibrium c (or a given initial "conformation", or zero like Q)
            conf = init.get("conformation")
            if conf is None:
                zero = self.cfg["polymer"]["initial_Q"] == "zero"
                conf = np.broadcast_to((0.0 if zero else d.conformation_equilibrium) * np.eye(d.dim),
                                       (n_all, d.dim, d.dim))
            st.conf[:st.n_owned] = np.asarray(conf)[mine]
        self.rates.fill_aux()

    # ------------------------------------------------------------ the step (stepper.py)
    @property
    def step(self):
        return self.stepper.step

    @step.setter
    def step(self, value):
        self.stepper.step = value

    @property
    def time(self):
        return self.step * self.dt

    @property
    def fene_counts(self):
        """[FENE predictor reached Q0, sample updates] on this rank."""
        return self.models.polymer.counts

    def start(self):
        """Neighbour list and rates of the initial state (a^0, drho^0, grad v^0)."""
        self.stepper.start()

    def advance(self, n_steps):
        """Take n_steps steps without output (the hot loop: numba calls only)."""
        self.stepper.advance(n_steps)

    def temperature(self):
        """T/T0 of the owned rows [T0] (1 in the isothermal model)."""
        return self.models.solvent.temperature(self.state, self.state.n_owned)

    def dumbbell_number(self):
        """N_i^d/N0 of the owned rows [1]: evolved with polymer diffusion, 1 otherwise."""
        return self.models.number.dumbbell_number(self.state, self.state.n_owned)

    # ------------------------------------------------------------ observables and guards
    def observables(self):
        """One time-series row (a collective; observables.py)."""
        self.start()  # the virials read the list and the rates of the current state
        return observables(self.state, self.box, self.rates, self.models, self.comm, self.d, self.step,
                           time.monotonic() - self._t_wall0)

    def check_state(self):
        """Global particle count and finite fields (collectives); RuntimeGuardError on every rank."""
        self.guard.check(self.step)

    def mark_wall_start(self):
        """The time series' wall_seconds count from here (the start of the run)."""
        self._t_wall0 = time.monotonic()

    # ------------------------------------------------------------ files (io/)
    def snapshot_arrays(self):
        """Owned rows with positions wrapped into the box (Lees-Edwards remap applied), as a dict of SNAPSHOT fields."""
        st, d = self.state, self.d
        n = st.n_owned
        x, v = st.x[:n].copy(), st.v[:n].copy()
        integrate.wrap_lees_edwards(x, v, v.copy(), n, self.box.lengths, self.box.offset(self.step),
                                    self.box.shear_velocity_at(self.step))
        Nd = self.dumbbell_number()
        out = {"id": st.gid[:n].copy(), "r": x, "v": v, "Q": st.Q[:n].reshape(n, self.dim).copy() if self.K == 1
               else st.Q[:n].copy(), "rho": st.rho[:n].copy(), "temperature": self.temperature().copy(),
               "dumbbell_number": Nd.copy(),
               "dumbbell_density": Nd * st.rho[:n] if d.particle_number_density else np.ones(n)}
        if "conformation" in self.models.polymer.snapshot_fields:
            out["conformation"] = st.conf[:n].copy()
        out["Q2"] = (np.trace(out["conformation"], axis1=1, axis2=2) if d.conformation else
                     np.sum(st.Q[:n].reshape(n, self.K, self.dim) ** 2, axis=2).mean(axis=1))
        if self.walls is not None:
            out = self._with_solids(out)
        return out

    def _with_solids(self, fluid):
        """The snapshot fields with this rank's solid particles after the fluid's, and `body` (-1 for the fluid,
        else the solid's body): positions periodic in x (and z), the body's velocity, the extrapolated
        density, no dumbbells."""
        st, dom = self.state, self.domain
        first, end = dom.solid_range(st)
        k = end - first
        x = st.x[first:end].copy()
        for axis in [0] + ([2] if self.dim == 3 else []):
            L = self.box.lengths[axis]
            x[:, axis] -= np.floor(x[:, axis] / L) * L
        solid = {"id": st.gid[first:end].copy(), "r": x, "v": dom.solid_velocity[:k].copy(),
                 "rho": st.rho_pred[first:end].copy()}
        out = {name: np.concatenate([a, solid[name] if name in solid else
                                     (np.zeros if name in ("Q", "Q2", "conformation") else np.ones)((k,) + a.shape[1:])])
               for name, a in fluid.items()}
        out["body"] = np.concatenate([np.full(len(fluid["id"]), -1, np.int64), dom.ghost_body[dom.n_halo:dom.n_halo + k]])
        return out

    def write_snapshot(self, path):
        """Collective snapshot, sorted by id (io/snapshot.py)."""
        from .io.snapshot import write_sorted_snapshot
        attrs = {"step": self.step, "time": self.time, "strain": self.box.strain(self.step),
                 "le_offset": self.box.offset(self.step), "config": config_mod.to_toml(self.cfg)}
        if self.run_id:
            attrs["run_id"] = self.run_id
        rows = self.d.n_particles + (self.walls.n_solid if self.walls is not None else 0)
        return write_sorted_snapshot(path, self.comm, self.snapshot_arrays(), rows, attrs,
                                     backend=self.cfg["output"]["io_backend"])

    def checkpoint_attrs(self):
        dom = self.domain
        return {"step": self.step, "time": self.time, "dt": self.dt, "seed": int(self.cfg["run"]["seed"]),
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
        from .io.runfolder import require_room
        self.start()
        if not self.guard.all_finite():
            raise RuntimeGuardError(f"state at step {self.step} holds NaN or Inf: no checkpoint written "
                                    f"(the last good checkpoint in {folder} is kept)")
        n = self.state.n_owned
        fields = {f: getattr(self.state, f)[:n] for f in self.state.checkpoint_fields}
        require_room(self.comm, Path(folder) / checkpoint_name(self.step), sum(a.nbytes for a in fields.values()))
        path, backend = write_checkpoint(folder, self.comm.mpi, fields, self.checkpoint_attrs(),
                                         keep=self.cfg["output"]["checkpoint_keep"],
                                         backend=self.cfg["output"]["io_backend"])
        return path

    def _load_checkpoint(self, path):
        """State, step and domain bookkeeping from a checkpoint (collective; CheckpointError if unusable)."""
        from .io.restart import restore_state
        attrs = restore_state(path, self.comm, self.cfg, self.d, self.state, self.domain)
        self.step = int(attrs["step"])
        if self.rank == 0:  # the global count continues on rank 0 (the time series reports the sum)
            self.fene_counts[:] = np.asarray(attrs.get("fene_counts", [0, 0]), dtype=np.float64).astype(np.int64)
        self.run_id = str(attrs.get("run_id", "")) or None
        self.restart_attrs = attrs
        if int(attrs["step_build"]) < 0:  # written before the first step's list existed: start afresh
            return
        self.rates.stress()
        if self.d.conformation_diffusivity > 0.0:  # not checkpointed: bitwise again on the reconstructed list
            self.rates.laplacian()
        self.stepper.started = True  # the rates of the last step come from the checkpoint

    # ------------------------------------------------------------ run (runner.py)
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
