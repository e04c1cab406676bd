"""The Q integrator alone under prescribed homogeneous kinematics (docs/validation.md#dumbbells).

No SPH: every dumbbell sees the same constant velocity gradient, so the
steady second moment solves kappa A + A kappa^T - A + C2^2 1 = 0 exactly.
Tolerances: 4 block-average standard errors (blocks of 5 lambda_H, fixed seeds)
plus 0.5 % for the O(dt^2) splitting error at dt = 0.01.
"""
import numpy as np

from parsph import analysis
from parsph.kernels import dumbbells

C2 = 0.3


def steady_moments(gradv_ab, n=20000, dt=0.01, t_end=60.0, t_min=10.0, seed=3, dim=2):
    Qk = np.zeros((n, 1, dim))  # K = 1 sample per row
    Q = Qk[:, 0, :]
    A = np.broadcast_to(np.asarray(gradv_ab, float), (n, dim, dim)).copy()
    gid = np.arange(n, dtype=np.int64)
    ones, counts = np.ones(n), np.zeros(2, np.int64)
    t, rows = [], []
    step = 0
    every = int(round(0.5 / dt))
    while step * dt < t_end - 1e-9:
        for _ in range(every):
            dumbbells.update_dumbbells_k(Qk, A, gid, ones, n, dt, C2, dumbbells.HOOKEAN, np.inf,
                                         np.uint64(seed), np.uint64(step), counts)
            step += 1
        t.append(step * dt)
        rows.append(np.einsum("ia,ib->ab", Q, Q) / n / C2 ** 2)
    rows = np.array(rows)
    out = {}
    for a in range(dim):
        for b in range(dim):
            out[(a, b)] = analysis.block_mean(t, rows[:, a, b], t_min, 5.0)[:2]
    return out


def check(res, expect):
    for key, value in expect.items():
        m, se = res[key]
        assert abs(m - value) <= 4 * se + 0.005 * max(1.0, abs(value)), f"A{key} = {m:.4f} +- {se:.4f}, expected {value}"


def test_simple_shear():
    g = 1.5
    # gradv[a, b] = d_a v_b: v_x = g y gives gradv[1, 0] = g
    res = steady_moments([[0.0, 0.0], [g, 0.0]])
    check(res, {(0, 1): g, (1, 1): 1.0, (0, 0): 1 + 2 * g * g})


def test_planar_elongation():
    e = 0.2
    res = steady_moments([[e, 0.0], [0.0, -e]])
    check(res, {(0, 0): 1 / (1 - 2 * e), (1, 1): 1 / (1 + 2 * e), (0, 1): 0.0})


def test_solid_body_rotation_is_objective():
    w = 3.0
    res = steady_moments([[0.0, -w], [w, 0.0]])
    check(res, {(0, 0): 1.0, (1, 1): 1.0, (0, 1): 0.0})


def test_uniaxial_elongation_3d():
    e = 0.2
    res = steady_moments(np.diag([e, -e / 2, -e / 2]), n=10000, dim=3)
    check(res, {(0, 0): 1 / (1 - 2 * e), (1, 1): 1 / (1 + e), (2, 2): 1 / (1 + e), (0, 1): 0.0})


def test_exact_ou_step_has_no_variance_bias():
    """At rest, even dt = 0.5 gives variance C2^2 (Euler-Maruyama: C2^2/(1 - dt/4) = 1.14 C2^2)."""
    res = steady_moments(np.zeros((2, 2)), dt=0.5, t_end=400.0, n=20000)
    m, se = res[(0, 0)]
    assert abs(m - 1.0) < 4 * se and se < 0.01
