"""particles.xdmf read by VTK's own XDMF reader (the `vtk` package from PyPI, the reader ParaView uses):
the number of time steps and their times, the number of points, the arrays and their values against the
HDF5 snapshots read with h5py; runs on 1 and 2 ranks, K = 1 and K = 3 dumbbells, 2D and 3D, the
conformation tensor, and a channel with its solid particles."""
import h5py
import numpy as np
import pytest

from parsph import config
from parsph.io.xdmf import XDMF_NAME, snapshot_files, write_xdmf
from parsph.simulation import Simulation

CASES = {
    "2d_k1": ["polymer.representation=samples"],
    "2d_k3": ["polymer.representation=samples", "polymer.dumbbells_per_particle=3"],
    "3d_k1": ["polymer.representation=samples", "box.dim=3", "box.lengths=[0.5, 0.5, 0.5]", "sph.n_particles=1000",
              "sph.cutoff=0.15"],
    "3d_k3": ["polymer.representation=samples", "polymer.dumbbells_per_particle=3", "box.dim=3",
              "box.lengths=[0.5, 0.5, 0.5]", "sph.n_particles=1000", "sph.cutoff=0.15"],
    "conformation": [],
    "channel": ["walls.kind=channel", "lees_edwards.shear_rate=0.0", "body_force.kind=uniform",
                "body_force.magnitude=1.0"],
}


def run_with_snapshots(folder, case, comm=None):
    cfg = config.load_discretised(None, ["box.lengths=[0.6, 0.6]", "sph.n_particles=900", "sph.cutoff=0.08",
                                         "run.t_end=0.06", "output.snapshot_every=0.03", "run.progress_seconds=0",
                                         *CASES[case]], "smooth")
    sim = Simulation(cfg, out_dir=folder, comm=comm, log=lambda *a: None)
    sim.run()
    return sim


def read_with_vtk(path):
    """{time: (points (N, 3), {name: array})} of every time step the VTK XDMF reader finds."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as pipeline
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
    reader = vtkXdmfReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    info = reader.GetOutputInformation(0)
    times = list(info.Get(pipeline.TIME_STEPS()))
    out = {}
    for t in times:
        reader.UpdateTimeStep(t)
        grid = reader.GetOutputDataObject(0)
        data = grid.GetPointData()
        arrays = {data.GetArrayName(k): vtk_to_numpy(data.GetArray(k)).copy() for k in range(data.GetNumberOfArrays())}
        out[t] = (vtk_to_numpy(grid.GetPoints().GetData()).copy(), arrays)
    return out


def padded(a):
    """A (N, D) array as VTK holds vectors: three components, the third 0 in 2D."""
    return np.hstack([a, np.zeros((len(a), 3 - a.shape[1]))]) if a.shape[1] < 3 else a


def check_folder(folder):
    files = snapshot_files(folder)
    assert len(files) == 3  # t = 0, 0.03, 0.06
    found = read_with_vtk(folder / XDMF_NAME)
    snaps = []
    for p in files:
        with h5py.File(p, "r") as f:
            snaps.append((float(f.attrs["time"]), {k: f[k][()] for k in f if isinstance(f[k], h5py.Dataset)}))
    assert sorted(found) == pytest.approx([t for t, _ in snaps], abs=1e-12)
    for (t, want), t_vtk in zip(snaps, sorted(found)):
        points, arrays = found[t_vtk]
        N, D = want["r"].shape
        assert points.shape == (N, 3) and np.array_equal(points, padded(want["r"]))
        expected = {k for k, a in want.items() if k != "r" and not (k == "Q" and a.ndim == 3)}
        if want["Q"].ndim == 3:
            expected |= {f"Q_{k}" for k in range(want["Q"].shape[1])}
        assert set(arrays) == expected
        for name, a in want.items():
            if name == "r":
                continue
            if name == "Q" and a.ndim == 3:
                for k in range(a.shape[1]):
                    assert np.array_equal(arrays[f"Q_{k}"], padded(a[:, k, :])), (t, k)
            elif a.ndim == 1:
                assert np.array_equal(arrays[name], a), (t, name)
            elif a.ndim == 2:
                assert np.array_equal(arrays[name], padded(a)), (t, name)
            else:
                assert np.array_equal(arrays[name], a.reshape(N, D * D)), (t, name)
    return snaps


@pytest.mark.parametrize("case", list(CASES))
def test_vtk_reads_the_snapshots_of_a_run(tmp_path, case):
    """The run writes particles.xdmf with each snapshot; VTK finds every snapshot at its time, with the
    positions and every dataset equal to the HDF5 data (Q per dumbbell, Q2, conformation, body)."""
    run_with_snapshots(tmp_path / "run", case)
    snaps = check_folder(tmp_path / "run")
    last = snaps[-1][1]
    if case.endswith("k3"):
        assert np.allclose(last["Q2"], np.sum(last["Q"] ** 2, axis=2).mean(axis=1), rtol=1e-14)
    if case == "conformation":
        assert np.allclose(last["Q2"], np.trace(last["conformation"], axis1=1, axis2=2), rtol=1e-14)
    if case == "channel":
        assert set(np.unique(last["body"])) == {-1, 0, 1} and np.all(last["Q2"][last["body"] >= 0] == 0.0)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("case", ["2d_k1", "2d_k3", "3d_k1", "3d_k3", "channel"])
def test_vtk_reads_the_snapshots_of_a_two_rank_run(comm, shared_tmp_path, case):
    """The same on two ranks (the snapshots written collectively): the description and the data VTK reads
    equal the files', and the rank-0 description equals a fresh `python -m parsph xdmf`."""
    folder = shared_tmp_path / case
    run_with_snapshots(folder, case, comm)
    comm.Barrier()
    if comm.Get_rank() == 0:
        check_folder(folder)
        written = (folder / XDMF_NAME).read_text()
        write_xdmf(folder)
        assert (folder / XDMF_NAME).read_text() == written


def test_the_xdmf_command(tmp_path, capsys):
    """python -m parsph xdmf DIR rewrites the description (e.g. after it was deleted); a folder without
    snapshots is refused with exit status 2."""
    from parsph.__main__ import main
    run_with_snapshots(tmp_path / "run", "2d_k1")
    (tmp_path / "run" / XDMF_NAME).unlink()
    assert main(["xdmf", str(tmp_path / "run")]) == 0
    assert "3 snapshots" in capsys.readouterr().out
    check_folder(tmp_path / "run")
    assert main(["xdmf", str(tmp_path)]) == 2
    assert "no snapshots/ folder" in capsys.readouterr().err
