"""Pair terms of the full model (kernels/pairs.py, the rate loops with dEdt and dNdt given): energy
(Eq. 43) and dumbbell number (Eq. 53).

- the isothermal rates (acc, drhodt, gradv) are those of the same loops without them;
- the continuous-time identities hold to round-off on disordered particles in a periodic box:
  sum_i (m v_i.acc_i + dEdt_i) = 0, sum_i dNdt_i = 0, and sum_i dEdt_i = 0 under conduction alone;
- the gather form equals the half-list form, is bitwise independent of the storage order, and
  its pair terms are bitwise (anti)symmetric;
- on a square lattice, conduction and diffusion are the SPH Laplacian: k^2 R(k) (sph.kernel_factors).

All quantities in the reduced units of docs/physics.md#units-and-notation (rho0 = 1).
"""
import functools
import math

import numpy as np
import pytest

from parsph.domain import LeesEdwardsBox, SlabDomain
from parsph.kernels import pairs
from parsph.kernels.sph import kernel_factors, kernel_norm
from parsph.state import ParticleState
from util import full_list, two_particle_systems

RC, SKIN = 0.21, 0.05  # [L0]
KERNELS = {0: "lucy", 1: "wendland_c2"}
# model constants of the test (arbitrary, O(1) contributions from every term)
MASS, VISC_A, VISC_AB = 0.013, 0.7, 0.3          # [m_s], friction a, a b
PRESSURE_COEF, PRESSURE_CONST, POLYMER_COEF = 2.0, 0.5, 3.0
CONDUCTIVITY, DIFFUSIVITY = 0.9, 0.4              # kappa T0, D [L0^2/lambda_H]
FULL, GATHER = pairs.compute_rates, pairs.compute_rates_gather  # half list, full list (gather)


def lengths_of(dim):
    return np.array([1.0, 0.8, 0.9][:dim])


class System:
    """Disordered particles in a periodic box (one rank): owned + ghost rows, half list and sorted full list.

    Per-particle values are kept by gid and copied to every row, ghosts included (with shear 0 a
    ghost carries the values of its source); x and the row order come from the SlabDomain.
    """

    def __init__(self, dim, seed, n=None, perm=None):
        rng = np.random.default_rng(seed)
        L = lengths_of(dim)
        n = n or (150 if dim == 2 else 220)
        gid = np.arange(n, dtype=np.int64) * 7 + 3  # gids: not the row numbers
        x = rng.random((n, dim)) * L
        g = 7 * n + 3
        self.v_g = np.zeros((g, dim))
        self.rho_g = np.zeros(g)
        self.Q_g = np.zeros((g, dim))
        self.v_g[gid] = rng.normal(size=(n, dim))
        self.rho_g[gid] = 1.0 + 0.4 * rng.random(n)
        self.Q_g[gid] = rng.normal(scale=0.5, size=(n, dim))
        self.theta_g = np.ones(g)
        self.nhat_g = np.ones(g)
        self.chem_g = np.zeros(g)
        self.theta_g[gid] = 1.0 + 0.3 * rng.random(n)
        self.nhat_g[gid] = 1.0 + 0.3 * rng.random(n)
        self.chem_g[gid] = rng.normal(size=n)
        if perm is not None:
            gid, x = gid[perm], x[perm]
        self.st, self.dom, self.start, self.rows = build(dim, gid, x)
        self.dim = dim

    def inputs(self, v=None, theta=None, stress=True):
        """(x, v, rho, stress_rho2, theta, nhat, chem, n_owned) of every row."""
        st = self.st
        rows_gid = st.gid[:st.n_total]
        rho = self.rho_g[rows_gid]
        vel = (self.v_g if v is None else v)[rows_gid]
        th = (self.theta_g if theta is None else theta)[rows_gid]
        S = stress_rho2(rho, self.Q_g[rows_gid]) if stress else np.zeros((len(rho), self.dim, self.dim))
        return (st.x[:st.n_total].copy(), vel, rho, S, th, self.nhat_g[rows_gid], self.chem_g[rows_gid],
                st.n_owned)

    def run(self, kernel, kernel_id, conductivity=CONDUCTIVITY, diffusivity=DIFFUSIVITY, **kw):
        lists = (self.dom.nbr_start, self.dom.nbr_rows) if kernel is FULL else (self.start, self.rows)
        return run(kernel, self.inputs(**kw), lists, kernel_id, conductivity, diffusivity)


def stress_rho2(rho, Q):
    """Pi/rho^2 with Pi = (c^2 rho + C3) 1 - C4 Q Q (Eq. 60), symmetric."""
    dim = Q.shape[1]
    p = PRESSURE_COEF * rho + PRESSURE_CONST
    Pi = p[:, None, None] * np.eye(dim) - POLYMER_COEF * Q[:, :, None] * Q[:, None, :]
    return Pi / (rho * rho)[:, None, None]


def build(dim, gid, x, lengths=None, rc=RC, skin=SKIN):
    """Periodic box (shear 0): SlabDomain ghosts and half list, and the gid-sorted full list."""
    L = lengths_of(dim) if lengths is None else lengths
    box = LeesEdwardsBox(L, 0.0, 1.0)
    n = len(gid)
    st = ParticleState(dim, capacity=4 * n)
    st.set_owned(gid, x, np.zeros((n, dim)), np.zeros((n, dim)), np.ones(n))
    dom = SlabDomain(box, rc, skin)
    dom.rebuild(st, 1)
    start, rows = full_list(dom, st)
    return st, dom, start, rows


def run(kernel, inputs, lists, kernel_id, conductivity, diffusivity, rc=RC, mass=MASS):
    x, v, rho, S, th, nh, ch, n = inputs
    dim = x.shape[1]
    cw = kernel_norm(KERNELS[kernel_id], dim, rc)
    out = {"acc": np.full((n, dim), np.nan), "drhodt": np.full(n, np.nan), "gradv": np.full((n, dim, dim), np.nan),
           "dEdt": np.full(n, np.nan), "dNdt": np.full(n, np.nan)}
    kernel(x, v, rho, S, n, lists[0], lists[1], rc, cw, kernel_id, mass, VISC_A, VISC_AB, out["acc"], out["drhodt"],
           out["gradv"], None, th, nh, ch, conductivity, diffusivity, out["dEdt"], out["dNdt"])
    for name, val in out.items():
        assert np.all(np.isfinite(val)), name
    return out


def isothermal(kernel, inputs, lists, kernel_id):
    """pairs.compute_rates(_gather) on the same rows without the full model's terms: acc, drhodt, gradv."""
    x, v, rho, S, th, nh, ch, n = inputs
    dim = x.shape[1]
    acc, drho, gradv = np.full((n, dim), np.nan), np.full(n, np.nan), np.full((n, dim, dim), np.nan)
    vir = np.zeros((2, dim, dim))
    kernel(x, v, rho, S, n, lists[0], lists[1], RC, kernel_norm(KERNELS[kernel_id], dim, RC), kernel_id, MASS,
           VISC_A, VISC_AB, acc, drho, gradv, vir)
    return {"acc": acc, "drhodt": drho, "gradv": gradv}


def rel_diff(got, ref):
    return np.linalg.norm(got - ref) / np.linalg.norm(ref)


def rel_sum(values):
    """|sum| / sum |.| of per-particle contributions (0 to round-off for a conserved total)."""
    return abs(values.sum()) / np.abs(values).sum()


SYSTEMS = {}


def system(dim, seed):
    """Systems are built once per (dim, seed) (the domain's numba kernels compile on first use)."""
    if (dim, seed) not in SYSTEMS:
        SYSTEMS[dim, seed] = System(dim, seed)
    return SYSTEMS[dim, seed]


# 1 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_isothermal_rates_equal_pairs_kernels(dim, kernel_id):
    """acc, drhodt, gradv: those of pairs.compute_rates (to 1e-13; measured 0) and, bitwise, those of
    pairs.compute_rates_gather."""
    s = system(dim, 10 + dim)
    inp = s.inputs()
    half = s.run(FULL, kernel_id)
    gath = s.run(GATHER, kernel_id)
    ref_half = isothermal(pairs.compute_rates, inp, (s.dom.nbr_start, s.dom.nbr_rows), kernel_id)
    ref_gath = isothermal(pairs.compute_rates_gather, inp, (s.start, s.rows), kernel_id)
    for name in ("acc", "drhodt", "gradv"):
        assert rel_diff(half[name], ref_half[name]) <= 1e-13, name  # measured 0: the same arithmetic
        assert np.array_equal(gath[name], ref_gath[name]), name
    # the new outputs are not trivially zero
    assert np.all(half["dEdt"] != 0.0) and np.all(half["dNdt"] != 0.0)


# 2 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_half_list_sees_every_cross_boundary_pair_from_both_sides(dim):
    """The premise of the one-rank conservation tests: the half list holds each owned pair once,
    and an entry (i, image of j) within rc (only row i is written) has its mirror (j, image of i),
    so the sum over owned rows of a pair quantity counts every pair of the periodic box from both sides."""
    s = system(dim, 10 + dim)
    st, dom = s.st, s.dom
    n = st.n_owned
    L = lengths_of(dim)
    row_of_gid = {g: r for r, g in enumerate(st.gid[:n])}
    owned, ghost = [], set()
    for i in range(n):
        for j in dom.nbr_rows[dom.nbr_start[i]:dom.nbr_start[i + 1]]:
            d = st.x[i] - st.x[j]
            if d @ d >= RC * RC:
                continue
            gi, gj = int(st.gid[i]), int(st.gid[j])
            if j < n:
                owned.append((min(gi, gj), max(gi, gj)))
            else:
                img = tuple(np.rint((st.x[j] - st.x[row_of_gid[gj]]) / L).astype(int))
                assert any(img)
                ghost.add((gi, gj, img))
    assert len(owned) == len(set(owned)), "an owned pair is listed twice"
    assert len(ghost) > 0.05 * len(owned)
    mirror = {(gj, gi, tuple(-c for c in img)) for gi, gj, img in ghost}
    assert mirror == ghost


@pytest.mark.parametrize("kernel", [FULL, GATHER], ids=["half", "gather"])
@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_total_energy_is_conserved_by_the_pair_terms(dim, kernel_id, kernel):
    """sum_i (m v_i.acc_i + dEdt_i) = 0: the kinetic power (pressure, polymer, friction) and the
    internal energy rate (reversible work, viscous heating, conduction) cancel; measured <= 1.3e-16."""
    s = system(dim, 20 + dim)
    r = s.run(kernel, kernel_id)
    v = s.inputs()[1][:s.st.n_owned]
    power = MASS * np.einsum("ia,ia->i", v, r["acc"])
    terms = np.concatenate([power, r["dEdt"]])
    assert rel_sum(terms) <= 1e-13, rel_sum(terms)
    # the test has teeth: the kinetic power alone is far from zero (measured: -1/2 of sum |terms|),
    # so a wrong factor in the reversible work or the heating would show
    assert abs(power.sum()) > 0.1 * np.abs(terms).sum()
    # without conduction the balance is the same: conduction adds nothing to the total
    r0 = s.run(kernel, kernel_id, conductivity=0.0)
    assert not np.array_equal(r0["dEdt"], r["dEdt"])
    assert rel_sum(np.concatenate([power, r0["dEdt"]])) <= 1e-13


@pytest.mark.parametrize("kernel", [FULL, GATHER], ids=["half", "gather"])
@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_dumbbell_number_and_conducted_energy_are_conserved(dim, kernel_id, kernel):
    """sum_i dNdt_i = 0 and, with v = 0 (no work, no heating), sum_i dEdt_i = 0; measured <= 4e-17."""
    s = system(dim, 30 + dim)
    r = s.run(kernel, kernel_id)
    assert rel_sum(r["dNdt"]) <= 1e-13, rel_sum(r["dNdt"])
    still = s.run(kernel, kernel_id, v=np.zeros_like(s.v_g))
    assert np.all(still["gradv"] == 0.0) and np.all(still["acc"] != 0.0)
    assert rel_sum(still["dEdt"]) <= 1e-13, rel_sum(still["dEdt"])
    # with the same v = 0 the conduction of a uniform temperature vanishes row by row (exactly)
    uniform = s.run(kernel, kernel_id, v=np.zeros_like(s.v_g), theta=np.full_like(s.theta_g, 1.7))
    assert np.all(uniform["dEdt"] == 0.0)


# 3 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_gather_equals_half_list_and_is_independent_of_storage_order(dim, kernel_id):
    """Gather vs half list: every output to 1e-12 (measured <= 3.2e-16); the gather results by gid
    are bitwise the same for another storage order of the rows."""
    seed = 40 + dim
    a = system(dim, seed)
    n = a.st.n_owned
    b = System(dim, seed, perm=np.random.default_rng(99).permutation(n))
    assert not np.array_equal(a.st.gid[:n], b.st.gid[:n]), "the permutation changed nothing"
    out = {}
    for key, s in (("a", a), ("b", b)):
        order = np.argsort(s.st.gid[:n])
        half = s.run(FULL, kernel_id)
        gath = s.run(GATHER, kernel_id)
        for name in half:
            assert rel_diff(gath[name], half[name]) <= 1e-12, (name, rel_diff(gath[name], half[name]))
        out[key] = ({k: v[order] for k, v in gath.items()}, {k: v[order] for k, v in half.items()})
    for name in out["a"][0]:
        assert np.array_equal(out["a"][0][name], out["b"][0][name]), name
    # the test has teeth: the half-list sums follow the storage order, and do differ in the last bits
    assert not np.array_equal(out["a"][1]["dEdt"], out["b"][1]["dEdt"])
    assert not np.array_equal(out["a"][1]["dNdt"], out["b"][1]["dNdt"])


@pytest.mark.parametrize("kernel_id", [0, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_gather_pair_terms_are_bitwise_antisymmetric_or_symmetric(dim, kernel_id):
    """K independent two-particle systems (rows 2k, 2k + 1), in both storage orders:
    dNdt and conduction (v = 0) are exact negatives, viscous heating (S = 0, kappa = 0) exact copies."""
    rng = np.random.default_rng(50 + dim)
    K = 300
    pos, vel, rho = two_particle_systems(rng, K, dim, RC)
    S = stress_rho2(rho, rng.normal(size=(2 * K, dim)))
    th = rng.uniform(0.5, 2.0, 2 * K)
    nh = rng.uniform(0.5, 2.0, 2 * K)
    ch = rng.normal(size=2 * K)
    start = np.arange(2 * K + 1, dtype=np.int64)
    rows = (np.arange(2 * K) ^ 1).astype(np.int32)  # row 2k lists 2k + 1 and vice versa
    results = []
    for swap in (False, True):
        o = (np.arange(2 * K) ^ 1) if swap else np.arange(2 * K)
        moving = run(GATHER, (pos[o], vel[o], rho[o], S[o], th[o], nh[o], ch[o], 2 * K), (start, rows),
                     kernel_id, CONDUCTIVITY, DIFFUSIVITY)
        still = run(GATHER, (pos[o], 0.0 * vel[o], rho[o], S[o], th[o], nh[o], ch[o], 2 * K), (start, rows),
                    kernel_id, CONDUCTIVITY, DIFFUSIVITY)
        heat = run(GATHER, (pos[o], vel[o], rho[o], 0.0 * S[o], th[o], nh[o], ch[o], 2 * K), (start, rows),
                   kernel_id, 0.0, DIFFUSIVITY)
        for name, val, sign in (("dNdt", moving["dNdt"], -1.0), ("conduction", still["dEdt"], -1.0),
                                ("heating", heat["dEdt"], 1.0)):
            assert np.all(val != 0.0), name
            assert np.array_equal(val[0::2], sign * val[1::2]), name
        assert np.all(heat["dEdt"] > 0.0)  # friction only heats
        inv = np.argsort(o)
        results.append([moving["dEdt"][inv], moving["dNdt"][inv]])
    assert np.array_equal(results[0][0], results[1][0]) and np.array_equal(results[0][1], results[1][1])


@pytest.mark.parametrize("kernel", [FULL, GATHER], ids=["half", "gather"])
def test_zero_coefficients_skip_the_terms(kernel):
    """conductivity = 0 skips conduction, diffusivity = 0 sets dNdt = 0: a NaN in theta (read only by
    conduction and diffusion) resp. chem (read only by diffusion) then does not reach the results."""
    s = system(2, 12)
    x, v, rho, S, th, nh, ch, n = s.inputs()
    lists = (s.dom.nbr_start, s.dom.nbr_rows) if kernel is FULL else (s.start, s.rows)
    ref = s.run(kernel, 1, conductivity=0.0)
    got = run(kernel, (x, v, rho, S, np.full_like(th, np.nan), nh, ch, n), lists, 1, 0.0, 0.0)  # asserts finite
    assert np.array_equal(got["dEdt"], ref["dEdt"]) and np.all(got["dNdt"] == 0.0)
    full = s.run(kernel, 1)
    got = run(kernel, (x, v, rho, S, th, nh, np.full_like(ch, np.nan), n), lists, 1, CONDUCTIVITY, 0.0)
    assert np.all(got["dNdt"] == 0.0)
    for name in ("acc", "drhodt", "gradv", "dEdt"):
        assert np.array_equal(got[name], full[name]), name


# 4 ---------------------------------------------------------------------------------------
N_SIDE, RHO_LATTICE = 30, 1.3  # 30 x 30 square lattice in the unit square, uniform density [rho0]
H = 1.0 / N_SIDE               # spacing [L0]
RC_LATTICE = 3.0 * H           # rc = 3 spacings [L0]
EPS = 1e-3


def lattice():
    if "lattice" not in SYSTEMS:
        g = (np.arange(N_SIDE) + 0.5) * H
        x = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
        gid = np.arange(len(x), dtype=np.int64)
        SYSTEMS["lattice"] = (gid, x) + build(2, gid, x, lengths=np.ones(2), rc=RC_LATTICE, skin=0.25 * RC_LATTICE)
    return SYSTEMS["lattice"]


def lattice_rates(kernel, kernel_id, field, n_k):
    """dEdt (theta = 1 + eps cos kx) or dNdt (nhat = 1 + eps cos kx, chem = ln nhat) at v = 0.

    Returns the per-particle density rate y [1/lambda_H] (conduction: (rho/m) dEdt, the rate of the
    internal energy density; diffusion: (rho/rho0) dNdt, the rate of nhat), cos k x_i, and k^2 R(k).
    """
    gid, x0, st, dom, start, rows = lattice()
    nt, n = st.n_total, st.n_owned
    x = st.x[:nt].copy()
    k = 2.0 * math.pi * n_k
    c_row = np.cos(k * x0[st.gid[:nt], 0])  # the values of the source particle (exactly periodic)
    mass = RHO_LATTICE * H * H  # so that m/rho = h^2, the lattice cell
    wave = 1.0 + EPS * c_row
    ones = np.ones(nt)
    if field == "energy":
        inputs = (x, np.zeros((nt, 2)), RHO_LATTICE * ones, np.zeros((nt, 2, 2)), wave, ones, np.zeros(nt), n)
    else:
        inputs = (x, np.zeros((nt, 2)), RHO_LATTICE * ones, np.zeros((nt, 2, 2)), ones, wave, np.log(wave), n)
    lists = (dom.nbr_start, dom.nbr_rows) if kernel is FULL else (start, rows)
    r = run(kernel, inputs, lists, kernel_id, CONDUCTIVITY, DIFFUSIVITY, rc=RC_LATTICE, mass=mass)
    if field == "energy":
        y = RHO_LATTICE / mass * r["dEdt"] / CONDUCTIVITY
        other = r["dNdt"]
    else:
        y = RHO_LATTICE * r["dNdt"] / DIFFUSIVITY
        other = r["dEdt"]
    assert np.all(other == 0.0)  # a uniform theta (chem) gives no conduction (diffusion) at all
    return y, c_row[:n], k * k * factor_R(kernel_id, n_k)


@functools.lru_cache(maxsize=None)
def factor_R(kernel_id, n_k):
    """R(k) at k = 2 pi n_k of the lattice test (n_quad = 1000: converged to 1e-11, and 20x faster than the default)."""
    return kernel_factors(2, RC_LATTICE, 2.0 * math.pi * n_k, n_quad=1000, kernel=KERNELS[kernel_id])[0]


@pytest.mark.parametrize("kernel", [FULL, GATHER], ids=["half", "gather"])
@pytest.mark.parametrize("field", ["energy", "number"])
@pytest.mark.parametrize("kernel_id", [0, 1])
def test_lattice_conduction_and_diffusion_are_the_sph_laplacian(kernel_id, field, kernel):
    """y_i = -k^2 R(k) eps cos(k x_i) within 0.5 %: conduction kappa lap T, diffusion D lap n.

    Measured (rc = 3 h, k = 4 pi, both kernel forms): Lucy +0.097 %, Wendland C2 -0.344 %, the
    lattice-sum error of the kernel's second moment (the same at k -> 0); the shape is a cosine to
    5e-13 (conduction, linear) and 2e-8 (diffusion: the O(eps^2) nonlinearity) of max |y|.
    """
    y, c, k2R = lattice_rates(kernel, kernel_id, field, n_k=2)
    amp = (y @ c) / (c @ c) / EPS  # fitted -k^2 R [L0^-2]
    assert np.max(np.abs(y - amp * EPS * c)) <= 1e-5 * np.max(np.abs(y))
    assert abs(-amp / k2R - 1.0) < 5e-3, -amp / k2R - 1.0
    # the test has teeth: R(k) differs from its k -> 0 limit 1 by 3.5 % (Lucy), 2.7 % (Wendland)
    k = 2.0 * math.pi * 2
    assert abs(k2R / (k * k) - 1.0) > 0.02
