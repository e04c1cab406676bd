"""Models: the physics a run is assembled from, each chosen once from the configuration.

  solvent.py       isothermal or non-isothermal solvent (energy equation, pressure law)
  polymer.py       sample dumbbells or the conformation tensor
  springs.py       spring laws of the sample dumbbells (Hookean, FENE)
  constitutive.py  constitutive laws of the conformation tensor (Oldroyd-B, FENE-P, Giesekus)
  number.py        the dumbbell number per particle: uniform or diffusing
  forcing.py       body forces

Each model declares the particle fields it adds (`fields`), its aux columns, its time-step limits
(names in config/timestep.TIME_STEP_LIMITS), its hooks in the step (`first_half`/`second_half` of the
kick-drift-kick for the scalars it evolves, `update` for the polymer, `add_acceleration` for a force),
and what the time series and snapshots read of it. `Models` holds one of each and the union of their
fields; the step calls the hooks that exist, chosen here, with no per-step tests of flags.
"""
from __future__ import annotations

from .forcing import forcing_of
from .number import number_of
from .polymer import polymer_of
from .solvent import solvent_of
from .springs import spring_of


class Models:
    """The solvent, polymer, dumbbell number and forcing of one run (from the resolved constants d)."""

    def __init__(self, d, cfg):
        self.d = d
        self.solvent = solvent_of(d)
        self.number = number_of(d, cfg)
        # aux rows [tau | theta | Nd_pred | phi] when the pair terms read the temperature or number
        # (the full model's loops); else tau alone
        self.extended_aux = self.solvent.evolves_energy or self.number.evolves_number
        self.polymer = polymer_of(d, cfg, spring_of(cfg), plain_aux=not self.extended_aux)
        self.forcing = forcing_of(d, cfg)
        # models that evolve a scalar by the kick-drift-kick (energy, dumbbell number), in this order
        self.scalars = tuple(m for m in (self.solvent, self.number) if hasattr(m, "first_half"))
        self.particle_number_density = d.particle_number_density  # nhat = N^d rho (else 1) in the stress

    @property
    def fields(self):
        """The particle fields the models add to x, v, Q, rho and the rates (ParticleState's optional ones)."""
        return self.solvent.fields + self.number.fields + self.polymer.fields

    @property
    def dt_limits(self):
        """Names of the time-step limits (config/timestep.TIME_STEP_LIMITS) that the models bring."""
        return tuple(dict.fromkeys(self.solvent.dt_limits + self.number.dt_limits + self.polymer.dt_limits))

    @property
    def aux_width(self):
        D2 = self.d.dim ** 2
        return (D2 + 3 if self.extended_aux else D2) + self.polymer.extra_aux_width

    def fill_aux(self, state, scratch, column_sums):
        """aux of the owned rows from their Q (or c), E_pred and N^d_pred: what the ghosts of these rows carry.
        column_sums(values, n): column sums over all ranks (a collective; every rank calls fill_aux)."""
        n = state.n_owned
        theta = self.solvent.predicted_temperature(state, n)
        phi = self.polymer.fill_stress(state, n, theta, scratch, column_sums)
        if self.extended_aux:
            D2 = self.d.dim ** 2
            state.aux[:n, D2] = theta
            state.aux[:n, D2 + 1] = self.number.predicted_number(state, n)
            state.aux[:n, D2 + 2] = phi[:n] if self.number.spring_term else 0.0


__all__ = ["Models"]
