"""Deterministic mode: full neighbour lists sorted by gid and the gather pair kernels.

Each owned row sums only its own pair terms in gid order, so its result does not
depend on the storage order of the rows (nor, later, on the decomposition).
"""
import itertools

import numpy as np
import pytest

from parsph.domain import LeesEdwardsBox, SlabDomain
from parsph.kernels import cells, integrate, pairs
from parsph.kernels.sph import kernel_norm
from parsph.state import ParticleState
from util import full_list, two_particle_systems

RC, SKIN = 0.21, 0.05
KERNELS = {0: "lucy", 1: "wendland_c2"}
# model constants of the test (arbitrary, O(1) contributions from every term)
MASS, VISC_A, VISC_AB = 0.013, 0.7, 0.3
PRESSURE_COEF, PRESSURE_CONST, POLYMER_COEF = 2.0, 0.5, 3.0


def lengths_of(dim):
    return np.array([1.0, 0.8, 0.9][:dim])


def particles(dim, seed, n=None):
    """Disordered positions, random velocities, non-uniform rho and dumbbells Q."""
    rng = np.random.default_rng(seed)
    L = lengths_of(dim)
    n = n or (150 if dim == 2 else 220)
    x = rng.random((n, dim)) * L
    v = rng.normal(size=(n, dim))
    Q = rng.normal(scale=0.5, size=(n, dim))
    rho = 1.0 + 0.4 * rng.random(n)
    return np.arange(n, dtype=np.int64) * 7 + 3, x, v, Q, rho  # gids: not the row numbers


def build(dim, offset_fraction, gid, x, v, Q, rho):
    """State with owned + ghost rows (Lees-Edwards offset at step 1), half and sorted full list."""
    L = lengths_of(dim)
    offset = offset_fraction * L[0]
    box = LeesEdwardsBox(L, offset / L[1], 1.0)  # dt = 1, step 1: the slide equals the offset
    st = ParticleState(dim, capacity=4 * len(gid))
    st.set_owned(gid, x, v, Q, rho)
    integrate.outer_into(st.Q, len(gid), st.aux)  # tau = Q Q of the owned rows, copied to the ghosts
    dom = SlabDomain(box, RC, SKIN)
    dom.rebuild(st, 1)
    start, rows = full_list(dom, st)
    return st, dom, box, start, rows


def image_of(st, i, j, box, gid_row):
    """Integer image (ix, iy, iz) of list entry (i, j): x_j = x_src + iy offset e_x + (ix Lx, iy Ly, iz Lz)."""
    L = box.lengths
    s = st.x[j] - st.x[gid_row[st.gid[j]]]
    iy = int(round(s[1] / L[1]))
    ix = int(round((s[0] - iy * box.offset(1)) / L[0]))
    iz = int(round(s[2] / L[2])) if box.dim == 3 else 0
    return ix, iy, iz


def brute_force_pairs(gid, x, box, r_list):
    """Ordered pairs (gid_i, gid_j, ix, iy, iz) with |x_i - x_j^image| < r_list, O(N^2) per image."""
    dim = box.dim
    L = box.lengths
    out = set()
    ranges = [range(-2, 3), range(-1, 2)] + [range(-1, 2)] * (dim - 2)
    for img in itertools.product(*ranges):
        s = np.zeros(dim)
        s[0] = img[0] * L[0] + img[1] * box.offset(1)
        s[1] = img[1] * L[1]
        if dim == 3:
            s[2] = img[2] * L[2]
        d = x[:, None, :] - (x[None, :, :] + s)
        close = np.einsum("ijk,ijk->ij", d, d) < r_list * r_list
        if not any(img):
            np.fill_diagonal(close, False)
        for i, j in zip(*np.nonzero(close)):
            out.add((gid[i], gid[j], img[0], img[1], img[2] if dim == 3 else 0))
    return out


def rates_inputs(st):
    """Pi/rho^2 of every row from rho_pred and tau = Q Q (ghosts carry copies in aux)."""
    nt = st.n_total
    pairs.compute_stress_rho2(st.rho_pred, st.aux, nt, PRESSURE_COEF, PRESSURE_CONST, POLYMER_COEF,
                              np.zeros(st.dim * st.dim), st.stress_rho2)
    return (st.x, st.v_pred, st.rho_pred, st.stress_rho2, st.n_owned)


def run_rates(kernel, st, start, rows, kernel_id, virials=True):
    n, D = st.n_owned, st.dim
    cw = kernel_norm(KERNELS[kernel_id], D, RC)
    acc, drho, gradv = np.full((n, D), np.nan), np.full(n, np.nan), np.full((n, D, D), np.nan)
    vir = np.full((2, D, D), np.nan) if virials else None  # None: the loop skips them
    kernel(*rates_inputs(st), start, rows, RC, cw, kernel_id, MASS, VISC_A, VISC_AB, acc, drho, gradv, vir)
    out = {"acc": acc, "drhodt": drho, "gradv": gradv}
    if virials:
        out.update(virial_cons=vir[0], virial_fric=vir[1])
    return out


def run_density(kernel, st, start, rows, kernel_id):
    out = np.full(st.n_owned, np.nan)
    kernel(st.x, st.n_owned, start, rows, RC, kernel_norm(KERNELS[kernel_id], st.dim, RC), kernel_id, MASS, out)
    return out


def run_grad_c(kernel, st, start, rows, kernel_id):
    out = np.full((st.n_owned, st.dim), np.nan)
    kernel(st.x, st.rho_pred, st.n_owned, start, rows, RC, kernel_norm(KERNELS[kernel_id], st.dim, RC),
           kernel_id, MASS, out)
    return out


def assert_close(got, ref, what, rtol=1e-12):
    err = np.linalg.norm(got - ref)
    assert np.all(np.isfinite(got)), what
    assert err <= rtol * np.linalg.norm(ref), f"{what}: |diff| = {err:.3e}, |ref| = {np.linalg.norm(ref):.3e}"


CASES = [(2, 0.0), (2, 0.137), (3, 0.0), (3, 0.61)]


# 1 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("dim,offset_fraction", CASES)
def test_full_list_equals_brute_force_and_rows_are_sorted_by_gid(dim, offset_fraction):
    gid, x, v, Q, rho = particles(dim, seed=10 + dim)
    st, dom, box, start, rows = build(dim, offset_fraction, gid, x, v, Q, rho)
    n = st.n_owned
    gid_row = {g: r for r, g in enumerate(st.gid[:n])}
    got = []
    for i in range(n):
        row = rows[start[i]:start[i + 1]]
        keys = st.gid[row]
        assert np.all(np.diff(keys) > 0), f"row {i} not strictly sorted by gid"
        for j in row:
            got.append((st.gid[i], st.gid[j], *image_of(st, i, j, box, gid_row)))
    assert len(got) == len(set(got)), "an entry is listed twice"
    ref = brute_force_pairs(gid, x, box, dom.width)
    assert set(got) == ref
    assert any(e[3] != 0 for e in got) and any(e[3] == 0 and e[2] != 0 for e in got)  # both ghost kinds occur


def test_sort_rows_by_gid_is_a_stable_sort():
    rng = np.random.default_rng(3)
    n_rows = 40
    gid = rng.integers(0, 25, size=500)  # many ties
    lengths = rng.integers(0, 130, size=n_rows)
    start = np.zeros(n_rows + 1, np.int64)
    np.cumsum(lengths, out=start[1:])
    rows = rng.integers(0, len(gid), size=start[-1] + 5).astype(np.int32)  # 5 entries past the rows
    ref = rows.copy()
    for i in range(n_rows):
        seg = ref[start[i]:start[i + 1]]
        ref[start[i]:start[i + 1]] = seg[np.argsort(gid[seg], kind="stable")]
    cells.sort_rows_by_gid(start, rows, gid, n_rows)
    assert np.array_equal(rows, ref)


# 2 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim,offset_fraction", CASES)
def test_gather_kernels_equal_half_list_kernels(dim, offset_fraction, kernel_id):
    gid, x, v, Q, rho = particles(dim, seed=20 + dim)
    st, dom, box, start, rows = build(dim, offset_fraction, gid, x, v, Q, rho)
    half = run_rates(pairs.compute_rates, st, dom.nbr_start, dom.nbr_rows, kernel_id)
    gath = run_rates(pairs.compute_rates_gather, st, start, rows, kernel_id)
    for name in half:
        assert_close(gath[name], half[name], name)
    # the fast D = 2, 3 paths are bit-identical to the generic one; skipping the virials changes nothing else
    generic = run_rates(pairs._rates_gather_nd, st, start, rows, kernel_id)
    no_vir = run_rates(pairs.compute_rates_gather, st, start, rows, kernel_id, virials=False)
    for name in ("acc", "drhodt", "gradv"):
        assert np.array_equal(gath[name], generic[name]), name
        assert np.array_equal(gath[name], no_vir[name]), name
    for name in ("virial_cons", "virial_fric"):
        assert_close(gath[name], generic[name], name, rtol=1e-14)  # row sums in another order
    assert_close(run_density(pairs.compute_density_sum_gather, st, start, rows, kernel_id),
                 run_density(pairs.compute_density_sum, st, dom.nbr_start, dom.nbr_rows, kernel_id), "rho")
    assert_close(run_grad_c(pairs.compute_concentration_gradient_gather, st, start, rows, kernel_id),
                 run_grad_c(pairs.compute_concentration_gradient, st, dom.nbr_start, dom.nbr_rows, kernel_id),
                 "grad C")


# 3 ---------------------------------------------------------------------------------------
def by_gid(st, values):
    order = np.argsort(st.gid[:st.n_owned])
    return values[order]


@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim,offset_fraction", CASES)
def test_gather_results_are_bitwise_independent_of_storage_order(dim, offset_fraction, kernel_id):
    gid, x, v, Q, rho = particles(dim, seed=30 + dim)
    perm = np.random.default_rng(99).permutation(len(gid))
    a = build(dim, offset_fraction, gid, x, v, Q, rho)
    b = build(dim, offset_fraction, gid[perm], x[perm], v[perm], Q[perm], rho[perm])
    sa, sb = a[0], b[0]
    assert not np.array_equal(sa.gid[:sa.n_owned], sb.gid[:sb.n_owned]), "the permutation changed nothing"
    out = {}
    for key, (st, dom, box, start, rows) in (("a", a), ("b", b)):
        r = run_rates(pairs.compute_rates_gather, st, start, rows, kernel_id, virials=False)
        r["rho"] = run_density(pairs.compute_density_sum_gather, st, start, rows, kernel_id)
        r["grad_c"] = run_grad_c(pairs.compute_concentration_gradient_gather, st, start, rows, kernel_id)
        half = run_rates(pairs.compute_rates, st, dom.nbr_start, dom.nbr_rows, kernel_id)
        r["half_acc"] = half["acc"]
        out[key] = {name: by_gid(st, val) for name, val in r.items() if val.shape[:1] == (st.n_owned,)}
    for name in ("acc", "drhodt", "gradv", "rho", "grad_c"):
        assert np.array_equal(out["a"][name], out["b"][name]), name
    # the test has teeth: the half-list kernel, whose sums follow the storage order, does differ
    assert not np.array_equal(out["a"]["half_acc"], out["b"]["half_acc"])
    assert_close(out["a"]["half_acc"], out["b"]["half_acc"], "half-list acc")


# 4 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_total_momentum_is_conserved_to_round_off(dim, kernel_id):
    gid, x, v, Q, rho = particles(dim, seed=40 + dim)
    st, dom, box, start, rows = build(dim, 0.0, gid, x, v, Q, rho)
    r = run_rates(pairs.compute_rates_gather, st, start, rows, kernel_id)
    f = MASS * r["acc"]
    total = np.abs(f).sum(axis=0)
    assert np.all(np.abs(f.sum(axis=0)) <= 1e-14 * total), (f.sum(axis=0), total)  # measured <= 5e-17


@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_pair_term_is_exactly_antisymmetric(dim, kernel_id):
    """K independent two-particle systems (rows 2k, 2k + 1), in both storage orders."""
    rng = np.random.default_rng(50 + dim)
    K = 400
    pos, vel, rho = two_particle_systems(rng, K, dim, RC)
    S = rng.normal(size=(2 * K, dim, dim))
    S = S + S.transpose(0, 2, 1)
    start = np.arange(2 * K + 1, dtype=np.int64)
    rows = (np.arange(2 * K) ^ 1).astype(np.int32)  # row 2k lists 2k + 1 and vice versa
    cw = kernel_norm(KERNELS[kernel_id], dim, RC)
    results = []
    for swap in (False, True):
        order = (np.arange(2 * K) ^ 1) if swap else np.arange(2 * K)
        acc, drho, gradv = np.zeros((2 * K, dim)), np.zeros(2 * K), np.zeros((2 * K, dim, dim))
        vir = np.zeros((2, dim, dim))
        pairs.compute_rates_gather(pos[order], vel[order], rho[order], S[order], 2 * K, start, rows, RC, cw,
                                   kernel_id, MASS, VISC_A, VISC_AB, acc, drho, gradv, vir)
        assert np.all(acc != 0.0)
        assert np.array_equal(acc[0::2], -acc[1::2])
        inv = np.argsort(order)
        results.append(acc[inv])
    assert np.array_equal(results[0], results[1])
