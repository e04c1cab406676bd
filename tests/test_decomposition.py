"""Slab decomposition: the same physics on 1, 2 and 3 ranks (docs/validation.md#parallel-runs-and-restarts;
the pair sets on 2 and 3 slabs: docs/validation.md#kernels-neighbours-and-boundaries).

Run in the 2-rank stage (-m mpi) and the 3-rank stage (-m mpi3, uneven slabs of a box
whose height is not a multiple of the rank count). The one-rank references run on
MPI.COMM_SELF inside the same session, so no file is needed to compare.
"""
import numpy as np
import pytest
from mpi4py import MPI

from parsph.simulation import Simulation
from util import (assert_same_owned_rows, gather_state, max_relative_difference, overlapped_and_blocking,
                  reduced_config, shared_dir)

quiet = dict(log=lambda *a: None)


def sheared(dim, deterministic=True, extra=()):
    """A small sheared box with stiff, noisy dumbbells (so Q feeds back on the flow)."""
    n_side = 24 if dim == 2 else 11
    return reduced_config(n_side=n_side, dim=dim, shear_rate=2.0, C2=0.3, C4=3.0,
                          extra=[f"run.deterministic={str(deterministic).lower()}", *extra])


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("dim", [2, 3])
def test_decomposition_independence_deterministic(dim, comm):
    """200 sheared steps on P ranks equal 1 rank per particle id to 1e-10 (bitwise in fact)."""
    cfg = sheared(dim)
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    rows_ref, rows_par = [], []
    for _ in range(4):
        ref.advance(50)
        par.advance(50)
        rows_ref.append(ref.observables())
        rows_par.append(par.observables())
    a, b = gather_state(ref), gather_state(par)
    assert par.domain.n_builds == ref.domain.n_builds > 3
    assert max_relative_difference(a, b, ("x", "v", "Q", "rho", "acc", "gradv")) <= 1e-10
    assert all(np.array_equal(a[f], b[f]) for f in ("x", "v", "Q", "rho"))  # what the design promises
    # the time series: reductions over ranks differ only in summation order
    for ra, rb in zip(rows_ref, rows_par):
        for k in ("polymer_stress", "QQ_mean", "Q2_mean", "kinetic_energy", "pressure_conservative",
                  "pressure_friction", "density_min", "density_max", "n_particles", "le_offset"):
            x, y = np.asarray(ra[k], float), np.asarray(rb[k], float)
            assert np.max(np.abs(x - y)) <= 1e-10 * max(1e-300, np.max(np.abs(x))), k
        # momentum sums to ~0: compare against the momentum scale sum m |v|
        scale = ref.d.mass * np.abs(a["v"]).sum()
        assert np.max(np.abs(np.asarray(ra["momentum"]) - rb["momentum"])) <= 1e-12 * scale


# every option of the full model at once (issue 4): energy equation with conduction, polymer
# diffusion with the spring term, K = 3 FENE dumbbells, oscillatory shear and a body force
FULL_MODEL = ("energy.model=non_isothermal", "energy.c_v_reduced=50.0", "energy.conductivity_reduced=2.0",
              "polymer.diffusion=true", "polymer.diffusivity=0.002", "polymer.diffusion_spring_term=true",
              "polymer.spring=fene", "polymer.fene_b=20.0",
              "polymer.dumbbells_per_particle=3", "lees_edwards.protocol=oscillatory",
              "lees_edwards.strain_amplitude=0.8", "lees_edwards.angular_frequency=3.0",
              "body_force.kind=sinusoidal", "body_force.magnitude=2.0")


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("dim", [2, 3])
def test_decomposition_independence_full_model(dim, comm):
    """The full model on P ranks equals 1 rank bitwise per particle id (deterministic mode), and its
    time series (energy, temperature, entropy, dumbbell number) to 1e-10."""
    cfg = sheared(dim, extra=FULL_MODEL)
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    for _ in range(3):
        ref.advance(50)
        par.advance(50)
        ra, rb = ref.observables(), par.observables()
        for k in ("polymer_stress", "QQ_mean", "total_energy", "internal_energy", "temperature_mean", "entropy",
                  "dumbbell_number", "fene_scheme_acts", "strain", "shear_rate"):
            x, y = np.asarray(ra[k], float), np.asarray(rb[k], float)
            assert np.max(np.abs(x - y)) <= 1e-10 * max(1e-300, np.max(np.abs(x))), k
    fields = ("x", "v", "Q", "rho", "E", "Nd", "acc", "dEdt", "dNddt")
    a, b = gather_state(ref, fields), gather_state(par, fields)
    assert all(np.array_equal(a[f], b[f]) for f in fields)
    # the options are really on: temperatures and dumbbell numbers moved, the oscillating shear slowed
    assert np.ptp(a["E"]) > 0 and np.ptp(a["Nd"]) > 1e-8
    assert ref.box.shear_rate_at(ref.step) < 0.7 * ref.box.shear_rate_at(0)


@pytest.mark.mpi(min_size=2)
def test_default_mode_same_physics_different_round_off(comm):
    """Half lists on 2 ranks: the first step agrees to round-off (the chaos then amplifies it).

    acc is a sum of ~50 pair terms about 100x larger than their sum, so summation-order
    round-off is ~50 * 1e-16 * 100 = 5e-13 of max|acc|; a wrong or missing ghost would
    show at the 1e-3 level.
    """
    cfg = sheared(2, deterministic=False)
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    ref.advance(1)
    par.advance(1)
    assert max_relative_difference(gather_state(ref), gather_state(par), ("x", "v", "acc", "gradv")) < 1e-11


@pytest.mark.mpi(min_size=2)
def test_momentum_and_particle_count_conserved_on_two_ranks(comm):
    """Periodic box, no shear, half lists: total momentum constant to round-off, no particle lost."""
    cfg = reduced_config(n_side=24, shear_rate=0.0, C2=0.3, C4=3.0, extra=["lees_edwards.initial_profile=false"])
    sim = Simulation(cfg, comm=comm, **quiet)
    rng = np.random.default_rng(3)  # the same kick on every rank, applied to the owned rows by id
    kick = rng.normal(scale=0.5, size=(sim.d.n_particles, 2))
    n = sim.state.n_owned
    sim.state.v[:n] += kick[sim.state.gid[:n]]
    sim.state.v_pred[:n] = sim.state.v[:n]
    p0 = sim.observables()["momentum"]
    scale = sim.d.mass * np.abs(kick).sum()
    for _ in range(10):
        sim.advance(50)
        sim.check_state()  # raises on a lost particle
        row = sim.observables()
        assert row["n_particles"] == sim.d.n_particles
        assert np.max(np.abs(row["momentum"] - p0)) <= 1e-13 * scale
    assert sim.domain.n_builds > 5
    crossings = comm.allreduce(sim.domain.crossings_up + sim.domain.crossings_down)
    assert crossings > 0  # particles did cross the periodic y boundary


def _lees_edwards_pairs(state, dom, rc):
    """Ordered pairs (gid_i, gid_j, rounded x_ij) within rc from this rank's list."""
    n = state.n_owned
    out = []
    for i in range(n):
        for k in range(dom.nbr_start[i], dom.nbr_start[i + 1]):
            j = dom.nbr_rows[k]
            dx = state.x[i] - state.x[j]
            if dx @ dx < rc * rc:
                out.append((int(state.gid[i]), int(state.gid[j]), *np.round(dx, 9)))
                if j < n and not dom.deterministic:  # half list: an owned pair stands for both orders
                    out.append((int(state.gid[j]), int(state.gid[i]), *np.round(-dx, 9)))
    return out


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("deterministic", [False, True])
@pytest.mark.parametrize("offset_fraction", [0.0, 0.37, 0.999])
def test_pair_set_equals_brute_force_on_slabs(comm, deterministic, offset_fraction):
    """Cells + halo messages + LE transform give the brute-force Lees-Edwards pair set, each pair once."""
    from parsph.domain import LeesEdwardsBox, SlabDomain
    from parsph.parallel.comm import make_comm
    from parsph.state import ParticleState
    from test_neighbours import brute_force
    rng = np.random.default_rng(11)
    n = 300
    lengths = np.array([1.0, 1.3])  # 1.3 / 3 ranks: slab faces not on cell edges
    x = rng.random((n, 2)) * lengths
    v = rng.normal(size=(n, 2))
    rc, skin = 0.2, 0.05
    gdot = offset_fraction * lengths[0] / lengths[1]  # dt = 1, step 1: the slide equals the offset
    box = LeesEdwardsBox(lengths, gdot, 1.0)
    dom = SlabDomain(box, rc, skin, make_comm(comm), deterministic)
    mine = dom.owner_of(x[:, 1]) == comm.Get_rank()
    st = ParticleState(2, capacity=4 * n)
    st.set_owned(np.arange(n)[mine], x[mine], v[mine], np.zeros((mine.sum(), 2)), np.ones(mine.sum()))
    dom.rebuild(st, 1)
    got = sorted(p for ps in comm.allgather(_lees_edwards_pairs(st, dom, rc)) for p in ps)
    ref = sorted((int(i), int(j), *d[:2]) for i, j, *d in brute_force(x, v, lengths, box.offset(1), gdot, rc))
    assert len(got) == len(set(got)), "a pair is listed twice"
    assert got == ref
    # the ghosts carry the LE velocity jump of their image
    gids = np.concatenate(comm.allgather(st.gid[:st.n_owned]))
    vel = np.empty((n, 2))
    vel[gids] = np.concatenate(comm.allgather(st.v_pred[:st.n_owned]))
    g = st.gid[st.n_owned:st.n_total]
    jump = st.v_pred[st.n_owned:st.n_total] - vel[g]
    assert np.allclose(jump[:, 0], dom.ghost_iy * gdot * lengths[1], atol=1e-14)
    assert np.allclose(jump[:, 1], 0.0)


def test_slabs_thinner_than_the_halo_are_refused():
    from parsph.domain import LeesEdwardsBox, SlabDomain
    from parsph.errors import ConfigError

    class TenRanks:
        size, rank = 10, 0
    with pytest.raises(ConfigError, match=r"at most 8 ranks"):
        SlabDomain(LeesEdwardsBox([1.0, 1.0], 0.0, 0.01), 0.11, 0.01, comm=TenRanks())


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("backend", ["mpio", "gather"])
def test_empty_rank_takes_part_and_snapshot_matches_one_rank(comm, shared_tmp_path, backend):
    """Particles only in 0.05 <= y < 0.30: the top slab is empty on 2 and 3 ranks. Steps, time
    series, snapshots and checkpoints work, and the snapshot equals the one-rank snapshot.

    The block is 4x denser than the configured lattice, so it starts at rho = 4 with the
    pressure offset that makes its surface stress-free (P = c_s^2 (rho - 4)).
    """
    from parsph.io.snapshot import read_snapshot
    nx, ny = 24, 6  # 144 particles = a 12x12 lattice for the configuration check
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) / nx, 0.05 + (np.arange(ny) + 0.5) / 24, indexing="ij")
    x = np.stack([gx.ravel(), gy.ravel()], axis=1)
    n = len(x)
    rng = np.random.default_rng(2)
    initial = (np.arange(n), x, 0.1 * rng.normal(size=(n, 2)), 0.3 * rng.normal(size=(n, 2)), np.full(n, 4.0))
    cfg = reduced_config(n_side=12, shear_rate=0.5, C2=0.3, C4=3.0,
                         extra=["sph.cutoff=0.12", "sph.skin=0.02", "sph.min_neighbours=1", "fluid.pressure_offset=400", "run.dt=0.002",
                                "run.t_end=0.0405", "run.deterministic=true", "output.timeseries_every=0.01",
                                "output.snapshot_times=[0.02, 0.04]", "output.checkpoint_wall_hours=0"])
    one = shared_dir(comm, shared_tmp_path, "one")
    if comm.Get_rank() == 0:
        Simulation(cfg, out_dir=one, comm=MPI.COMM_SELF, initial=initial, **quiet).run()
    comm.Barrier()
    many = shared_dir(comm, shared_tmp_path, "many")
    cfg["output"]["io_backend"] = backend
    sim = Simulation(cfg, out_dir=many, comm=comm, initial=initial, **quiet)
    summary = sim.run()
    assert np.abs(sim.state.v[:sim.state.n_owned]).max(initial=0.0) < 1.0  # a sane flow, not an explosion
    counts = comm.allgather(sim.state.n_owned)
    assert counts[-1] == 0 and sum(counts) == n, counts  # the top rank stayed empty
    assert summary["steps"] == 20
    for name in ("snap_000000010.h5", "snap_000000020.h5"):
        a = read_snapshot(one / "snapshots" / name)
        b = read_snapshot(many / "snapshots" / name)
        assert b["attrs"]["io_backend"] == backend
        for k in ("id", "r", "v", "Q", "rho"):
            assert np.array_equal(a[k], b[k]), k
    assert (many / "checkpoints" / "ckpt_000000000020.h5").is_file()


@pytest.mark.mpi(min_size=2)
def test_lost_particle_reported_once_on_every_rank(comm):
    """A particle removed on the last rank: every rank raises the same message, headline once."""
    from parsph.errors import RuntimeGuardError
    sim = Simulation(reduced_config(n_side=16, shear_rate=1.0), comm=comm, **quiet)
    sim.advance(5)
    sim.check_state()
    st = sim.state
    last = comm.Get_size() - 1
    victim = comm.bcast(int(st.gid[0]) if comm.Get_rank() == last else None, root=last)
    if comm.Get_rank() == last:
        keep = np.ones(st.n_owned, bool)
        keep[0] = False
        st.remove_and_append(keep, np.empty((0, st.pack_rows(np.arange(1)).shape[1])))
    with pytest.raises(RuntimeGuardError) as err:
        sim.check_state()
    text = str(err.value)
    assert text.count("lost particles: expected 256, found 255") == 1
    assert f"missing ids [{victim}]" in text and f"id {victim} was last at" in text and f"on rank {last}" in text
    assert comm.allgather(text) == [text] * comm.Get_size()


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
def test_overlapped_step_equals_blocking_step(comm):
    """The overlapped step (halo and rebuild reduction in flight during the owned pairs) changes
    when data arrive, not what is computed: bitwise the blocking step, rebuild decisions included."""
    (a, b), default = overlapped_and_blocking(sheared(2, deterministic=False), (150, 50), comm=comm)
    assert default  # the 2D paper model takes the overlapped path by default
    assert a.domain.n_builds == b.domain.n_builds > 5
    assert_same_owned_rows(a, b, ("gid", "x", "v", "Q", "rho", "acc", "gradv"))


@pytest.mark.mpi(min_size=2)
@pytest.mark.mpi3
@pytest.mark.parametrize("dim", [2, 3])
def test_decomposition_independence_conformation(dim, comm):
    """polymer.representation = 'conformation' on P ranks equals 1 rank bitwise per particle id
    (deterministic mode): c migrates and is checkpointed with its particle."""
    cfg = sheared(dim, extra=["polymer.representation=conformation"])
    ref = Simulation(cfg, comm=MPI.COMM_SELF, **quiet)
    par = Simulation(cfg, comm=comm, **quiet)
    ref.advance(200)
    par.advance(200)
    ra, rb = ref.observables(), par.observables()
    for k in ("polymer_stress", "QQ_mean", "Q2_mean"):
        x, y = np.asarray(ra[k], float), np.asarray(rb[k], float)
        assert np.max(np.abs(x - y)) <= 1e-10 * np.max(np.abs(x)), k
    fields = ("x", "v", "Q", "conf", "rho", "acc")
    a, b = gather_state(ref, fields), gather_state(par, fields)
    assert all(np.array_equal(a[f], b[f]) for f in fields)
    assert np.ptp(a["conf"][:, 0, 1]) > 0  # c moved, and differs between particles
