"""The polymer of each fluid particle: K sample dumbbells with a spring law, or the conformation tensor
with a constitutive law (polymer.representation).

A representation declares the particle fields it adds and its snapshot fields, updates itself once per
step from the SPH velocity gradient (hooks of the step), writes its stress tau into the first D*D aux
columns that the pair terms read (`fill_stress`), and gives the per-particle tau and potential phi that
the time series sums. Spring laws: models/springs.py; constitutive laws: models/constitutive.py.

Reduced units: Q in L0, c and tau in L0^2 (the stress is -C4 nhat tau + C3 theta nhat 1), phi in kB T.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..kernels import conformation, dumbbells, integrate
from ..state import CONFORMATION_FIELDS, SHADOW_FIELDS
from .constitutive import law_of
from .springs import spring_of


class SampleDumbbells:
    """K stochastic dumbbells Q per particle (K = 1, Hookean: the paper's Sec. VI model); tau = (1/K)
    sum_k f(Q_k) Q_k Q_k, with deviates keyed by (seed, step, gid, sample)."""
    name = "samples"
    fields = ()
    dt_limits = ("relaxation",)
    snapshot_fields = ()
    # aux columns after tau (and the full model's), and where the tensor that the conformation diffusion
    # acts on starts in aux (tau itself: 0)
    extra_aux_width = 0
    laplacian_offset = 0

    def __init__(self, d, spring, seed, plain_aux):
        """plain_aux: the aux row is tau alone (isothermal, no number diffusion), so that the
        paper's model can write Q Q straight into it."""
        self.d = d
        self.spring = spring
        self.spring_id = d.spring_id
        self.K = d.dumbbells_per_particle
        self.seed = np.uint64(seed)
        self.counts = np.zeros(2, np.int64)  # [explicit predictor reached Q0, sample updates] (this rank)
        # the paper's model (Hookean, one Q per particle, plain aux): tau = Q Q, no scratch
        self.outer_product = spring.name == "hookean" and self.K == 1 and plain_aux
        self.shared_noise = d.shared_noise
        self._zero_ids = np.zeros(0, np.int64)

    def noise_ids(self, state, n):
        """The ids that key the samples' deviates: the particles' (independent noise), or 0 for every
        particle (polymer.sample_noise = 'shared')."""
        if not self.shared_noise:
            return state.gid
        if self._zero_ids.shape[0] < n:
            self._zero_ids = np.zeros(max(n, state.capacity), np.int64)
        return self._zero_ids

    def update(self, state, n, dt, step, theta, rates):
        """Q^n -> Q^{n+1} with grad v^n (kernels/dumbbells.py; the exact OU step for Hookean springs)."""
        dumbbells.update_dumbbells_k(state.Q, state.gradv, self.noise_ids(state, n), theta, n, dt, self.d.C2,
                                     self.spring_id, self.d.Q0sq, self.seed, np.uint64(step), self.counts,
                                     self.deviates(state))

    def deviates(self, state):
        """The scratch of the samples' deviates (dumbbells.deviate_rows), kept between steps."""
        return state.scratch("deviates", (2 * state.Q.shape[1] * state.capacity,))

    def strain(self, state, n, jump):
        """A step strain: Q moved with the particles by integrate.strain_particles; nothing more."""

    def tensor(self, state, n, theta, tau, phi):
        """tau (n, D, D) and phi (n,) of the owned rows into the given arrays."""
        dumbbells.polymer_tensor(state.Q, n, self.spring_id, self.d.Q0sq, self.d.C2, theta, tau, phi)
        return tau

    def raw_tensor(self, state, n, theta, tau, phi):
        """The samples' own mean (1/K) sum f(Q) Q Q where the momentum equation reads another tau (the time
        series' raw stress), else None: here it is tensor() itself."""
        return None

    def fill_stress(self, state, n, theta, scratch, column_sums):
        """tau of the owned rows into aux[:, :D*D]; returns phi (n,) or None where it is not computed.
        column_sums(values, n): the rates' reduction over the ranks (a collective), for estimators that
        need box sums."""
        if self.outer_product:
            integrate.outer_into(state.Q, n, state.aux)
            return None
        D = self.d.dim
        phi = scratch("phi", (n,))
        tau = self.tensor(state, n, theta, scratch("tau", (n, D, D)), phi)
        state.aux[:n, :D * D] = tau[:n].reshape(n, D * D)
        return phi

    def moment_sums(self, state, n):
        """None: the time series' QQ_mean is that of the samples (integrate.local_sums)."""
        return None


class ConformationTensor(SampleDumbbells):
    """c_i = <Q Q> of the particle's dumbbells by its closed moment equation (the K -> infinity limit of
    Hookean samples, or FENE-P, Giesekus); optional diffusion D_c lap(c). The K samples ride along as
    passive tracers (snapshots)."""
    name = "conformation"
    fields = CONFORMATION_FIELDS
    snapshot_fields = ("conformation",)

    def __init__(self, d, spring, seed):
        super().__init__(d, spring, seed, plain_aux=True)
        self.law_id = d.constitutive_id
        self.law_parameter = d.constitutive_parameter
        self.diffusivity = d.conformation_diffusivity
        if self.diffusivity > 0.0:
            self.dt_limits = ("relaxation", "conformation diffusion")

    def update(self, state, n, dt, step, theta, rates):
        super().update(state, n, dt, step, theta, rates)  # the tracers
        if self.diffusivity > 0.0:  # explicit Euler with lap(c^n), before the update of c^n
            dumbbells.add_symmetric_rows(state.conf, rates.conformation_laplacian, n, dt * self.diffusivity)
        conformation.update_conformation(state.conf, state.gradv, theta, n, dt, self.d.C2, self.law_id,
                                         self.law_parameter, self.relaxation_factors(state, n))

    def relaxation_factors(self, state, n):
        """Where update_conformation leaves each row's relaxation factor, or None (not kept)."""
        return None

    def strain(self, state, n, jump):
        """c <- F c F^T, F = 1 + jump e_x e_y."""
        F = np.eye(self.d.dim)
        F[0, 1] = jump
        state.conf[:n] = np.einsum("ab,ibc,dc->iad", F, state.conf[:n], F)

    def tensor(self, state, n, theta, tau, phi):
        """The law's tau (c, or f c for FENE-P), as the momentum equation reads it; phi is not used."""
        D = self.d.dim
        flat = tau.reshape(tau.shape[0], D * D)
        conformation.conformation_stress(state.conf, n, self.law_id, self.law_parameter, flat)
        return tau

    def raw_tensor(self, state, n, theta, tau, phi):
        """The tracers' sample mean."""
        return SampleDumbbells.tensor(self, state, n, theta, tau, phi)

    def fill_stress(self, state, n, theta, scratch, column_sums):
        conformation.conformation_stress(state.conf, n, self.law_id, self.law_parameter, state.aux)
        return None

    def moment_sums(self, state, n):
        """sum_i c_i (D, D): the time series' QQ_mean and Q2_mean are those of c, not of the tracers."""
        return state.conf[:n].sum(axis=0)


class ControlVariateSamples(ConformationTensor):
    """K FENE sample dumbbells whose stress estimate has its noise taken out by a control variate
    (polymer.stress_estimator = 'control_variate'; docs/physics.md#variance-reduced-polymer-stress).

    Each sample Q_k has a shadow S_k: a linear spring with FENE-P's mean-field factor f_P(c_i), driven by
    the same deviates, whose second moment E[S S] = c_i the particle carries and updates exactly by the
    same discrete map (kernels/conformation.update_conformation with the spring's closed law). The pair
    terms read tau_i = f_P c_i + (1/K) sum_k [f(Q_k) Q_k Q_k - f_P S_k S_k]: its mean is that of the
    sample mean (1/K) sum f(Q) Q Q, and its noise is that of the difference of two correlated samples.
    The shadows Q_shadow start as copies of Q. (Hookean springs: S_k = Q_k, the sum vanishes and tau = c:
    the control variate is the conformation tensor with its tracers, polymer_of.)
    """
    name = "samples"
    fields = CONFORMATION_FIELDS + SHADOW_FIELDS

    def __init__(self, d, spring, seed):
        super().__init__(d, spring, seed)
        if self.diffusivity > 0.0:  # tau is not c: c rides in aux after tau, for lap(c)
            self.extra_aux_width = self.laplacian_offset = d.dim * d.dim

    def update(self, state, n, dt, step, theta, rates):
        super().update(state, n, dt, step, theta, rates)  # the samples and c, keeping c's relaxation factors
        # the shadows take the samples' deviates, which that update left in the scratch
        dumbbells.update_linear_samples(state.Q_shadow, state.gradv, self.noise_ids(state, n), theta,
                                        self.relaxation_factors(state, n), n, dt, self.d.C2, self.seed,
                                        np.uint64(step), self.deviates(state), True)

    def relaxation_factors(self, state, n):
        """The factors the shadows relax with, so that c stays their exact second moment."""
        return state.scratch("relaxation_factors", (n,))

    def strain(self, state, n, jump):
        super().strain(state, n, jump)
        integrate.strain_dumbbells(state.Q_shadow, n, jump)  # the shadows deform with the fluid as Q does

    def fill_stress(self, state, n, theta, scratch, column_sums):
        """tau = g - beta e into aux, with beta = cov(g, e)/var(e) over all particles, component by
        component (column_sums: the rates' reduction over the ranks, a collective): the least-variance
        multiple of the shadows' error (beta = 1 is the plain control variate; also with shared noise,
        where the particles' samples are nearly alike and there is no ensemble to regress over). beta is a
        box average over N K samples, so its correlation with one particle's error biases tau by
        O(1/(N K))."""
        D2 = self.d.dim ** 2
        columns = scratch("control_variate_columns", (n, 4 * D2))
        dumbbells.control_variate_terms(state.Q, state.Q_shadow, state.conf, n, self.spring_id, self.d.Q0sq,
                                        columns)
        beta = np.ones(D2)
        if not self.shared_noise:
            sums = column_sums(columns, n) / self.d.n_particles
            g, e, ge, ee = sums[:D2], sums[D2:2 * D2], sums[2 * D2:3 * D2], sums[3 * D2:]
            var = ee - e * e
            with np.errstate(divide="ignore", invalid="ignore"):
                fitted = np.where(var > 0.0, (ge - g * e) / var, 1.0)
            beta = np.where(np.isfinite(fitted), fitted, 1.0)
        dumbbells.combine_control_variate(columns, beta, n, state.aux)
        if self.laplacian_offset:
            state.aux[:n, D2:2 * D2] = state.conf[:n].reshape(n, D2)
        return None

    def tensor(self, state, n, theta, tau, phi):
        """The tau the momentum equation read: the last fill_stress's (aux)."""
        D2 = self.d.dim ** 2
        tau.reshape(tau.shape[0], D2)[:n] = state.aux[:n, :D2]
        return tau

    def moment_sums(self, state, n):
        """sum_i of the control-variate estimate of <Q Q>: c_i + (1/K) sum_k (Q_k Q_k - S_k S_k)."""
        D = self.d.dim
        moments = state.scratch("moments_obs", (n, D, D))
        dumbbells.control_variate_moments(state.Q, state.Q_shadow, state.conf, n, moments)
        return moments[:n].sum(axis=0)


def check_polymer(cfg, n_particles, max_samples):
    """The refusals of the polymer representation, its spring and constitutive laws (ConfigError)."""
    po, en = cfg["polymer"], cfg["energy"]
    K = po["dumbbells_per_particle"]
    if K < 1:
        raise ConfigError(f"polymer.dumbbells_per_particle = {K}: use at least 1 (1 = the model of Sec. VI)")
    if n_particles * K > max_samples:
        raise ConfigError(f"polymer.dumbbells_per_particle = {K} with {n_particles} particles is "
                          f"{n_particles * K:.3g} sample dumbbells, more than any machine can hold: at most "
                          f"2^53 = {max_samples} in all")
    spring_of(cfg).check(cfg)
    conformation = po["representation"] == "conformation"
    if conformation:
        other = [f"{k} = {v!r}" for k, v, ok in (
            ("polymer.spring", po["spring"], po["spring"] == "hookean"),
            ("energy.model", en["model"], en["model"] == "isothermal"),
            ("polymer.diffusion", po["diffusion"], not po["diffusion"])) if not ok]
        if other:
            raise ConfigError(f"polymer.representation = 'conformation' is the Hookean isothermal model without "
                              f"diffusion (its closed moment equation); {', '.join(other)} needs "
                              f"representation = 'samples'")
    control_variate = po["stress_estimator"] == "control_variate"
    if control_variate and conformation:
        raise ConfigError("polymer.stress_estimator = 'control_variate' reduces the noise of sample dumbbells; the "
                          "conformation tensor has none: use it with polymer.representation = 'samples', or "
                          "stress_estimator = 'sample_mean'")
    if control_variate and (en["model"] != "isothermal" or po["diffusion"]):
        raise ConfigError("polymer.stress_estimator = 'control_variate' is implemented for the isothermal model "
                          "without diffusion (the energy and number equations read the samples' own stress and "
                          "potential): set energy.model = 'isothermal' and polymer.diffusion = false, or "
                          "stress_estimator = 'sample_mean'")
    law = law_of(cfg)
    if law.name != "oldroyd_b" and not conformation:
        raise ConfigError(f"polymer.constitutive = {law.name!r} is a law of the conformation tensor: set "
                          "polymer.representation = 'conformation' (sample dumbbells follow polymer.spring)")
    law.check(cfg)
    conf_diffusivity = po["conformation_diffusivity"]
    if conf_diffusivity < 0:
        raise ConfigError(f"polymer.conformation_diffusivity = {conf_diffusivity}: must be >= 0 (0 = off)")
    if conf_diffusivity > 0 and not (conformation or control_variate):
        raise ConfigError(f"polymer.conformation_diffusivity = {conf_diffusivity} acts on a conformation tensor: "
                          "set polymer.representation = 'conformation', or samples with stress_estimator = "
                          "'control_variate' (whose closed moment it diffuses), or the diffusivity to 0")


def polymer_of(d, cfg, spring, plain_aux):
    seed = cfg["run"]["seed"]
    if d.control_variate and spring.name != "hookean":
        return ControlVariateSamples(d, spring, seed)
    if d.closed_moment:  # the Hookean control variate too: its shadows are the samples, tau = c
        return ConformationTensor(d, spring, seed)
    return SampleDumbbells(d, spring, seed, plain_aux)
