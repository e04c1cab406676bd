"""Shear protocols, body forces and their reference solutions (docs/validation.md#protocols-and-body-forces;
the Lees-Edwards offset from the step count: docs/validation.md#kernels-neighbours-and-boundaries)."""
import math
import pickle

import numpy as np
import pytest

from parsph import analysis, theory
from parsph.domain import LeesEdwardsBox
from parsph.kernels.forces import BODY_FORCE_IDS, add_body_force, body_force_id
from parsph.protocols import (ProtocolError, ShearProtocol, lees_edwards_offset, lees_edwards_slide,
                              shear_velocity)
from parsph.errors import ConfigError

C2 = 0.3


def all_protocols():
    return [ShearProtocol("steady", 0.8),
            ShearProtocol("cessation", 1.5, stop_time=2.0),
            ShearProtocol("oscillatory", 0.0, strain_amplitude=0.4, angular_frequency=2.5),
            ShearProtocol("step", 0.0, strain_amplitude=0.7, step_time=1.25)]


# --- protocols: closed forms ------------------------------------------------------------
def test_strain_closed_forms():
    t = np.array([0.0, 0.5, 1.0, 2.0, 3.7, 10.0])
    steady, cess, osc, step = all_protocols()
    assert np.array_equal(steady.strain(t), 0.8 * t)
    assert np.allclose(cess.strain(t), 1.5 * np.minimum(t, 2.0), rtol=0, atol=1e-15)
    assert np.allclose(osc.strain(t), 0.4 * np.sin(2.5 * t), rtol=0, atol=1e-15)
    assert np.array_equal(step.strain(t), np.where(t >= 1.25, 0.7, 0.0))
    assert np.allclose(osc.shear_rate_at(t), 0.4 * 2.5 * np.cos(2.5 * t), rtol=0, atol=1e-15)
    assert np.array_equal(cess.shear_rate_at(np.array([1.999, 2.0, 5.0])), [1.5, 0.0, 0.0])
    assert np.array_equal(step.shear_rate_at(t), np.zeros_like(t))
    for p in all_protocols():  # scalar path and array path are the same arithmetic
        assert p.strain(0.0) == 0.0
        assert all(p.strain(float(s)) == a for s, a in zip(t, p.strain(t)))
        assert isinstance(p.strain(1.0), float) and isinstance(p.shear_rate_at(1.0), float)


@pytest.mark.parametrize("p", all_protocols()[:3], ids=["steady", "cessation", "oscillatory"])
def test_strain_is_continuous_and_its_derivative_is_the_shear_rate(p):
    eps = 1e-9
    for t0 in (0.3, 1.0, 2.0, 4.4):  # 2.0 is the cessation stop
        assert abs(p.strain(t0 + eps) - p.strain(t0 - eps)) < 1e-8
    h = 1e-5
    t = np.linspace(0.1, 6.0, 61)
    t = t[np.abs(t - 2.0) > 2 * h]  # not across the stop of cessation
    fd = (p.strain(t + h) - p.strain(t - h)) / (2 * h)
    assert np.allclose(fd, p.shear_rate_at(t), rtol=0, atol=1e-8)


def test_step_strain_jump():
    p = all_protocols()[3]
    dt = 0.01
    first = next(s for s in range(1000) if s * dt >= 1.25)
    assert p.strain_at_step(first - 1, dt) == 0.0 and p.strain_at_step(first, dt) == 0.7
    assert p.strain_jump(first - 1, first, dt) == 0.7
    assert p.strain_jump(0, first - 1, dt) == 0.0
    assert p.strain_jump(first, first + 100, dt) == 0.0
    assert p.strain_jump(0, 10**6, dt) == 0.7
    assert p.strain_jump(first, first, dt) == 0.0
    for other in all_protocols()[:3]:  # continuous strain: carried by the velocity, never a jump
        assert other.strain_jump(0, 10**4, dt) == 0.0
    assert p.is_sheared() and p.max_shear_rate() == 0.0
    assert p.event_times() == (1.25,)


def test_summaries():
    steady, cess, osc, step = all_protocols()
    assert [p.is_sheared() for p in all_protocols()] == [True, True, True, True]
    assert not ShearProtocol("steady", 0.0).is_sheared()
    assert ShearProtocol("steady", -2.0).max_shear_rate() == 2.0
    assert cess.max_shear_rate() == 1.5
    assert osc.max_shear_rate() == pytest.approx(1.0)
    assert osc.max_shear_velocity(2.0) == pytest.approx(2.0)
    for p in all_protocols():
        assert ShearProtocol(**p.as_dict()) == p
        assert pickle.loads(pickle.dumps(p)) == p
        assert p.kind in repr(p)


def test_strain_at_step_is_a_closed_form_reproduced_after_restart():
    dt = 1e-3
    for p in all_protocols():
        restarted = ShearProtocol(**p.as_dict())  # what a restart rebuilds from the stored config
        for step in (0, 1, 999, 123457, 10**7, 2**40 + 3):
            a = p.strain_at_step(step, dt)
            assert a == restarted.strain_at_step(step, dt) == p.strain(step * dt)
            assert lees_edwards_slide(p, 1.7, step, dt) == lees_edwards_slide(restarted, 1.7, step, dt)
            assert shear_velocity(p, 1.7, step, dt) == shear_velocity(restarted, 1.7, step, dt)
    # a running sum of increments drifts; the closed form does not
    p = all_protocols()[2]
    acc = 0.0
    for s in range(1, 20001):
        acc += p.shear_rate_at((s - 0.5) * dt) * dt
    assert acc != p.strain_at_step(20000, dt)
    assert acc == pytest.approx(p.strain_at_step(20000, dt), abs=1e-7)


def test_lees_edwards_helpers_match_the_box():
    L = [2.0, 1.5]
    dt = 1e-3
    box = LeesEdwardsBox(L, 0.8, dt)
    steady = ShearProtocol("steady", 0.8)
    for step in (0, 1, 1000, 123457, 10**7):
        assert lees_edwards_slide(steady, L[1], step, dt) == box.slide(step)  # bitwise
        assert lees_edwards_offset(steady, L[0], L[1], step, dt) == box.offset(step)
        assert shear_velocity(steady, L[1], step, dt) == box.shear_velocity
    cess = ShearProtocol("cessation", 0.8, stop_time=1.0)
    assert lees_edwards_slide(cess, L[1], 500, dt) == box.slide(500)
    assert lees_edwards_slide(cess, L[1], 5000, dt) == pytest.approx(0.8 * 1.5 * 1.0)
    assert shear_velocity(cess, L[1], 999, dt) == box.shear_velocity and shear_velocity(cess, L[1], 1000, dt) == 0.0
    osc = ShearProtocol("oscillatory", strain_amplitude=0.4, angular_frequency=2.5)
    step = ShearProtocol("step", strain_amplitude=-0.7, step_time=1.25)
    for p in (osc, step):
        for s in (0, 77, 1250, 4321):
            slide = lees_edwards_slide(p, L[1], s, dt)
            assert slide == L[1] * p.strain_at_step(s, dt)
            off = lees_edwards_offset(p, L[0], L[1], s, dt)
            assert 0.0 <= off < L[0] and off == pytest.approx(slide % L[0], abs=1e-12)
            assert shear_velocity(p, L[1], s, dt) == L[1] * p.shear_rate_at(s * dt)


@pytest.mark.parametrize("kwargs, words", [
    (dict(kind="stedy", shear_rate=1.0), "did you mean 'steady'"),
    (dict(kind="cessation", shear_rate=1.0, stop_time=-1.0), "stop_time"),
    (dict(kind="cessation", shear_rate=1.0), "stop_time > 0"),
    (dict(kind="cessation", shear_rate=0.0, stop_time=1.0), "shear_rate = 0"),
    (dict(kind="oscillatory", strain_amplitude=0.1), "angular_frequency = 0"),
    (dict(kind="oscillatory", strain_amplitude=0.1, angular_frequency=-1.0), "positive frequency"),
    (dict(kind="oscillatory", angular_frequency=1.0), "strain_amplitude = 0"),
    (dict(kind="oscillatory", shear_rate=1.0, strain_amplitude=0.1, angular_frequency=1.0), "set shear_rate = 0"),
    (dict(kind="steady", shear_rate=1.0, stop_time=3.0), "'cessation'"),
    (dict(kind="step", strain_amplitude=0.5, step_time=-0.5), "step_time"),
    (dict(kind="step", strain_amplitude=0.5), "step_time > 0"),
    (dict(kind="step", step_time=1.0), "strain_amplitude = 0"),
    (dict(kind="steady", shear_rate=float("nan")), "not finite"),
    (dict(kind="steady", shear_rate="fast"), "not a number"),
])
def test_protocol_validation(kwargs, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(")) as info:
        ShearProtocol(**kwargs)
    assert isinstance(info.value, ConfigError)


def test_time_and_step_validation():
    p = ShearProtocol("steady", 1.0)
    with pytest.raises(ValueError, match="t >= 0"):
        p.strain(-0.1)
    with pytest.raises(ValueError, match="t >= 0"):
        p.shear_rate_at(np.array([0.0, -1.0]))
    with pytest.raises(ValueError, match="step = -1"):
        p.strain_at_step(-1, 0.1)
    with pytest.raises(ValueError, match="dt"):
        p.strain_at_step(3, 0.0)
    with pytest.raises(ValueError, match="integer"):
        p.strain_at_step(2.5, 0.1)
    with pytest.raises(ValueError, match="earlier step first"):
        p.strain_jump(10, 5, 0.1)
    with pytest.raises(ProtocolError):
        lees_edwards_slide(p, 1.0, -3, 0.1)


# --- body forces ------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_add_body_force_each_kind(dim):
    Ly, g = 2.0, 0.3
    y = np.array([0.0, 0.25, 0.5, 0.999, 1.0, 1.5, 1.999999, -0.25, 2.25, -1e-17, 7.0])
    x = np.zeros((len(y) + 2, dim))
    x[:len(y), 1] = y
    x[len(y):, 1] = 0.5  # rows past n (ghosts) are not touched
    n = len(y)
    expect = {
        "none": np.zeros(n),
        "uniform": np.full(n, g),
        "sinusoidal": g * np.sin(2 * np.pi * y / Ly),
        "reverse_poiseuille": np.array([g, g, g, g, -g, -g, -g, -g, g, -g, -g]),
    }
    assert set(expect) == set(BODY_FORCE_IDS)
    for kind, ref in expect.items():
        acc = np.ones((n + 2, dim))
        add_body_force(x, acc, n, body_force_id(kind), g, Ly)
        assert np.allclose(acc[:n, 0] - 1.0, ref, rtol=0, atol=1e-15), kind
        assert np.array_equal(acc[:, 1:], np.ones((n + 2, dim - 1))) and np.array_equal(acc[n:, 0], [1.0, 1.0])
    with pytest.raises(ValueError, match="reverse_poiseuille"):
        body_force_id("poiseuille")


# --- Hookean moments -------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("method", ["exact", "rk4"])
def test_hookean_moments_startup_and_steady_state(dim, method):
    g, C4 = 1.7, 50.0
    t = np.array([0.0, 0.1, 0.5, 1.0, 2.5, 4.0, 40.0])
    A = theory.hookean_moments(t, ShearProtocol("steady", g), dim, C2, method=method)
    Axy, Axx, q2 = analysis.startup_theory(t, dim, g, C2)
    scale = C2 ** 2 * (1 + 2 * g * g)
    assert np.max(np.abs(A[:, 0, 1] - Axy)) < 1e-6 * scale
    assert np.max(np.abs(A[:, 0, 0] - Axx)) < 1e-6 * scale
    assert np.max(np.abs(np.trace(A, axis1=1, axis2=2) / (dim * C2 ** 2) - q2)) < 1e-6
    assert np.allclose(A[:, 1, 1], C2 ** 2, rtol=1e-12) and np.allclose(A, np.transpose(A, (0, 2, 1)))
    if dim == 3:
        assert np.allclose(A[:, 2, 2], C2 ** 2, rtol=1e-12) and np.allclose(A[:, 0, 2], 0.0, atol=1e-15)
    th = analysis.hookean_theory(dim, g, C2, C4)
    Ass = A[-1]
    assert -C4 * Ass[0, 1] == pytest.approx(th["tau_xy"], rel=1e-6)
    assert C4 * (Ass[0, 0] - Ass[1, 1]) == pytest.approx(th["N1"], rel=1e-6)
    assert np.trace(Ass) / th["Q2_eq"] == pytest.approx(th["Q2_ratio"], rel=1e-6)
    assert np.allclose(Ass, theory.hookean_steady_moments(dim, g, C2), rtol=1e-6)
    # output follows the order of the input times
    perm = np.array([3, 0, 6, 1])
    assert np.allclose(theory.hookean_moments(t[perm], ShearProtocol("steady", g), dim, C2, method=method), A[perm],
                       rtol=1e-12, atol=0)


@pytest.mark.parametrize("method", ["exact", "rk4"])
def test_hookean_moments_cessation(method):
    g, ts = 2.0, 3.0
    p = ShearProtocol("cessation", g, stop_time=ts)
    t = np.array([0.0, 1.0, 2.999, 3.0, 3.5, 5.0, 9.0])
    A = theory.hookean_moments(t, p, 2, C2, A0=theory.hookean_steady_moments(2, g, C2), method=method)
    Axy, N = theory.cessation_theory(t, g, C2, ts)
    assert np.allclose(Axy[3:], g * C2 ** 2 * np.exp(-(t[3:] - ts)), rtol=1e-14)  # the brief's closed form
    assert np.max(np.abs(A[:, 0, 1] - Axy)) < 1e-8 * g * C2 ** 2
    assert np.max(np.abs(A[:, 0, 0] - A[:, 1, 1] - N)) < 1e-8 * g * g * C2 ** 2
    A = theory.hookean_moments(t, p, 2, C2, method=method)  # start-up from equilibrium, then stop
    Axy, N = theory.cessation_theory(t, g, C2, ts, from_steady_state=False)
    assert np.max(np.abs(A[:, 0, 1] - Axy)) < 1e-8 * g * C2 ** 2
    assert np.max(np.abs(A[:, 0, 0] - A[:, 1, 1] - N)) < 1e-8 * g * g * C2 ** 2


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("method", ["exact", "rk4"])
def test_hookean_moments_step_strain(dim, method):
    g0, ts = 1.3, 0.75
    t = np.array([0.0, 0.5, 0.7499, 0.75, 1.0, 2.0, 6.0])
    A = theory.hookean_moments(t, ShearProtocol("step", strain_amplitude=g0, step_time=ts), dim, C2,
                               method=method)
    Axy, N = theory.step_strain_theory(t, g0, C2, ts)
    assert np.allclose(Axy[3:], g0 * C2 ** 2 * np.exp(-(t[3:] - ts)), rtol=1e-14)
    assert np.allclose(N[3:], g0 ** 2 * C2 ** 2 * np.exp(-(t[3:] - ts)), rtol=1e-14)
    assert np.max(np.abs(A[:, 0, 1] - Axy)) < 1e-9 * C2 ** 2
    assert np.max(np.abs(A[:, 0, 0] - A[:, 1, 1] - N)) < 1e-9 * C2 ** 2
    assert np.allclose(A[:3], np.eye(dim) * C2 ** 2, rtol=1e-12)
    assert np.allclose(A[:, 1, 1], C2 ** 2, rtol=1e-12)


@pytest.mark.parametrize("w", [0.5, 1.0, 3.0])
def test_oscillatory_moments_reproduce_maxwell_moduli(w):
    g0, C4 = 0.01, 40.0
    C3 = C4 * C2 ** 2
    period = 2 * math.pi / w
    t_start = 20.0
    t = t_start + np.linspace(0.0, 3 * period, 601)[:-1]  # three whole periods after the transient
    p = ShearProtocol("oscillatory", strain_amplitude=g0, angular_frequency=w)
    A = theory.hookean_moments(t, p, 2, C2)
    assert np.max(np.abs(A[:, 0, 1] - theory.oscillatory_theory(t, g0, w, C2))) < 1e-8 * g0 * C2 ** 2
    sigma = C4 * A[:, 0, 1]  # rheological shear stress, -tau_xy
    G1, G2, c = theory.fit_moduli(t, sigma, g0, w)
    G1_ref, G2_ref = theory.maxwell_moduli(w, C3)
    assert G1 == pytest.approx(G1_ref, rel=1e-3) and G2 == pytest.approx(G2_ref, rel=1e-3)
    assert abs(c) < 1e-6 * g0 * C3
    # start of the run: the transient of the closed form is reproduced too
    t0 = np.linspace(0.0, 3.0, 7)
    A0 = theory.hookean_moments(t0, p, 2, C2)
    assert np.max(np.abs(A0[:, 0, 1] - theory.oscillatory_theory(t0, g0, w, C2))) < 1e-8 * g0 * C2 ** 2


def test_hookean_moments_arguments():
    p = ShearProtocol("steady", 1.0)
    with pytest.raises(ValueError, match="t >= 0"):
        theory.hookean_moments([-1.0], p, 2, C2)
    with pytest.raises(ValueError, match="'rk4'"):
        theory.hookean_moments([1.0], ShearProtocol("oscillatory", strain_amplitude=1, angular_frequency=1), 2, C2,
                               method="exact")
    with pytest.raises(ValueError, match="shape"):
        theory.hookean_moments([1.0], p, 3, C2, A0=np.eye(2))
    with pytest.raises(ValueError, match="dim"):
        theory.hookean_moments([1.0], p, 1, C2)


# --- Newtonian body-force profiles --------------------------------------------------------------
def test_reverse_poiseuille_profile():
    g, nu, Ly = 0.4, 0.05, 2.0
    y = np.linspace(0.0, Ly, 4001)[:-1]
    h = y[1] - y[0]
    u = theory.newtonian_body_force_profile("reverse_poiseuille", g, nu, Ly, y)
    force = np.where(y < Ly / 2, g, -g)
    lap = (np.roll(u, -1) - 2 * u + np.roll(u, 1)) / h ** 2  # periodic second difference
    far = np.minimum(np.abs(y - Ly / 2), np.minimum(y, Ly - y)) > 1.5 * h  # away from the kinks
    assert np.allclose(nu * lap[far], -force[far], rtol=1e-9, atol=1e-9 * g)
    assert abs(np.mean(u)) < 1e-12 * np.max(np.abs(u))
    assert np.max(u) == pytest.approx(g * Ly ** 2 / (32 * nu), rel=1e-12)
    assert u[1000] == pytest.approx(g * Ly ** 2 / (32 * nu), rel=1e-12)  # at y = Ly/4
    # periodic and continuous (wrap): y and y + Ly agree, no jump across the kinks
    assert np.allclose(theory.newtonian_body_force_profile("reverse_poiseuille", g, nu, Ly, y + Ly), u, atol=1e-12)
    assert np.max(np.abs(np.diff(np.append(u, u[0])))) < 1.01 * g * Ly / (4 * nu) * h
    # Fourier series (used with a start-up time or a per-mode R) agrees with the parabola
    useries = theory.newtonian_body_force_profile("reverse_poiseuille", g, nu, Ly, y[::40], R=lambda k: 1.0)
    assert np.allclose(useries, u[::40], rtol=0, atol=1e-7 * np.max(u))
    # start-up from rest: after 3 decay times only the n = 1 mode is left (n = 3 decays 9 times faster)
    T = theory.body_force_decay_time("reverse_poiseuille", nu, Ly)
    k = 2 * math.pi / Ly
    assert T == pytest.approx(1.0 / (nu * k * k))
    late = theory.newtonian_body_force_profile("reverse_poiseuille", g, nu, Ly, y[::40], t=3 * T)
    first_mode = 4 * g / (math.pi * nu * k * k) * math.exp(-3.0) * np.sin(k * y[::40])
    assert np.allclose(u[::40] - late, first_mode, rtol=0, atol=1e-7 * np.max(u))
    assert np.allclose(theory.newtonian_body_force_profile("reverse_poiseuille", g, nu, Ly, y[::40], t=0.0), 0.0,
                       atol=1e-12)


def test_sinusoidal_profile_and_decay_time():
    g, nu, Ly, R = 0.4, 0.05, 2.0, 0.99438
    k = 2 * math.pi / Ly
    y = np.linspace(0.0, Ly, 201)
    u = theory.newtonian_body_force_profile("sinusoidal", g, nu, Ly, y, R=R)
    assert np.allclose(u, g * np.sin(k * y) / (nu * k * k * R), rtol=1e-14, atol=1e-15)
    T = theory.body_force_decay_time("sinusoidal", nu, Ly, R=R)
    assert T == pytest.approx(1.0 / (nu * k * k * R), rel=1e-14)
    ut = theory.newtonian_body_force_profile("sinusoidal", g, nu, Ly, y, R=R, t=T)
    assert np.allclose(ut, u * (1 - math.exp(-1.0)), rtol=1e-13, atol=1e-15)
    assert np.array_equal(theory.newtonian_body_force_profile("none", g, nu, Ly, y), np.zeros_like(y))
    with pytest.raises(ValueError, match="no steady"):
        theory.newtonian_body_force_profile("uniform", g, nu, Ly, y)
    with pytest.raises(ValueError, match="one of"):
        theory.newtonian_body_force_profile("kolmogorov", g, nu, Ly, y)
