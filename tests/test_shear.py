"""Short steady Lees-Edwards shear of Hookean dumbbells against theory (docs/validation.md#dumbbells).

A small reduced-unit system (900 particles, ~50 neighbours, Mach ~0.15 at the
box edge) in which the SPH particle noise is small, so the comparison
tests the coupled machinery (Lees-Edwards images, SPH gradient, Q integrator,
polymer stress) rather than the noise. Tolerances follow the pass rule of
docs/validation.md#the-papers-shear-experiment:
3 block-average standard errors (blocks of 5 lambda_H, fixed seed) plus the
2 % (4 % for Psi_1) allowance for the SPH gradient bias.
"""
import numpy as np
import pytest

from parsph import analysis
from parsph.simulation import Simulation
from util import reduced_config


@pytest.mark.parametrize("shear_rate,c_s", [(1.0, 3.0), (3.0, 10.0)])
def test_steady_shear_material_functions(shear_rate, c_s):
    # Mach number gdot (Ly/2) / c_s = 0.17 and 0.15
    cfg = reduced_config(n_side=30, shear_rate=shear_rate, c_s=c_s, eta=0.02, C2=0.1, C4=1.0, t_end=40.0, seed=5)
    sim = Simulation(cfg)
    every = int(round(0.05 / sim.dt))
    rows = {"time": [], "polymer_stress": [], "Q2_mean": []}
    while sim.time < 40.0 - 1e-9:
        sim.advance(every)
        o = sim.observables()
        for k in rows:
            rows[k].append(o[k])
    ts = {k: np.asarray(v) for k, v in rows.items()}
    s = analysis.steady_summary(ts, 2, shear_rate, sim.d.C2, sim.d.C4, 5.0, 5.0)
    th = s["theory"]
    assert s["n_blocks"] >= 6
    for key, allowance in (("eta_p", 0.02), ("psi_1", 0.04), ("Q2_ratio", 0.02)):
        rel = abs(s[key] / th[key] - 1.0)
        se = s[key + "_se"] / th[key]
        assert 0 < se < 0.05, f"{key}: implausible SE {se}"
        assert rel <= 3 * se + allowance, f"{key} = {s[key]:.5g} +- {s[key + '_se']:.2g}, theory {th[key]:.5g}"
    # A_yy stays at C2^2 under shear (docs/physics.md#hookean-reference-results)
    Ayy = analysis.block_mean(ts["time"], (sim.d.C3 - ts["polymer_stress"][:, 1, 1]) / sim.d.C3, 5.0, 5.0)
    assert abs(Ayy[0] - 1.0) <= 3 * Ayy[1] + 0.01


def test_steady_shear_3d_q2_ratio():
    """3D: <Q^2>/<Q^2>_eq = 1 + (2/3) gdot^2 (docs/physics.md#eq-69-in-3d), A_zz = A_yy = C2^2."""
    shear_rate = 1.0
    cfg = reduced_config(n_side=12, dim=3, neighbours=50, shear_rate=shear_rate, c_s=5.0, eta=0.02, C2=0.1, C4=1.0,
                         t_end=30.0, seed=8)
    sim = Simulation(cfg)
    every = int(round(0.05 / sim.dt))
    t, q2, qq = [], [], []
    while sim.time < 30.0 - 1e-9:
        sim.advance(every)
        o = sim.observables()
        t.append(o["time"])
        q2.append(o["Q2_mean"])
        qq.append(o["QQ_mean"])
    qq = np.asarray(qq) / sim.d.C2 ** 2
    m, se, nb = analysis.block_mean(t, np.asarray(q2) / sim.d.Q2_eq, 5.0, 5.0)
    expect = 1.0 + 2.0 / 3.0 * shear_rate ** 2
    assert nb >= 4
    assert abs(m / expect - 1.0) <= 3 * se / expect + 0.02, f"{m:.4f} +- {se:.4f} vs {expect:.4f}"
    for comp in ((1, 1), (2, 2)):
        mc, sec, _ = analysis.block_mean(t, qq[:, comp[0], comp[1]], 5.0, 5.0)
        assert abs(mc - 1.0) <= 3 * sec + 0.02
