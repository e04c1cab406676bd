"""polymer.representation = 'conformation': the K -> infinity limit of the Hookean sample dumbbells.

The kernel test checks that update_conformation is the exact conditional second moment of the
sample update (a statistical test over many samples, tolerance from the samples' own standard
error); the others check its fixed point, its steady shear against Oldroyd-B, the SPH model
built on it, and its configuration rules.
"""
import numpy as np
import pytest

from parsph.errors import ConfigError
from parsph.kernels import conformation, dumbbells
from parsph.kernels.conformation import OLDROYD_B
from parsph.simulation import Simulation
from util import reduced_config

quiet = dict(log=lambda *a: None)


@pytest.mark.parametrize("dim", [2, 3])
def test_update_is_the_second_moment_of_the_sample_update(dim):
    """E[q' q' | q] = update_conformation(q q) for one step of the sample scheme, per sample.

    X_k = q'_k q'_k - update_conformation(q_k q_k) has mean zero; its sample mean is compared
    with 4 standard errors std(X_k)/sqrt(K) (fixed seed, K = 40000 samples)."""
    rng = np.random.default_rng(11 + dim)
    K, dt, C2 = 40000, 0.3, 0.7
    G = rng.normal(scale=0.8, size=(dim, dim))  # a large step: M = 1 + hG + (hG)^2/2 is far from 1
    Q0 = rng.normal(size=(1, K, dim)) @ rng.normal(size=(dim, dim))  # anisotropic start
    Q1 = Q0.copy()
    dumbbells.update_dumbbells_k(Q1, G[None], np.array([5], np.int64), np.ones(1), 1, dt, C2,
                                 dumbbells.HOOKEAN, np.inf, np.uint64(3), np.uint64(17), np.zeros(2, np.int64))
    conf = np.einsum("ka,kb->kab", Q0[0], Q0[0])
    conformation.update_conformation(conf, np.broadcast_to(G, (K, dim, dim)).copy(), np.ones(K), K, dt, C2, OLDROYD_B, 0.0)
    X = np.einsum("ka,kb->kab", Q1[0], Q1[0]) - conf
    mean = X.mean(axis=0)
    se = X.std(axis=0, ddof=1) / np.sqrt(K)
    assert np.all(np.abs(mean) < 4 * se), (mean / se)
    # and the test can fail: a 44 % error in the noise variance (C2 20 % off) is many SE away
    conf_bad = np.einsum("ka,kb->kab", Q0[0], Q0[0])
    conformation.update_conformation(conf_bad, np.broadcast_to(G, (K, dim, dim)).copy(), np.ones(K), K, dt,
                                     C2 * 1.2, OLDROYD_B, 0.0)
    Xb = np.einsum("ka,kb->kab", Q1[0], Q1[0]) - conf_bad
    assert np.any(np.abs(Xb.mean(axis=0)) > 6 * se)


@pytest.mark.parametrize("dim", [2, 3])
def test_equilibrium_is_a_fixed_point_and_steady_shear_is_oldroyd_b(dim):
    C2, dt = 0.3, 1e-3
    eq = np.broadcast_to(C2 ** 2 * np.eye(dim), (4, dim, dim)).copy()
    c = eq.copy()
    for _ in range(2000):
        conformation.update_conformation(c, np.zeros((4, dim, dim)), np.ones(4), 4, dt, C2, OLDROYD_B, 0.0)
    assert np.allclose(c, eq, rtol=1e-12, atol=1e-15)
    # simple shear v_x = g y (gradv[y, x] = g), lambda_H = 1: c/C2^2 = [[1 + 2 g^2, g], [g, 1]]
    g = 3.0
    G = np.zeros((1, dim, dim))
    G[0, 1, 0] = g
    c = C2 ** 2 * np.eye(dim)[None].copy()
    for _ in range(int(30 / dt)):
        conformation.update_conformation(c, G, np.ones(1), 1, dt, C2, OLDROYD_B, 0.0)
    ref = np.eye(dim)
    ref[0, 0] = 1 + 2 * g * g
    ref[0, 1] = ref[1, 0] = g
    # the scheme is second order: the steady state is within O((g dt)^2) = 1e-5 of Oldroyd-B
    assert np.allclose(c[0] / C2 ** 2, ref, rtol=2e-5, atol=2e-5)


def _smooth(shear_rate, extra=()):
    """Small smooth-solvent box (no background pressure, summation density) with strong polymers."""
    return reduced_config(n_side=20, shear_rate=shear_rate, c_s=10.0, C2=0.1, C4=1.0, t_end=6.0,
                          extra=["polymer.representation=conformation", "fluid.pressure_offset=100",
                                 "sph.density=summation", *extra])


def test_sph_start_up_follows_oldroyd_b():
    """Start-up of shear in SPH with the conformation model: A(t) follows the Oldroyd-B start-up for
    the shear rate the SPH gradient measures. Deterministic (no noise in the stress), so the
    tolerance is the discretisation's: 1 % (dt^2 and the sheared-lattice gradient error)."""
    gdot = 2.0
    sim = Simulation(_smooth(gdot), **quiet)
    C2sq = sim.d.C2 ** 2
    t_out, measured, rate = [], [], []
    for _ in range(6):
        sim.advance(int(round(1.0 / sim.dt)))
        row = sim.observables()
        t_out.append(sim.time)
        measured.append(row["QQ_mean"] / C2sq)
        rate.append(row["shear_rate_sph"])
    t = np.array(t_out)
    A = np.array(measured)
    g = np.mean(rate)
    assert abs(g / gdot - 1) < 0.01  # the solvent shears as imposed (laminar)
    Axy = g * (1 - np.exp(-t))
    Axx = 1 + 2 * g * g * (1 - (1 + t) * np.exp(-t))
    assert np.allclose(A[:, 0, 1], Axy, rtol=0.01)
    assert np.allclose(A[:, 0, 0], Axx, rtol=0.01)
    assert np.allclose(A[:, 1, 1], 1.0, rtol=0.01)
    # the stress carries c: polymer_stress_xy = -C4 <c_xy> (the pressure-tensor sign of Eq. 64)
    assert row["polymer_stress"][0, 1] == pytest.approx(-sim.d.C4 * A[-1, 0, 1] * C2sq, rel=1e-12)


def test_step_strain_deforms_the_conformation_affinely():
    sim = Simulation(_smooth(0.0, ["lees_edwards.protocol=step", "lees_edwards.strain_amplitude=0.5",
                                   "lees_edwards.step_time=0.01"]), **quiet)
    C2sq = sim.d.C2 ** 2
    sim.advance(int(round(0.0101 / sim.dt)) + 1)
    c = sim.state.conf[:sim.state.n_owned] / C2sq
    # just after the jump (relaxation over ~1e-3 lambda_H is negligible at this tolerance)
    assert np.allclose(np.median(c[:, 0, 1]), 0.5, rtol=0.02)
    assert np.allclose(np.median(c[:, 0, 0]), 1.25, rtol=0.02)


@pytest.mark.parametrize("other", ["polymer.spring=fene", "energy.model=non_isothermal", "polymer.diffusion=true"])
def test_conformation_refuses_what_it_cannot_represent(other):
    extra = ["polymer.representation=conformation", other]
    if other.startswith("energy"):
        extra.append("fluid.pressure_offset=0")
    with pytest.raises(ConfigError, match="representation = 'samples'"):
        Simulation(reduced_config(n_side=16, extra=extra), **quiet)


@pytest.mark.parametrize("D_c", [0.0, 0.01])
def test_conformation_restart_is_bitwise(tmp_path, D_c):
    cfg = _smooth(1.0, ["run.t_end=0.5", f"polymer.conformation_diffusivity={D_c}"])
    full = Simulation(cfg, **quiet)
    full.advance(200)
    first = Simulation(cfg, out_dir=tmp_path, **quiet)
    first.advance(100)
    latest = first.write_checkpoint(tmp_path / "checkpoints")
    second = Simulation(cfg, restart=latest, **quiet)
    second.advance(100)
    order_a = np.argsort(full.state.gid[:full.state.n_owned])
    order_b = np.argsort(second.state.gid[:second.state.n_owned])
    for name in ("x", "v", "Q", "conf", "rho"):
        a = getattr(full.state, name)[:full.state.n_owned][order_a]
        b = getattr(second.state, name)[:second.state.n_owned][order_b]
        assert np.array_equal(a, b), name
