"""Helpers shared by the tests: small reduced-unit configurations, the tools/ scripts as modules."""
import importlib.util
import math
from pathlib import Path

from parsph import config


def reduced_config(n_side=30, dim=2, neighbours=50, shear_rate=0.0, c_s=10.0, eta=0.01, C2=0.1, C4=1.0,
                   t_end=1.0, seed=1, extra=()):
    """A small box of n_side^dim particles with rc chosen for ~`neighbours` neighbours."""
    n = n_side ** dim
    if dim == 2:
        rc = math.sqrt((neighbours + 1) / (n * math.pi))
    else:
        rc = ((neighbours + 1) * 3 / (4 * math.pi * n)) ** (1 / 3)
    lengths = "[" + ", ".join(["1.0"] * dim) + "]"
    sets = [f"box.dim={dim}", f"box.lengths={lengths}", f"sph.n_particles={n}", f"sph.cutoff={rc:.6f}",
            f"sph.skin={0.25 * rc:.6f}", "fluid.input_units=reduced", f"fluid.eta={eta}", f"fluid.c_s={c_s}",
            f"polymer.C2={C2}", f"polymer.C4={C4}", f"lees_edwards.shear_rate={shear_rate}",
            f"run.t_end={t_end}", f"run.seed={seed}", "run.progress_seconds=0", *extra]
    return config.load(assignments=sets)


def gather_state(sim, fields=("x", "v", "Q", "rho", "acc", "gradv")):
    """Every particle's fields from all ranks of sim, sorted by id (dict name -> array; 'gid' too)."""
    import numpy as np
    st = sim.state
    n = st.n_owned
    mine = {f: getattr(st, f)[:n].copy() for f in ("gid",) + tuple(fields)}
    if sim.comm.size == 1:
        parts = [mine]
    else:
        parts = sim.comm.mpi.allgather(mine)
    out = {f: np.concatenate([p[f] for p in parts]) for f in mine}
    order = np.argsort(out["gid"], kind="stable")
    return {f: a[order] for f, a in out.items()}


def max_relative_difference(a, b, fields=("x", "v", "Q", "rho")):
    """max over fields of max|a - b| / max|a| (gathered states of the same particles)."""
    import numpy as np
    assert np.array_equal(a["gid"], b["gid"]), "the particle sets differ"
    return max(float(np.max(np.abs(a[f] - b[f])) / max(float(np.max(np.abs(a[f]))), 1e-300)) for f in fields)


def shared_dir(comm, base, name):
    """The folder base/name, made by rank 0 of the mpi4py communicator comm and seen by all its ranks."""
    path = base / name
    if comm.Get_rank() == 0:
        path.mkdir(parents=True, exist_ok=True)
    comm.Barrier()
    return path


def full_list(dom, st, sort=True):
    """build_full_list_sorted on the domain's cell grid (owned rows come sorted by cell)."""
    import numpy as np
    from parsph.kernels import cells
    n, nt = st.n_owned, st.n_total
    n_cells_total = int(np.prod(dom.n_cells))
    cell_of = np.zeros(nt, np.int64)
    cells.cell_index(st.x, nt, dom.origin, dom.cell_size, dom.n_cells, cell_of)
    assert np.all(np.diff(cell_of[:n]) >= 0), "owned rows are not sorted by cell"
    owned_start = np.zeros(n_cells_total + 1, np.int64)
    np.cumsum(np.bincount(cell_of[:n], minlength=n_cells_total), out=owned_start[1:])
    ghost_start = np.zeros(n_cells_total + 1, np.int64)
    ghost_rows = np.zeros(nt - n, np.int64)
    cells.bin_rows(cell_of[n:nt], nt - n, n_cells_total, ghost_start, ghost_rows)
    ghost_rows += n
    start = np.zeros(n + 1, np.int64)
    rows = np.zeros(16, np.int32)
    k = cells.build_full_list_sorted(st.x, n, cell_of, owned_start, ghost_start, ghost_rows, dom.n_cells,
                                     dom.width, start, rows)
    assert k < 0, "16 entries cannot hold the list"
    rows = np.zeros(-k, np.int32)  # -k: an upper bound of the entries needed
    k2 = cells.build_full_list_sorted(st.x, n, cell_of, owned_start, ghost_start, ghost_rows, dom.n_cells,
                                      dom.width, start, rows)
    assert 0 <= k2 <= -k and k2 == start[n]
    if sort:
        cells.sort_rows_by_gid(start, rows, st.gid, n)
    return start, rows


def two_particle_systems(rng, K, dim, rc):
    """K independent pairs (rows 2k, 2k + 1) closer than rc, with random velocities and densities:
    (positions (2K, D), velocities (2K, D), densities (2K,)) for pair-symmetry tests."""
    import numpy as np
    xa = rng.random((K, dim))
    sep = rng.normal(size=(K, dim))
    sep *= (rc * rng.uniform(0.05, 0.99, K) / np.linalg.norm(sep, axis=1))[:, None]
    pos = np.stack([xa, xa + sep], axis=1).reshape(2 * K, dim)
    return pos, rng.normal(size=(2 * K, dim)), rng.uniform(0.6, 1.7, 2 * K)


def overlapped_and_blocking(cfg, chunks, comm=None):
    """The same run twice, with the overlapped step and with the blocking step (sim.stepper.overlap), each
    advanced by advance(c) for c in chunks. Returns ((overlapped, blocking), the default sim.stepper.overlap)."""
    from parsph.simulation import Simulation
    runs, default = [], []
    for overlap in (True, False):
        sim = Simulation(cfg, comm=comm, log=lambda *a: None)
        default.append(sim.stepper.overlap)
        sim.stepper.overlap = overlap
        for c in chunks:
            sim.advance(c)
        runs.append(sim)
    return tuple(runs), all(default)


def assert_same_owned_rows(a, b, names):
    """Owned rows of the two simulations' states bitwise equal, field by field (same storage order)."""
    import numpy as np
    n = a.state.n_owned
    assert n == b.state.n_owned
    for name in names:
        assert np.array_equal(getattr(a.state, name)[:n], getattr(b.state, name)[:n]), name


def rates_2d_one_pass(x, v, rho, stress_rho2, n_owned, nbr_start, nbr_rows, rc, cw, kernel_id, mass, visc_a,
                      visc_ab, acc, drhodt, gradv, rows_in, rows_out, n_rows, max_row_length):
    """The 2D step's rates over whole rows in one pass (pack_rows_2d, then pair_pass_2d finishing the rows),
    with the argument list of pairs.compute_rates plus the packed-row scratch."""
    import numpy as np
    from parsph.kernels import pairs
    rows_self = np.empty((n_owned, 8))
    pairs.pack_rows_2d(x, v, rho, stress_rho2, 0, n_rows, rows_in)
    pairs.pair_pass_2d(rows_in, rows_out, rows_self, nbr_rows, nbr_start[:n_owned], nbr_start[1:n_owned + 1],
                       n_owned, False, rc, cw, kernel_id, mass, visc_a, visc_ab, max_row_length, None, None, True,
                       None, acc, drhodt, gradv)


def launcher_env():
    """The environment for a child mpiexec: without this (singleton) process's MPI variables."""
    import os
    return {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}


def load_script(name):
    """tools/<name>.py imported by path as a module (the scripts are not a package), so that a test runs
    the code that made a documented table or a stored reference."""
    path = Path(__file__).resolve().parents[1] / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"{name}_under_test", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
