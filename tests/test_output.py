"""Run folder: timeseries.h5 schema, units/description attributes, stored config, snapshots."""
import tomllib

import h5py
import numpy as np

from parsph.io.schema import SNAPSHOT, TIMESERIES
from parsph.simulation import Simulation
from util import reduced_config


def test_run_folder_contents(tmp_path):
    cfg = reduced_config(n_side=16, shear_rate=1.0, t_end=0.5,
                         extra=["output.timeseries_every=0.05", "output.snapshot_times=[0.1, 0.3]"])
    sim = Simulation(cfg, out_dir=tmp_path, log=lambda s: None)
    summary = sim.run()
    f = h5py.File(tmp_path / "timeseries.h5", "r")
    n = f["step"].shape[0]
    every, n_end = sim.d.timeseries_every, sim.d.n_steps
    expect = list(range(0, n_end + 1, every)) + ([n_end] if n_end % every else [])
    assert f["step"][()].tolist() == expect  # cadence rows only, plus the final step
    for name, (units, desc) in TIMESERIES.items():
        assert f[name].shape[0] == n
        assert f[name].attrs["units"] == units and f[name].attrs["description"] == desc
    D = 2
    assert f["polymer_stress"].shape == (n, D, D) and f["QQ_mean"].shape == (n, D, D)
    assert f["momentum"].shape == (n, D)
    assert np.all(np.diff(f["step"][()]) > 0)
    assert np.allclose(f["time"][()], f["step"][()] * sim.dt)
    assert np.allclose(f["strain"][()], 1.0 * f["time"][()])
    # polymer stress is C3 1 - C4 <QQ> (Eq. 64 sign)
    C3, C4 = sim.d.C3, sim.d.C4
    assert np.allclose(f["polymer_stress"][()], C3 * np.eye(D) - C4 * f["QQ_mean"][()])
    assert np.allclose(f["Q2_mean"][()], np.trace(f["QQ_mean"][()], axis1=1, axis2=2))
    stored = tomllib.loads(f.attrs["config"])
    assert stored["lees_edwards"]["shear_rate"] == 1.0 and stored["sph"]["n_particles"] == 256
    f.close()
    snaps = sorted((tmp_path / "snapshots").glob("snap_*.h5"))
    assert len(snaps) == 2
    with h5py.File(snaps[0], "r") as s:
        for name in SNAPSHOT:
            assert "units" in s[name].attrs
        assert np.array_equal(s["id"][()], np.arange(256))
        r = s["r"][()]
        assert np.all((r >= 0) & (r < 1.0))
        assert abs(s.attrs["time"] - 0.1) < sim.dt
    assert (tmp_path / "summary.json").is_file() and summary["steps"] == sim.step


def test_timeseries_append_while_another_process_reads(tmp_path):
    """A reader holding timeseries.h5 open must not break the run's appends."""
    import subprocess
    import sys

    from parsph.io.timeseries import TimeSeriesWriter, read_timeseries
    from parsph.io.schema import TIMESERIES, timeseries_row_shape
    path = tmp_path / "timeseries.h5"
    w = TimeSeriesWriter(path, 2, "", {"dim": 2}, flush_seconds=0.0)
    row = {k: np.zeros(timeseries_row_shape(k, 2)) for k in TIMESERIES}
    reader = subprocess.Popen([sys.executable, "-c",
                               f"import h5py, time; f = h5py.File({str(path)!r}, 'r'); print('open', flush=True); "
                               "time.sleep(3)"], stdout=subprocess.PIPE, text=True)
    assert reader.stdout.readline().strip() == "open"
    for k in range(3):
        w.append(dict(row, step=k))
    w.flush(final=True)
    reader.wait()
    assert read_timeseries(path)["step"].tolist() == [0, 1, 2]
