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
from parsph.experiments.channel import peak, row_profile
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


def follows_series(sim, side, scale, **drive):
    """Advance to t = 0.05, 0.1, 0.2, 0.5 and 1 viscous times, asserting at each that the row profile is
    within 1 % of `scale` of theory.channel_startup_profile with `drive` (g, u_top); returns the last
    (y, u)."""
    nu = sim.d.eta / sim.d.rho0
    for t in (0.05, 0.1, 0.2, 0.5, 1.0):
        sim.advance(int(round(t * H * H / nu / sim.dt)) - sim.step)
        y, u = row_profile(sim, side)
        exact = theory.channel_startup_profile(y, sim.time, H, nu, **drive)
        assert np.max(np.abs(u - exact)) < 0.01 * scale, t
    return y, u


def test_poiseuille_startup_and_momentum_balance():
    """Start-up from rest under g: the row profile within 1 % of u_max of the series at t = 0.05 ... 1
    viscous times; the velocity extrapolated to the wall within 1 % of the centre's; in the steady state
    the walls carry the body force on the fluid's mass to 1 %."""
    side, u_max = 40, 1.0
    g = 8.0 * ETA * u_max / H ** 2
    sim = Simulation(channel(side, ["body_force.kind=uniform", f"body_force.magnitude={g}"]), **quiet)
    y, u = follows_series(sim, side, u_max, g=g)
    # no slip: the parabola through the three rows next to each wall, at the wall
    for rows, wall in ((slice(0, 3), 0.0), (slice(-3, None), H)):
        at_wall = np.polyval(np.polyfit(y[rows], u[rows], 2), wall)
        assert abs(at_wall) < 0.01 * u[side // 2]
    forces, _ = sim.rates.wall_forces()
    fluid_mass = sim.d.mass * sim.d.n_particles
    assert abs(forces[:, 0].sum() / (g * fluid_mass) - 1.0) < 0.01
    assert forces[0, 0] == pytest.approx(forces[1, 0], rel=0.01)  # the flow is symmetric


def test_couette_startup_and_wall_stress():
    """The top wall set moving at U at t = 0: the profile within 1 % of U of the series, and the steady
    stress on each wall within 1 % of eta U/H (the fluid drags the bottom wall along, holds the top back)."""
    side, U = 20, 1.0
    sim = Simulation(channel(side, [f"walls.velocity_top={U}"]), **quiet)
    follows_series(sim, side, U, u_top=U)
    stress = sim.rates.wall_forces()[0][:, 0] / np.asarray(sim.walls.wetted)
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


# the energy equation next to walls: the isothermal pressure c_s^2 rho, sample dumbbells, c_v = 1
HEAT = "energy.model=non_isothermal energy.pressure=isothermal polymer.representation=samples energy.c_v_reduced=1.0"


@pytest.mark.parametrize("setting, words", [
    ("lees_edwards.shear_rate=1.0", "exclusive"),
    ("sph.subtract_mean_stress=true", "not force-free"),
    ("energy.model=non_isothermal polymer.representation=samples", "energy.pressure = 'isothermal'"),
    ("walls.temperature=[1.0,1.0]", "need energy.model = 'non_isothermal'"),
    (f"{HEAT} walls.temperature=[1.0]", "one temperature per body"),
    (f"{HEAT} walls.temperature=[1.0,0.0]", "positive"),
    ("walls.layers=2", "do not fill"),
])
def test_walls_refuse_what_does_not_work_next_to_them(setting, words):
    with pytest.raises(ConfigError, match=words):
        channel(20, setting.split())


def row_temperature(sim, side):
    """theta averaged over each lattice row of the channel (y, theta)."""
    st, d = sim.state, sim.d
    n = st.n_owned
    rows = np.clip(np.floor(st.x[:n, 1] / (H / side)).astype(int), 0, side - 1)
    theta = st.E[:n] / (d.mass * d.c_v)
    return (np.arange(side) + 0.5) * H / side, np.bincount(rows, theta, side) / np.bincount(rows, None, side)


def test_conduction_between_walls_at_two_temperatures():
    """Fluid at rest between walls at 1.1 and 0.9 T0 (walls.temperature), from 1 T0: theta(y, t) within 1 %
    of the temperature difference of the heat equation's series (theory.channel_startup_profile with the
    diffusivity kappa/(rho c_v); measured 0.58 % at t = 0.005 H^2 rho c_v/kappa, 0.3 % at 0.01, 3e-5
    steady; 3.4 % at 20^2), and the internal energy kept (the walls are symmetric about 1)."""
    side, kappa = 40, 0.5
    sim = Simulation(channel(side, [*HEAT.split(), f"energy.conductivity_reduced={kappa}",
                                    "walls.temperature=[1.1, 0.9]"]), **quiet)
    alpha = kappa / (sim.d.rho0 * sim.d.c_v)
    E0 = sim.state.E[:sim.state.n_owned].sum()
    for t in (0.005, 0.01, 0.02, 0.05, 0.1, 0.3):
        sim.advance(int(round(t * H * H / alpha / sim.dt)) - sim.step)
        y, theta = row_temperature(sim, side)
        exact = 1.0 + theory.channel_startup_profile(y, sim.time, H, alpha, u_bottom=0.1, u_top=-0.1)
        assert np.max(np.abs(theta - exact)) < 0.01 * 0.2, t
    assert abs(sim.state.E[:sim.state.n_owned].sum() / E0 - 1.0) < 1e-6


def couette_with_heat(side, kappa, temperature, U=1.0):
    """Plane Couette flow (top wall at U) with the energy equation, run to t = 20 (two viscous times
    H^2 rho/eta: the flow is steady)."""
    sim = Simulation(channel(side, [*HEAT.split(), f"energy.conductivity_reduced={kappa}", f"walls.velocity_top={U}",
                                    f"walls.temperature={temperature}"]), **quiet)
    sim.advance(int(round(20.0 / sim.dt)))
    return sim


def test_adiabatic_walls_keep_the_heat_of_the_moving_wall():
    """Steady plane Couette flow between adiabatic walls (walls.temperature = []), 20^2: the internal and
    kinetic energy gain over 2 lambda_H equals the moving wall's work, integral of -F_top U dt, to 1e-3
    (measured 7e-5: no heat is conducted into the walls)."""
    U = 1.0
    sim = couette_with_heat(20, 0.5, "[]", U)
    d = sim.d

    def energy():
        st = sim.state
        return st.E[:st.n_owned].sum() + 0.5 * d.mass * np.sum(st.v[:st.n_owned] ** 2)
    before, work, chunk = energy(), 0.0, 10
    force = sim.rates.wall_forces()[0][1, 0]
    for _ in range(int(round(2.0 / sim.dt)) // chunk):
        sim.advance(chunk)
        now = sim.rates.wall_forces()[0][1, 0]
        work -= 0.5 * (force + now) * U * chunk * sim.dt
        force = now
    assert work > 0.0
    assert abs((energy() - before) / work - 1.0) < 1e-3


def test_viscous_heating_between_walls_at_a_fixed_temperature():
    """Steady plane Couette flow (U = 1, eta = 0.1, kappa = 0.1) between walls held at T0, 40^2: the
    temperature the Brinkman profile 1 + eta U^2 y (H - y)/(2 kappa H^2) to 2 % of its rise at the centre
    (measured 0.91 %; 1.9 % at 20^2, 0.88 % at 40^2 with kappa = 0.5)."""
    side, kappa, U = 40, 0.1, 1.0
    sim = couette_with_heat(side, kappa, "[1.0, 1.0]", U)
    y, theta = row_temperature(sim, side)
    rise = sim.d.eta * U * U / (2.0 * kappa * H * H)
    assert np.max(np.abs(theta - (1.0 + rise * y * (H - y)))) < 0.02 * rise * H * H / 4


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
    st.x[victim, 1] = -0.6 * sim.d.spacing[1]  # past half a spacing beyond the wall: onto its first solid row
    with pytest.raises(RuntimeGuardError, match=f"ids {int(st.gid[victim])} "):
        sim.domain.rebuild(st, sim.step)


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("dim, heat", [(2, False), (3, False), (2, True)])
def test_channel_on_several_ranks_equals_one_rank(comm, dim, heat):
    """Poiseuille under g with a moving top wall, deterministic mode: 300 steps on P ranks equal one rank
    bitwise per particle id, and so do the wall forces (2D, 3D with a z period, and 2D with the energy
    equation between walls at two temperatures)."""
    from mpi4py import MPI
    from util import gather_state
    shape = [] if dim == 2 else ["box.dim=3", f"box.lengths=[{H}, {H}, 0.75]", f"sph.n_particles={12 * 12 * 9}",
                                 f"sph.cutoff={3.0 / 12}", f"sph.skin={0.5 / 12}"]
    energy = [*HEAT.split(), "energy.conductivity_reduced=0.05", "walls.temperature=[1.2, 0.9]"] if heat else []
    cfg = channel(24, ["body_force.kind=uniform", "body_force.magnitude=0.8", "walls.velocity_top=0.5",
                       "run.deterministic=true", *shape, *energy])
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    for _ in range(3):
        ref.advance(100)
        par.advance(100)
        assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(ref.rates.wall_forces(), par.rates.wall_forces()))
    fields = ("x", "v", "Q", "rho", "acc", "gradv") + (("E",) if heat else ())
    a, b = gather_state(ref, fields), gather_state(par, fields)
    assert par.domain.n_builds == ref.domain.n_builds > 3
    assert all(np.array_equal(a[f], b[f]) for f in ("gid",) + fields)


def finite_difference_oldroyd_b(t_end, H, rho, eta_s, eta_p, lam, g, cells=200, steps=4000):
    """Start-up of Oldroyd-B Poiseuille flow by Crank-Nicolson on a staggered grid (u at the nodes,
    tau_xy between them): an independent check of theory.oldroyd_b_channel_startup. Returns u(H/2, t_end)."""
    h = H / cells
    nu, nu_ = cells - 1, cells  # interior velocity nodes, stress cells
    A = np.zeros((nu + nu_, nu + nu_))
    for i in range(nu):  # du_i/dt = g + (eta_s/rho) (u_{i+1} - 2 u_i + u_{i-1})/h^2 + (tau_{i+1/2} - tau_{i-1/2})/(rho h)
        A[i, i] = -2.0 * eta_s / (rho * h * h)
        if i > 0:
            A[i, i - 1] = eta_s / (rho * h * h)
        if i < nu - 1:
            A[i, i + 1] = eta_s / (rho * h * h)
        A[i, nu + i + 1] = 1.0 / (rho * h)
        A[i, nu + i] = -1.0 / (rho * h)
    for c in range(nu_):  # dtau_c/dt = (eta_p (u_{c+1} - u_c)/h - tau_c)/lam, u = 0 at the walls
        if c < nu:
            A[nu + c, c] += eta_p / (lam * h)
        if c > 0:
            A[nu + c, c - 1] -= eta_p / (lam * h)
        A[nu + c, nu + c] = -1.0 / lam
    b = np.zeros(nu + nu_)
    b[:nu] = g
    dt = t_end / steps
    eye = np.eye(nu + nu_)
    step = np.linalg.solve(eye - 0.5 * dt * A, eye + 0.5 * dt * A)
    forcing = np.linalg.solve(eye - 0.5 * dt * A, dt * b)
    z = np.zeros(nu + nu_)
    for _ in range(steps):
        z = step @ z + forcing
    return z[cells // 2 - 1]


@pytest.mark.parametrize("t", [0.25, 0.5, 1.5])
def test_oldroyd_b_reference_against_finite_differences(t):
    """The mode solution against an independent Crank-Nicolson solution (E = 1, beta = 0.5), and its
    Newtonian limit against channel_startup_profile."""
    H, rho, eta_s, eta_p, lam, g = 1.0, 1.0, 0.5, 0.5, 1.0, 8.0
    u_modes = theory.oldroyd_b_channel_startup([0.5], t, H, rho, eta_s, eta_p, lam, g)[0][0]
    assert u_modes == pytest.approx(finite_difference_oldroyd_b(t, H, rho, eta_s, eta_p, lam, g), rel=2e-4)
    newtonian = theory.oldroyd_b_channel_startup([0.3, 0.5], t, H, rho, 1.0, 0.0, lam, g)[0]
    assert np.allclose(newtonian, theory.channel_startup_profile(np.array([0.3, 0.5]), t, H, 1.0, g=g), rtol=1e-6)


def test_oldroyd_b_poiseuille_startup_conformation():
    """Oldroyd-B (conformation tensor) start-up at E = lam eta/(rho H^2) = 1, beta = eta_s/eta = 0.5,
    Re = Wi = 1: the centre-line velocity within 2 % of u_steady of Waters & King's solution at every
    0.05 lambda_H to t = 3 (its overshoot to 1.56 u_steady at t = 0.46 and the damped oscillation), and
    the overshoot's height and time within 2 %."""
    side = 40
    eta_s, eta_p, C2, g = 0.5, 0.5, 0.1, 8.0
    sim = Simulation(channel(side, ["polymer.stress_feedback=true", f"fluid.eta={eta_s}", f"polymer.C2={C2}",
                                    f"polymer.C4={eta_p / C2 ** 2}", "body_force.kind=uniform",
                                    f"body_force.magnitude={g}"]), **quiet)
    assert sim.cfg["polymer"]["representation"] == "conformation" and sim.d.eta_p == pytest.approx(eta_p)
    u_steady = g * H * H / (8.0 * (eta_s + eta_p))
    times, measured, exact = [], [], []
    for k in range(1, 301):
        t = 0.01 * k
        sim.advance(int(round(t / sim.dt)) - sim.step)
        y, u = row_profile(sim, side)
        times.append(sim.time)
        measured.append(u[side // 2 - 1:side // 2 + 1].mean())
        exact.append(theory.oldroyd_b_channel_startup(y[side // 2 - 1:side // 2 + 1], sim.time, H, 1.0, eta_s,
                                                      eta_p, 1.0, g)[0].mean())
    times, measured, exact = np.array(times), np.array(measured), np.array(exact)
    assert np.max(np.abs(measured - exact)) < 0.02 * u_steady
    peak_measured, peak_exact = peak(times, measured), peak(times, exact)
    assert peak_exact[1] / u_steady > 1.5  # a clear overshoot
    assert peak_measured[1] == pytest.approx(peak_exact[1], rel=0.02)
    assert peak_measured[0] == pytest.approx(peak_exact[0], rel=0.02)



def test_oldroyd_b_poiseuille_startup_samples():
    """The same start-up with K = 8 Hookean sample dumbbells per particle (stress feedback on, the sample
    mean), 8 seeds: the seeds' mean centre-line velocity within 3 standard errors (from the seeds'
    scatter) + 2 % of u_steady of Waters & King at every 0.01 lambda_H to t = 3, and the overshoot's
    height and time within 2 % (+ 3 SE for the height); measured 1.75 % beyond 3 SE."""
    from parsph.experiments.channel import run_oldroyd_b
    r = run_oldroyd_b(40, samples=8, replicas=8)
    assert r["replicas"] == 8 and r["se_max"] > 0.0
    assert r["beyond_3se"] < 0.02
    (t_peak, u_peak), (t_exact, u_exact) = r["peak"], r["peak_exact"]
    assert abs(u_peak / u_exact - 1.0) < 0.02 + 3.0 * r["se_max"] / u_exact
    assert abs(t_peak / t_exact - 1.0) < 0.02


def steady_shear_stress(law, rates, b=10.0, alpha=0.3):
    """tau_xy / C3 of the law's own conformation equation in steady simple shear at the shear rates
    `rates` (lambda_H = 1, c in units of C2^2), from c = 1 by RK4 to t = 40 (40 relaxation times; all the
    rates at once): written here from the equations of docs/physics.md, not from parsph's kernels."""
    c = np.tile(np.eye(2), (len(rates), 1, 1))
    G = np.zeros((len(rates), 2, 2))
    G[:, 1, 0] = rates

    def rhs(c):
        adv = np.transpose(G, (0, 2, 1)) @ c + c @ G
        if law == "fene_p":
            f = 1.0 / (1.0 - np.trace(c, axis1=1, axis2=2) / b)
            return adv - (f[:, None, None] * c - np.eye(2))
        d = c - np.eye(2)
        return adv - d - alpha * d @ d
    dt = 2e-3
    for _ in range(int(40 / dt)):
        k1 = rhs(c)
        k2 = rhs(c + 0.5 * dt * k1)
        k3 = rhs(c + 0.5 * dt * k2)
        k4 = rhs(c + dt * k3)
        c = c + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    f = 1.0 / (1.0 - np.trace(c, axis1=1, axis2=2) / b) if law == "fene_p" else np.ones(len(rates))
    return f * c[:, 0, 1]


@pytest.mark.parametrize("law, parameter", [("fene_p", "polymer.fene_b=10"), ("giesekus", "polymer.giesekus_alpha=0.3")])
def test_steady_poiseuille_flow_of_shear_thinning_laws(law, parameter):
    """FENE-P (b = 10) and Giesekus (alpha = 0.3), conformation tensor, in the channel of the Oldroyd-B
    start-up (eta_s = eta_p = 0.5, lambda_H = 1, g = 8: the wall's shear rate ~4/lambda_H): the steady
    profile (t = 8) within 2 % of u_max (the issue's target for viscoelastic channel flow; measured 1.0 %
    and 0.83 % at 40^2, 0.56 % and 0.51 % at 80^2) of the viscometric solution, which in fully developed
    channel flow is exact: the shear stress rho g (H/2 - y) = eta_s gdot + tau_xy(gdot) with tau_xy(gdot)
    of the law's steady simple shear (steady_shear_stress), integrated from the wall. Both laws thin
    enough that the Oldroyd-B profile misses theirs by over 20 % (the test tells them apart)."""
    side = 40
    eta_s, eta_p, C2, g = 0.5, 0.5, 0.1, 8.0
    sim = Simulation(channel(side, ["polymer.stress_feedback=true", f"fluid.eta={eta_s}", f"polymer.C2={C2}",
                                    f"polymer.C4={eta_p / C2 ** 2}", "body_force.kind=uniform",
                                    f"body_force.magnitude={g}", f"polymer.constitutive={law}", parameter]), **quiet)
    C3 = sim.d.C3
    rates = np.linspace(0.0, 12.0, 241)
    stress = eta_s * rates + C3 * steady_shear_stress(law, rates)
    assert np.all(np.diff(stress) > 0)  # invertible: one shear rate per stress
    y_fine = np.linspace(0.0, H / 2, 2001)
    gdot = np.interp(sim.d.rho0 * g * (H / 2 - y_fine), stress, rates)
    assert gdot[0] < rates[-1]
    u_half = np.concatenate(([0.0], np.cumsum(0.5 * (gdot[1:] + gdot[:-1]) * np.diff(y_fine))))
    sim.advance(int(round(8.0 / sim.dt)))
    y, u = row_profile(sim, side)
    exact = np.interp(np.minimum(y, H - y), y_fine, u_half)
    u_max = exact.max()
    newtonian = g * y * (H - y) / (2.0 * (eta_s + eta_p))  # Oldroyd-B's steady profile
    assert np.max(np.abs(newtonian - exact)) > 0.2 * u_max
    assert np.max(np.abs(u - exact)) < 0.02 * u_max


def test_cylinder_drag_converges_and_the_forces_balance():
    """The confined cylinder (R/H = 0.5, parsph.experiments.cylinder) at 8 and 12 spacings per radius: the
    walls and the cylinder carry the body force on the fluid to 1 %, and the drag coefficient moves
    towards the benchmark's 132.36 as the resolution grows."""
    from parsph.experiments import cylinder
    coarse, finer = cylinder.run(8, 8.0, 6.0), cylinder.run(12, 8.0, 6.0)
    for r in (coarse, finer):
        assert abs(r["balance"] - 1.0) < 0.01
        assert abs(r["last_change"]) < 1e-3  # steady
        assert r["Re"] < 0.05
    assert abs(finer["deviation"]) < abs(coarse["deviation"])


@pytest.mark.parametrize("per_radius", [16, 24, 32])
def test_cylinder_oldroyd_b_runs_hold_the_conformation_diffusion_fixed(per_radius):
    """The Oldroyd-B cylinder's D_c is 5/512 R^2/lam at every resolution: the smooth preset's
    0.15625 rc^2 at 16 per radius (rc = R/4), so the 16-per-radius runs are the preset's; --set still wins."""
    from parsph.config import SMOOTH_CONFORMATION_DIFFUSION_NUMBER, resolve
    from parsph.experiments import cylinder
    extra = cylinder.oldroyd_b_settings(0.3, 6.0)[0]
    d = resolve(cylinder.cylinder_config(per_radius, 8.0, 1.0, extra))
    assert d.conformation_diffusivity == 5.0 / 512.0
    assert d.conformation_diffusivity == SMOOTH_CONFORMATION_DIFFUSION_NUMBER * (4.0 / 16) ** 2
    preset = resolve(cylinder.cylinder_config(per_radius, 8.0, 1.0))
    assert (preset.conformation_diffusivity == d.conformation_diffusivity) == (per_radius == 16)
    mine = resolve(cylinder.cylinder_config(per_radius, 8.0, 1.0, [*extra, "polymer.conformation_diffusivity=0.002"]))
    assert mine.conformation_diffusivity == 0.002


def torque_from_the_fluid_side(sim):
    """Per body the force and z torque of the fluid on it, summed pair by pair from the fluid's side: each
    (fluid f, solid s) pair within rc as a one-entry gather list of a copy of row f, its force -m f_fs
    applied at x_s, the lever x_s - c (periodic along x) about the closed-form cylinder centre."""
    from parsph.kernels import pairs
    st, dom, d, walls = sim.state, sim.domain, sim.d, sim.walls
    first, end = dom.solid_range(st)
    solid, fluid = [], []
    for s in range(first, end):
        for e in range(dom.solid_start[s - first], dom.solid_start[s - first + 1]):
            f = dom.solid_rows[e]
            if np.sum((st.x[f] - st.x[s]) ** 2) < d.cutoff ** 2:
                solid.append(s)
                fluid.append(f)
    solid, fluid = np.array(solid), np.array(fluid)
    P = len(fluid)
    stack = [np.concatenate((a[fluid], a[:st.n_total])) for a in (st.x, st.v_pred, st.rho_pred, st.stress_rho2)]
    acc = np.zeros((P, d.dim))
    pairs.compute_rates_gather(*stack, P, np.arange(P + 1, dtype=np.int64), (solid + P).astype(np.int32), d.cutoff,
                               sim.rates.cw, sim.rates.kernel_id, d.mass, d.visc_a, d.visc_ab, acc, np.zeros(P),
                               np.zeros((P, d.dim, d.dim)))
    on_solid = -d.mass * acc
    body = walls.body[st.gid[solid] - walls.gid_base]
    forces, torques = np.zeros((walls.n_bodies, d.dim)), np.full(walls.n_bodies, np.nan)
    for b in range(walls.n_bodies):
        mine = body == b
        forces[b] = on_solid[mine].sum(axis=0)
        if b >= 2 * walls.channel:
            cx, cy, _ = walls.cylinders[b - 2 * walls.channel]
            lever = st.x[solid[mine], :2] - (cx, cy)
            lever[:, 0] -= np.round(lever[:, 0] / d.lengths[0]) * d.lengths[0]
            torques[b] = np.sum(lever[:, 0] * on_solid[mine, 1] - lever[:, 1] * on_solid[mine, 0])
    return forces, torques


@pytest.mark.parametrize("cylinders", [[0.2, 0.62, 0.25, 1.2, 0.38, 0.25], [1.0, 0.5, 0.25]])
def test_wall_forces_and_torques_equal_the_pair_sums_from_the_fluid_side(cylinders):
    """Rates.wall_forces (per solid particle, the solid's side of the pairs) against the sum over every
    fluid-solid pair from the fluid's side (Newton's third law), with the torque about each cylinder's
    axis: two off-centre cylinders (one across the periodic x boundary) under a body force and a moving
    wall, to round-off; a cylinder centred in a symmetric Poiseuille flow feels no torque."""
    moving = cylinders[0] != 1.0
    cfg = channel(40, ["body_force.kind=uniform", "body_force.magnitude=0.8", "box.lengths=[2, 1]",
                       "sph.n_particles=3200", f"walls.cylinders={cylinders}",
                       f"walls.velocity_top={0.5 if moving else 0.0}"])
    sim = Simulation(cfg, **quiet)
    sim.advance(300)
    forces, torques = sim.rates.wall_forces()
    want_forces, want_torques = torque_from_the_fluid_side(sim)
    scale = np.abs(want_forces).max()
    assert np.abs(forces - want_forces).max() < 1e-12 * scale
    assert np.isnan(torques[:2]).all() and np.isnan(want_torques[:2]).all()
    radius = cylinders[2]
    if moving:
        assert np.abs(want_torques[2:]).min() > 1e-3 * scale * radius  # off-centre: a torque to check
        assert np.abs(torques[2:] - want_torques[2:]).max() < 1e-12 * scale * radius
    else:  # the lattice, the cylinder and the flow are mirror images about y = 1/2
        assert abs(torques[2]) < 1e-9 * scale * radius


@pytest.mark.parametrize("n_tensor", [0, 4])
def test_the_2d_solid_extrapolation_is_the_general_loop_bit_for_bit(n_tensor):
    """pairs.extrapolate_solid_rows in 2D (scalar sums, compacted neighbours) against its loops over D on the
    same state: a channel with two cylinders under a body force after 300 steps, the fluid's stress columns
    made uneven so that the fit's slopes matter; the solid rows' v, rho and fitted columns equal bitwise."""
    from parsph.kernels import pairs
    cfg = channel(40, ["body_force.kind=uniform", "body_force.magnitude=0.8", "box.lengths=[2, 1]",
                       "sph.n_particles=3200", "walls.cylinders=[0.2, 0.62, 0.25, 1.2, 0.38, 0.25]"])
    sim = Simulation(cfg, **quiet)
    sim.advance(300)
    st, d, dom, rates = sim.state, sim.d, sim.domain, sim.rates
    first, end = dom.solid_range(st)
    aux = st.aux.copy()
    aux[:first] += np.random.default_rng(3).normal(size=aux[:first].shape)
    got = []
    for loop in (pairs._extrapolate_solid_rows_2d, pairs._extrapolate_solid_rows_nd):
        v, rho, a = st.v_pred.copy(), st.rho_pred.copy(), aux.copy()
        args = (st.x, v, rho, a, first, end, dom.solid_start, dom.solid_rows, dom.solid_velocity[:dom.n_solid],
                dom.solid_surface, rates._wall_gravity[1], d.cutoff, rates.cw, rates.kernel_id, d.mass, 1.0 / d.C5,
                d.rho0, n_tensor, rates.walls.half_spacing)
        loop(*(args + ((-1, dom.solid_temperature) if loop is pairs._extrapolate_solid_rows_nd else ())))
        got.append((v[first:end], rho[first:end], a[first:end, :max(n_tensor, 1)]))
    assert end - first > 500
    if n_tensor:
        assert np.abs(got[0][2]).max() > 0.0  # a fit to compare
    for mine, general in zip(*got):
        assert np.array_equal(mine, general)


PERIODIC_CYLINDER = ["box.lengths=[2, 2]", "sph.n_particles=6400", "lees_edwards.shear_rate=0.0", "run.t_end=100",
                     "run.progress_seconds=0", "body_force.kind=uniform", "body_force.magnitude=0.1",
                     "polymer.stress_feedback=false", "fluid.input_units=reduced", "fluid.eta=1", "fluid.c_s=10",
                     "sph.cutoff=0.1", "sph.skin=0.0125", "walls.cylinders=[1, 1, 0.4]"]


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("box", ["channel", "periodic"])
def test_cylinder_across_slabs_equals_one_rank(comm, box):
    """A cylinder that spans the slabs (its solid particles travel in the solid halo), in the channel and
    in a periodic box (the halo then also wraps in y), deterministic mode: 200 steps on P ranks equal one
    rank bitwise, and so do the forces on every body."""
    from mpi4py import MPI
    from parsph.experiments import cylinder
    from util import gather_state
    cfg = (cylinder.cylinder_config(8, 8.0, 10.0, ["run.deterministic=true"]) if box == "channel" else
           config.load_discretised(None, [*PERIODIC_CYLINDER, "run.deterministic=true"], "smooth"))
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    assert par.domain.n_solid < par.walls.n_solid or comm.Get_size() == 1
    for k in range(2):
        ref.advance(100)
        par.advance(100)
        if box == "channel" and k == 0:  # slabs balanced by particle count (fluid and solid): the cylinder's is wider
            load = comm.allgather(par.state.n_owned + par.domain.n_solid)
            assert max(load) < 1.03 * np.mean(load), load
        assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(ref.rates.wall_forces(), par.rates.wall_forces()))
    a, b = gather_state(ref), gather_state(par)
    assert all(np.array_equal(a[f], b[f]) for f in ("gid", "x", "v", "rho", "acc"))


def test_slab_bounds_balance_the_particle_count_and_keep_the_halo_width():
    """domain.slab_bounds: without counts (no walls) the equal slabs Ly r / P, bit for bit; with the
    counts per lattice row, bounds on row edges whose slabs hold shares within one row's count of the
    mean, every slab at least the halo width thick even where the count is concentrated in one row,
    and the equal slabs when the rows cannot hold P halo widths."""
    from parsph.domain import slab_bounds
    for P in (1, 2, 3, 5):
        assert np.array_equal(slab_bounds(4.0, P, 0.3), np.append(4.0 * np.arange(P) / P, 4.0))
    rng = np.random.default_rng(5)
    per_row = rng.integers(10, 60, size=64)
    for P in (2, 3, 4, 7):
        b = slab_bounds(4.0, P, 0.3, per_row)
        edges = np.round(b / (4.0 / 64)).astype(int)
        assert np.allclose(b, edges * (4.0 / 64), rtol=0, atol=1e-15) and b[0] == 0.0 and b[-1] == 4.0
        shares = np.add.reduceat(per_row, edges[:-1])
        assert np.all(np.abs(shares - per_row.sum() / P) <= per_row.max()), (P, shares)
        assert np.all(np.diff(b) >= 0.3)
    heavy = np.ones(64, int)
    heavy[30] = 10 ** 6  # all the load in one row: the slabs around it still a halo width thick
    b = slab_bounds(4.0, 4, 0.3, heavy)
    assert np.all(np.diff(b) >= 0.3 - 1e-12)
    assert np.array_equal(slab_bounds(4.0, 4, 1.01, per_row), np.append(np.arange(4.0), 4.0))


def test_profile_tool_against_the_couette_series(tmp_path):
    """python -m parsph profile on a channel run's last snapshot: the row profile against the start-up
    series at the snapshot's time (within 1 % of U, the Couette start-up target), the files written; and
    bad input (no snapshot) refused with exit 2."""
    from parsph.experiments import profile
    cfg = channel(20, ["walls.velocity_top=1.0", "run.t_end=2.0", "output.snapshot_times=[2.0]"])
    Simulation(cfg, out_dir=tmp_path / "run", **quiet).run()
    assert profile.main([str(tmp_path / "run")]) == 0
    header = (tmp_path / "run" / "profile.txt").read_text().splitlines()
    assert "Newtonian start-up series" in header[0]
    assert float(header[1].split("=")[-1]) < 0.01
    assert (tmp_path / "run" / "profile.png").stat().st_size > 0
    table = np.loadtxt(tmp_path / "run" / "profile.txt")
    # the passive dumbbells' stress is listed, without a theory (they do not act on this Newtonian flow)
    assert table.shape == (20, 5) and np.all(np.isfinite(table[:, 3])) and np.all(np.isnan(table[:, 4]))
    assert profile.main([str(tmp_path / "nothing")]) == 2


def test_snapshots_hold_the_solid_particles_with_their_body(tmp_path):
    """A snapshot of a channel with a cylinder: the fluid's rows (ids 0 ... N-1, body -1), then every solid
    particle (body 0 bottom, 1 top, 2 the cylinder) at its closed-form position, with its body's velocity."""
    from parsph.io.snapshot import read_snapshot
    cfg = channel(20, ["walls.velocity_top=1.0", "walls.cylinders=[0.5, 0.5, 0.2]", "run.t_end=0.2",
                       "output.snapshot_times=[0.2]"])
    sim = Simulation(cfg, out_dir=tmp_path / "run", **quiet)
    sim.run()
    snap = read_snapshot(sorted((tmp_path / "run" / "snapshots").glob("snap_*.h5"))[-1])
    N, walls = sim.d.n_particles, sim.walls
    assert len(snap["id"]) == N + walls.n_solid and np.array_equal(snap["id"], np.arange(N + walls.n_solid))
    assert np.all(snap["body"][:N] == -1) and np.array_equal(snap["body"][N:], walls.body)
    gap = snap["r"][N:] - walls.positions(int(snap["attrs"]["step"]))
    gap[:, 0] -= np.round(gap[:, 0] / H) * H  # the same place across the x period
    assert np.max(np.abs(gap)) < 1e-12
    assert np.array_equal(snap["v"][N:], walls.velocity)
    assert np.bincount(walls.body).tolist() == [20 * sim.d.wall_layers] * 2 + [int(np.sum(walls.body == 2))]
    import h5py
    with h5py.File(tmp_path / "run" / "timeseries.h5", "r") as f:  # per body: force, shear stress, torque
        n_rows = len(f["step"])
        assert n_rows > 1 and f["wall_force"].shape == (n_rows, 3, 2) and f["wall_torque"].shape == (n_rows, 3)
        torque, force = f["wall_torque"][-1], f["wall_force"][-1]
        assert np.isnan(torque[:2]).all() and np.isfinite(torque[2]) and torque[2] != 0.0
        assert np.allclose(f["wall_shear_stress"][-1], force[:, 0] / np.asarray(walls.wetted), rtol=1e-14)
