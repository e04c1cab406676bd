"""Bitwise regression harness: a fixed set of small runs whose end states must not change by one bit.

    .venv/bin/python tools/bitwise_harness.py list
    .venv/bin/python tools/bitwise_harness.py record DIR [--case NAME ...] [--commit REV | --source FOLDER]
                                             [--jobs J]
    .venv/bin/python tools/bitwise_harness.py compare DIR [--case NAME ...] [--commit REV | --source FOLDER]
                                              [--tolerance TOL] [--jobs J] [--save DIR2]

A safety net for refactors that must leave the physics bit for bit the same (pair kernels, model
classes, step loop). `record` runs every case (or the --case ones) through the Simulation API into a
temporary run folder and stores its end state in DIR/<case>.npz, with DIR/manifest.json (git commit,
parsph version, library versions, per-case sizes and wall times). `compare` reruns the cases on the
code under test and prints, per case, the fields compared, whether all are bitwise equal, and
otherwise the max relative difference max|a - b| / max|a| of every field that differs and the time-series
dataset that differs first (earliest row). Exit code 0 only when every case is bitwise equal, 1 otherwise.
--tolerance TOL also accepts cases whose every field and time-series dataset is within TOL (relative, as
above; integer datasets and NaN positions must still match exactly) and names the cases that needed it.

End state: for every particle, sorted by global id, gid, x, v, Q (the K sample dumbbells; the passive
tracers with the conformation tensor), c (the conformation tensor, when the model has it), rho, E and N^d
(when the model evolves them), acc, drhodt and gradv; and every dataset of timeseries.h5 except
wall_seconds. A field or dataset the reference has and the rerun lacks is a difference; one only the
rerun has is named as a note and not compared.

Each case runs in its own process (`_worker` mode of this script: `python -m mpi4py tools/bitwise_harness.py
_worker ...` under mpiexec for multi-rank cases, rank 0 writes the npz), with OMP_NUM_THREADS=1 and
NUMBA_NUM_THREADS=1, so that a case's result does not depend on which other cases ran.

Code under test: the parsph package of this work tree (default); with --commit REV, the parsph/ of
that commit exported by `git archive` into ~/.cache/parsph_bitwise/<hash> (read-only on the repository;
numba compiles it once, then caches it there): record the reference from a commit while the work tree is
being edited, e.g. `record DIR --commit HEAD`; with --source FOLDER, the parsph/ in FOLDER (another
checkout, a git worktree of a branch). The harness itself is always this file.

Note on --tolerance: the sheared noisy runs are chaotic. A change of summation order (1 ulp at step 0)
grows to ~1e-10..1e-7 in the end state after 200-250 steps (measured: a 1-ulp change of the friction
coefficient gives x 3e-10, v 4e-9 in `paper`, 2e-9 in `paper_3d`, 4e-13 in `full`), so an end-state
tolerance of 1e-12 accepts only differences that are round-off at the end. The column "first differing
time series" gives the step where the time series first differs and the size of the difference there
(rel ~1e-16 at step 0 or 10: a round-off-level change, amplified later; rel >> 1e-12: a real change).

Note on the relative differences: fields that are pure round-off in a case (acc, drhodt and the momentum
of smooth_gdot10, whose lattice stays affine) have max|a| ~ 1e-11 and relative differences of order 1
for any change at all; the details lines below the table give max|a - b| and max|a| for every field.

Cross-checks (reported, in the manifest, and counted in the exit code of compare): deterministic_1 and
deterministic_3 (run.deterministic = true on 1 and 3 ranks) must hold bitwise the same particle state;
the restarted run of `restart` must equal its uninterrupted run bitwise (particle state and time series).
The time series of deterministic_1 and deterministic_3 are compared too, but only reported: the
observables are plain MPI sums, whose round-off depends on the rank count.
"""
import argparse
import concurrent.futures
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HARNESS_VERSION = 1
MANIFEST = "manifest.json"
QUIET = dict(log=lambda *a, **k: None)

# ------------------------------------------------------------------ the cases (frozen: changing one
# invalidates every reference recorded with it; add new cases instead)

# the full model of issue 4 (tests/test_restart.py FULL_MODEL): K = 3 FENE samples, energy equation,
# polymer diffusion with the spring term, oscillatory shear and a body force
FULL_MODEL = ("energy.model=non_isothermal", "energy.c_v_reduced=50.0", "energy.conductivity_reduced=2.0",
              "polymer.diffusion=true", "polymer.diffusivity=0.002", "polymer.diffusion_spring_term=true",
              "polymer.spring=fene", "polymer.fene_b=20.0",
              "polymer.dumbbells_per_particle=3", "lees_edwards.protocol=oscillatory",
              "lees_edwards.strain_amplitude=0.8", "lees_edwards.angular_frequency=3.0",
              "body_force.kind=reverse_poiseuille", "body_force.magnitude=2.0")
SHIFTING = ("sph.shifting=0.01", "fluid.pressure_offset=100.0", "sph.density=summation")
DETERMINISTIC = ("run.deterministic=true",)
SAMPLES_K8 = ("polymer.representation=samples", "polymer.dumbbells_per_particle=8")


def _cutoff(n_side, dim, neighbours=50):
    """rc for ~`neighbours` neighbours in the unit box of n_side^dim particles (tests/util.reduced_config)."""
    n = n_side ** dim
    if dim == 2:
        return math.sqrt((neighbours + 1) / (n * math.pi))
    return ((neighbours + 1) * 3 / (4 * math.pi * n)) ** (1 / 3)


def _common(n_side, dim, steps, dt):
    rc = _cutoff(n_side, dim)
    return [f"sph.n_particles={n_side ** dim}", f"sph.cutoff={rc:.6f}", f"sph.skin={0.25 * rc:.6f}",
            f"run.dt={dt}", f"run.t_end={(steps + 0.25) * dt}", "run.progress_seconds=0",
            f"output.timeseries_every={10 * dt}", "output.checkpoint_wall_hours=0"]


def reduced_sets(n_side, dim, steps, dt, extra=()):
    """A sheared noisy box in reduced units (the set-up of tests/test_restart.py): unit box of n_side^dim
    particles, ~50 neighbours, c_s = 10, eta = 0.01, C2 = 0.3, C4 = 3, gdot = 2, seed 1."""
    lengths = "[" + ", ".join(["1.0"] * dim) + "]"
    return ([f"box.dim={dim}", f"box.lengths={lengths}", "fluid.input_units=reduced", "fluid.eta=0.01",
             "fluid.c_s=10.0", "polymer.C2=0.3", "polymer.C4=3.0", "lees_edwards.shear_rate=2.0", "run.seed=1"]
            + _common(n_side, dim, steps, dt) + list(extra))


def smooth_sets(n_side, steps, dt, shear_rate, extra=()):
    """The paper's parameters (SI defaults) at n_side^2 particles, with --discretisation smooth on top."""
    return _common(n_side, 2, steps, dt) + [f"lees_edwards.shear_rate={shear_rate}"] + list(extra)


def _case(ranks, dim, n_side, steps, dt, sets, doc, discretisation="paper", kind="run"):
    return dict(ranks=ranks, dim=dim, n_particles=n_side ** dim, steps=steps, dt=dt, sets=sets, doc=doc,
                discretisation=discretisation, kind=kind)


RESTART_STEPS = 105  # the checkpoint step N of `restart` (between list builds and time-series rows)
CASES = {
    "paper": _case(1, 2, 24, 250, 0.004, reduced_sets(24, 2, 250, 0.004),
                   "the paper's 2D model (continuity density, Lucy, one stochastic Q, stress feedback), half lists"),
    "paper_2ranks": _case(2, 2, 24, 250, 0.004, reduced_sets(24, 2, 250, 0.004),
                          "paper on 2 ranks, half lists"),
    "smooth_gdot10": _case(1, 2, 24, 200, 0.0015, smooth_sets(24, 200, 0.0015, 10.0),
                           "smooth preset, paper parameters, gdot = 10 (conformation tensor, summation density, "
                           "mean stress subtracted, Wendland C2, D_c = 1e-3)", discretisation="smooth"),
    "smooth_samples_gdot1": _case(1, 2, 24, 300, 0.002, smooth_sets(24, 300, 0.002, 1.0, SAMPLES_K8),
                                  "smooth preset with K = 8 sample dumbbells (representation = samples), gdot = 1",
                                  discretisation="smooth"),
    "smooth_gdot10_2ranks": _case(2, 2, 24, 200, 0.0015, smooth_sets(24, 200, 0.0015, 10.0),
                                  "smooth_gdot10 on 2 ranks", discretisation="smooth"),
    "paper_3d": _case(1, 3, 9, 200, 0.004, reduced_sets(9, 3, 200, 0.004), "the paper's model in 3D, half lists"),
    "paper_3d_2ranks": _case(2, 3, 9, 200, 0.004, reduced_sets(9, 3, 200, 0.004), "paper_3d on 2 ranks"),
    "full": _case(1, 2, 24, 250, 0.002, reduced_sets(24, 2, 250, 0.002, FULL_MODEL),
                  "K = 3 FENE, energy equation, diffusion + spring term, oscillatory shear, body force"),
    "full_2ranks": _case(2, 2, 24, 250, 0.002, reduced_sets(24, 2, 250, 0.002, FULL_MODEL),
                         "full on 2 ranks, half lists"),
    "deterministic_1": _case(1, 2, 24, 250, 0.004, reduced_sets(24, 2, 250, 0.004, DETERMINISTIC),
                             "paper, run.deterministic = true, 1 rank"),
    "deterministic_3": _case(3, 2, 24, 250, 0.004, reduced_sets(24, 2, 250, 0.004, DETERMINISTIC),
                             "paper, run.deterministic = true, 3 ranks (= deterministic_1 bitwise)"),
    "restart": _case(1, 2, 24, 2 * RESTART_STEPS, 0.002,
                     reduced_sets(24, 2, 2 * RESTART_STEPS, 0.002, FULL_MODEL + DETERMINISTIC),
                     f"full model, deterministic: {RESTART_STEPS} steps, checkpoint, restart to "
                     f"{2 * RESTART_STEPS} (stores the restarted end state; = the uninterrupted run)", kind="restart"),
    "shifting": _case(1, 2, 24, 250, 0.004, reduced_sets(24, 2, 250, 0.004, SHIFTING),
                      "paper with particle shifting 0.01 (summation density, pressure offset c_s^2)"),
}
# (a, b, what must be bitwise equal) checked when both cases ran
CROSS_CHECKS = (("deterministic_1", "deterministic_3"),)

# state fields: stored name -> attribute of ParticleState (owned rows [0, n_owned))
STATE_FIELDS = {"gid": "gid", "x": "x", "v": "v", "Q": "Q", "c": "conf", "rho": "rho", "E": "E", "Nd": "Nd",
                "acc": "acc", "drhodt": "drhodt", "gradv": "gradv"}
TS_SKIP = ("wall_seconds",)


def build_config(case, sets=None):
    from parsph import config
    sets = list(case["sets"] if sets is None else sets)
    if case["discretisation"] == "paper":
        return config.load(assignments=sets)
    return config.load_discretised(None, sets, case["discretisation"])


# ------------------------------------------------------------------ worker (one case, all ranks)

def _mpi_world():
    from mpi4py import MPI
    return MPI.COMM_WORLD


def gather_state(sim, mpi):
    """Every particle's STATE_FIELDS the model has, from all ranks, sorted by id (rank 0; None elsewhere)."""
    st = sim.state
    n = st.n_owned
    mine = {}
    for name, attr in STATE_FIELDS.items():
        arr = getattr(st, attr, None)
        if isinstance(arr, np.ndarray) and arr.shape[:1] and arr.shape[0] >= n:
            mine[name] = np.ascontiguousarray(arr[:n]).copy()
    parts = [mine] if mpi is None else mpi.gather(mine, root=0)
    if parts is None:
        return None
    names = [f for f in STATE_FIELDS if all(f in p for p in parts)]
    out = {f: np.concatenate([p[f] for p in parts]) for f in names}
    order = np.argsort(out["gid"], kind="stable")
    return {f: a[order] for f, a in out.items()}


def read_timeseries(path):
    """Every dataset of timeseries.h5 but TS_SKIP: name -> array (schema order first, then the others)."""
    import h5py
    found = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and name.split("/")[-1] not in TS_SKIP:
                found[name] = obj[()]
        f.visititems(visit)
    try:
        from parsph.io.schema import TIMESERIES
        order = [k for k in TIMESERIES if k in found]
    except ImportError:
        order = []
    return {k: found[k] for k in order + sorted(k for k in found if k not in order)}


def _run_one(case, sets, out_dir, comm, restart=None):
    from parsph.simulation import Simulation
    sim = Simulation(build_config(case, sets), out_dir=out_dir, comm=comm, restart=restart, **QUIET)
    sim.run()
    return sim


def _with_steps(case, steps):
    """The case's assignments with run.t_end for `steps` steps."""
    return [s for s in case["sets"] if not s.startswith("run.t_end=")] + [f"run.t_end={(steps + 0.25) * case['dt']}"]


def _compare_arrays(ref, new, tol=0.0):
    """(bitwise equal, max relative difference, within tol, first differing row) of two arrays."""
    ref, new = np.asarray(ref), np.asarray(new)
    if ref.shape != new.shape or ref.dtype.kind != new.dtype.kind:
        return False, math.inf, False, 0
    if ref.dtype.kind not in "fc":
        eq = np.array_equal(ref, new)
        return eq, (0.0 if eq else math.inf), eq, (None if eq else _first_row(ref != new))
    # bitwise: the same bytes (-0.0 vs 0.0 and NaN payloads count as differences)
    if _byte_rows(ref) == _byte_rows(new):
        return True, 0.0, True, None
    nan_r, nan_n = np.isnan(ref), np.isnan(new)
    if not np.array_equal(nan_r, nan_n):
        rel = math.inf
    else:
        ok = ~nan_r
        diff = float(np.max(np.abs(ref[ok] - new[ok]), initial=0.0))
        scale = float(np.max(np.abs(ref[ok]), initial=0.0))
        rel = 0.0 if diff == 0.0 else (diff / scale if scale > 0 else math.inf)
    first = next(i for i, (a, b) in enumerate(zip(_byte_rows(ref), _byte_rows(new))) if a != b)
    return False, rel, rel <= tol, first


def _byte_rows(a):
    """The bytes of every row (first index) of a, for bitwise comparisons."""
    a = np.ascontiguousarray(a)
    a = a.reshape(1, -1) if a.ndim == 0 else a.reshape(a.shape[0], -1)
    return [r.tobytes() for r in a]


def _first_row(mask):
    mask = np.asarray(mask)
    rows = mask.reshape(mask.shape[0], -1).any(axis=1) if mask.ndim else np.atleast_1d(mask)
    hit = np.nonzero(rows)[0]
    return int(hit[0]) if len(hit) else 0


def worker(case_name, out_path):
    """Run one case on the ranks of this process's job; rank 0 writes out_path (npz) and out_path.json."""
    case = CASES[case_name]
    mpi = _mpi_world() if case["ranks"] > 1 else None
    rank = 0 if mpi is None else mpi.Get_rank()
    if mpi is not None and mpi.Get_size() != case["ranks"]:
        raise SystemExit(f"case {case_name} needs {case['ranks']} ranks, got {mpi.Get_size()}")
    tmp = tempfile.mkdtemp(prefix=f"bitwise_{case_name}_") if rank == 0 else None
    tmp = Path(tmp if mpi is None else mpi.bcast(tmp))
    import parsph
    info = {"case": case_name, "ranks": case["ranks"], "parsph_version": parsph.__version__,
            "parsph_path": str(Path(parsph.__file__).resolve().parent)}
    t0 = time.monotonic()
    try:
        if case["kind"] == "restart":
            n = RESTART_STEPS
            out = tmp / "split"
            _run_one(case, _with_steps(case, n), out, mpi)
            latest = (out / "checkpoints" / "LATEST").read_text().strip()
            sim = _run_one(case, case["sets"], out, mpi, restart=out / "checkpoints" / latest)
            info["restart_from"] = latest
            run_dir = out
            t_case = time.monotonic() - t0
            whole = _run_one(case, case["sets"], tmp / "whole", mpi)  # the cross-check, not timed
            whole_state = gather_state(whole, mpi)
        else:
            run_dir = tmp / "run"
            sim = _run_one(case, case["sets"], run_dir, mpi)
            t_case = time.monotonic() - t0
            whole_state = None
        state = gather_state(sim, mpi)
        info.update(steps=int(sim.step), n_builds=int(getattr(sim.domain, "n_builds", -1)), run_seconds=t_case)
        if mpi is not None:
            builds = mpi.gather(info["n_builds"], root=0)
            info["n_builds"] = builds if rank == 0 else None
        if rank == 0:
            ts = read_timeseries(run_dir / "timeseries.h5")
            if whole_state is not None:
                info["cross_check"] = _restart_cross_check(state, ts, whole_state,
                                                           read_timeseries(tmp / "whole" / "timeseries.h5"))
            arrays = {f"state.{k}": v for k, v in state.items()}
            arrays.update({f"ts.{k}": v for k, v in ts.items()})
            info["state_fields"] = list(state)
            info["timeseries"] = list(ts)
            info["n_particles"] = int(len(state["gid"]))
            info["timeseries_rows"] = int(len(ts["step"])) if "step" in ts else None
            out_path = Path(out_path)
            tmp_npz = out_path.with_name(out_path.name + ".tmp.npz")
            np.savez(tmp_npz, **arrays)
            os.replace(tmp_npz, out_path)
            out_path.with_name(out_path.name + ".json").write_text(json.dumps(info, indent=1))
    finally:
        if mpi is not None:
            mpi.Barrier()
        if rank == 0:
            shutil.rmtree(tmp, ignore_errors=True)


def _restart_cross_check(state, ts, whole_state, whole_ts):
    """The restarted run against the uninterrupted one: every particle field bitwise, and the rows of the
    uninterrupted time series bitwise (the restarted series also holds the last row of the first part, at
    the checkpoint step RESTART_STEPS, which is not on the output cadence)."""
    bad = [f for f in whole_state if f not in state or not _compare_arrays(whole_state[f], state[f])[0]]
    steps, whole_steps = np.asarray(ts.get("step", [])), np.asarray(whole_ts.get("step", []))
    rows = np.isin(steps, whole_steps)
    extra_steps = sorted(int(s) for s in steps[~rows])
    if not np.array_equal(steps[rows], whole_steps) or extra_steps not in ([], [RESTART_STEPS]):
        bad.append(f"ts.step (restarted {steps.tolist()}, uninterrupted {whole_steps.tolist()})")
    else:
        bad += [f"ts.{k}" for k in whole_ts if k not in ts or not _compare_arrays(whole_ts[k], ts[k][rows])[0]]
    return {"what": "restarted run == uninterrupted run (state; time-series rows of the uninterrupted run"
                    + (f", plus the restarted run's row at step {RESTART_STEPS}" if extra_steps else "") + ")",
            "equal": not bad, "differing": bad}


# ------------------------------------------------------------------ driver (parent process)

def child_environment(pythonpath=None):
    """The environment of a worker: no launcher variables of this process, one thread, oversubscription ok."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env.update(OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", PYTHONUNBUFFERED="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join([str(pythonpath)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def worker_command(case_name, out_path):
    script = str(Path(__file__).resolve())
    ranks = CASES[case_name]["ranks"]
    if ranks == 1:
        return [sys.executable, script, "_worker", case_name, str(out_path)]
    mpiexec = Path(sys.executable).parent / "mpiexec"
    return [str(mpiexec if mpiexec.exists() else "mpiexec"), "-n", str(ranks), sys.executable, "-m", "mpi4py",
            script, "_worker", case_name, str(out_path)]


def run_case(case_name, out_path, source, timeout=900):
    """Run one case in a worker; returns (info dict, None) or (None, error text)."""
    out_path = Path(out_path)
    for p in (out_path, out_path.with_name(out_path.name + ".json")):
        p.unlink(missing_ok=True)
    t0 = time.monotonic()
    try:
        r = subprocess.run(worker_command(case_name, out_path), capture_output=True, text=True,
                           env=child_environment(source), timeout=timeout, cwd=tempfile.gettempdir())
    except subprocess.TimeoutExpired:
        return None, f"timed out after {timeout} s"
    wall = time.monotonic() - t0
    side = out_path.with_name(out_path.name + ".json")
    if r.returncode != 0 or not out_path.exists() or not side.exists():
        tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-25:])
        return None, f"worker exit code {r.returncode}\n{tail}"
    info = json.loads(side.read_text())
    side.unlink()
    info["wall_seconds"] = wall
    return info, None


def run_cases(names, folder, source, jobs):
    """Run `names` into folder/<case>.npz, `jobs` at a time: {name: (info, error)} (in case order)."""
    folder.mkdir(parents=True, exist_ok=True)
    results = {}

    def one(name):
        res = run_case(name, folder / f"{name}.npz", source)
        status = f"{res[0]['wall_seconds']:.1f} s" if res[0] else "FAILED"
        print(f"  {name:<22} {CASES[name]['ranks']} rank(s)  {status}", flush=True)
        return name, res
    if jobs <= 1:
        for name in names:
            results.update([one(name)])
    else:
        with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
            results.update(pool.map(one, names))
    return {n: results[n] for n in names}


def load_npz(path):
    with np.load(path, allow_pickle=False) as z:
        state = {k[6:]: z[k] for k in z.files if k.startswith("state.")}
        ts = {k[3:]: z[k] for k in z.files if k.startswith("ts.")}
    return state, ts


def compare_case(ref_path, new_path, tol):
    """Field-by-field comparison of two case files (see the module docstring)."""
    rs, rt = load_npz(ref_path)
    ns, nt = load_npz(new_path)
    fields = {}
    missing = [f for f in rs if f not in ns] + [f"ts.{k}" for k in rt if k not in nt]
    extra = [f for f in ns if f not in rs] + [f"ts.{k}" for k in nt if k not in rt]
    for f in rs:
        if f in ns:
            eq, rel, ok, _ = _compare_arrays(rs[f], ns[f], tol)
            fields[f] = (eq, rel, ok)
    ts = {}
    steps = rt.get("step")
    for k in rt:
        if k in nt:
            eq, rel, ok, first = _compare_arrays(rt[k], nt[k], tol)
            ts[k] = (eq, rel, ok, first)
    if "gid" in fields and not fields["gid"][0]:
        missing.append("gid (the particle sets differ)")
    bitwise = not missing and all(v[0] for v in fields.values()) and all(v[0] for v in ts.values())
    within = not missing and all(v[2] for v in fields.values()) and all(v[2] for v in ts.values())
    differing_ts = [(v[3], i, k) for i, (k, v) in enumerate(ts.items()) if not v[0]]
    first_ts = None
    if differing_ts:
        row, _, k = min(differing_ts)
        at = f"step {int(steps[row])}" if steps is not None and row < len(steps) else f"row {row}"
        first_ts = f"{k} ({at}, rel {_fmt_rel(_row_difference(rt[k], nt[k], row))})"
    return dict(bitwise=bitwise, within=within, fields=fields, ts=ts, missing=missing, extra=extra,
                first_ts=first_ts)


def cross_check(folder, a, b):
    """Particle states of cases a and b (files in folder) bitwise equal? and their time series."""
    sa, ta = load_npz(folder / f"{a}.npz")
    sb, tb = load_npz(folder / f"{b}.npz")
    state_diff = {f: _compare_arrays(sa[f], sb[f])[1] for f in sa if f in sb and not _compare_arrays(sa[f], sb[f])[0]}
    state_diff.update({f: math.inf for f in set(sa) ^ set(sb)})
    ts_diff = {k: _compare_arrays(ta[k], tb[k])[1] for k in ta if k in tb and not _compare_arrays(ta[k], tb[k])[0]}
    return {"what": f"{a} == {b}", "state_equal": not state_diff, "state_differing": state_diff,
            "timeseries_equal": not ts_diff, "timeseries_differing": ts_diff}


def _row_difference(ref, new, row):
    """max|a - b| over row `row` / max|a| over the whole dataset: the size of a difference where it starts
    (round-off ~1e-16 there, then amplified by the chaotic dynamics, points to a changed summation order)."""
    ref, new = np.asarray(ref, float), np.asarray(new, float)
    if ref.shape != new.shape:
        return math.inf
    a, b = ref[row], new[row]
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return math.inf
    ok = ~np.isnan(a)
    diff = float(np.max(np.abs(a[ok] - b[ok]), initial=0.0)) if np.ndim(a) else float(abs(a - b) if ok else 0.0)
    scale = float(np.nanmax(np.abs(ref))) if np.any(~np.isnan(ref)) else 0.0
    return 0.0 if diff == 0.0 else (diff / scale if scale > 0 else math.inf)


def _max_abs(a, b):
    if np.shape(a) != np.shape(b):
        return f"shape {np.shape(a)} -> {np.shape(b)}"
    a, b = np.asarray(a, float), np.asarray(b, float)
    return f"{float(np.max(np.abs(a - b))):.2e} ({float(np.max(np.abs(a))):.2e})"


def _fmt_rel(x):
    return "inf" if math.isinf(x) else f"{x:.2e}"


def describe_cross(cc):
    s = f"{cc['what']}: particle state {'bitwise equal' if cc['state_equal'] else 'DIFFERS'}"
    if not cc["state_equal"]:
        s += " (" + ", ".join(f"{f} {_fmt_rel(r)}" for f, r in cc["state_differing"].items()) + ")"
    s += "; time series " + ("bitwise equal" if cc["timeseries_equal"] else
                             "differ in round-off only, not counted: " if all(
                                 r < 1e-10 for r in cc["timeseries_differing"].values()) else "DIFFER: ")
    if not cc["timeseries_equal"]:
        worst = max(cc["timeseries_differing"].items(), key=lambda kv: kv[1])
        s += f"{len(cc['timeseries_differing'])} datasets, max rel {_fmt_rel(worst[1])} ({worst[0]})"
    return s


# ------------------------------------------------------------------ source of the code under test

def git(*args, cwd=ROOT):
    r = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)
    return r.stdout.rstrip() if r.returncode == 0 else None  # rstrip: porcelain lines start with a space


def export_commit(rev):
    """parsph/ of commit `rev` exported (git archive) into a cache folder; (folder, full hash)."""
    full = git("rev-parse", "--verify", f"{rev}^{{commit}}")
    if not full:
        raise SystemExit(f"bitwise_harness: unknown commit {rev!r}")
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "parsph_bitwise" / full
    if not (base / "parsph" / "__init__.py").exists():
        base.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix="export_", dir=base.parent))
        archive = subprocess.run(["git", "archive", "--format=tar", full, "parsph"], cwd=ROOT, capture_output=True)
        if archive.returncode != 0:
            raise SystemExit(f"bitwise_harness: git archive {full} failed: {archive.stderr.decode()}")
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive.stdout, check=True)
        try:
            tmp.rename(base)
        except OSError:  # exported meanwhile by another harness
            shutil.rmtree(tmp, ignore_errors=True)
    return base, full


def source_info(commit, source=None):
    """(PYTHONPATH for the workers, provenance dict)."""
    if commit and source:
        raise SystemExit("bitwise_harness: give --commit or --source, not both")
    if source:
        src = Path(source).resolve()
        if not (src / "parsph" / "__init__.py").exists():
            raise SystemExit(f"bitwise_harness: {src} holds no parsph/ package")
        dirty = git("status", "--porcelain", "--", "parsph", cwd=src)
        return src, {"source": f"folder {src}", "git_commit": git("rev-parse", "HEAD", cwd=src),
                     "dirty": [line[3:] for line in (dirty or "").splitlines()]}
    if commit:
        path, full = export_commit(commit)
        return path, {"source": f"git archive of commit {full}", "git_commit": full, "dirty": []}
    dirty = git("status", "--porcelain", "--", "parsph")
    return ROOT, {"source": f"work tree {ROOT}", "git_commit": git("rev-parse", "HEAD"),
                  "dirty": [line[3:] for line in (dirty or "").splitlines()]}


def environment_info():
    import importlib.metadata as md
    out = {"python": platform.python_version(), "machine": platform.machine(), "host": platform.node()}
    for pkg in ("numpy", "numba", "llvmlite", "mpi4py", "h5py"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


# ------------------------------------------------------------------ commands

def selected(args):
    names = [n for item in (args.case or []) for n in item.split(",") if n]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise SystemExit(f"bitwise_harness: unknown case(s) {', '.join(unknown)}; `list` shows the cases")
    return [n for n in CASES if n in names] if names else list(CASES)


def cmd_list(args):
    print(f"{'case':<22} {'ranks':>5} {'dim':>3} {'particles':>9} {'steps':>5} {'dt':>7}  description")
    for name, c in CASES.items():
        print(f"{name:<22} {c['ranks']:>5} {c['dim']:>3} {c['n_particles']:>9} {c['steps']:>5} {c['dt']:>7g}  {c['doc']}")
    return 0


def cmd_record(args):
    names = selected(args)
    folder = Path(args.dir)
    pythonpath, prov = source_info(args.commit, args.source)
    if prov["dirty"]:
        print(f"bitwise_harness: warning: parsph/ has uncommitted changes ({', '.join(prov['dirty'])}): the reference "
              f"is of the work tree, not of commit {prov['git_commit']} (use --commit to record a commit)")
    print(f"recording {len(names)} case(s) into {folder} ({prov['source']})")
    t0 = time.monotonic()
    results = run_cases(names, folder, pythonpath, args.jobs)
    failed = {n: e for n, (i, e) in results.items() if e}
    path = folder / MANIFEST
    manifest = json.loads(path.read_text()) if path.exists() else {}
    cases = manifest.get("cases", {})
    for n, (info, err) in results.items():
        if info:
            c = CASES[n]
            cases[n] = dict(info, dim=c["dim"], dt=c["dt"], discretisation=c["discretisation"], sets=c["sets"],
                            doc=c["doc"], git_commit=prov["git_commit"], recorded_utc=_utc())
    cross = {}
    for a, b in CROSS_CHECKS:
        if a in cases and b in cases and not (set(failed) & {a, b}):
            cross[f"{a} == {b}"] = cross_check(folder, a, b)
    manifest.update(harness_version=HARNESS_VERSION, created_utc=_utc(), **prov,
                    parsph_version=next((i["parsph_version"] for i, _ in results.values() if i), None),
                    environment=environment_info(), cases={n: cases[n] for n in CASES if n in cases})
    manifest.setdefault("cross_checks", {}).update(cross)
    manifest["total_wall_seconds"] = time.monotonic() - t0
    path.write_text(json.dumps(manifest, indent=1, default=_jsonable) + "\n")
    for cc in cross.values():
        print("cross-check " + describe_cross(cc))
    for n, (info, _) in results.items():
        if info and "cross_check" in info:
            print(f"cross-check {n}: {info['cross_check']['what']}: "
                  + ("bitwise equal" if info["cross_check"]["equal"] else
                     "DIFFERS: " + ", ".join(info["cross_check"]["differing"])))
    print(f"manifest: {path} (total {manifest['total_wall_seconds']:.1f} s)")
    for n, e in failed.items():
        print(f"\n{n} FAILED: {e}", file=sys.stderr)
    return 1 if failed else 0


def cmd_compare(args):
    ref = Path(args.dir)
    path = ref / MANIFEST
    if not path.exists():
        raise SystemExit(f"bitwise_harness: {path} does not exist (record a reference first)")
    manifest = json.loads(path.read_text())
    if manifest.get("harness_version") != HARNESS_VERSION:
        print(f"bitwise_harness: warning: the reference was recorded by harness version "
              f"{manifest.get('harness_version')}, this is version {HARNESS_VERSION}")
    names = [n for n in selected(args) if args.case or n in manifest["cases"]]
    absent = [n for n in names if not (ref / f"{n}.npz").exists()]
    if not args.case and set(CASES) - set(manifest["cases"]):
        print(f"not in the reference (not run): {', '.join(n for n in CASES if n not in manifest['cases'])}")
    pythonpath, prov = source_info(args.commit, args.source)
    print(f"reference {ref}: {manifest.get('source')} (parsph {manifest.get('parsph_version')})")
    print(f"code under test: {prov['source']}" + (f", uncommitted changes in {', '.join(prov['dirty'])}"
                                                  if prov["dirty"] else ""))
    keep = Path(args.save) if args.save else None
    work = keep or Path(tempfile.mkdtemp(prefix="bitwise_compare_"))
    try:
        results = run_cases([n for n in names if n not in absent], work, pythonpath, args.jobs)
        rows, ok_all, needed_tol, details = [], True, [], []
        for n in names:
            if n in absent:
                rows.append((n, "-", "no reference", "", ""))
                ok_all = False
                continue
            info, err = results[n]
            if err:
                rows.append((n, "-", "RUN FAILED", err.splitlines()[0], ""))
                ok_all = False
                continue
            recorded = manifest["cases"].get(n, {})
            if recorded and (recorded.get("sets") != CASES[n]["sets"] or recorded.get("ranks") != CASES[n]["ranks"]):
                rows.append((n, "-", "CASE CHANGED", "the reference was recorded with other settings of this case "
                             "(compare its manifest entry with CASES); record it again", ""))
                ok_all = False
                continue
            res = compare_case(ref / f"{n}.npz", work / f"{n}.npz", args.tolerance)
            n_fields = ",".join(res["fields"]) + f" +{len(res['ts'])} ts"
            if res["bitwise"]:
                verdict = "yes"
            elif args.tolerance > 0 and res["within"]:
                verdict = f"no (within {args.tolerance:g})"
                needed_tol.append(n)
            else:
                verdict = "NO"
                ok_all = False
            diffs = [f"{f} {_fmt_rel(r)}" for f, (eq, r, _) in res["fields"].items() if not eq]
            diffs += [f"missing {m}" for m in res["missing"]]
            ts_worst = [(r, k) for k, (eq, r, _, _) in res["ts"].items() if not eq]
            if ts_worst:
                diffs.append(f"ts max {_fmt_rel(max(ts_worst)[0])} ({max(ts_worst)[1]})")
            if res["extra"]:
                diffs.append("not in reference: " + ", ".join(res["extra"]))
            t_ref = manifest["cases"].get(n, {}).get("run_seconds")
            t = f"{t_ref:.2f}/{info['run_seconds']:.2f}" if t_ref else f"-/{info['run_seconds']:.2f}"
            rows.append((n, n_fields, verdict, "; ".join(diffs), res["first_ts"] or "", t))
            if not res["bitwise"]:
                steps = load_npz(ref / f"{n}.npz")[1].get("step")
                ts_lines = [f"{k} {_fmt_rel(r)} from " + (f"step {int(steps[first])}" if steps is not None and
                                                           first < len(steps) else f"row {first}")
                            for k, (eq, r, _, first) in res["ts"].items() if not eq]
                rs, ns = load_npz(ref / f"{n}.npz")[0], load_npz(work / f"{n}.npz")[0]
                abs_lines = [f"{f} {_max_abs(rs[f], ns[f])}" for f, (eq, _, _) in res["fields"].items() if not eq]
                details.append(f"{n}: fields differing, max|a-b| (max|a|): " + (", ".join(abs_lines) or "none")
                               + "\n" + " " * len(n) + "  time series differing: " + (", ".join(ts_lines) or "none"))
            if "cross_check" in info and not info["cross_check"]["equal"]:
                ok_all = False
        print()
        head = ("case", "fields", "bitwise equal", "max rel. difference (max|a-b|/max|a|) per differing field",
                "first differing time series", "run s ref/now")
        widths = [max(len(str(r[i])) if i < len(r) else 0 for r in rows + [head]) for i in range(len(head))]
        for r in [head] + rows:
            print("  ".join(str(x).ljust(w) for x, w in zip(r, widths)).rstrip())
        print()
        for line in details:
            print(line)
        for a, b in CROSS_CHECKS:
            if a in names and b in names and not (results.get(a, (None, 1))[1] or results.get(b, (None, 1))[1]):
                cc = cross_check(work, a, b)
                print("cross-check " + describe_cross(cc))
                ok_all &= cc["state_equal"]
        for n in names:
            info = results.get(n, (None, None))[0]
            if info and "cross_check" in info:
                cc = info["cross_check"]
                print(f"cross-check {n}: {cc['what']}: "
                      + ("bitwise equal" if cc["equal"] else "DIFFERS: " + ", ".join(cc["differing"])))
        for n in names:
            info, err = results.get(n, (None, None))
            if err:
                print(f"\n{n} FAILED: {err}")
        if needed_tol:
            print(f"needed --tolerance {args.tolerance:g} (not bitwise equal): {', '.join(needed_tol)}")
        verdict = ("all bitwise equal" if ok_all and not needed_tol else
                   f"all equal within {args.tolerance:g}" if ok_all else "DIFFERENCES FOUND")
        print(f"{verdict}: {len(names)} case(s)" + (f"; rerun files kept in {keep}" if keep else ""))
        return 0 if ok_all else 1
    finally:
        if keep is None:
            shutil.rmtree(work, ignore_errors=True)


def _utc():
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _jsonable(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, float) and math.isinf(o):
        return "inf"
    raise TypeError(type(o))


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["_worker"]:
        worker(*argv[1:3])
        return 0
    p = argparse.ArgumentParser(prog="bitwise_harness.py", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="the cases, their sizes and steps")
    for name, what in (("record", "run the cases and store their end states in DIR"),
                       ("compare", "rerun the cases and compare them with the reference in DIR")):
        s = sub.add_parser(name, help=what)
        s.add_argument("dir", metavar="DIR")
        s.add_argument("--case", action="append", metavar="NAME", help="only these cases (repeat, or a,b,c)")
        s.add_argument("--commit", metavar="REV", help="run the parsph/ of this commit (git archive) instead of "
                                                       "the work tree's")
        s.add_argument("--source", metavar="FOLDER", help="run the parsph/ package in FOLDER (e.g. another "
                                                          "checkout or a git worktree) instead of this work tree's")
        s.add_argument("--jobs", type=int, default=1, help="cases run at once (default 1; timings then overlap)")
        if name == "compare":
            s.add_argument("--tolerance", type=float, default=0.0, metavar="TOL",
                           help="also accept relative differences up to TOL (e.g. 1e-12); exit 0 then, naming "
                                "the cases that needed it")
            s.add_argument("--save", metavar="DIR2", help="keep the rerun's npz files in DIR2")
    args = p.parse_args(argv)
    return {"list": cmd_list, "record": cmd_record, "compare": cmd_compare}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
