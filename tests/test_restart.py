"""Checkpoints and restarts on one rank and across rank counts (docs/validation.md#parallel-runs-and-restarts,
docs/reliability.md#checkpoints; the run-time guards: docs/physics.md#time-integration).

Tests taking the `ranks` fixture run on one rank (COMM_SELF, 1-rank stage) and on all
ranks of the MPI stages. Shear, dumbbell noise and feedback are on throughout.
"""
import shutil

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from parsph.errors import CheckpointError, RuntimeGuardError
from parsph.io.schema import TIMESERIES
from parsph.simulation import Simulation
from util import gather_state, max_relative_difference, reduced_config, shared_dir

quiet = dict(log=lambda *a: None)
CKPT_FIELDS = ("x", "v", "v_pred", "Q", "rho", "rho_pred", "acc", "drhodt", "gradv", "x_build",
               "E", "E_pred", "dEdt", "Nd", "Nd_pred", "dNddt", "aux")
# every option of the full model (issue 4) at once; the restart must continue all of it bitwise
FULL_MODEL = ("energy.model=non_isothermal", "energy.c_v_reduced=50.0", "energy.conductivity_reduced=2.0",
              "polymer.diffusion=true", "polymer.diffusivity=0.002", "polymer.diffusion_spring_term=true",
              "polymer.spring=fene", "polymer.fene_b=20.0",
              "polymer.dumbbells_per_particle=3", "lees_edwards.protocol=oscillatory",
              "lees_edwards.strain_amplitude=0.8", "lees_edwards.angular_frequency=3.0",
              "body_force.kind=reverse_poiseuille", "body_force.magnitude=2.0")
# the solvent of ./run shear (python -m parsph sweep --discretisation smooth) with the noisy sample dumbbells
# (the conformation tensor's restart is tested in test_conformation.py)
SMOOTH = ("fluid.pressure_offset=100.0", "sph.density=summation", "sph.subtract_mean_stress=true", "run.seed=3")
# walls (issue 16): Poiseuille under g with a moving top wall; the solid particles are placed anew, not stored
CHANNEL = ("lees_edwards.shear_rate=0.0", "walls.kind=channel", "sph.kernel=wendland_c2", "sph.density=summation",
           "body_force.kind=uniform", "body_force.magnitude=2.0", "walls.velocity_top=0.5", "run.seed=5")
# a cylinder across the slabs of the channel (its solid particles travel in their own halo)
CYLINDER = CHANNEL + ("walls.cylinders=[0.5, 0.5, 0.25]",)
# the energy equation between walls at two temperatures
CHANNEL_HEAT = CHANNEL + ("energy.model=non_isothermal", "energy.pressure=isothermal", "energy.c_v_reduced=50.0",
                          "energy.conductivity_reduced=2.0", "walls.temperature=[1.1, 0.9]")
MODELS = {"paper": (), "full": FULL_MODEL, "smooth": SMOOTH, "channel": CHANNEL, "cylinder": CYLINDER,
          "channel_heat": CHANNEL_HEAT}


def present(sim):
    """The CKPT_FIELDS this model evolves (E and N^d exist only with the energy equation / diffusion)."""
    return tuple(f for f in CKPT_FIELDS if f in sim.state.checkpoint_fields)
on_mpi_stages = [pytest.mark.mpi(min_size=2), pytest.mark.mpi3]


@pytest.fixture(params=[pytest.param("self", id="1rank"), pytest.param("world", id="world", marks=on_mpi_stages)])
def ranks(request, comm):
    return MPI.COMM_SELF if request.param == "self" else comm


def config(steps, deterministic=True, extra=(), dim=2):
    """Sheared noisy box; t_end chosen so that the run takes exactly `steps` steps."""
    return reduced_config(n_side=20 if dim == 2 else 9, dim=dim, shear_rate=2.0, C2=0.3, C4=3.0,
                          extra=["run.dt=0.004", f"run.t_end={(steps + 0.25) * 0.004}",
                                 f"run.deterministic={str(deterministic).lower()}", "output.timeseries_every=0.04",
                                 "output.checkpoint_wall_hours=0", *extra])


def run(cfg, out, comm, restart=None):
    sim = Simulation(cfg, out_dir=out, comm=comm, restart=restart, **quiet)
    summary = sim.run()
    return sim, summary


def timeseries(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in TIMESERIES}


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("deterministic", [True, False], ids=["deterministic", "half-lists"])
def test_restart_equals_uninterrupted_run_bitwise(ranks, shared_tmp_path, deterministic, dim, model):
    """N steps, checkpoint, restart, N steps == 2N steps, bitwise, on the same rank count (both modes;
    the paper's model and the full model with every option of issue 4)."""
    if model == "cylinder" and dim == 3:
        pytest.skip("the 3D test box has too few spacings per radius for a cylinder (the 3D channel is tested)")
    if model in ("full", "smooth", "channel", "channel_heat") and dim == 3 and not deterministic:
        pytest.skip("one 3D case of this model (deterministic) is enough")
    N = 60
    extra = MODELS[model]
    whole, _ = run(config(2 * N, deterministic, dim=dim, extra=extra), shared_dir(ranks, shared_tmp_path, "whole"),
                   ranks)
    out = shared_dir(ranks, shared_tmp_path, "split")
    first, _ = run(config(N, deterministic, dim=dim, extra=extra), out, ranks)
    assert first.domain.n_builds > 3 and first.domain.step_build != N  # the checkpoint falls between builds
    ckpt = out / "checkpoints" / f"ckpt_{N:012d}.h5"
    assert (out / "checkpoints" / "LATEST").read_text().strip() == ckpt.name
    second, _ = run(config(2 * N, deterministic, dim=dim, extra=extra), out, ranks, restart=ckpt)
    fields = present(whole)
    a, b = gather_state(whole, fields), gather_state(second, fields)
    for f in fields:
        assert np.array_equal(a[f], b[f]), f
    assert second.domain.n_builds == whole.domain.n_builds
    ta = timeseries(shared_tmp_path / "whole" / "timeseries.h5")
    tb = timeseries(out / "timeseries.h5")
    assert tb["step"].tolist() == ta["step"].tolist()  # no duplicated, no missing rows
    for k in TIMESERIES:
        if k != "wall_seconds":
            assert np.array_equal(ta[k], tb[k], equal_nan=True), k  # entropy is NaN (undefined) when isothermal


def _subcomm(comm, size):
    """Communicator of the first `size` ranks (MPI.COMM_NULL on the others)."""
    color = 0 if comm.Get_rank() < size else MPI.UNDEFINED
    return comm.Split(color, comm.Get_rank())


@pytest.mark.parametrize("writers, readers", [
    pytest.param(2, 1, marks=pytest.mark.mpi(min_size=2)), pytest.param(1, 2, marks=pytest.mark.mpi(min_size=2)),
    pytest.param(2, 3, marks=pytest.mark.mpi3), pytest.param(3, 1, marks=pytest.mark.mpi3)])
@pytest.mark.parametrize("model", list(MODELS))
def test_restart_on_another_rank_count(comm, shared_tmp_path, writers, readers, model):
    """Checkpoint on `writers` ranks, continue on `readers`: equals the uninterrupted run to 1e-10."""
    extra = MODELS[model]
    shared_tmp_path = shared_dir(comm, shared_tmp_path, model)
    assert comm.Get_size() >= max(writers, readers), "run in the stage with enough ranks"
    N = 60
    ref_comm = MPI.COMM_SELF  # deterministic mode: one rank is the reference for every count
    whole = None
    if comm.Get_rank() == 0:
        whole, _ = run(config(2 * N, extra=extra), shared_tmp_path / "whole", ref_comm)
    out = shared_tmp_path / "split"
    wcomm = _subcomm(comm, writers)
    if wcomm != MPI.COMM_NULL:
        run(config(N, extra=extra), out, wcomm)
        wcomm.Free()
    comm.Barrier()
    rcomm = _subcomm(comm, readers)
    if rcomm != MPI.COMM_NULL:
        second, _ = run(config(2 * N, extra=extra), out, rcomm, restart=out / "checkpoints" / f"ckpt_{N:012d}.h5")
        fields = present(second)
        b = gather_state(second, fields)
        rcomm.Free()
        if comm.Get_rank() == 0:
            a = gather_state(whole, fields)
            assert max_relative_difference(a, b, fields) <= 1e-10
            assert all(np.array_equal(a[f], b[f]) for f in fields)  # bitwise, in fact
            ta = timeseries(shared_tmp_path / "whole" / "timeseries.h5")
            tb = timeseries(out / "timeseries.h5")
            assert tb["step"].tolist() == ta["step"].tolist()
            for k in ("polymer_stress", "Q2_mean", "kinetic_energy", "pressure_conservative"):
                assert np.allclose(ta[k], tb[k], rtol=1e-10, atol=0), k
    comm.Barrier()


def test_checkpoint_pointer_keep_and_no_nan_state(tmp_path):
    cfg = config(50, extra=["output.checkpoint_every_steps=10", "output.checkpoint_keep=2"])
    sim, _ = run(cfg, tmp_path, MPI.COMM_SELF)
    kept = sorted(p.name for p in (tmp_path / "checkpoints").glob("ckpt_*.h5"))
    assert kept == ["ckpt_000000000040.h5", "ckpt_000000000050.h5"]
    assert (tmp_path / "checkpoints" / "LATEST").read_text().strip() == "ckpt_000000000050.h5"
    good = (tmp_path / "checkpoints" / "ckpt_000000000050.h5").read_bytes()
    sim.state.v[3, 0] = np.nan
    with pytest.raises(RuntimeGuardError, match="NaN or Inf"):
        sim.write_checkpoint(tmp_path / "checkpoints")
    assert (tmp_path / "checkpoints" / "ckpt_000000000050.h5").read_bytes() == good
    assert (tmp_path / "checkpoints" / "LATEST").read_text().strip() == "ckpt_000000000050.h5"
    assert not list((tmp_path / "checkpoints").glob("*.tmp"))


@pytest.fixture(scope="module")
def written_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt")
    run(config(20), out, MPI.COMM_SELF)
    return out / "checkpoints" / "ckpt_000000000020.h5"


@pytest.mark.parametrize("change, says", [
    ("sph.n_particles=400", "sph.n_particles = 400 in the checkpoint, 256 now"),
    ("box.dim=3", "box.dim = 2 in the checkpoint, 3 now"),
    ("fluid.eta=0.02", "fluid.eta"),
    ("lees_edwards.shear_rate=1.0", "lees_edwards.shear_rate"),
    ("run.seed=7", "run.seed"),
    ("run.deterministic=false", "run.deterministic"),
])
def test_mismatched_checkpoint_is_refused_with_what_differs(written_checkpoint, tmp_path, change, says):
    key = change.split("=")[0]
    extra = [change]
    if key == "sph.n_particles":
        extra = []
        cfg = reduced_config(n_side=16, shear_rate=2.0, C2=0.3, C4=3.0,
                             extra=["run.dt=0.004", "run.t_end=0.2", "run.deterministic=true"])
    elif key == "box.dim":
        cfg = reduced_config(n_side=7, dim=3, shear_rate=2.0, C2=0.3, C4=3.0,
                             extra=["run.dt=0.004", "run.t_end=0.2", "run.deterministic=true"])
    else:
        cfg = config(40, extra=extra)
    if key == "sph.n_particles":
        says = "sph.n_particles = 400 in the checkpoint, 256 now"
    with pytest.raises(CheckpointError) as err:
        Simulation(cfg, out_dir=tmp_path, comm=MPI.COMM_SELF, restart=written_checkpoint, **quiet)
    assert str(written_checkpoint) in str(err.value) and says in str(err.value)


def test_allowed_changes_on_restart(written_checkpoint, tmp_path):
    """t_end, output cadence and progress may change; the run continues from step 20."""
    out = tmp_path / "run"
    shutil.copytree(written_checkpoint.parent.parent, out)
    cfg = config(30, extra=["output.timeseries_every=0.012", "run.progress_seconds=5"])
    sim, _ = run(cfg, out, MPI.COMM_SELF, restart=out / "checkpoints" / written_checkpoint.name)
    steps = timeseries(out / "timeseries.h5")["step"].tolist()
    assert sim.step == 30 and steps == [0, 10, 20, 21, 24, 27, 30]  # multiples of the new cadence


@pytest.mark.parametrize("damage", ["truncated", "garbage", "incomplete", "missing"])
def test_broken_checkpoint_is_refused(written_checkpoint, tmp_path, damage):
    bad = tmp_path / "ckpt_000000000020.h5"
    data = written_checkpoint.read_bytes()
    if damage == "truncated":
        bad.write_bytes(data[:len(data) // 2])
    elif damage == "garbage":
        bad.write_bytes(np.random.default_rng(1).bytes(len(data)))
    elif damage == "incomplete":
        bad.write_bytes(data)
        with h5py.File(bad, "a") as f:
            del f.attrs["complete"]
    with pytest.raises(CheckpointError) as err:
        Simulation(config(40), out_dir=tmp_path, comm=MPI.COMM_SELF, restart=bad, **quiet)
    assert str(bad) in str(err.value)


def test_lost_particle_is_reported_with_its_id_and_last_position(tmp_path):
    sim = Simulation(config(10), out_dir=tmp_path, comm=MPI.COMM_SELF, **quiet)
    sim.advance(3)
    sim.check_state()  # a good check remembers where everybody was
    st = sim.state
    victim = int(st.gid[5])
    where = st.x[5].round(6).tolist()
    keep = np.ones(st.n_owned, bool)
    keep[5] = False
    st.remove_and_append(keep, np.empty((0, st.pack_rows(np.arange(1)).shape[1])))
    with pytest.raises(RuntimeGuardError, match=rf"lost particles: expected 400, found 399 .*missing ids \[{victim}\]") as err:
        sim.check_state()
    assert f"id {victim} was last at {where} on rank 0 (step 3)" in str(err.value)


def test_nan_stops_the_run_with_a_diagnostic_snapshot(tmp_path, monkeypatch):
    sim = Simulation(config(40), out_dir=tmp_path, comm=MPI.COMM_SELF, **quiet)
    advance = sim.advance

    def poisoned(n):
        advance(n)
        if sim.step >= 20:
            sim.state.Q[7, 0, 1] = np.inf
    monkeypatch.setattr(sim, "advance", poisoned)
    with pytest.raises(RuntimeGuardError, match="non-finite Q"):
        sim.run()
    diag = list((tmp_path / "snapshots").glob("diagnostic_*.h5"))
    assert len(diag) == 1
    assert not list((tmp_path / "checkpoints").glob("ckpt_*.h5"))  # nothing written from a bad state


@pytest.mark.parametrize("how", ["SIGTERM", "STOP file"])
def test_signal_or_stop_file_checkpoints_and_restart_finishes(tmp_path, how):
    """A running job stops with exit 3 and a checkpoint; --restart finishes it with a complete series."""
    import os
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "run"
    sets = ["sph.n_particles=1600", "sph.cutoff=0.09", "fluid.input_units=reduced", "fluid.c_s=10",
            "run.t_end=6", "run.progress_seconds=0.2", "output.timeseries_every=0.05"]
    cmd = [sys.executable, "-m", "parsph", "run", "--out", str(out)] + [a for s in sets for a in ("--set", s)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    for line in proc.stdout:  # wait until it steps
        lines.append(line)
        if line.strip().startswith("step "):
            break
    if how == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        (out / "STOP").write_text("")
    rest, _ = proc.communicate(timeout=120)
    assert proc.returncode == 3, "".join(lines) + rest
    assert "checkpoint written" in rest
    latest = (out / "checkpoints" / "LATEST").read_text().strip()
    stopped_at = int(latest[5:17])
    assert 0 < stopped_at < 4528  # 6 / dt steps
    done = subprocess.run([sys.executable, "-m", "parsph", "run", "--out", str(out), "--restart"],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"restarted at step {stopped_at}" in done.stdout
    steps = timeseries(out / "timeseries.h5")["step"]
    every = int(steps[1])
    assert steps.tolist() == list(range(0, int(steps[-1]) + 1, every)) + (
        [int(steps[-1])] if steps[-1] % every else [])
    assert not (out / "STOP").exists()
