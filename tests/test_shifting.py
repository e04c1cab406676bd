"""Particle shifting (sph.shifting, not in the paper): it orders the arrangement and leaves an ordered one alone."""
import numpy as np

from parsph.kernels import pairs
from parsph.simulation import Simulation
from util import reduced_config


def concentration_spread(sim):
    """Standard deviation over owned rows of |grad C| * rc (0 for a perfect lattice)."""
    st, d, dom = sim.state, sim.d, sim.domain
    n = st.n_owned
    g = np.zeros((n, sim.dim))
    pairs.compute_concentration_gradient(st.x, st.rho_pred, n, dom.nbr_start, dom.nbr_rows, d.cutoff, sim.rates.cw,
                                         sim.rates.kernel_id, d.mass, g)
    return float(np.sqrt((g * g).sum(axis=1)).mean() * d.cutoff)


def config(shifting):
    return reduced_config(n_side=20, C4=0.0, eta=0.05, c_s=5.0, t_end=5.0,
                          extra=[f"sph.shifting={shifting}", "fluid.pressure_offset=25.0", "sph.density=summation"])


def test_perfect_lattice_is_left_in_place():
    sim = Simulation(config(0.01))
    x0 = sim.state.x[:sim.state.n_owned].copy()
    sim.advance(20)
    assert np.allclose(sim.state.x[:sim.state.n_owned][np.argsort(sim.state.gid[:sim.state.n_owned])], x0,
                       atol=1e-12)


def test_shifting_orders_a_disordered_arrangement():
    spreads = {}
    for shifting in (0.0, 0.01):
        sim = Simulation(config(shifting))
        n = sim.state.n_owned
        rng = np.random.default_rng(4)
        sim.state.x[:n] += rng.normal(scale=0.15 * sim.d.spacing[0], size=(n, 2))
        sim.start()
        before = concentration_spread(sim)
        sim.advance(200)
        spreads[shifting] = (before, concentration_spread(sim))
    before, after = spreads[0.01]
    assert after < 0.3 * before, spreads
    assert after < 0.5 * spreads[0.0][1], spreads  # and much better than without shifting
