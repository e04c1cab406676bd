"""The control-variate polymer stress of sample dumbbells (polymer.stress_estimator = 'control_variate').

Claims checked: the conformation tensor is the exact second moment of the shadow samples (so the
estimator is unbiased), the estimator's mean equals the sample mean's in a prescribed flow while its
variance is smaller, Hookean springs reduce it to the conformation tensor itself, and the FENE model
restarts bitwise and is independent of the rank count. Fixed seeds; tolerances from standard errors.
"""
import math

import numpy as np
import pytest

from parsph.errors import ConfigError
from parsph.kernels import conformation, dumbbells
from parsph.simulation import Simulation
from util import gather_state, reduced_config

quiet = dict(log=lambda *a: None)


def _prescribed_shear(n, K, wi, t_end, dt=0.005, b=50.0, C2=1.0, seed=7):
    """FENE samples, their FENE-P shadows and c for n particles under a prescribed steady shear (no SPH):
    the kernels as the model calls them (models/polymer.ControlVariateSamples.update)."""
    dim = 2
    Q0sq = b * C2 ** 2
    gid = np.arange(n, dtype=np.int64)
    Q = np.zeros((n, K, dim))
    dumbbells.equilibrium_dumbbells(gid, K, dim, C2, dumbbells.FENE, Q0sq, np.uint64(seed), Q)
    S = Q.copy()
    conf = np.zeros((n, dim, dim))
    conf[:] = C2 ** 2 * b / (b + dim + 2.0) * np.eye(dim)  # E[Q Q] of the FENE equilibrium
    gradv = np.zeros((n, dim, dim))
    gradv[:, 1, 0] = wi  # d_y v_x
    theta = np.ones(n)
    factors = np.zeros(n)
    counts = np.zeros(2, np.int64)
    for step in range(int(round(t_end / dt))):
        dumbbells.update_dumbbells_k(Q, gradv, gid, theta, n, dt, C2, dumbbells.FENE, Q0sq, np.uint64(seed),
                                     np.uint64(step), counts)
        conformation.update_conformation(conf, gradv, theta, n, dt, C2, conformation.FENE_P, Q0sq, factors)
        dumbbells.update_linear_samples(S, gradv, gid, theta, factors, n, dt, C2, np.uint64(seed), np.uint64(step))
    columns = np.zeros((n, 4 * dim * dim))  # the plain control variate (beta = 1)
    dumbbells.control_variate_terms(Q, S, conf, n, dumbbells.FENE, Q0sq, columns)
    tau_cv = np.zeros((n, dim * dim))
    dumbbells.combine_control_variate(columns, np.ones(dim * dim), n, tau_cv)
    moments = np.zeros((n, dim, dim))
    dumbbells.control_variate_moments(Q, S, conf, n, moments)
    tau_raw = np.zeros((n, dim, dim))
    dumbbells.polymer_tensor(Q, n, dumbbells.FENE, Q0sq, C2, theta, tau_raw, np.zeros(n))
    return Q, S, conf, tau_cv.reshape(n, dim, dim), tau_raw, moments


def test_conformation_is_the_second_moment_of_the_shadow_samples():
    """E[S S] = c at every time: the ensemble mean of S S over 20000 independent particles (K = 1) agrees
    with c within 4 standard errors, component by component, in the stretched state of Wi = 5."""
    n = 20000
    Q, S, conf, _, _, _ = _prescribed_shear(n, 1, wi=5.0, t_end=2.0)
    SS = np.einsum("ika,ikb->iab", S, S)[:, :, :].reshape(n, 4)
    mean, se = SS.mean(axis=0), SS.std(axis=0, ddof=1) / math.sqrt(n)
    c = conf[0].reshape(4)
    assert np.all(np.abs(mean - c) <= 4 * se), (mean, c, se)
    assert np.ptp(conf[:, 0, 1]) == 0.0  # the same flow for every particle: the same c
    assert c[1] > 0.5  # stretched: the check is not the trivial equilibrium one


def test_control_variate_is_unbiased_and_reduces_the_variance():
    """Prescribed shear Wi = 2, 4000 particles x K = 4: the particle means of the control-variate and the
    raw tau_xy agree within 4 SE of their paired difference, and the particle variance drops by more
    than 3x (measured ~10x); the <Q Q> estimate agrees with the raw <Q Q> likewise."""
    n = 4000
    Q, _, _, tau_cv, tau_raw, moments = _prescribed_shear(n, 4, wi=2.0, t_end=4.0)
    diff = tau_cv[:, 0, 1] - tau_raw[:, 0, 1]
    assert abs(diff.mean()) <= 4 * diff.std(ddof=1) / math.sqrt(n)
    ratio = tau_raw[:, 0, 1].var() / tau_cv[:, 0, 1].var()
    assert ratio > 3.0, ratio
    qq = np.einsum("ika,ikb->iab", Q, Q) / Q.shape[1]
    d2 = moments[:, 0, 0] - qq[:, 0, 0]
    assert abs(d2.mean()) <= 4 * d2.std(ddof=1) / math.sqrt(n)


def _smooth_samples(shear_rate, extra=(), n_side=20):
    return reduced_config(n_side=n_side, shear_rate=shear_rate, c_s=10.0, C2=0.1, C4=1.0, t_end=2.0,
                          extra=["polymer.dumbbells_per_particle=3", "fluid.pressure_offset=100",
                                 "sph.density=summation", "sph.kernel=wendland_c2",
                                 "sph.subtract_mean_stress=true", *extra])


def _state(sim, fields):
    st = sim.state
    order = np.argsort(st.gid[:st.n_owned])
    return {f: getattr(st, f)[:st.n_owned][order] for f in fields}


def test_hookean_control_variate_is_the_conformation_tensor_with_its_tracers():
    """Hookean springs: S = Q, so the control variate's stress is c and the run is the conformation
    tensor's run with K tracers, bit for bit (x, v, Q, c), also with the conformation diffusion."""
    extra = ["polymer.conformation_diffusivity=0.01"]
    cv = Simulation(_smooth_samples(2.0, extra + ["polymer.stress_estimator=control_variate"]), **quiet)
    ct = Simulation(_smooth_samples(2.0, extra + ["polymer.representation=conformation"]), **quiet)
    for sim in (cv, ct):
        sim.advance(150)
    a, b = _state(cv, ("x", "v", "Q", "conf")), _state(ct, ("x", "v", "Q", "conf"))
    assert all(np.array_equal(a[f], b[f]) for f in a)
    assert "Q_shadow" not in cv.state.fields


def test_fene_control_variate_restart_is_bitwise(tmp_path):
    cfg = _smooth_samples(2.0, ["polymer.spring=fene", "polymer.stress_estimator=control_variate"])
    full = Simulation(cfg, **quiet)
    full.advance(120)
    first = Simulation(cfg, out_dir=tmp_path, **quiet)
    first.advance(60)
    second = Simulation(cfg, restart=first.write_checkpoint(tmp_path / "checkpoints"), **quiet)
    second.advance(60)
    fields = ("x", "v", "Q", "Q_shadow", "conf", "rho")
    a, b = _state(full, fields), _state(second, fields)
    assert all(np.array_equal(a[f], b[f]) for f in fields)
    assert not np.array_equal(a["Q"], a["Q_shadow"])  # the shadows moved apart from the samples


def test_time_series_reports_raw_stress_and_variance_reduction():
    sim = Simulation(_smooth_samples(2.0, ["polymer.spring=fene", "polymer.stress_estimator=control_variate"]),
                     **quiet)
    sim.advance(200)
    row = sim.observables()
    assert row["polymer_stress"][0, 1] != row["polymer_stress_raw"][0, 1]
    assert row["stress_variance_ratio"] > 1.5
    raw = Simulation(_smooth_samples(2.0, ["polymer.spring=fene"]), **quiet)
    raw.advance(20)
    row = raw.observables()
    assert np.array_equal(row["polymer_stress"], row["polymer_stress_raw"])
    assert row["stress_variance_ratio"] == 1.0


@pytest.mark.parametrize("extra, match", [
    (["polymer.representation=conformation"], "no[ne]* noise|has none"),
    (["energy.model=non_isothermal", "fluid.pressure_offset=0"], "isothermal model"),
    (["polymer.diffusion=true"], "isothermal model"),
])
def test_control_variate_refusals(extra, match):
    with pytest.raises(ConfigError, match=match):
        reduced_config(n_side=16, extra=["polymer.stress_estimator=control_variate", *extra])


def test_sample_mean_refuses_the_conformation_diffusion():
    with pytest.raises(ConfigError, match="acts on a conformation tensor"):
        reduced_config(n_side=16, extra=["polymer.spring=fene", "polymer.conformation_diffusivity=0.01"])


def test_fene_control_variate_diffuses_its_closed_moment():
    """With D_c the FENE control variate's c (in aux after tau) diffuses; a uniform c stays exactly as without."""
    base = ["polymer.spring=fene", "polymer.stress_estimator=control_variate"]
    plain = Simulation(_smooth_samples(2.0, base), **quiet)
    diff = Simulation(_smooth_samples(2.0, base + ["polymer.conformation_diffusivity=0.01"]), **quiet)
    assert diff.state.aux.shape[1] == 8 and plain.state.aux.shape[1] == 4
    for sim in (plain, diff):
        st = sim.state
        n = st.n_owned
        st.conf[:n, 0, 0] *= 1 + 0.3 * np.sin(2 * np.pi * st.x[:n, 1])  # a c that varies along y
        sim.rates.fill_aux()
        sim.advance(40)
    # the diffusion flattens the sinusoid of c_xx: its amplitude decays faster than without
    def amplitude(sim):
        st = sim.state
        n = st.n_owned
        return abs(np.sum(st.conf[:n, 0, 0] * np.sin(2 * np.pi * st.x[:n, 1])))
    assert amplitude(diff) < amplitude(plain)


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("noise", ["independent", "shared"])
def test_fene_control_variate_is_independent_of_the_rank_count(comm, noise):
    """Deterministic mode: P ranks give the 1-rank state bit for bit, shadows and c included (the regression
    coefficient from the reproducible reduction), with a background pressure kept (the preset's for FENE)."""
    from mpi4py import MPI
    cfg = _smooth_samples(3.0, ["polymer.spring=fene", "polymer.stress_estimator=control_variate",
                                "run.deterministic=true", f"polymer.sample_noise={noise}",
                                "sph.background_pressure=10.0"], n_side=24)
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    for sim in (ref, par):
        sim.advance(100)
    fields = ("x", "v", "Q", "Q_shadow", "conf", "rho")
    a, b = gather_state(ref, fields), gather_state(par, fields)
    assert all(np.array_equal(a[f], b[f]) for f in fields)


def test_shared_noise_leaves_a_sheared_lattice_undisturbed():
    """Brownian configuration fields (polymer.sample_noise = shared): sample k of every particle starts from
    the same draw and gets the same deviates, so in homogeneous shear every particle's stress is the same and
    the mean-stress-free lattice feels no force from the sample noise (peculiar kinetic energy at round-off),
    while independent noise stirs it; each particle's samples still move (a nonzero stress)."""
    def run(noise):
        sim = Simulation(_smooth_samples(5.0, ["polymer.spring=fene", "polymer.stress_estimator=control_variate",
                                               f"polymer.sample_noise={noise}"]), **quiet)
        st = sim.state
        assert (np.ptp(st.Q[:st.n_owned], axis=0).max() == 0.0) == (noise == "shared")
        sim.advance(150)
        return sim.observables()
    shared, independent = run("shared"), run("independent")
    assert shared["kinetic_energy_peculiar"] < 1e-20 and independent["kinetic_energy_peculiar"] > 1e-10
    assert shared["polymer_stress"][0, 1] < 0.0
