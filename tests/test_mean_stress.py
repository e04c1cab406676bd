"""sph.subtract_mean_stress (not in the paper): the box-mean stress taken out of the momentum equation.

A uniform stress exerts no force on a periodic or Lees-Edwards flow; on SPH
particles it pushes the arrangement (a square lattice under a uniform pressure
is unstable: pairing for P > 0, tensile for P < 0). These tests check that the
mean is computed order-independently, that no uniform stress then reaches the
particles, and that what the model conserves is still conserved.
"""
import math

import numpy as np
import pytest

from parsph.config import ConfigError, resolve
from parsph.parallel.comm import SelfComm, reproducible_sums
from parsph.simulation import Simulation
from util import reduced_config

quiet = dict(log=lambda *a: None)


def test_reproducible_sums_are_exact_and_ignore_order():
    rng = np.random.default_rng(7)
    # values on a 2^-60 grid (|v| < 2^23): exactly representable by the limbs, so the sum is exact
    v = np.round(rng.normal(size=(5000, 3)) * [1.0, 1e-5, 3e3] * 2.0 ** 60) / 2.0 ** 60
    comm = SelfComm()
    ref = reproducible_sums(comm, v, len(v))
    assert np.array_equal(ref, [math.fsum(v[:, k]) for k in range(3)])  # exact, rounded once
    for _ in range(3):
        perm = rng.permutation(len(v))
        assert np.array_equal(reproducible_sums(comm, v[perm], len(v)), ref)
    assert np.array_equal(reproducible_sums(comm, v, 0), np.zeros(3))


def test_reproducible_sums_refuse_non_finite_values():
    v = np.ones((4, 2))
    v[2, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        reproducible_sums(SelfComm(), v, 4)


def lattice(extra=(), shear_rate=0.0, C4=0.0, **kw):
    """A 20 x 20 lattice with summation density; C4 = 0: no polymer stress noise unless asked for."""
    return reduced_config(n_side=20, C2=0.3, C4=C4, c_s=10.0, eta=0.02, shear_rate=shear_rate,
                          extra=["sph.density=summation", *extra], **kw)


def test_forces_do_not_depend_on_a_uniform_stress():
    """With the mean taken out, a pressure offset and the osmotic C3 leave the forces bitwise unchanged."""
    accs = []
    for offset in (0.0, 100.0, -37.5):
        sim = Simulation(lattice([f"fluid.pressure_offset={offset}", "sph.subtract_mean_stress=true"],
                                 shear_rate=1.0, C4=3.0), **quiet)
        n = sim.state.n_owned
        rng = np.random.default_rng(3)
        sim.state.x[:n] += rng.normal(scale=0.05 * sim.d.spacing[0], size=(n, 2))
        sim.stepper.started = False
        sim.start()
        accs.append(sim.state.acc[:n].copy())
    assert np.abs(accs[0]).max() > 0
    assert all(np.array_equal(accs[0], a) for a in accs[1:])


def peculiar_ke_growth(extra, steps=1500):
    """Peculiar kinetic energy after `steps` at rest, from a lattice disturbed by 1e-6 spacings."""
    sim = Simulation(lattice(extra), **quiet)
    n = sim.state.n_owned
    rng = np.random.default_rng(5)
    sim.state.x[:n] += rng.normal(scale=1e-6 * sim.d.spacing[0], size=(n, 2))
    sim.stepper.started = False
    sim.advance(steps)
    return sim.observables()["kinetic_energy_peculiar"]


def test_uniform_pressure_breaks_the_lattice_and_its_removal_does_not():
    """A square lattice under a uniform pressure P = 20 rho0 v0^2 (pressure_offset = c_s^2 rho0 - 20)
    falls apart from a 1e-6 disturbance; with the mean stress taken out the same start stays calm."""
    offset = 100.0 - 20.0  # c_s^2 = 100
    grown = peculiar_ke_growth([f"fluid.pressure_offset={offset}"])
    calm = peculiar_ke_growth([f"fluid.pressure_offset={offset}", "sph.subtract_mean_stress=true"])
    assert grown > 1e6 * calm, (grown, calm)
    assert calm < 1e-14  # the disturbance has velocity 0 and a restoring force only


def test_momentum_conserved_with_mean_stress():
    """Pi - <Pi> enters the symmetric pair force: total momentum stays at round-off (1000 steps, no shear)."""
    sim = Simulation(lattice(["sph.subtract_mean_stress=true"], t_end=10.0, C4=3.0), **quiet)
    n = sim.state.n_owned
    rng = np.random.default_rng(9)
    sim.state.v[:n] += rng.normal(scale=0.05, size=(n, 2))
    sim.state.v[:n] -= sim.state.v[:n].mean(axis=0)
    sim.stepper.started = False
    p0 = sim.observables()["momentum"]
    sim.advance(1000)
    p1 = sim.observables()["momentum"]
    scale = sim.d.mass * n * 0.05
    assert np.abs(p1 - p0).max() < 1e-12 * scale


def test_virial_observable_keeps_the_mean_stress():
    """pressure_conservative adds back the mean that the forces left out: it agrees with the plain run
    to the lattice's gradient factor (|M - 1| < 1 %) on a lattice at rest."""
    out = []
    for on in ("false", "true"):
        sim = Simulation(lattice([f"sph.subtract_mean_stress={on}", "fluid.pressure_offset=50"]), **quiet)
        out.append(sim.observables()["pressure_conservative"])
    plain, subtracted = out
    assert abs(np.trace(plain)) > 10
    assert np.allclose(subtracted, plain, rtol=0.01, atol=1e-3 * abs(np.trace(plain)))


def test_refused_with_the_energy_equation():
    with pytest.raises(ConfigError, match="subtract_mean_stress"):
        resolve(lattice(["sph.subtract_mean_stress=true", "energy.model=non_isothermal"]))


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("density", ["summation", "continuity"])
def test_decomposition_independence_with_mean_stress(density, comm):
    """The mean is reduced with integer limbs: P ranks equal 1 rank bitwise (deterministic mode, sheared,
    noisy dumbbells feeding back, so the mean changes at every step)."""
    from mpi4py import MPI
    from util import gather_state
    cfg = reduced_config(n_side=24, shear_rate=2.0, C2=0.3, C4=3.0,
                         extra=["run.deterministic=true", "sph.subtract_mean_stress=true", f"sph.density={density}"])
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    ref.advance(150)
    par.advance(150)
    fields = ("x", "v", "Q", "rho", "acc")
    a, b = gather_state(ref, fields), gather_state(par, fields)
    assert all(np.array_equal(a[f], b[f]) for f in fields)
    assert np.array_equal(ref.rates._tau_mean, par.rates._tau_mean) and np.abs(ref.rates._tau_mean).max() > 0
