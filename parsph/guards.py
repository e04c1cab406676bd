"""Run-time guards: the particle count and finite, physical fields, checked on every rank together.

StateGuard.check(step) is a collective; on a problem every rank raises RuntimeGuardError with one
message that names the step, the rank, the particle ids and what to change.
"""
from __future__ import annotations

import numpy as np

from .errors import RuntimeGuardError

# a weakly compressible solvent stays within a few % of rho0 (|drho/rho| ~ Mach^2): a density outside
# [1/DENSITY_GUARD, DENSITY_GUARD] rho0 means the SPH solution has broken down, finite or not
DENSITY_GUARD = 5.0


class StateGuard:
    def __init__(self, state, models, comm, d):
        self.state, self.models, self.comm, self.d = state, models, comm, d
        self.rank = comm.rank
        self.last_seen = None  # (gid, x, step) of the owned rows at the last good check
        self.failure = None

    def check(self, step):
        """Global particle count and finite fields (collectives); RuntimeGuardError on every rank."""
        st, d = self.state, self.d
        n = st.n_owned
        t = step * d.dt
        problems = []
        for name in [f for f in ("x", "v", "Q", "rho", "E", "Nd") if f in st.fields]:
            arr = getattr(st, name)[:n]
            if not np.all(np.isfinite(arr)):
                bad = np.nonzero(~np.isfinite(arr.reshape(n, -1)).all(axis=1))[0][:5]
                problems.append(f"non-finite {name} at step {step} (t = {t:.4g}) on rank {self.rank} "
                                f"for particle ids {st.gid[bad].tolist()}: the time step may be too large "
                                f"(run.dt = {d.dt:.4g})")
        rho = st.rho[:n]
        wild = np.nonzero(np.isfinite(rho) & ((rho > DENSITY_GUARD) | (rho < 1.0 / DENSITY_GUARD)))[0]
        if len(wild):
            bad = wild[:5]
            problems.append(f"density outside [{1 / DENSITY_GUARD:g}, {DENSITY_GUARD:g}] rho0 at step {step} "
                            f"(t = {t:.4g}) on rank {self.rank} for particle ids {st.gid[bad].tolist()} "
                            f"(rho {np.round(rho[bad], 4).tolist()}): the SPH solution has broken down; reduce "
                            f"run.dt (now {d.dt:.4g}) or the shear rate, or raise fluid.c_s")
        problems += self._physical_ranges(step)
        n_global = self.comm.sum_int(n)
        if n_global != d.n_particles:
            problems += self._lost_particles_report(n_global, step)
        gathered = self.comm.gather(problems)
        message = "; ".join(p for ps in gathered for p in ps) if self.rank == 0 else None
        message = self.comm.bcast(message)
        if message:
            self.failure = message
            raise RuntimeGuardError(message)
        # where every owned particle was at this (good) check: a later loss can name the last place
        self.last_seen = (st.gid[:n].copy(), st.x[:n].copy(), step)

    def _physical_ranges(self, step):
        """T > 0 and N^d > 0 where the models evolve them: no silent clipping, the run stops and says where."""
        st, models = self.state, self.models
        n = st.n_owned
        out = []
        checks = (("temperature", models.solvent.temperature(st, n) if models.solvent.evolves_energy else None,
                   "T <= 0"),
                  ("dumbbell_number", st.Nd[:n] if models.number.evolves_number else None, "N^d <= 0"))
        for name, arr, what in checks:
            if arr is not None and np.any(arr <= 0):
                bad = np.nonzero(arr <= 0)[0][:5]
                hint = (" (polymer.diffusion_spring_term makes N^d stiff with few dumbbells per particle: "
                        "use polymer.dumbbells_per_particle >= 8 or switch the term off)"
                        if name == "dumbbell_number" and models.number.spring_term else "")
                out.append(f"{what} at step {step} on rank {self.rank} for particle ids "
                           f"{st.gid[bad].tolist()} ({name} {arr[bad].tolist()}): reduce run.dt, or the "
                           f"conductivity/diffusivity (their stability limits are printed at start){hint}")
        return out

    def _lost_particles_report(self, n_global, step):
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
            out.append(f"lost particles: expected {N}, found {n_global} at step {step}; "
                       f"missing ids {missing.tolist()}")
        for g in np.nonzero(counts > 1)[0][:10]:
            for k in np.nonzero(gids == g)[0][:1]:
                out.append(f"id {g} duplicated, at {st.x[k].round(6).tolist()} on rank {self.rank}")
        if self.last_seen is not None:
            seen_gid, seen_x, seen_step = self.last_seen
            for g in missing:
                for k in np.nonzero(seen_gid == g)[0][:1]:
                    out.append(f"id {g} was last at {seen_x[k].round(6).tolist()} on rank {self.rank} "
                               f"(step {seen_step})")
        return out

    def all_finite(self):
        """Every checkpoint field of every rank finite (a collective)."""
        st = self.state
        n = st.n_owned
        ok = all(np.all(np.isfinite(getattr(st, f)[:n])) for f in st.checkpoint_fields if f != "gid")
        return not self.comm.any(not ok)
