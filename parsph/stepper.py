"""The time step: kick-drift-kick with the models' hooks (one rate evaluation per step).

  1. v <- v + dt/2 a^n;  x <- x + dt v;  rho <- rho + dt/2 drho^n        (kick-drift)
     and the same half kick of the scalars the models evolve (E, N^d); the pair terms of the new
     step read the predicted v + dt/2 a^n and rho + dt/2 drho^n (velocity-Verlet with a DPD-style
     predictor, because the friction and continuity terms depend on v);
  2. the after_drift hooks: the polymer update with grad v^n (models/polymer.py: the Q samples by
     the Strang scheme with deviates keyed by (seed, step, gid), the conformation tensor by its
     moment equation); a step strain, when the protocol has one at this step;
  3. aux of the owned rows, then the ghosts refreshed, or the list rebuilt when the displacement
     relative to the imposed shear could have brought a new pair within rc (domain.must_rebuild);
  4. rates a, drho, grad v at the new positions (rates.py);  v <- v + dt/2 a;  rho <- rho + dt/2 drho
     (and E, N^d); particle shifting when configured.
Forces are pairwise antisymmetric, so total momentum is conserved to round-off in a periodic box
whatever dt. Every rank runs this on its slab; the collectives are in the domain and the rates.
"""
from __future__ import annotations

from .kernels import integrate


class Stepper:
    """Advances state, domain and models by whole steps; `step` is the step of the current state.

    The models enter through named hooks, lists of callables fixed at construction (no flag is tested
    in the loop): `after_drift(n)` after the kick-drift (the scalars' half kicks, the polymer update, a
    step strain), `after_kick(n)` at the end of the step (the scalars' half kicks, particle shifting).
    """

    def __init__(self, d, cfg, state, domain, rates, models, box, protocol, comm):
        self.state, self.domain, self.rates, self.models, self.comm = state, domain, rates, models, comm
        self.box, self.protocol = box, protocol
        self.d = d
        self.dt = d.dt
        self.step = 0
        self.evolve_rho = cfg["sph"]["density"] == "continuity"
        step_strain = protocol.kind == "step"
        dt = self.dt
        self.after_drift = ([lambda n, m=m: m.first_half(state, n, dt) for m in models.scalars]
                            + [self._update_polymer] + ([self._step_strain] if step_strain else []))
        self.after_kick = ([lambda n, m=m: m.second_half(state, n, dt) for m in models.scalars]
                           + ([lambda n: rates.shift()] if cfg["sph"]["shifting"] > 0.0 else []))
        # the overlapped step (2D half lists, continuity density): the halo refresh and the next
        # rebuild decision travel while the owned pairs are summed; bitwise the same result
        # (not with step strain: the jump moves x after the decision was posted)
        # (not with walls: the solid rows are extrapolated from the refreshed ghosts before the pass)
        # (not on one rank: its halo is its own rows, nothing travels, and the pass in two parts would
        # set up every row with ghost entries twice)
        self.overlap = rates.packed_2d and self.evolve_rho and domain.walls is None and comm.size > 1
        self._criterion_ahead = not step_strain
        # virials_at(step) is True when the time series observes `step`: the rate evaluation of that
        # step then also sums the pair virials (the runner sets it)
        self.virials_at = None
        self.started = False

    def _update_polymer(self, n):
        st = self.state
        self.models.polymer.update(st, n, self.dt, self.step, self.models.solvent.temperature(st, n), self.rates)

    def _step_strain(self, n):
        jump = self.protocol.strain_jump(self.step, self.step + 1, self.dt)
        if jump != 0.0:  # impulsive affine deformation of particles and dumbbells
            integrate.strain_particles(self.state.x, self.state.Q, n, jump, 0.5 * self.d.lengths[1])
            self.models.polymer.strain(self.state, n, jump)

    def _observed(self):
        return self.virials_at is not None and self.virials_at(self.step)

    def start(self):
        """Neighbour list and rates of the initial state (a^0, drho^0, grad v^0)."""
        if self.started:
            return
        st, dom = self.state, self.domain
        self.rates.fill_aux()  # the owned rows' Q, E, N^d may have been set after construction
        if dom.must_rebuild(st, self.step):
            dom.rebuild(st, self.step)
        else:
            dom.update(st, self.step)
        self.rates.evaluate(self.step, observed=self._observed())
        self.started = True

    def advance(self, n_steps):
        """Take n_steps steps without output (the hot loop: numba calls only)."""
        self.start()
        st, dom, rates = self.state, self.domain, self.rates
        dt = self.dt
        ahead = self.overlap and self._criterion_ahead
        pending_criterion = None  # the rebuild decision's reduction, posted a step ahead
        for k in range(n_steps):
            n = st.n_owned
            integrate.first_half(st.x, st.v, st.v_pred, st.rho, st.rho_pred, st.acc, st.drhodt, n, dt,
                                 self.evolve_rho)
            for hook in self.after_drift:
                hook(n)
            self.step += 1
            rates.fill_aux()
            if dom.must_rebuild(st, self.step, pending_criterion):
                dom.rebuild(st, self.step)
                halo = None
            elif self.overlap:
                halo = dom.update_start(st)
            else:
                dom.update(st, self.step)
                halo = None
            rates.evaluate(self.step, halo, self._observed())
            n = st.n_owned  # n changes on migration
            integrate.second_half(st.v, st.rho, st.acc, st.drhodt, n, dt, self.evolve_rho)
            for hook in self.after_kick:
                hook(n)
            # the next decision can be reduced now when only first_half moves the particles before it
            # (not across a call: the caller may change the state)
            pending_criterion = dom.start_next_criterion(st, self.step, dt) if ahead and k + 1 < n_steps else None
        self.comm.complete_sends()
