"""Shear-wave decay measures the solvent viscosity (docs/validation.md#solvent), 2D and 3D.

A particle lattice under a background pressure P0 has a transverse rigidity
(about 1.5 % of P0 here): the wave then oscillates instead of decaying. The
test removes the background (fluid.pressure_offset = c_s^2 rho0); the small
amplitude keeps the lattice regular over the run.

Polymer off (C4 = 0) and no momentum noise, so the run is deterministic; the
reference rate nu k^2 R(k) includes the continuum-kernel factor R(k).
"""
import math

import numpy as np
import pytest

from parsph.kernels.sph import kernel_factors
from parsph.simulation import Simulation
from util import reduced_config


def measured_viscosity(dim, n_side, coefficients="dimension", neighbours=50):
    eta = 0.05
    cfg = reduced_config(n_side=n_side, dim=dim, neighbours=neighbours, C4=0.0, eta=eta, c_s=10.0, t_end=1.0,
                         extra=[f"fluid.viscous_coefficients={coefficients}", "fluid.pressure_offset=100.0"])
    sim = Simulation(cfg)
    st = sim.state
    n = st.n_owned
    k = 2 * math.pi / sim.d.lengths[1]
    u0 = 1e-3
    st.v[:n, 0] = u0 * np.sin(k * st.x[:n, 1])
    st.v_pred[:n] = st.v[:n]
    ts, amp = [], []
    steps = int(round(0.4 / sim.dt))
    for _ in range(8):
        sim.advance(steps // 8)
        x = st.x[:st.n_owned]
        amp.append(2.0 / n * np.sum(st.v[:st.n_owned, 0] * np.sin(k * x[:, 1])))
        ts.append(sim.time)
    rate = -np.polyfit(ts, np.log(amp), 1)[0]
    R, _ = kernel_factors(dim, sim.d.cutoff, k)
    return rate / (k * k * R) * sim.d.rho0, eta


@pytest.mark.parametrize("dim,n_side,neighbours", [(2, 40, 50), (3, 16, 110)])
def test_shear_wave_gives_input_viscosity(dim, n_side, neighbours):
    # 3D lattice sums need about 3 spacings per cutoff to match the continuum R(k) at 1 %
    eta_meas, eta = measured_viscosity(dim, n_side, neighbours=neighbours)
    assert eta_meas == pytest.approx(eta, rel=0.02), f"measured {eta_meas:.5f}, input {eta}"


def test_paper_coefficients_in_2d_give_25_over_24():
    """Eq. 56's 5 eta/3 [v + e(e.v)] in 2D is a shear viscosity of 25/24 eta (docs/physics.md#friction-in-d-dimensions)."""
    eta_meas, eta = measured_viscosity(2, 40, "paper")
    assert eta_meas == pytest.approx(25 / 24 * eta, rel=0.02)


def test_sound_wave_speed():
    """Longitudinal wave without background pressure: omega = c_s k G(k) (SPH gradient used twice)."""
    cfg = reduced_config(n_side=40, C4=0.0, eta=0.0, c_s=10.0, t_end=1.0, extra=["fluid.pressure_offset=100.0"])
    sim = Simulation(cfg)
    st = sim.state
    n = st.n_owned
    k = 2 * math.pi
    st.v[:n, 0] = 1e-4 * np.sin(k * st.x[:n, 0])
    st.v_pred[:n] = st.v[:n]
    t, amp = [], []
    for _ in range(150):
        sim.advance(2)
        t.append(sim.time)
        amp.append(2.0 / n * np.sum(st.v[:n, 0] * np.sin(k * st.x[:n, 0])))
    t, amp = np.array(t), np.array(amp)
    crossings = t[1:][np.sign(amp[1:]) != np.sign(amp[:-1])]
    omega = math.pi / np.mean(np.diff(crossings))
    _, G = kernel_factors(2, sim.d.cutoff, k)
    assert len(crossings) >= 4
    assert omega == pytest.approx(10.0 * k * G, rel=0.02)


@pytest.mark.parametrize("dim,n_side,neighbours", [(2, 30, 50), (3, 14, 110)])
def test_couette_friction_stress_is_eta_gdot(dim, n_side, neighbours):
    """LE Couette, solvent only: the friction pair virial gives P_xy = -eta gdot (docs/validation.md#solvent), D-correct coefficients."""
    eta, gdot = 0.05, 1.0
    cfg = reduced_config(n_side=n_side, dim=dim, neighbours=neighbours, C4=0.0, eta=eta, c_s=3.0,
                         shear_rate=gdot, t_end=1.0)
    sim = Simulation(cfg)
    vals = []
    for _ in range(10):
        sim.advance(5)
        vals.append(sim.observables()["pressure_friction"][1, 0])  # flux of x momentum across y planes
    assert np.mean(vals) == pytest.approx(-eta * gdot, rel=0.02)
