"""Cell lists + ghost images give exactly the brute-force Lees-Edwards pair set (docs/validation.md#kernels-neighbours-and-boundaries)."""
import itertools

import numpy as np
import pytest

from parsph.domain import LeesEdwardsBox, SlabDomain
from parsph.state import ParticleState


def brute_force(x, v, lengths, offset, gdot, rc):
    """Ordered interactions (gid_i, gid_j, dx...) with Lees-Edwards minimum images, O(N^2)."""
    dim = len(lengths)
    Lx, Ly = lengths[0], lengths[1]
    out = []
    # x image index -2..2: the LE shift (up to Lx) plus a periodic x copy
    rng = [(-2, -1, 0, 1, 2), (-1, 0, 1)] + [(-1, 0, 1)] * (dim - 2)
    for i in range(len(x)):
        for j in range(len(x)):
            for img in itertools.product(*rng):
                if i == j and not any(img):
                    continue
                iy = img[1]
                s = np.zeros(dim)
                s[1] = iy * Ly
                s[0] = iy * offset + img[0] * Lx
                if dim == 3:
                    s[2] = img[2] * lengths[2]
                dx = x[i] - (x[j] + s)
                if np.dot(dx, dx) < rc * rc:
                    out.append((i, j, *np.round(dx, 9), iy))
    return sorted(set(out))


def from_lists(dom, st, rc):
    out = []
    n = st.n_owned
    for i in range(n):
        for k in range(dom.nbr_start[i], dom.nbr_start[i + 1]):
            j = dom.nbr_rows[k]
            dx = st.x[i] - st.x[j]
            if np.dot(dx, dx) >= rc * rc:
                continue
            iy = 0 if j < n else dom.ghost_iy[j - n]
            out.append((st.gid[i], st.gid[j], *np.round(dx, 9), iy))
            if j < n:
                out.append((st.gid[j], st.gid[i], *np.round(-dx, 9), 0))
    return sorted(out)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("offset_fraction", [0.0, 0.137, 0.5, 0.999999])
def test_pair_set_equals_brute_force(dim, offset_fraction):
    rng = np.random.default_rng(42 + dim)
    lengths = np.array([1.0, 0.8, 0.9][:dim])
    n = 150 if dim == 2 else 220
    x = rng.random((n, dim)) * lengths
    rc, skin = 0.21, 0.05
    offset = offset_fraction * lengths[0]
    gdot = offset / lengths[1]  # with dt = 1 and step = 1 the slide equals the offset
    box = LeesEdwardsBox(lengths, gdot, 1.0)
    st = ParticleState(dim, capacity=4 * n)
    v = rng.normal(size=(n, dim))
    st.set_owned(np.arange(n), x, v, np.zeros((n, dim)), np.ones(n))
    dom = SlabDomain(box, rc, skin)
    dom.rebuild(st, 1)
    got = from_lists(dom, st, rc)
    ref = brute_force(x, v, lengths, box.offset(1), gdot, rc)
    ref = [r for r in ref]
    assert len(got) == len(set(got)), "a pair is listed twice"
    assert got == ref
    # ghosts carry the Lees-Edwards velocity jump and unchanged Q, rho
    ng = st.n_ghost
    row_of_gid = np.empty(n, np.int64)
    row_of_gid[st.gid[:n]] = np.arange(n)
    src = row_of_gid[st.gid[n:n + ng]]
    dv = st.v_pred[n:n + ng] - st.v_pred[src]
    assert np.allclose(dv[:, 0], dom.ghost_iy * gdot * lengths[1], atol=1e-14)
    assert np.allclose(dv[:, 1:], 0.0)
    # every row lists its owned neighbours first, then its ghosts, split at nbr_split (the overlapped step)
    for i in range(n):
        row = dom.nbr_rows[dom.nbr_start[i]:dom.nbr_start[i + 1]]
        k = dom.nbr_split[i] - dom.nbr_start[i]
        assert np.all(row[:k] < n) and np.all(row[k:] >= n)
    assert np.any(dom.nbr_split[:n] < dom.nbr_start[1:n + 1])  # some rows do have ghosts


def test_refresh_between_rebuilds_matches_fresh_build():
    """Ghost positions refreshed with the slid offset equal those of a new build (mod Lx)."""
    rng = np.random.default_rng(5)
    lengths = np.array([1.0, 1.0])
    n = 200
    x = rng.random((n, 2))
    box = LeesEdwardsBox(lengths, 0.37, 0.01)
    st = ParticleState(2, capacity=4 * n)
    st.set_owned(np.arange(n), x, np.zeros((n, 2)), np.zeros((n, 2)), np.ones(n))
    dom = SlabDomain(box, 0.15, 0.05)
    dom.rebuild(st, 1000)
    dom.update(st, 1003)
    n_own = st.n_owned
    a = {(g, iy, round(xx[1], 9)): xx[0] for g, iy, xx in zip(st.gid[n_own:st.n_total], dom.ghost_iy, st.x[n_own:st.n_total])}
    dom2 = SlabDomain(box, 0.15, 0.05)
    dom2.rebuild(st, 1003)
    b = {(g, iy, round(xx[1], 9)): xx[0] for g, iy, xx in zip(st.gid[n_own:st.n_total], dom2.ghost_iy, st.x[n_own:st.n_total])}
    common = set(a) & set(b)
    assert len(common) > 20
    for k in common:
        d = (a[k] - b[k]) % 1.0
        assert min(d, 1.0 - d) < 1e-12


def _pairs_within(dom, st, rc):
    n = st.n_owned
    out = set()
    for i in range(n):
        for k in range(dom.nbr_start[i], dom.nbr_start[i + 1]):
            j = dom.nbr_rows[k]
            dx = st.x[i] - st.x[j]
            if np.dot(dx, dx) < rc * rc:
                out.add((min(st.gid[i], st.gid[j]), max(st.gid[i], st.gid[j]), round(float(np.dot(dx, dx)), 12)))
    return out


@pytest.mark.parametrize("shear_rate", [0.0, 5.0])
def test_verlet_list_never_misses_a_pair_between_rebuilds(shear_rate):
    """The rebuild criterion (relative to the affine shear) keeps every pair within rc listed."""
    import copy

    from parsph.simulation import Simulation
    from util import reduced_config
    cfg = reduced_config(n_side=20, shear_rate=shear_rate, C2=0.3, C4=3.0, t_end=5.0)
    sim = Simulation(cfg)
    rng = np.random.default_rng(1)
    n = sim.state.n_owned
    sim.state.v[:n] += rng.normal(scale=0.3, size=(n, 2))  # peculiar motion as well
    sim.state.v_pred[:n] = sim.state.v[:n]
    checked = 0
    for _ in range(30):
        sim.advance(7)
        if sim.domain.step_build == sim.step:
            continue
        fresh_state = copy.deepcopy(sim.state)
        fresh = SlabDomain(sim.box, sim.d.cutoff, sim.d.skin)
        fresh.rebuild(fresh_state, sim.step)
        got = _pairs_within(sim.domain, sim.state, sim.d.cutoff)
        ref = _pairs_within(fresh, fresh_state, sim.d.cutoff)
        assert {p[:2] for p in ref} <= {p[:2] for p in got}
        checked += 1
    assert checked >= 10 and sim.domain.n_builds >= 2
