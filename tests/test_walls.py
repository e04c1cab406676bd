"""Walls (walls.kind = 'channel'): Newtonian start-up of plane Poiseuille and plane Couette flow against
the series solutions (parsph.theory, written from the heat equation, not from the solver), the force on
the walls against the body force, the refusals, the crossing guard, and the same run on 1, 2 and 3
ranks (docs/validation.md#walls-and-channel-flows).

Tolerances: the issue's targets (1 % of the maximum velocity, 1 % of the wall stress and of the
momentum balance), not fitted to the results.
"""
import numpy as np
import pytest

from parsph import config, theory
from parsph.errors import ConfigError, RuntimeGuardError
from parsph.simulation import Simulation

quiet = dict(log=lambda *a: None)
H, ETA = 1.0, 0.1  # channel height [L0], viscosity [rho0 L0 v0]: viscous time H^2/nu = 10 lambda_H


def channel(side, extra=(), discretisation="smooth"):
    """side^2 particles in the unit channel, rc = 4 spacings, Mach 0.05 at a velocity scale 1."""
    return config.load_discretised(None, [
        f"box.lengths=[{H}, {H}]", f"sph.n_particles={side * side}", "walls.kind=channel",
        "lees_edwards.shear_rate=0.0", "run.progress_seconds=0", "run.t_end=100", "polymer.stress_feedback=false",
        "fluid.input_units=reduced", f"fluid.eta={ETA}", "fluid.c_s=20", f"sph.cutoff={4.0 / side}",
        f"sph.skin={0.5 / side}", *extra], discretisation)


def row_profile(sim, side):
    """The fluid's mean u_x in each lattice row (y bins of one spacing) and the bin centres."""
    st = sim.state
    n = st.n_owned
    rows = np.clip((st.x[:n, 1] / H * side).astype(int), 0, side - 1)
    u = np.bincount(rows, st.v[:n, 0], side) / np.bincount(rows, None, side)
    return (np.arange(side) + 0.5) * H / side, u


def test_poiseuille_startup_and_momentum_balance():
    """Start-up from rest under g: the row profile within 1 % of u_max of the series at t = 0.05 ... 1
    viscous times; the velocity extrapolated to the wall within 1 % of the centre's; in the steady state
    the walls carry the body force on the fluid's mass to 1 %."""
    side, u_max = 40, 1.0
    g = 8.0 * ETA * u_max / H ** 2
    sim = Simulation(channel(side, ["body_force.kind=uniform", f"body_force.magnitude={g}"]), **quiet)
    nu = sim.d.eta / sim.d.rho0
    for t in (0.05, 0.1, 0.2, 0.5, 1.0):
        sim.advance(int(round(t * H * H / nu / sim.dt)) - sim.step)
        y, u = row_profile(sim, side)
        exact = theory.channel_startup_profile(y, sim.time, H, nu, g=g)
        assert np.max(np.abs(u - exact)) < 0.01 * u_max, t
    # no slip: the parabola through the three rows next to each wall, at the wall
    for rows, wall in ((slice(0, 3), 0.0), (slice(-3, None), H)):
        at_wall = np.polyval(np.polyfit(y[rows], u[rows], 2), wall)
        assert abs(at_wall) < 0.01 * u[side // 2]
    forces = sim.rates.wall_forces()
    fluid_mass = sim.d.mass * sim.d.n_particles
    assert abs(forces[:, 0].sum() / (g * fluid_mass) - 1.0) < 0.01
    assert forces[0, 0] == pytest.approx(forces[1, 0], rel=0.01)  # the flow is symmetric


def test_couette_startup_and_wall_stress():
    """The top wall set moving at U at t = 0: the profile within 1 % of U of the series, and the steady
    stress on each wall within 1 % of eta U/H (the fluid drags the bottom wall along, holds the top back)."""
    side, U = 20, 1.0
    sim = Simulation(channel(side, [f"walls.velocity_top={U}"]), **quiet)
    nu = sim.d.eta / sim.d.rho0
    for t in (0.05, 0.1, 0.2, 0.5, 1.0):
        sim.advance(int(round(t * H * H / nu / sim.dt)) - sim.step)
        y, u = row_profile(sim, side)
        exact = theory.channel_startup_profile(y, sim.time, H, nu, u_top=U)
        assert np.max(np.abs(u - exact)) < 0.01 * U, t
    stress = sim.rates.wall_forces()[:, 0] / sim.walls.area
    bottom, top = theory.channel_wall_shear_stress(sim.d.eta, H, u_top=U)
    assert stress[0] == pytest.approx(bottom, rel=0.01)
    assert stress[1] == pytest.approx(top, rel=0.01)


def test_series_solution_limits():
    """The reference itself: zero at t = 0 (the body force's series), the steady parabola at large t, the
    wall speeds at the walls."""
    y = np.linspace(0.0, 1.0, 11)
    assert np.max(np.abs(theory.channel_startup_profile(y, 0.0, 1.0, 0.1, g=0.8))) < 1e-6
    steady = theory.channel_startup_profile(y, None, 1.0, 0.1, g=0.8)
    assert np.allclose(theory.channel_startup_profile(y, 200.0, 1.0, 0.1, g=0.8), steady, atol=1e-12)
    assert steady[5] == pytest.approx(0.8 / (8 * 0.1))
    couette = theory.channel_startup_profile(y, None, 1.0, 0.1, u_bottom=-1.0, u_top=2.0)
    assert couette[0] == -1.0 and couette[-1] == 2.0


@pytest.mark.parametrize("setting, words", [
    ("lees_edwards.shear_rate=1.0", "exclusive"),
    ("sph.subtract_mean_stress=true", "not force-free"),
    ("energy.model=non_isothermal polymer.representation=samples", "wall temperature"),
    ("walls.layers=2", "do not fill"),
])
def test_walls_refuse_what_does_not_work_next_to_them(setting, words):
    with pytest.raises(ConfigError, match=words):
        channel(20, setting.split())


def test_walls_refuse_the_lucy_kernel_and_stray_wall_speeds():
    with pytest.raises(ConfigError, match="pairing instability"):
        config.resolve(channel(20, discretisation="paper"))
    with pytest.raises(ConfigError, match="needs walls.kind"):
        config.load(assignments=["walls.velocity_top=1.0"])


def test_a_particle_through_the_wall_stops_the_run_with_its_id():
    sim = Simulation(channel(20), **quiet)
    sim.advance(2)
    st = sim.state
    victim = int(np.argmin(st.x[:st.n_owned, 1]))
    st.x[victim, 1] = -0.001
    with pytest.raises(RuntimeGuardError, match=f"ids {int(st.gid[victim])} "):
        sim.domain.rebuild(st, sim.step)


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
def test_channel_on_several_ranks_equals_one_rank(comm):
    """Poiseuille under g with a moving top wall, deterministic mode: 300 steps on P ranks equal one rank
    bitwise per particle id, and so do the wall forces."""
    from mpi4py import MPI
    from util import gather_state
    cfg = channel(24, ["body_force.kind=uniform", "body_force.magnitude=0.8", "walls.velocity_top=0.5",
                       "run.deterministic=true"])
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    for _ in range(3):
        ref.advance(100)
        par.advance(100)
        assert np.array_equal(ref.rates.wall_forces(), par.rates.wall_forces())
    a, b = gather_state(ref), gather_state(par)
    assert par.domain.n_builds == ref.domain.n_builds > 3
    assert all(np.array_equal(a[f], b[f]) for f in ("gid", "x", "v", "rho", "acc"))
