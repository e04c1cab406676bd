"""Constitutive laws of the conformation tensor: Oldroyd-B, FENE-P, Giesekus.

References, each independent of the code under test:
- the steady state of the law's ODE in simple shear, integrated here with RK4 in dimensionless form
  (c/C2^2, lambda_H = 1), against the closed forms of parsph.models.constitutive;
- those closed forms against the kernel's conformation update under a prescribed shear (no SPH);
- the closed forms at the SPH shear rate the particles feel against full runs (test_sph_*).
"""
import math

import numpy as np
import pytest

from parsph.kernels import conformation as kern
from parsph.models.constitutive import LAWS

C2 = 0.1
C4 = 2.0
C3 = C4 * C2 ** 2


def cfg_of(law, b=50.0, alpha=0.2):
    return {"polymer": {"constitutive": law, "fene_b": b, "giesekus_alpha": alpha}}


def rk4_steady(rhs, dim):
    """Steady state of dc/dt = rhs(c) from c = 1 (dimensionless), by RK4 until it stops changing."""
    c = np.eye(dim)
    dt = 2e-3
    for _ in range(200000):
        k1 = rhs(c)
        k2 = rhs(c + 0.5 * dt * k1)
        k3 = rhs(c + 0.5 * dt * k2)
        k4 = rhs(c + dt * k3)
        new = c + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if np.max(np.abs(new - c)) < 1e-15:
            return new
        c = new
    raise AssertionError("no steady state")


def ode_reference(law, wi, dim, b=50.0, alpha=0.2):
    """eta_p, Psi_1, Psi_2, <Q^2> of the law's own equations (dimensionless c, then scaled)."""
    G = np.zeros((dim, dim))
    G[1, 0] = wi
    one = np.eye(dim)

    def rhs(c):
        adv = G.T @ c + c @ G
        if law == "fene_p":
            return adv - (c / (1.0 - np.trace(c) / b) - one)
        d = c - one
        return adv - d - (alpha * d @ d if law == "giesekus" else 0.0)
    c = rk4_steady(rhs, dim)
    tau = c / (1.0 - np.trace(c) / b) if law == "fene_p" else c
    psi_2 = (tau[1, 1] - tau[2, 2]) * C3 / wi ** 2 if dim == 3 else None
    return {"eta_p": tau[0, 1] * C3 / wi, "psi_1": (tau[0, 0] - tau[1, 1]) * C3 / wi ** 2, "psi_2": psi_2,
            "Q2": np.trace(c) * C2 ** 2}


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("wi", [0.1, 1.0, 10.0])
@pytest.mark.parametrize("law, params", [("oldroyd_b", {}), ("fene_p", {"b": 50.0}), ("fene_p", {"b": 10.0}),
                                         ("giesekus", {"alpha": 0.2}), ("giesekus", {"alpha": 0.5})])
def test_closed_forms_solve_the_steady_equations(law, params, wi, dim):
    got = LAWS[law].steady_shear(cfg_of(law, **params), wi, C2, C3, dim)
    ref = ode_reference(law, wi, dim, **params)
    for k in ("eta_p", "psi_1", "Q2"):
        assert got[k] == pytest.approx(ref[k], rel=1e-8), k
    if dim == 3:
        assert got["psi_2"] == pytest.approx(ref["psi_2"], rel=1e-7, abs=1e-12 * C3)


@pytest.mark.parametrize("law", ["oldroyd_b", "fene_p", "giesekus"])
def test_equilibrium_is_a_fixed_point_of_the_update(law):
    cfg = cfg_of(law)
    for dim in (2, 3):
        c_eq = LAWS[law].equilibrium(cfg, C2, dim)
        c = np.broadcast_to(c_eq * np.eye(dim), (4, dim, dim)).copy()
        kern.update_conformation(c, np.zeros((4, dim, dim)), np.ones(4), 4, 0.01, C2, LAWS[law].law_id,
                                 LAWS[law].parameter(cfg, C2))
        assert np.allclose(c, c_eq * np.eye(dim), rtol=1e-13, atol=0)
    if law == "fene_p":
        assert LAWS[law].equilibrium(cfg, C2, 2) == pytest.approx(C2 ** 2 * 50 / 52)


@pytest.mark.parametrize("wi", [0.1, 1.0, 10.0])
@pytest.mark.parametrize("law", ["oldroyd_b", "fene_p", "giesekus"])
def test_kernel_reaches_the_closed_form_under_prescribed_shear(law, wi):
    """Homogeneous shear, the update alone: its steady state differs from the law's by O(dt^2)."""
    cfg = cfg_of(law)
    dim, dt = 2, 0.002
    model = LAWS[law]
    c = (model.equilibrium(cfg, C2, dim) * np.eye(dim))[None].copy()
    g = np.zeros((1, dim, dim))
    g[0, 1, 0] = wi
    for _ in range(int(30.0 / dt)):
        kern.update_conformation(c, g, np.ones(1), 1, dt, C2, model.law_id, model.parameter(cfg, C2))
    aux = np.zeros((1, dim * dim))
    kern.conformation_stress(c, 1, model.law_id, model.parameter(cfg, C2), aux)
    tau = aux[0].reshape(dim, dim)
    ref = model.steady_shear(cfg, wi, C2, C3, dim)
    assert C4 * tau[0, 1] / wi == pytest.approx(ref["eta_p"], rel=2e-5)
    assert C4 * (tau[0, 0] - tau[1, 1]) / wi ** 2 == pytest.approx(ref["psi_1"], rel=2e-5)
    assert np.trace(c[0]) == pytest.approx(ref["Q2"], rel=2e-5)


def test_oldroyd_b_update_is_the_hookean_second_moment():
    """Law 0 is the exact second moment of the Hookean sample scheme: for one step from a random c,
    M^T c M, then e^{-dt} c + C2^2 theta (1 - e^{-dt}) 1, then M^T c M (written out here)."""
    rng = np.random.default_rng(3)
    dim, dt = 3, 0.05
    a = rng.normal(size=(dim, dim))
    c0 = a @ a.T
    G = rng.normal(size=(dim, dim))
    M = np.eye(dim) + 0.5 * dt * G + 0.125 * dt * dt * G @ G
    ref = M.T @ c0 @ M
    ref = math.exp(-dt) * ref + C2 ** 2 * 1.3 * (1 - math.exp(-dt)) * np.eye(dim)
    ref = M.T @ ref @ M
    c = c0[None].copy()
    kern.update_conformation(c, G[None], np.array([1.3]), 1, dt, C2, kern.OLDROYD_B, 0.0)
    assert np.allclose(c[0], ref, rtol=1e-13)


def test_giesekus_relaxation_is_exact():
    """Without flow, d = c - C2^2 1 follows dd/dt = -d - (alpha/C2^2) d d: one step of any dt equals
    the eigenvalue-wise solution lambda(t) = lambda0 e^-t/(1 + k lambda0 (1 - e^-t))."""
    rng = np.random.default_rng(5)
    a = rng.normal(size=(2, 2)) * C2
    c0 = a @ a.T + 0.3 * C2 ** 2 * np.eye(2)
    alpha, dt = 0.3, 0.7
    lam, vec = np.linalg.eigh(c0 - C2 ** 2 * np.eye(2))
    k = alpha / C2 ** 2
    lam_t = lam * math.exp(-dt) / (1 + k * lam * (1 - math.exp(-dt)))
    ref = vec @ np.diag(lam_t) @ vec.T + C2 ** 2 * np.eye(2)
    c = c0[None].copy()
    kern.update_conformation(c, np.zeros((1, 2, 2)), np.ones(1), 1, dt, C2, kern.GIESEKUS, alpha)
    assert np.allclose(c[0], ref, rtol=1e-12)


@pytest.mark.parametrize("sets, says", [
    (["polymer.constitutive=fene_p"], "set polymer.representation = 'conformation'"),
    (["polymer.representation=conformation", "polymer.constitutive=giesekus", "polymer.giesekus_alpha=1.0"],
     "polymer.giesekus_alpha = 1.0"),
    (["polymer.representation=conformation", "polymer.constitutive=giesekus", "polymer.giesekus_alpha=-0.1"],
     "must be in [0, 1)"),
    (["polymer.representation=conformation", "polymer.constitutive=fene_p", "polymer.fene_b=0"],
     "FENE-P extensibility b must be positive"),
    (["polymer.constitutive=maxwell"], "must be one of 'oldroyd_b', 'fene_p', 'giesekus'"),
])
def test_bad_constitutive_settings_are_refused(sets, says):
    from parsph import config
    with pytest.raises(config.ConfigError, match=None) as err:
        config.load(assignments=sets)
    assert says in str(err.value)


def test_resolved_constants_of_each_law():
    from parsph import config
    base = ["polymer.representation=conformation"]
    d = config.resolve(config.load(assignments=base))
    assert (d.constitutive_id, d.constitutive_parameter, d.conformation_equilibrium) == (0, 0.0, d.C2 ** 2)
    d = config.resolve(config.load(assignments=base + ["polymer.constitutive=fene_p", "polymer.fene_b=20"]))
    assert d.constitutive_id == 1 and d.constitutive_parameter == 20 * d.C2 ** 2
    assert d.conformation_equilibrium == pytest.approx(d.C2 ** 2 * 20 / 22, rel=1e-15)
    d = config.resolve(config.load(assignments=base + ["polymer.constitutive=giesekus", "polymer.giesekus_alpha=0.3"]))
    assert (d.constitutive_id, d.constitutive_parameter) == (2, 0.3)


def sph_steady_shear(law, wi, paper_resolution):
    """A sheared box in the smooth discretisation with the conformation tensor of `law`: the steady
    means of tau_xy, N1 and <Q^2>, the mean SPH shear rate the particles feel, and the run's constants."""
    import tempfile

    import h5py

    from parsph import config
    from parsph.simulation import Simulation
    if paper_resolution:  # the paper's spacing, cutoff and constants in a 30 x 30 piece of its box
        sets = ["box.lengths=[0.6, 0.6]", "sph.n_particles=900", "run.t_end=6", "output.steady_after=3"]
    else:
        n, rc = 400, math.sqrt(51 / (400 * math.pi))
        sets = ["box.lengths=[1.0, 1.0]", f"sph.n_particles={n}", f"sph.cutoff={rc:.6f}", f"sph.skin={0.25 * rc:.6f}",
                "fluid.input_units=reduced", "fluid.eta=0.01", "fluid.c_s=10", "polymer.C2=0.1", "polymer.C4=1.0",
                "run.t_end=12", "output.steady_after=6"]
    sets += [f"lees_edwards.shear_rate={wi}", "output.block_time=1", "run.progress_seconds=0",
             "polymer.representation=conformation", f"polymer.constitutive={law}", "polymer.fene_b=50",
             "polymer.giesekus_alpha=0.2"]
    cfg = config.load_discretised(None, sets, "smooth")
    with tempfile.TemporaryDirectory() as tmp:
        sim = Simulation(cfg, out_dir=tmp, log=lambda *a: None)
        summary = sim.run()
        with h5py.File(f"{tmp}/timeseries.h5", "r") as f:
            steady = f["time"][()] >= cfg["output"]["steady_after"]
            tau = f["polymer_stress"][()][steady]
            means = {"tau_xy": tau[:, 0, 1].mean(), "N1": (tau[:, 1, 1] - tau[:, 0, 0]).mean(),
                     "Q2": f["Q2_mean"][()][steady].mean(), "rate": f["shear_rate_sph"][()][steady].mean()}
    return means, cfg, sim.d, summary


@pytest.mark.parametrize("law, wi, paper_resolution", [
    ("fene_p", 0.1, False), ("fene_p", 1.0, False), ("fene_p", 10.0, True),
    ("giesekus", 0.1, False), ("giesekus", 1.0, False), ("giesekus", 10.0, True)])
def test_sph_steady_shear_follows_the_closed_form(law, wi, paper_resolution):
    """Deterministic (no noise): the polymer stress equals the closed form at the SPH shear rate the
    particles feel (it differs from the imposed one by the lattice's gradient factor, 0.998 here) to 1 %."""
    m, cfg, d, summary = sph_steady_shear(law, wi, paper_resolution)
    assert 0.99 < m["rate"] / wi < 1.0  # the gradient factor of the quiet sheared lattice
    th = LAWS[law].steady_shear(cfg, m["rate"], d.C2, d.C3, 2)
    # the pressure-tensor sign: polymer_stress = C3 1 - C4 tau, so -P_xy is the shear stress and
    # P_yy - P_xx = C4 (tau_xx - tau_yy) the first normal stress difference
    assert -m["tau_xy"] == pytest.approx(th["eta_p"] * m["rate"], rel=0.01)
    assert m["N1"] == pytest.approx(th["psi_1"] * m["rate"] ** 2, rel=0.01)
    assert m["Q2"] == pytest.approx(th["Q2"], rel=0.01)
    # the run's own summary compares with the law's closed form (at the imposed rate)
    assert summary["theory"]["eta_p"] == pytest.approx(LAWS[law].steady_shear(cfg, wi, d.C2, d.C3, 2)["eta_p"])
