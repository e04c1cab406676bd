"""Pair virials summed by the step: on the steps that Stepper.virials_at names (the run loop's output
steps) the rate evaluation also sums the pair virials, and observables() reads them instead of a pass of
its own. Both ways run the same loop over the same inputs, so the time-series rows are bitwise the same,
and summing the virials changes nothing else of the step."""
import numpy as np
import pytest

from parsph.simulation import Simulation
from util import reduced_config

quiet = dict(log=lambda *a: None)
FULL_MODEL = ("energy.model=non_isothermal", "energy.c_v_reduced=50.0", "energy.conductivity_reduced=2.0",
              "polymer.diffusion=true", "polymer.diffusivity=0.002", "polymer.spring=fene", "polymer.fene_b=20.0",
              "polymer.dumbbells_per_particle=3")
SMOOTH = ("polymer.representation=conformation", "fluid.pressure_offset=100", "sph.density=summation",
          "sph.kernel=wendland_c2", "polymer.conformation_diffusivity=0.01", "sph.subtract_mean_stress=true")
# each rate loop of the step: 2D packed half list (overlapped step; and with summation density), 3D half
# list, the half list of the full model (any D), the gather loops (2D, 3D, full model)
CASES = {
    "paper_2d": (2, ()),
    "smooth_2d": (2, SMOOTH),
    "paper_3d": (3, ()),
    "full_2d": (2, FULL_MODEL),
    "deterministic_2d": (2, ("run.deterministic=true",)),
    "deterministic_3d": (3, ("run.deterministic=true",)),
    "full_deterministic_3d": (3, FULL_MODEL + ("run.deterministic=true",)),
}
EVERY = 7
STATE = ("x", "v", "Q", "rho", "acc", "drhodt", "gradv")


def observed_run(dim, extra, hook, comm=None, blocks=3):
    cfg = reduced_config(n_side=20 if dim == 2 else 9, dim=dim, shear_rate=2.0, C2=0.3, C4=3.0, extra=extra)
    sim = Simulation(cfg, comm=comm, **quiet)
    if hook:
        sim.stepper.virials_at = lambda s: s % EVERY == 0
    rows, by_step = [], []
    for _ in range(blocks):
        sim.advance(EVERY)
        by_step.append(sim.rates.virials_step == sim.step)
        rows.append(sim.observables())
    return sim, rows, by_step


def assert_same(a, b):
    (sa, ra, _), (sb, rb, _) = a, b
    n = sa.state.n_owned
    assert n == sb.state.n_owned
    for name in STATE + tuple(f for f in ("E", "Nd", "conf") if f in sa.state.fields):
        assert np.array_equal(getattr(sa.state, name)[:n], getattr(sb.state, name)[:n]), name
    for x, y in zip(ra, rb):
        for k in x:
            if k != "wall_seconds":
                assert np.array_equal(np.asarray(x[k]), np.asarray(y[k]), equal_nan=True), k


@pytest.mark.parametrize("case", list(CASES))
def test_virials_of_the_step_equal_those_of_a_pass_of_their_own(case):
    dim, extra = CASES[case]
    hooked = observed_run(dim, extra, True)
    plain = observed_run(dim, extra, False)
    assert all(hooked[2]) and not any(plain[2])  # the test has teeth: the step summed them, resp. observables()
    assert np.any(hooked[1][-1]["pressure_conservative"] != 0.0)
    assert_same(hooked, plain)


def test_particle_shifting_takes_the_virials_after_the_shift():
    """Shifting moves the particles after the rates: the step leaves the virials to observables()."""
    extra = ("sph.shifting=0.01", "fluid.pressure_offset=100.0", "sph.density=summation")
    hooked = observed_run(2, extra, True)
    plain = observed_run(2, extra, False)
    assert not any(hooked[2])
    assert_same(hooked, plain)


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("case", ["paper_2d", "full_2d", "deterministic_2d"])
def test_virials_of_the_step_on_several_ranks(case, comm):
    """The overlapped 2D step (halo received between the owned and the ghost part) and the others."""
    dim, extra = CASES[case]
    hooked = observed_run(dim, extra, True, comm)
    plain = observed_run(dim, extra, False, comm)
    assert all(hooked[2]) and not any(plain[2])
    assert_same(hooked, plain)
