"""The step's fast 2D loops against the plain loops they replace: bitwise the same sums.

- pairs._density_sum_2d (what compute_density_sum runs for D = 2: compacted rows, vectorised W)
  against the plain loop _density_sum_nd;
- the conformation Laplacian summed inside pairs.pair_pass_2d (lap=...) against
  compute_field_laplacian_2d3, in one part and in the step's two parts (owned entries, then ghost
  entries), and the rates of the fused pass against the pass without it;
- Simulation: the lap(c) the 2D step leaves against a separate _conformation_laplacian;
- the rows that pairs.pair_pass_2d finishes itself (acc, drho/dt, grad v; in one pass and in the ghost
  part) against O + S summed here.
"""
import numpy as np
import pytest

from parsph import config
from parsph.kernels import pairs
from parsph.simulation import Simulation

quiet = dict(log=lambda *a: None)


def same_bits(a, b):
    """a and b hold the same float64 bit patterns (np.array_equal would let -0.0 == 0.0 pass)."""
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


def _smooth_sim(n_side=24, steps=60, shear_rate=10.0):
    """A sheared, disordered smooth-preset box (conformation tensor, summation density, Wendland, D_c)."""
    rc = np.sqrt(51 / (n_side ** 2 * np.pi))
    sets = [f"sph.n_particles={n_side ** 2}", f"sph.cutoff={rc:.6f}", f"sph.skin={0.25 * rc:.6f}",
            "run.dt=0.0015", "run.t_end=10", "run.progress_seconds=0", "output.checkpoint_wall_hours=0",
            f"lees_edwards.shear_rate={shear_rate}"]
    sim = Simulation(config.load_discretised(None, sets, "smooth"), **quiet)
    sim.advance(steps)
    return sim


@pytest.mark.parametrize("kernel_id", [0, 1])
def test_density_2d_is_the_plain_loop_bitwise(kernel_id):
    sim = _smooth_sim()
    st, d, dom = sim.state, sim.d, sim.domain
    # coincident particles (r = 0 counts in the summation density) and entries beyond rc both occur
    x = st.x.copy()
    x[5] = x[dom.nbr_rows[dom.nbr_start[5]]]
    out = {}
    for name, kernel in (("2d", pairs._density_sum_2d), ("nd", pairs._density_sum_nd),
                         ("public", pairs.compute_density_sum)):
        rho = np.full(st.capacity, np.nan)
        kernel(x, st.n_owned, dom.nbr_start, dom.nbr_rows, d.cutoff, sim.rates.cw, kernel_id, d.mass, rho)
        out[name] = rho[:st.n_owned]
    assert np.all(np.isfinite(out["nd"]))
    assert same_bits(out["2d"], out["nd"])
    assert same_bits(out["public"], out["nd"])


def _rows(sim, field):
    st = sim.state
    P = np.zeros((st.n_total, 12))
    pairs.pack_rows_2d(st.x, st.v_pred, st.rho_pred, st.stress_rho2, 0, st.n_total, P, field)
    return P


@pytest.mark.parametrize("split", [False, True])
def test_laplacian_in_the_pair_pass_is_the_laplacian_pass_bitwise(split):
    sim = _smooth_sim()
    st, d, dom = sim.state, sim.d, sim.domain
    n, nt = st.n_owned, st.n_total
    rng = np.random.default_rng(3)
    field = st.aux.copy()
    field[:nt] += rng.normal(size=(nt, 4)) * 0.1  # a rough field: every term matters
    field[:nt, 2] = field[:nt, 1]
    # reference: the separate Laplacian pass
    lap_rows = np.zeros((nt, 6))
    pairs.pack_laplacian_rows(st.x, st.rho_pred, field, np.array([0, 1, 3]), nt, lap_rows)
    ref = np.zeros((n, 3))
    pairs.compute_field_laplacian_2d3(lap_rows, n, dom.nbr_start, dom.nbr_rows, d.cutoff, sim.rates.cw, sim.rates.kernel_id,
                                      d.mass, ref)
    P = _rows(sim, field)
    outs = {}
    for with_lap in (False, True):
        O = np.zeros((len(P), 11))  # a row for every packed row: ghost rows collect (unread) sums too
        S = np.zeros((n, 8))
        lap = np.full((n, 3), np.nan) if with_lap else None
        args = (d.cutoff, sim.rates.cw, sim.rates.kernel_id, d.mass, d.visc_a, d.visc_ab, dom.max_row_length, None, lap)
        if split:  # the step's two parts
            pairs.pair_pass_2d(P, O, S, dom.nbr_rows, dom.nbr_start[:n], dom.nbr_split[:n], n, False, *args)
            pairs.pair_pass_2d(P, O, S, dom.nbr_rows, dom.nbr_split[:n], dom.nbr_start[1:n + 1], n, True, *args)
        else:
            pairs.pair_pass_2d(P, O, S, dom.nbr_rows, dom.nbr_start[:n], dom.nbr_start[1:n + 1], n, False, *args)
        outs[with_lap] = (O, S, lap)
    assert same_bits(outs[True][2], ref)
    # the rates' sums (O's columns 8-10 hold the Laplacian's sums from other rows)
    assert same_bits(outs[True][0][:n, :8], outs[False][0][:n, :8]) and same_bits(outs[True][1], outs[False][1])
    assert np.any(ref != 0.0)


def test_step_laplacian_is_the_separate_pass_bitwise():
    sim = _smooth_sim(steps=40)
    sim.rates.evaluate(sim.step)
    fused = sim.rates.conformation_laplacian[:sim.state.n_owned].copy()
    sim.rates.laplacian()
    assert same_bits(fused, sim.rates.conformation_laplacian[:sim.state.n_owned])
    assert np.any(fused != 0.0)


def test_oldroyd_b_2d_update_is_the_generic_loop_bitwise():
    from parsph.kernels import conformation
    rng = np.random.default_rng(5)
    n = 500
    A = rng.normal(size=(n, 2, 2))
    conf0 = np.einsum("iab,icb->iac", A, A) + 0.1 * np.eye(2)  # symmetric positive definite
    gradv = rng.normal(size=(n, 2, 2)) * 3.0
    gradv[:7] = 0.0  # zeros (signed-zero paths) too
    theta = 1.0 + 0.1 * rng.random(n)
    out = {}
    for name, kernel in (("2d", conformation._update_oldroyd_b_2d), ("nd", None), ("public", None)):
        conf = conf0.copy()
        if name == "2d":
            kernel(conf, gradv, theta, n, 0.01, 0.3)
        elif name == "nd":
            conformation._update_conformation_nd(conf, gradv, theta, n, 0.01, 0.3, conformation.OLDROYD_B, 0.0, None)
        else:
            conformation.update_conformation(conf, gradv, theta, n, 0.01, 0.3, conformation.OLDROYD_B, 0.0)
        out[name] = conf
    assert same_bits(out["2d"], out["nd"])
    assert same_bits(out["public"], out["nd"])
    assert not np.array_equal(out["nd"], conf0)


@pytest.mark.parametrize("n", [0, 1, 2, 7, 40001])
def test_column_sums_are_numpys_bitwise(n):
    from parsph.kernels import integrate
    rng = np.random.default_rng(n)
    for width, k in ((4, 4), (7, 4), (9, 9), (12, 9)):
        values = np.zeros((n + 5, width))
        values[:n] = rng.normal(size=(n, width)) * np.exp(5 * rng.normal(size=(n, width)))
        out = np.full(k, np.nan)
        integrate.column_sums(values, n, k, out)
        assert same_bits(out, values[:n, :k].sum(axis=0)), (width, k)


def test_pass_over_the_density_near_list_is_the_list_pass_bitwise():
    """pair_pass_2d over the entries within rc that compute_density_sum keeps (near_rows, near_mid,
    near_end) against the pass over the whole list, in the step's two parts; coincident particles
    (r = 0: in the density's list, not in the pass's pairs) included."""
    sim = _smooth_sim()
    st, d, dom = sim.state, sim.d, sim.domain
    n, nt = st.n_owned, st.n_total
    x = st.x.copy()
    x[5] = x[dom.nbr_rows[dom.nbr_start[5]]]
    rho = np.full(st.capacity, np.nan)
    near_rows = np.zeros(len(dom.nbr_rows), np.uint32)
    near_mid = np.full(n, -1, np.int64)
    near_end = np.full(n, -1, np.int64)
    pairs.compute_density_sum(x, n, dom.nbr_start, dom.nbr_rows, d.cutoff, sim.rates.cw, sim.rates.kernel_id, d.mass,
                              rho, near_rows, near_mid, near_end)
    plain = np.full(st.capacity, np.nan)
    pairs.compute_density_sum(x, n, dom.nbr_start, dom.nbr_rows, d.cutoff, sim.rates.cw, sim.rates.kernel_id, d.mass,
                              plain)
    assert same_bits(rho[:n], plain[:n])
    start = dom.nbr_start
    within = 0
    for i in range(n):  # the kept entries: the list's entries within rc, in order, owned ones first
        row = dom.nbr_rows[start[i]:start[i + 1]]
        r2 = ((x[i] - x[row]) ** 2).sum(axis=1)
        keep = row[r2 < d.cutoff ** 2]
        assert np.array_equal(near_rows[start[i]:near_end[i]], keep)
        assert near_mid[i] - start[i] == np.count_nonzero(keep < n)
        within += len(keep)
    assert within < start[n] - start[0]  # the list holds entries beyond rc: the test means something
    P = np.zeros((nt, 12))
    pairs.pack_rows_2d(x, st.v_pred, st.rho_pred, st.stress_rho2, 0, nt, P, st.aux)
    outs = []
    for entries, split, stop in ((dom.nbr_rows, dom.nbr_split, start[1:]), (near_rows, near_mid, near_end)):
        O = np.zeros((nt, 11))
        S = np.zeros((n, 8))
        lap = np.full((n, 3), np.nan)
        virials = np.zeros((2, 2, 2))
        args = (d.cutoff, sim.rates.cw, sim.rates.kernel_id, d.mass, d.visc_a, d.visc_ab, dom.max_row_length,
                virials, lap)
        pairs.pair_pass_2d(P, O, S, entries, start[:n], split[:n], n, False, *args)
        pairs.pair_pass_2d(P, O, S, entries, split[:n], stop[:n], n, True, *args)
        outs.append((O[:n], S, lap, virials))
    for a, b in zip(*outs):
        assert same_bits(a, b)
    assert np.all(np.isfinite(outs[0][0])) and np.any(outs[0][2] != 0.0)


def test_step_with_the_near_list_is_the_list_step_bitwise():
    """A smooth step's rates (which read the density's near list) against the pass over the list."""
    sim = _smooth_sim(steps=40)
    rates, st = sim.rates, sim.state
    assert rates.near_list
    rates.evaluate(sim.step, observed=True)
    n = st.n_owned
    got = [a[:n].copy() for a in (st.acc, st.drhodt, st.gradv, rates.conformation_laplacian)] + [rates.virials.copy()]
    rates._update_mean_stress(sim.step)  # the same inputs, the whole list
    rates._rates_2d(sim.step, None, rates.virials, None)
    ref = [a[:n].copy() for a in (st.acc, st.drhodt, st.gradv, rates.conformation_laplacian)] + [rates.virials.copy()]
    for a, b in zip(got, ref):
        assert same_bits(a, b)


@pytest.mark.parametrize("split", [False, True])
@pytest.mark.parametrize("continuity", [True, None])
def test_rows_the_pass_finishes_are_o_plus_s_bitwise(split, continuity):
    """acc = O + S, drho/dt = O + S and grad v = (O + S) m/rho (numpy, here) against the rows the pass finishes
    as they end, over whole rows or in the step's two parts (each row finished by the part its entries end
    in); with and without the continuity sums."""
    sim = _smooth_sim()
    st, d, dom = sim.state, sim.d, sim.domain
    n = st.n_owned
    P = _rows(sim, None)
    args = (d.cutoff, sim.rates.cw, sim.rates.kernel_id, d.mass, d.visc_a, d.visc_ab, dom.max_row_length, None,
            None, continuity, None)
    O, S = np.zeros((len(P), 8)), np.zeros((n, 8))
    pairs.pair_pass_2d(P, O, S, dom.nbr_rows, dom.nbr_start[:n], dom.nbr_split[:n], n, False, *args)
    pairs.pair_pass_2d(P, O, S, dom.nbr_rows, dom.nbr_split[:n], dom.nbr_start[1:n + 1], n, True, *args)
    total = O[:n] + S
    want = (total[:, :2], total[:, 2], total[:, 3:7] * (d.mass / P[:n, 4])[:, None])
    acc, drhodt, gradv = np.full((n, 2), np.nan), np.full(n, np.nan), np.full((n, 2, 2), np.nan)
    # S2: read only where the owned part wrote it; O2's ghost rows are never zeroed nor read
    O2, S2 = np.full((len(P), 8), np.nan), np.full((n, 8), np.nan)
    if split:  # the owned part finishes the rows without ghost entries, the ghost part the others
        pairs.pair_pass_2d(P, O2, S2, dom.nbr_rows, dom.nbr_start[:n], dom.nbr_split[:n], n, False, *args,
                           acc, drhodt, gradv, dom.nbr_start[1:n + 1])
        pairs.pair_pass_2d(P, O2, S2, dom.nbr_rows, dom.nbr_split[:n], dom.nbr_start[1:n + 1], n, True, *args,
                           acc, drhodt, gradv)
    else:
        pairs.pair_pass_2d(P, O2, S2, dom.nbr_rows, dom.nbr_start[:n], dom.nbr_start[1:n + 1], n, False, *args,
                           acc, drhodt, gradv)
    assert same_bits(acc, want[0]) and same_bits(drhodt, want[1]) and same_bits(gradv.reshape(n, 4), want[2])
    assert np.any(acc != 0.0) and (continuity is None or np.any(drhodt != 0.0))
    # rows without entries in a part occur (finished from O alone, or from what the first part left in S)
    parts = (dom.nbr_split[:n] - dom.nbr_start[:n], dom.nbr_start[1:n + 1] - dom.nbr_split[:n])
    assert np.any(parts[1] == 0) and np.any(parts[1] > 0)
