"""python -m parsph plot: the PNGs of a short sheared run and of a body-force run exist, are pictures
(more than two colours), have labelled axes and carry the theory curve where one applies; bad input
exits 2."""
import numpy as np
import pytest

import parsph
from parsph.experiments import plot

SMALL = ["box.lengths=[0.6, 0.6]", "sph.n_particles=900", "sph.cutoff=0.08", "run.progress_seconds=0"]


def run_folder(folder, extra):
    cfg = parsph.load_config(None, [*SMALL, *extra])
    parsph.Simulation(cfg, out_dir=folder, log=lambda *a: None).run()
    return folder


def colours(path):
    import matplotlib.image
    image = matplotlib.image.imread(path)
    return len(np.unique(image.reshape(-1, image.shape[-1]), axis=0))


@pytest.mark.parametrize("case, extra, figures, theory_lines", [
    ("shear", ["run.t_end=0.5", "lees_edwards.shear_rate=2.0", "polymer.representation=samples"],
     {"stress", "q2", "energy", "shear_rate"}, {"stress": 4, "q2": 2}),
    ("oscillatory", ["run.t_end=0.5", "lees_edwards.protocol=oscillatory", "lees_edwards.strain_amplitude=0.5",
                     "lees_edwards.angular_frequency=6.0", "lees_edwards.shear_rate=0.0"],
     {"stress", "q2", "energy", "shear_rate"}, {"stress": 3, "q2": 1}),  # N1, <Q^2>: no homogeneous theory
    ("fene", ["run.t_end=0.3", "lees_edwards.shear_rate=1.0", "polymer.representation=samples",
              "polymer.spring=fene", "polymer.fene_b=50"],
     {"stress", "q2", "energy", "shear_rate"}, {"stress": 4, "q2": 2}),  # the stored BD case D = 2, b = 50, Wi = 1
    ("body_force", ["run.t_end=0.3", "lees_edwards.shear_rate=0.0", "body_force.kind=sinusoidal",
                    "body_force.magnitude=0.5", "polymer.stress_feedback=false", "output.snapshot_times=[0.3]"],
     {"stress", "q2", "energy", "shear_rate", "profile"}, {"profile": 2}),
])
def test_plot_writes_labelled_figures_with_theory(tmp_path, case, extra, figures, theory_lines):
    folder = run_folder(tmp_path / case, extra)
    written = plot.figures(parsph.open_run(folder), tmp_path)
    names = {p.rsplit("/", 1)[-1][:-4]: axes for p, axes in written}
    assert set(names) == figures
    for name, axes in names.items():
        assert colours(tmp_path / f"{name}.png") > 2, name
        assert all(x and y for x, y, _ in axes), (name, axes)
    for name, lines in theory_lines.items():
        assert names[name][0][2] == lines, (name, names[name])  # parsph and theory curves


def test_plot_command_and_bad_input(tmp_path, capsys):
    from parsph.__main__ import main
    folder = run_folder(tmp_path / "run", ["run.t_end=0.2"])
    assert main(["plot", str(folder)]) == 0
    assert len(list((folder / "figures").glob("*.png"))) == 4
    assert main(["plot", str(tmp_path)]) == 2
    assert "not a parsph run folder" in capsys.readouterr().err
