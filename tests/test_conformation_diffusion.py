"""polymer.conformation_diffusivity (not in the paper): D_c lap(c) added to the conformation equation.

A numerical stress diffusion that damps the lattice-scale polymer mode of the sheared SPH lattice
(docs/physics.md#the-smooth-discretisation, item 6; parsph/experiments/stability.py). These tests
check the SPH Laplacian it uses (Brookshaw's form), that the explicit step decays a conformation
wave at the rate the Laplacian predicts, that a uniform conformation (homogeneous shear) does not
feel it, and its configuration rules.
"""
import numpy as np
import pytest

from parsph import config
from parsph.errors import ConfigError
from parsph.kernels import pairs
from parsph.simulation import Simulation
from util import reduced_config

quiet = dict(log=lambda *a: None)


def _box(n_side, dim=2, extra=(), shear_rate=0.0, D_c=0.01, kernel="wendland_c2"):
    return reduced_config(n_side=n_side, dim=dim, shear_rate=shear_rate, c_s=10.0, C2=0.1, C4=1.0, t_end=2.0,
                          extra=["polymer.representation=conformation", "fluid.pressure_offset=100",
                                 "sph.density=summation", f"sph.kernel={kernel}",
                                 f"polymer.conformation_diffusivity={D_c}", *extra])


def _laplacian(sim, field, gather=False, specialised=False):
    """lap(field) of the owned rows of a started one-rank sim (field: (n_owned, k), owned row order)."""
    st, d, dom = sim.state, sim.d, sim.domain
    n, nt = st.n_owned, st.n_total
    full = np.zeros((nt, field.shape[1]))
    full[:n] = field
    # on one rank every ghost row is a periodic (Lees-Edwards) image of an owned row: map it by id
    pos = {g: i for i, g in enumerate(st.gid[:n])}
    full[n:nt] = field[[pos[g] for g in st.gid[n:nt]]]
    out = np.zeros((n, field.shape[1]))
    rows = np.zeros((nt, sim.dim + 1 + field.shape[1]))
    pairs.pack_laplacian_rows(st.x, st.rho_pred, full, np.arange(field.shape[1]), nt, rows)
    kernel = pairs.compute_field_laplacian_gather if gather else pairs.compute_field_laplacian
    if gather:
        from util import full_list
        start, nbr = full_list(dom, st)
    else:
        start, nbr = dom.nbr_start, dom.nbr_rows
    if specialised:  # the 2D, three-field pass of the step
        pairs.compute_field_laplacian_2d3(rows, n, start, nbr, d.cutoff, sim.rates.cw, sim.rates.kernel_id, d.mass, out)
    else:
        kernel(rows, sim.dim, n, start, nbr, d.cutoff, sim.rates.cw, sim.rates.kernel_id, d.mass, out)
    return out


@pytest.mark.parametrize("dim,kernel", [(2, "wendland_c2"), (2, "lucy"), (3, "wendland_c2")])
def test_laplacian_of_a_wave_and_of_a_linear_field(dim, kernel):
    """On the lattice cos(k y) is an eigenfunction of the SPH Laplacian; its eigenvalue is -k^2 to
    O((k rc)^2) (2 % here); a linear field (x_j - x_i summed over a symmetric lattice) gives 0."""
    sim = Simulation(_box(40 if dim == 2 else 14, dim=dim, kernel=kernel), **quiet)
    sim.start()  # the list build sorts the owned rows
    st = sim.state
    n = st.n_owned
    k = 2 * np.pi
    y = st.x[:n, 1]
    wave = np.stack([np.cos(k * y), np.sin(k * y), np.cos(k * y) - 0.5 * np.sin(k * y)], axis=1)
    lap = _laplacian(sim, wave)
    ratio = np.sum(lap * wave) / np.sum(wave * wave) / -k ** 2
    assert np.allclose(lap, -ratio * k ** 2 * wave, atol=1e-9 * k ** 2)  # an eigenfunction
    krc = k * sim.d.cutoff
    assert abs(ratio - 1) < 0.1 * krc ** 2, (ratio, krc)
    # the gather form over a full list is the same sum; the step's 2D pass is bitwise the generic one
    assert np.allclose(_laplacian(sim, wave, gather=True), lap, rtol=1e-12, atol=1e-10)
    if dim == 2:
        assert np.array_equal(_laplacian(sim, wave, specialised=True), lap)


def test_laplacian_conserves_the_volume_integral():
    """sum_i (m/rho_i) lap(f)_i = 0 for any f (symmetric weights), so diffusion conserves int c dV."""
    sim = Simulation(_box(20, shear_rate=3.0), **quiet)
    sim.advance(50)  # a sheared, slightly irregular arrangement
    st = sim.state
    n = st.n_owned
    rng = np.random.default_rng(5)
    f = rng.normal(size=(n, 3))
    lap = _laplacian(sim, f)
    vol = sim.d.mass / st.rho_pred[:n]
    assert np.all(np.abs(vol @ lap) < 1e-12 * np.abs(vol[:, None] * lap).sum(axis=0))
    assert np.abs(lap).max() > 1.0


def test_a_conformation_wave_decays_at_the_predicted_rate():
    """At rest, c_xx = C2^2 (1 + eps cos k y) relaxes and diffuses: the wave's amplitude decays as
    exp(-(1 + D_c kappa) t), kappa = -lap/wave of the SPH Laplacian at t = 0; deterministic, so the
    tolerance is twice the time discretisation's leading error."""
    D_c = 0.02
    cfg = _box(30, D_c=D_c)
    from parsph.initial import make_initial
    d = config.resolve(cfg)
    init = dict(make_initial(d, cfg))
    k = 2 * np.pi
    C2sq = d.C2 ** 2
    eps = 0.3
    conf = np.broadcast_to(C2sq * np.eye(2), (len(init["gid"]), 2, 2)).copy()
    conf[:, 0, 0] += C2sq * eps * np.cos(k * init["x"][:, 1])
    init["conformation"] = conf
    sim = Simulation(cfg, initial=init, **quiet)
    sim.start()
    st = sim.state
    n = st.n_owned
    wave = np.cos(k * st.x[:n, 1])
    kappa = -np.sum(_laplacian(sim, wave[:, None])[:, 0] * wave) / np.sum(wave * wave)
    t = 1.0
    sim.advance(int(round(t / sim.dt)))
    amp = np.sum((st.conf[:n, 0, 0] / C2sq - 1) * np.cos(k * st.x[:n, 1])) / np.sum(wave * wave)
    expected = eps * np.exp(-(1 + D_c * kappa) * sim.time)
    # explicit Euler for the diffusion: a relative error -(D_c kappa)^2 dt t/2 to leading order (~1e-3)
    assert amp == pytest.approx(expected, rel=(D_c * kappa) ** 2 * sim.dt * sim.time)
    # and the diffusion acted: without it the wave decays by e^-t only (D_c kappa t ~ 0.8 here)
    assert abs(amp / (eps * np.exp(-sim.time)) - 1) > 0.3


def test_homogeneous_shear_does_not_feel_the_diffusion():
    """Start-up of shear on the lattice: every c_i is the same up to round-off, so lap(c) ~ 0 and the
    conformation with D_c is that without it to round-off."""
    runs = []
    for D_c in (0.0, 0.02):
        sim = Simulation(_box(20, shear_rate=2.0, D_c=D_c), **quiet)
        sim.advance(400)
        order = np.argsort(sim.state.gid[:sim.state.n_owned])
        runs.append(sim.state.conf[:sim.state.n_owned][order].copy())
    assert np.abs(runs[1] - runs[0]).max() < 1e-9 * np.abs(runs[0]).max()
    assert np.abs(runs[0][:, 0, 1]).max() > 1e-3  # the shear did stretch the dumbbells


def test_conformation_diffusion_configuration_rules():
    with pytest.raises(ConfigError, match="acts on a conformation tensor"):
        reduced_config(n_side=16, extra=["polymer.conformation_diffusivity=0.01"])
    with pytest.raises(ConfigError, match="must be >= 0"):
        reduced_config(n_side=16, extra=["polymer.representation=conformation",
                                          "polymer.conformation_diffusivity=-1"])
    with pytest.raises(ConfigError, match="conformation diffusion"):  # the explicit step's limit
        reduced_config(n_side=16, extra=["polymer.representation=conformation",
                                          "polymer.conformation_diffusivity=10", "run.dt=0.01"])
    # the smooth preset: one solvent for every representation; D_c where the stress is a conformation tensor
    cfg = config.load(validate=False)
    items = dict(a.split("=", 1) for a in config.discretisation_assignments("smooth", cfg))
    assert items["sph.kernel"] == "wendland_c2"
    assert float(items["polymer.conformation_diffusivity"]) == 1e-3  # 0.15625 rc^2 at rc = 0.08
    assert "polymer.stress_estimator" not in items

    def smooth(*sets):
        user = config.load(assignments=list(sets), validate=False)
        items = dict(a.split("=", 1) for a in config.discretisation_assignments("smooth", user, list(sets)))
        config.load(assignments=[f"{k}={v}" for k, v in items.items()] + list(sets))  # valid as a whole
        return items
    samples = smooth("polymer.representation=samples")
    assert samples["sph.kernel"] == "wendland_c2" and samples["sph.subtract_mean_stress"] == "true"
    assert samples["polymer.stress_estimator"] == "control_variate"
    assert float(samples["polymer.conformation_diffusivity"]) == 1e-3
    # in units of the kernel support: a finer kernel gets a smaller D_c, D_c/rc^2 fixed
    fine = smooth("sph.cutoff=0.04", "sph.n_particles=10000", "sph.skin=0.005")
    assert float(fine["polymer.conformation_diffusivity"]) == pytest.approx(0.15625 * 0.04 ** 2, rel=1e-15)
    raw = smooth("polymer.representation=samples", "polymer.stress_estimator=sample_mean")
    assert raw["sph.kernel"] == "wendland_c2" and "polymer.conformation_diffusivity" not in raw
    fene = smooth("polymer.representation=samples", "polymer.spring=fene")
    assert fene["polymer.stress_estimator"] == "control_variate" and "polymer.conformation_diffusivity" in fene
    assert "polymer.sample_noise" not in fene and "polymer.sample_noise" not in samples
    hot = smooth("polymer.representation=samples", "energy.model=non_isothermal")
    assert hot["sph.kernel"] == "wendland_c2"
    assert not {"sph.subtract_mean_stress", "polymer.stress_estimator", "polymer.conformation_diffusivity"} & set(hot)
    # a --set of the user stays the user's, and the preset's own value is then valid
    user = ["polymer.conformation_diffusivity=0.002"]
    cfg_user = config.load(assignments=user, validate=False)
    items = config.discretisation_assignments("smooth", cfg_user, user)
    final = config.load(assignments=items + user)
    assert final["polymer"]["conformation_diffusivity"] == 0.002


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
def test_decomposition_independence_with_conformation_diffusion(comm):
    """Deterministic mode: the gather Laplacian sums in id order, so P ranks equal 1 rank bitwise."""
    from mpi4py import MPI
    from util import gather_state
    cfg = _box(24, shear_rate=5.0, extra=["run.deterministic=true", "sph.subtract_mean_stress=true"])
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    for sim in (ref, par):  # a disturbed start, so that lap(c) is not zero
        st = sim.state
        n = st.n_owned
        st.conf[:n, 0, 0] *= 1 + 0.2 * np.sin(2 * np.pi * st.x[:n, 0]) * np.cos(4 * np.pi * st.x[:n, 1])
        sim.rates.fill_aux()
        sim.advance(150)
    fields = ("x", "v", "conf", "rho", "acc")
    a, b = gather_state(ref, fields), gather_state(par, fields)
    assert all(np.array_equal(a[f], b[f]) for f in fields)
