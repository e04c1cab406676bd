"""Dynamics: momentum conservation, SPH gradient, storage-order independence, equilibrium <Q^2>."""
import numpy as np
import pytest

from parsph import analysis
from parsph.kernels import integrate, pairs
from parsph.kernels.sph import lucy_norm
from parsph.simulation import Simulation
from util import assert_same_owned_rows, overlapped_and_blocking, rates_2d_one_pass, reduced_config


def test_momentum_conserved_to_round_off_over_1000_steps():
    """Periodic box, no shear, polymer stress and Q noise on: sum m v stays zero to round-off."""
    cfg = reduced_config(n_side=20, C2=0.2, C4=5.0, t_end=10.0)
    sim = Simulation(cfg)
    rng = np.random.default_rng(3)
    n = sim.state.n_owned
    v = rng.normal(scale=0.1, size=(n, 2))
    v -= v.mean(axis=0)  # zero momentum exactly up to round-off
    sim.state.v[:n] = v
    sim.state.v_pred[:n] = v
    p0 = sim.d.mass * sim.state.v[:n].sum(axis=0)
    scale = sim.d.mass * np.abs(sim.state.v[:n]).sum()
    worst = 0.0
    for _ in range(10):
        sim.advance(100)
        p = sim.d.mass * sim.state.v[:sim.state.n_owned].sum(axis=0)
        worst = max(worst, np.max(np.abs(p - p0)) / scale)
    assert sim.step == 1000
    assert sim.domain.n_builds > 1
    assert worst < 1e-13, f"relative momentum drift {worst:.2e}"


def test_sph_gradient_of_linear_field():
    """For v = G x on an open lattice, the SPH gradient equals M_i.G with M_i = (1/d_i) sum F x x."""
    n = 21
    h = 0.05
    g = (np.arange(n) - n // 2) * h
    X, Y = np.meshgrid(g, g, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel()], axis=1)
    N = len(x)
    rc = 4 * h
    cw = lucy_norm(2, rc)
    G = np.array([[0.3, -1.2], [0.7, 0.1]])  # G[a, b] = d_a v_b
    v = x @ G
    starts, rows = [0], []
    for i in range(N):
        rows.extend(j for j in range(i + 1, N) if np.sum((x[i] - x[j]) ** 2) < rc * rc)
        starts.append(len(rows))
    mass = h * h
    rho = np.ones(N)
    S = np.zeros((N, 2, 2))
    acc, drho, grad = np.zeros((N, 2)), np.zeros(N), np.zeros((N, 2, 2))
    rows = np.array(rows, np.int32)
    starts = np.array(starts)
    longest = int(np.max(np.diff(starts)))
    rates_2d_one_pass(x, v, rho, S, N, starts, rows, rc, cw, 0, mass, 0.0, 0.0,
                      acc, drho, grad, np.empty((N, 9)), np.empty((N, 8)), N, longest)
    interior = np.all(np.abs(x) < (n // 2 - 4) * h + 1e-9, axis=1)
    i0 = np.nonzero(interior)[0]
    for i in i0:
        d = x[i] - x
        r = np.sqrt((d * d).sum(axis=1))
        F = np.where((r < rc) & (r > 0), 12 * cw * (1 - r / rc) ** 2 / rc ** 2, 0.0)
        M = (mass / rho[i]) * np.einsum("j,ja,jb->ab", F, d, d)
        assert np.allclose(grad[i], M @ G, rtol=1e-12, atol=1e-13)
        assert np.allclose(M, np.eye(2) * M[0, 0], atol=1e-12)
    # the square-lattice factor (docs/validation.md#conventions) for rc = 4 spacings, with d_i the summation
    # density (self term included): M = 1.0023
    q = np.minimum(r / rc, 1.0)
    d_sum = np.sum(cw * (1 + 3 * q) * (1 - q) ** 3)
    M_sum = np.einsum("j,ja,jb->ab", F, d, d) / d_sum
    assert M_sum[0, 0] == pytest.approx(1.0023, abs=2e-4)
    # generic and specialised kernels agree
    acc2, drho2, grad2 = np.zeros((N, 2)), np.zeros(N), np.zeros((N, 2, 2))
    pairs.compute_rates(x, v, rho, S, N, starts, rows, rc, cw, 0, mass, 0.0, 0.0,
                        acc2, drho2, grad2, np.zeros((2, 2, 2)))
    assert np.allclose(grad2, grad, rtol=1e-13, atol=1e-14) and np.allclose(drho2, drho, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_specialised_rate_kernels_match_generic(dim):
    rng = np.random.default_rng(dim)
    cfg = reduced_config(n_side=12 if dim == 3 else 20, dim=dim, shear_rate=0.7)
    sim = Simulation(cfg)
    st = sim.state
    n = st.n_owned
    st.x[:n] += rng.normal(scale=0.1 * sim.d.spacing[0], size=(n, dim))
    st.Q[:n] = rng.normal(size=(n, 1, dim))
    st.rho[:n] = 1 + 0.01 * rng.normal(size=n)
    st.rho_pred[:n] = st.rho[:n]
    sim.start()
    args = (st.x, st.v_pred, st.rho_pred, st.stress_rho2, n, sim.domain.nbr_start, sim.domain.nbr_rows,
            sim.d.cutoff, sim.rates.cw, sim.rates.kernel_id, sim.d.mass, 0.3, 0.2)
    outs = [(np.zeros((n, dim)), np.zeros(n), np.zeros((n, dim, dim))) for _ in range(2)]
    pairs.compute_rates(*args, *outs[0], np.zeros((2, dim, dim)))
    if dim == 2:
        rates_2d_one_pass(*args, *outs[1], np.empty((st.n_total, 9)), np.empty((st.n_total, 8)), st.n_total,
                          sim.domain.max_row_length)
    else:
        pairs.compute_rates_3d(*args, *outs[1])
    for a, b in zip(*outs):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def test_results_do_not_depend_on_storage_order():
    """Same seed, particles stored in another order: same per-particle state by id (noise keyed by id)."""
    cfg = reduced_config(n_side=16, shear_rate=1.0, t_end=1.0)
    a = Simulation(cfg)
    b = Simulation(cfg)
    st = b.state
    n = st.n_owned
    perm = np.random.default_rng(0).permutation(n)
    st.set_owned(st.gid[:n][perm].copy(), st.x[:n][perm].copy(), st.v[:n][perm].copy(), st.Q[:n][perm].copy(),
                 st.rho[:n][perm].copy())
    a.advance(100)
    b.advance(100)
    for sim in (a, b):
        o = np.argsort(sim.state.gid[:n])
        sim._sorted = {k: getattr(sim.state, k)[:n][o] for k in ("x", "v", "Q", "rho")}
    for k in ("x", "v", "Q", "rho"):
        assert np.allclose(a._sorted[k], b._sorted[k], rtol=1e-10, atol=1e-10 * np.abs(a._sorted[k]).max()), k


def test_equilibrium_Q2_within_standard_error():
    """Fluid at rest: <Q^2> = D C2^2 (V1); tolerance 3 block-average standard errors (fixed seed)."""
    cfg = reduced_config(n_side=20, C2=0.1, C4=1.0, t_end=40.0, seed=11)
    sim = Simulation(cfg)
    every = int(round(0.1 / sim.dt))
    t, q2, qq = [], [], []
    for _ in range(int(cfg["run"]["t_end"] / 0.1)):
        sim.advance(every)
        o = sim.observables()
        t.append(o["time"])
        q2.append(o["Q2_mean"])
        qq.append(o["QQ_mean"][0, 1])
    m, se, nb = analysis.block_mean(t, np.array(q2) / sim.d.Q2_eq, 0.0, 4.0)
    assert nb >= 8
    assert abs(m - 1.0) < 3 * se, f"<Q^2>/<Q^2>_eq = {m:.4f} +- {se:.4f}"
    # relative SE expected ~ sqrt(2/(D N T)) for OU components: 0.5 % here; the estimate must be sane
    assert 0.001 < se < 0.02
    mxy, sexy, _ = analysis.block_mean(t, np.array(qq) / sim.d.C2 ** 2, 0.0, 4.0)
    assert abs(mxy) < 3 * sexy + 1e-3


def test_pair_virial_matches_the_forces_of_the_rate_kernel():
    """Without ghosts, sum over pairs x_ij f_ij = sum_i x_i (m a_i): ties the virials to the specialised forces."""
    rng = np.random.default_rng(21)
    n = 14
    h = 0.05
    g = np.arange(n) * h
    X, Y = np.meshgrid(g, g, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel()], axis=1) + rng.normal(scale=0.1 * h, size=(n * n, 2))
    N = len(x)
    rc = 3.5 * h
    cw = lucy_norm(2, rc)
    v = rng.normal(size=(N, 2))
    rho = 1 + 0.01 * rng.normal(size=N)
    Q = rng.normal(scale=0.3, size=(N, 2))
    S = np.zeros((N, 2, 2))
    tau = np.einsum("ia,ib->iab", Q, Q).reshape(N, 4)  # Q Q of one dumbbell per particle
    pairs.compute_stress_rho2(rho, tau, N, 10.0, 0.1, 2.0, np.zeros(4), S)
    starts, rows = [0], []
    for i in range(N):
        rows.extend(j for j in range(i + 1, N) if np.sum((x[i] - x[j]) ** 2) < rc * rc)
        starts.append(len(rows))
    starts, rows = np.array(starts), np.array(rows, np.int32)
    mass, a, ab = h * h, 0.3, 0.2
    acc, drho, grad = np.zeros((N, 2)), np.zeros(N), np.zeros((N, 2, 2))
    rates_2d_one_pass(x, v, rho, S, N, starts, rows, rc, cw, 0, mass, a, ab, acc, drho, grad,
                      np.empty((N, 9)), np.empty((N, 8)), N, int(np.max(np.diff(starts))))
    vir = np.zeros((2, 2, 2))
    pairs.compute_rates(x, v, rho, S, N, starts, rows, rc, cw, 0, mass, a, ab,
                        np.empty((N, 2)), np.empty(N), np.empty((N, 2, 2)), vir)
    vc, vv = vir
    direct = np.einsum("ia,ib->ab", x, mass * acc)
    assert np.allclose(vc + vv, direct, rtol=1e-10, atol=1e-12 * np.abs(direct).max())


def test_overlapped_step_is_the_blocking_step_on_one_rank():
    """The rebuild decision posted a step ahead (next_peculiar_displacement2) is bitwise the one taken
    after first_half: same rebuild steps, same state, at a high shear rate (frequent rebuilds)."""
    (a, b), _ = overlapped_and_blocking(reduced_config(n_side=16, shear_rate=5.0, t_end=1.0), (120, 80))
    assert a.domain.n_builds == b.domain.n_builds > 10
    assert_same_owned_rows(a, b, ("x", "v", "Q", "rho", "acc", "gradv"))


def test_next_displacement_equals_displacement_after_first_half():
    rng = np.random.default_rng(5)
    n, dim, dt = 500, 2, 3e-3
    x = rng.random((n, dim))
    x_build = x + rng.normal(scale=1e-3, size=(n, dim))
    v, acc = rng.normal(size=(n, dim)), rng.normal(scale=50.0, size=(n, dim))
    predicted = integrate.next_peculiar_displacement2(x, v, acc, x_build, n, dt, 0.013, 0.5)
    v_pred, rho = np.empty_like(v), np.ones(n)
    integrate.first_half(x, v, v_pred, rho, rho.copy(), acc, np.zeros(n), n, dt, True)
    assert predicted == integrate.max_peculiar_displacement2(x, x_build, n, 0.013, 0.5)
