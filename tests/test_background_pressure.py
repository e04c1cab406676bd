"""The background pressure kept after the mean stress is taken out (sph.background_pressure).

Claims checked: it is refused where it has no meaning; the smooth preset gives it (0.03 c_s^2 rho0 gdot
lambda_H, at most 0.1) to noisy sample dumbbells only; it exerts no force on an even lattice; it keeps a
sheared box ordered where the box without it disorders (a Newtonian lattice at gdot = 10 seeded with a small
velocity noise, and FENE sample dumbbells, K = 8, with stress feedback at Wi = 10); and too much of it makes
a slowly sheared lattice unstable. Fixed seeds.
"""
import math

import numpy as np
import pytest

from parsph import analysis, config
from parsph.config.resolve import resolve
from parsph.errors import ConfigError
from parsph.experiments.stability import NEUTRAL_BIAS, LatticeModel, growth_rates, stable_dt
from parsph.simulation import Simulation
from util import reduced_config

quiet = dict(log=lambda *a: None)
# the smooth preset's background pressure for noisy samples in the paper's case, 0.03 c_s^2 rho0 gdot lambda_H
# up to 0.1 c_s^2 rho0: 41.58 at gdot = 1, 138.6 at gdot = 10 (and at every rate before 2026-12-25)
PRESET_PB_AT_1 = 0.03 * resolve(config.load()).C5
PRESET_PB_AT_10 = 0.1 * resolve(config.load()).C5


def _smooth(*sets):
    return resolve(config.load_discretised(None, list(sets), "smooth"))


def test_refusals():
    with pytest.raises(ConfigError, match="subtract_mean_stress = true"):
        reduced_config(n_side=16, extra=["sph.background_pressure=1.0"])
    with pytest.raises(ConfigError, match="must be >= 0"):
        reduced_config(n_side=16, extra=["sph.subtract_mean_stress=true", "sph.background_pressure=-1.0"])
    with pytest.raises(ConfigError, match="pins a slowly driven"):
        reduced_config(n_side=16, extra=["sph.subtract_mean_stress=true", "sph.background_pressure=1.0",
                                         "body_force.kind=sinusoidal", "body_force.magnitude=0.05"])


def test_the_smooth_preset_gives_it_to_noisy_samples_only():
    fene = _smooth("polymer.representation=samples", "polymer.dumbbells_per_particle=8", "polymer.spring=fene")
    assert fene.background_pressure == pytest.approx(0.03 * fene.C5 * fene.rho0, rel=1e-15)  # gdot = 1
    raw = _smooth("polymer.representation=samples", "polymer.stress_estimator=sample_mean")
    assert raw.background_pressure == pytest.approx(0.03 * raw.C5, rel=1e-15)
    for rate, share in ((0.1, 0.003), (0.4, 0.012), (2.5, 0.075), (5.0, 0.1), (10.0, 0.1)):  # with the rate, capped
        d = _smooth("polymer.representation=samples", "polymer.spring=fene", f"lees_edwards.shear_rate={rate}")
        assert d.background_pressure == pytest.approx(share * d.C5, rel=1e-14)
    for noiseless in (_smooth(), _smooth("polymer.representation=samples", "polymer.dumbbells_per_particle=8")):
        assert noiseless.background_pressure == 0.0  # the conformation tensor; the Hookean control variate
    for other_flow in (["body_force.kind=sinusoidal", "body_force.magnitude=0.05"],
                       ["lees_edwards.protocol=oscillatory", "lees_edwards.angular_frequency=1.0",
                        "lees_edwards.strain_amplitude=0.5"]):
        fene_elsewhere = _smooth("polymer.representation=samples", "polymer.spring=fene", *other_flow)
        assert fene_elsewhere.background_pressure == 0.0
    mine = _smooth("polymer.representation=samples", "polymer.spring=fene", "sph.background_pressure=5.0")
    assert mine.background_pressure == 5.0
    assert resolve(config.load_discretised(None, [], "paper")).background_pressure == 0.0


def _seeded_shear(background, extra=(), amplitude=1e-2, t_end=4.0, side=50, observe_from=None, rate=10.0):
    """A box of side^2 particles at the paper's spacing (the smooth preset, gdot = rate), velocities seeded with
    a Gaussian noise of the given amplitude; (peculiar kinetic energy at the start, at t_end, SPH shear rate
    / gdot at t_end, the rows observed every 0.25 from observe_from)."""
    L = side * 0.02
    cfg = config.load_discretised(None, [f"lees_edwards.shear_rate={rate}", "run.progress_seconds=0", "run.t_end=100",
                                         f"box.lengths=[{L}, {L}]", f"sph.n_particles={side * side}",
                                         f"sph.background_pressure={background}", *extra], "smooth")
    sim = Simulation(cfg, **quiet)
    st = sim.state
    n = st.n_owned
    st.v[:n] += amplitude * np.random.default_rng(3).normal(size=(n, 2))
    sim.rates.fill_aux()
    sim.advance(1)
    first = sim.observables()["kinetic_energy_peculiar"]
    rows = []
    if observe_from is not None:
        sim.advance(int(round(observe_from / sim.dt)))
        every = int(round(0.25 / sim.dt))
        while sim.stepper.step * sim.dt < t_end:
            sim.advance(every)
            rows.append(sim.observables())
    else:
        sim.advance(int(round(t_end / sim.dt)))
        rows.append(sim.observables())
    row = rows[-1]
    return first, row["kinetic_energy_peculiar"], row["shear_rate_sph"] / rate, rows, sim.d


def test_no_force_on_an_even_lattice():
    """On the initial lattice every particle's p_b terms cancel: the accelerations equal those without it
    to round-off of p_b's own terms (c_s^2 rho0 / (rho0 rc) ~ 2e4 here)."""
    def acc(background):
        cfg = config.load_discretised(None, ["lees_edwards.shear_rate=10", "run.progress_seconds=0",
                                             f"sph.background_pressure={background}"], "smooth")
        sim = Simulation(cfg, **quiet)
        sim.advance(1)
        return sim.state.acc[:sim.state.n_owned].copy(), sim.d
    plain, d = acc(0.0)
    kept, _ = acc(PRESET_PB_AT_10)
    scale = PRESET_PB_AT_10 / (d.rho0 * d.cutoff)
    assert np.max(np.abs(kept - plain)) < 1e-12 * scale
    assert np.max(np.abs(plain)) > 0.0  # the polymer and friction terms are there


def test_a_seeded_newtonian_lattice_stays_ordered_with_it():
    """Newtonian (stress feedback off), gdot = 10, velocity noise 1e-2: without a background pressure the
    noise grows and disorders the lattice (measured: peculiar energy 1.7e-5 -> 2e-2, gdot_SPH 0.82 gdot by
    t = 6); with the preset's 0.1 c_s^2 rho0 it is damped."""
    start, end, gdot_ratio, _, _ = _seeded_shear(PRESET_PB_AT_10, ["polymer.stress_feedback=false"])
    assert end < 0.5 * start and gdot_ratio > 0.997
    start0, end0, gdot_ratio0, _, _ = _seeded_shear(0.0, ["polymer.stress_feedback=false"], t_end=5.0)
    assert end0 > 30.0 * start0 and gdot_ratio0 < 0.99


def test_too_much_of_it_destabilises_a_slowly_sheared_lattice():
    """At gdot = 1 the linearised lattice (python -m parsph stability, Newtonian) is unstable with 0.1 c_s^2 rho0
    (the preset's value at gdot = 10, and at every rate before 2026-12-25) in a band of Bloch modes along the
    label y, q_y/2pi = 0.07-0.17 (4.0 per lambda_H at 0.11, a parametric resonance with the shear), and stable
    with the preset's 0.03 at this rate (q_y/2pi = 0.01-0.50 scanned); a 24^2 run seeded with a velocity noise
    of 1e-3 agrees (measured: peculiar energy 6.8e-7 -> 3.0e-4 by t = 8 with 0.1,
    2.4e-9 -> 1.5e-8 with 0.03)."""
    def largest_rate(background):
        cfg = config.load_discretised(None, [f"sph.background_pressure={background}"], "smooth")
        model = LatticeModel(cfg, 1.0, passive=True)
        band = [(0.0, 0.08), (0.0, 0.11), (0.0, 0.14), (0.0, 0.25), (0.0, 0.39)]  # the unstable band and beyond
        return growth_rates(model, 2 * np.pi * np.array(band), 8.0, stable_dt(model)).max()
    assert largest_rate(PRESET_PB_AT_10) > 3.0 * NEUTRAL_BIAS
    assert largest_rate(PRESET_PB_AT_1) < NEUTRAL_BIAS
    newtonian = ["polymer.stress_feedback=false"]
    start, end, _, _, _ = _seeded_shear(PRESET_PB_AT_10, newtonian, amplitude=1e-3, t_end=4.0, side=24, rate=1.0)
    start_p, end_p, ratio_p, _, _ = _seeded_shear(PRESET_PB_AT_1, newtonian, amplitude=1e-3, t_end=4.0, side=24,
                                                  rate=1.0)
    assert end > 30.0 * start and end_p < start_p and ratio_p > 0.997


def test_fene_samples_with_feedback_at_wi_10_against_brownian_dynamics():
    """FENE b = 50, K = 8 samples (control variate) pushing on the flow at gdot = lambda_H = 10 from an even
    lattice, a 24^2 box: with the preset's background pressure the lattice stays ordered and eta_p, Psi_1
    are those of homogeneous FENE shear (tools/fene_bd.py's reference, no SPH) within 3 SE + 2 % over
    t = 3-9 (blocks of 1.5); without it the sample noise disorders the box by t = 3 (measured at the paper's
    size: eta_p +147 %)."""
    sets = ["polymer.representation=samples", "polymer.dumbbells_per_particle=8", "polymer.spring=fene"]
    _, _, gdot_ratio0, _, _ = _seeded_shear(0.0, sets, amplitude=0.0, t_end=3.0, side=24)
    assert gdot_ratio0 < 0.97
    _, _, gdot_ratio, rows, d = _seeded_shear(PRESET_PB_AT_10, sets, amplitude=0.0, t_end=9.0, side=24,
                                              observe_from=3.0)
    assert gdot_ratio > 0.997
    reference = analysis.fene_reference(2, 50.0, 10.0)
    stress = np.array([r["polymer_stress"] for r in rows])
    measured = {"eta_p": -stress[:, 0, 1] / (10.0 * d.C3),
                "Psi_1": (stress[:, 1, 1] - stress[:, 0, 0]) / (100.0 * d.C3)}
    for name, series in measured.items():
        blocks = series[:len(series) // 4 * 4].reshape(4, -1).mean(axis=1)
        mean, se = blocks.mean(), blocks.std(ddof=1) / 2.0
        ref, ref_se = reference[name], reference[name + "_se"]
        assert abs(mean / ref - 1.0) <= 3.0 * math.hypot(se, ref_se) / ref + 0.02, (name, mean, se, ref)
