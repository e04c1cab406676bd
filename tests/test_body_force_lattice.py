"""tools/body_force_lattice.py: the lattice factors of the sinusoidal body-force start-up and one short
solver run against the lattice-corrected Newtonian solution (docs/validation.md#sinusoidal-body-force-start-up).

The script is imported by path (importlib), so these tests run the code that made the documented table.
"""
import math

import numpy as np
import pytest

from parsph.kernels.sph import kernel_factors
from util import load_script

K = 2.0 * math.pi
RC = 0.08
ETA = 0.01


@pytest.fixture(scope="module")
def bfl():
    return load_script("body_force_lattice")


def square_lattice_factors(bfl, kernel, n, density="summation", form="dimension", dim=2, k=K):
    h = RC / n
    a, ab = bfl.friction_coefficients(dim, ETA, 0.0, form)
    return bfl.lattice_factors(kernel, dim, RC, (h,) * dim, h ** dim, k, ETA, a, ab, density)


@pytest.mark.parametrize("kernel", ["lucy", "wendland_c2"])
def test_lattice_sums_approach_the_continuum_kernel_factors_as_rc_over_spacing_grows(bfl, kernel):
    """R_lat (friction), B_lat (Brookshaw Laplacian) -> R(k) and G_lat, D_lat (gradient, divergence) -> G(k)
    of parsph.kernels.sph.kernel_factors, an independent quadrature, and rho_lat -> rho0, as h -> 0 at fixed rc.
    Measured (2D, rc = 0.08, k = 2 pi): |error| 1.6-2.3e-3 at rc/h = 4, <= 3e-5 at rc/h = 16."""
    R, G = kernel_factors(2, RC, K, kernel=kernel)
    errors = {}
    for n in (4, 8, 16):
        f = square_lattice_factors(bfl, kernel, n)
        assert f["R_cont"] == pytest.approx(R, rel=1e-6)  # the script's own quadrature agrees with parsph's
        assert f["G_cont"] == pytest.approx(G, rel=1e-6)
        errors[n] = max(abs(f["R_lat"] / R - 1), abs(f["B_lat"] / R - 1), abs(f["G_lat"] / G - 1),
                        abs(f["D_lat"] / G - 1), abs(f["rho"] - 1))
    assert errors[16] < 2e-4, errors
    assert errors[16] < errors[4] / 10, errors


def test_lattice_sum_in_3d_with_the_central_friction_term_tends_to_its_continuum_limit(bfl):
    """3D, where a b != 0: the s_x^2/s^2 weight of the central term is summed on the cubic lattice too."""
    f4 = square_lattice_factors(bfl, "wendland_c2", 4, dim=3)
    f8 = square_lattice_factors(bfl, "wendland_c2", 8, dim=3)
    assert abs(f8["R_lat"] / f8["R_cont"] - 1) < 1e-3
    assert abs(f8["R_lat"] / f8["R_cont"] - 1) < abs(f4["R_lat"] / f4["R_cont"] - 1)
    assert abs(f8["G_lat"] / f8["G_cont"] - 1) < 1e-3


def test_printed_friction_coefficients_give_25_over_24_of_eta_at_long_wavelength(bfl):
    """Eq. 56's 5 eta/3 [v + e (e.v)] in 2D: shear viscosity 25/24 eta (docs/physics.md#friction-in-d-dimensions),
    the k rc -> 0 limit of the continuum friction factor; the dimension-correct a, a b give 1."""
    a, ab = bfl.friction_coefficients(2, ETA, 0.0, "paper")
    assert bfl.continuum_factors("lucy", 2, RC, 0.05, ETA, a, ab)["R_cont"] == pytest.approx(25 / 24, rel=1e-5)
    a, ab = bfl.friction_coefficients(2, ETA, 0.0, "dimension")
    assert bfl.continuum_factors("lucy", 2, RC, 0.05, ETA, a, ab)["R_cont"] == pytest.approx(1.0, rel=1e-5)


@pytest.mark.parametrize("discretisation,sets", [
    ("paper", ["polymer.stress_feedback=false"]),
    ("smooth", ["polymer.stress_feedback=true"]),
    ("smooth", ["polymer.stress_feedback=false", "polymer.representation=samples", "polymer.dumbbells_per_particle=8"]),
])
def test_lattice_factors_are_the_solvers_rates_on_the_initial_lattice(bfl, discretisation, sets):
    """The solver's first rate evaluation for u_x = U sin(k y) (and, with feedback, c_xy = C2^2 eps cos(k y)) on its
    initial lattice: acceleration -nu k^2 R_lat u - C4 k D_lat c_xy, SPH gradient U k G_lat cos(k y), conformation
    Laplacian -k^2 B_lat c_xy, density rho_lat (measured: the acceleration within 2e-9 to 7e-9 of its largest
    value, the round-off of the pressure terms under c_s^2 = 1386; the rest within 3e-14)."""
    from parsph.config.presets import load_discretised
    from parsph.simulation import Simulation

    assignments = bfl.case_assignments(sets + ["run.seed=7"], 0.0, 1.0, 1)
    p = bfl.case_parameters(discretisation, assignments)
    f = bfl.factors_of(p)
    sim = Simulation(load_discretised(None, assignments, discretisation), log=lambda *a, **k: None)
    st = sim.state
    n, k = st.n_owned, p["k"]
    y = st.x[:n, 1]
    U, C = 0.05, 0.05 * p["C2"] ** 2
    st.v[:n, 0] = U * np.sin(k * y)
    st.v_pred[:n] = st.v[:n]
    conformation = p["representation"] == "conformation"
    if conformation:
        st.conf[:n, 0, 1] += C * np.cos(k * y)
        st.conf[:n, 1, 0] += C * np.cos(k * y)
    sim.start()
    expected = -p["eta"] * k * k * f["R_lat"] * U * np.sin(k * y)
    if conformation and p["feedback"]:
        expected -= p["C4"] * k * f["D_lat"] * C * np.sin(k * y)
    scale = np.max(np.abs(expected))
    assert np.max(np.abs(st.acc[:n, 0] - expected)) < 1e-6 * scale
    assert np.max(np.abs(st.acc[:n, 1])) < 1e-6 * scale
    assert np.allclose(st.gradv[:n, 1, 0], U * k * f["G_lat"] * np.cos(k * y), rtol=0, atol=1e-12 * U * k)
    assert np.allclose(st.rho[:n], f["rho"], rtol=1e-13)
    if conformation and p["D_c"] > 0:
        lap_xy = sim.rates.conformation_laplacian[:n, 1]  # columns xx, xy, yy
        assert np.allclose(lap_xy, -k * k * f["B_lat"] * C * np.cos(k * y), rtol=0, atol=1e-9 * k * k * C)


def mode_parameters(feedback, dt=5.37e-4, g=0.05):
    return {"k": K, "eta": ETA, "rho0": 1.0, "dt": dt, "g": g, "feedback": feedback, "C2": 4.68761e-3,
            "C4": 188.5, "D_c": 1e-3}


def test_kick_drift_kick_recursion_and_matrix_exponential_agree_with_the_closed_forms(bfl):
    """Newtonian: the recursion of the solver's step differs from g/lambda (1 - e^-lambda t) by O((lambda dt)^2);
    Oldroyd-B: the matrix exponential equals a fine RK4 of the same 2 x 2 system, and the step's held velocity
    gradient shifts it by O(dt)."""
    f = {"R_lat": 0.9924, "G_lat": 0.9892, "D_lat": 0.9880, "B_lat": 0.9936}
    p = mode_parameters(False)
    steps = np.array([1000, 5000, 20000])
    lam = ETA * K * K * f["R_lat"]
    exact = p["g"] / lam * -np.expm1(-lam * steps * p["dt"])
    assert np.max(np.abs(bfl.discrete_reference(p, f, steps)[:, 0] / exact - 1)) < 1e-6
    assert np.allclose(bfl.continuous_reference(p, f, steps * p["dt"])[:, 0], exact, rtol=1e-12)

    p = mode_parameters(True, g=0.01)
    A, b = bfl.linear_system(p, f)
    x, h = np.zeros(2), 1e-3
    rhs = lambda x: A @ x + b  # noqa: E731
    for _ in range(5000):  # RK4 to t = 5
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * h * k1)
        k3 = rhs(x + 0.5 * h * k2)
        k4 = rhs(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    cont = bfl.continuous_reference(p, f, [5.0])[0]
    assert np.allclose(cont, x, rtol=1e-10)
    n = int(round(5.0 / p["dt"]))
    disc = bfl.discrete_reference(p, f, [n])[0]
    cont = bfl.continuous_reference(p, f, [n * p["dt"]])[0]
    assert np.max(np.abs(disc / cont - 1)) < 1e-3


def test_smooth_preset_startup_follows_the_lattice_corrected_newtonian_solution(bfl):
    """The paper's box (2500 particles, rc = 4 spacings) in the smooth preset, passive polymer, g = 0.05, to
    t = 5 (~9300 steps, ~10 s): U(t) within 0.05 % of the lattice-corrected reference at t = 1 ... 5
    (measured: -0.002 ... -0.006 %).

    Tolerance: the full comparison to t = 15 measures <= 0.008 % (docs/validation.md); what the reference
    leaves out (rows sliding past each other, round-off of the summation density under c_s^2 = 1386) is
    that small. 0.05 % is ~6 times that, and ~4 times smaller than the effect of the lattice factor itself:
    with the continuum-kernel factor R(k) in place of R_lat the reference moves by 0.2 % at t = 5 (checked
    below), so the test resolves the lattice correction."""
    from parsph.config.presets import load_discretised
    from parsph.simulation import Simulation

    sets = bfl.case_assignments(["polymer.stress_feedback=false", "run.seed=7"], 0.05, 5.0, 5)
    p = bfl.case_parameters("smooth", sets)
    assert (p["kernel"], p["density"], p["representation"]) == ("wendland_c2", "summation", "conformation")
    f = bfl.factors_of(p)
    sim = Simulation(load_discretised(None, sets, "smooth"), log=lambda *a, **k: None)
    st = sim.state
    per = int(round(1.0 / sim.dt))
    steps, U = [], []
    for _ in range(5):
        sim.advance(per)
        n = st.n_owned
        U.append(bfl.project(st.x[:n, 1], st.v[:n, 0], p["k"])[0])
        steps.append(sim.step)
    ref = bfl.discrete_reference(p, f, steps)[:, 0]
    dev = np.asarray(U) / ref - 1
    assert np.max(np.abs(dev)) < 5e-4, dev
    no_lattice = np.asarray(bfl.newtonian_continuum(p, np.asarray(steps) * p["dt"]))
    assert abs(no_lattice[-1] / ref[-1] - 1) > 1.5e-3
