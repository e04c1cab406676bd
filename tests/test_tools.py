"""Fast tests of parsph.experiments: analyze, sweep (input checks, plan), startup, stability
(analysis), on synthetic run folders written with h5py in the parsph output schema."""
import importlib
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from parsph import config as pconfig


C2 = 4.6876e-3
C4 = 188.5
C3 = C4 * C2 ** 2


def load_tool(name):
    """The experiment module parsph.experiments.<name>."""
    return importlib.import_module(f"parsph.experiments.{name}")


@pytest.fixture(scope="module")
def asw():
    return load_tool("analyze")


def write_run(folder, gdot, *, t_end=20.0, t_stop=None, every=0.02, noise=0.02, eta_factor=1.0, seed=0,
              steady_after=2.0, block_time=2.0, finished=True, dim=2, A_of_t=None, run_seed=1):
    """A run folder with timeseries.h5 (+ summary.json when finished) mimicking parsph's schema.

    A = <QQ> is the Hookean steady state (or A_of_t(t) -> (Axy, Axx) in units of C2^2) plus
    Gaussian noise of relative size `noise` (fixed seed); eta_factor scales A_xy.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t_stop = t_end if t_stop is None else t_stop
    n = int(round(t_stop / every)) + 1
    t = np.arange(n) * every
    D = dim
    A = np.zeros((n, D, D))
    if A_of_t is None:
        axy, axx = gdot * np.ones(n), 1 + 2 * gdot ** 2 * np.ones(n)
    else:
        axy, axx = A_of_t(t)
    A[:, 0, 0] = C2 ** 2 * axx
    A[:, 0, 1] = A[:, 1, 0] = C2 ** 2 * axy * eta_factor
    for k in range(1, D):
        A[:, k, k] = C2 ** 2
    scale = C2 ** 2 * np.array([[1 + 2 * gdot ** 2, 1 + gdot], [1 + gdot, 1.0]])
    eps = rng.normal(size=(n, 2, 2)) * noise * scale
    eps[:, 1, 0] = eps[:, 0, 1]
    A[:, :2, :2] += eps
    stress = C3 * np.eye(D) - C4 * A
    cfg = pconfig.load(assignments=[f"lees_edwards.shear_rate={gdot}", f"run.t_end={t_end}",
                                    f"output.steady_after={steady_after}", f"output.block_time={block_time}",
                                    f"run.seed={run_seed}", f"box.dim={dim}"])
    d = pconfig.resolve(cfg)
    rows = {
        "step": np.arange(n, dtype=np.int64) * 40, "time": t, "strain": gdot * t,
        "shear_rate": np.full(n, gdot), "le_offset": (gdot * t) % 1.0,
        "polymer_stress": stress, "QQ_mean": A, "Q2_mean": np.trace(A, axis1=1, axis2=2),
        "shear_rate_sph": gdot * (1 + 1e-3 * rng.normal(size=n)),
        "kinetic_energy": np.full(n, gdot ** 2 / 24), "kinetic_energy_peculiar": np.full(n, 1e-3),
        "momentum": np.zeros((n, D)), "density_min": np.full(n, 0.99), "density_max": np.full(n, 1.01),
        "n_particles": np.full(n, 2500, dtype=np.int64), "wall_seconds": t * 10,
    }
    with h5py.File(folder / "timeseries.h5", "w") as f:
        f.attrs["schema"] = "parsph.timeseries"
        f.attrs["config"] = pconfig.to_toml(cfg)
        par = f.create_group("parameters")
        for k, v in dict(C2=C2, C3=C3, C4=C4, dim=dim, shear_rate=gdot, dt=every / 40, eta_p=C3, psi_1=2 * C3,
                         Q2_eq=dim * C2 ** 2, n_steps=d.n_steps).items():
            par.attrs[k] = v
        for k, v in rows.items():
            ds = f.create_dataset(k, data=v)
            ds.attrs["units"] = "-"
            ds.attrs["description"] = k
    if finished:
        (folder / "summary.json").write_text("{}")
    return folder


def write_snapshots(folder, gdot, times=(0.1, 0.3, 0.6, 1.0, 2.0, 4.0), n=200, seed=5):
    from parsph.analysis import startup_theory
    rng = np.random.default_rng(seed)
    (Path(folder) / "snapshots").mkdir(exist_ok=True)
    for t in times:
        Axy, Axx, _ = startup_theory(t, 2, gdot, C2)
        cov = np.array([[float(Axx), float(Axy)], [float(Axy), C2 ** 2]])
        Q = rng.multivariate_normal([0, 0], cov, size=n)
        step = int(round(t / 5e-4))
        with h5py.File(Path(folder) / "snapshots" / f"snap_{step:09d}.h5", "w") as f:
            f.attrs["step"] = step
            f.attrs["time"] = step * 5e-4
            f.create_dataset("id", data=np.arange(n))
            f.create_dataset("r", data=rng.random((n, 2)))
            f.create_dataset("v", data=np.zeros((n, 2)))
            f.create_dataset("Q", data=Q)
            f.create_dataset("rho", data=np.ones(n))


FIGS = ("fig2_tau_xy.png", "fig3_N1.png", "fig4_eta_psi.png", "fig5_Q2.png", "fig6_Q2_startup.png",
        "fig7_Q_scatter.png")


def test_analyze_sweep_values_pass_and_figures(tmp_path, asw):
    rates = (0.1, 1.0, 10.0)
    for i, g in enumerate(rates):
        write_run(tmp_path / f"gdot_{g:g}", g, seed=i)
    write_snapshots(tmp_path / "gdot_10", 10.0)
    res = asw.analyse(tmp_path)
    assert res["verdict"] == "PASS", res["table"]
    tab = json.loads((tmp_path / "table.json").read_text())
    assert [r["gdot"] for r in tab["runs"]] == list(rates)
    for r in tab["runs"]:
        g = r["gdot"]
        th = r["theory"]
        assert th["eta_p"] == pytest.approx(C3) and th["psi_1"] == pytest.approx(2 * C3)
        assert th["tau_xy"] == pytest.approx(-C3 * g) and th["N1"] == pytest.approx(2 * C3 * g ** 2)
        assert th["Q2_ratio"] == pytest.approx(1 + g ** 2)
        assert r["eta_p"] == pytest.approx(C3, rel=0.01)
        assert r["tau_xy"] == pytest.approx(-C3 * g, rel=0.01)
        assert r["Q2_ratio"] == pytest.approx(1 + g ** 2, rel=0.01)
        assert r["eta_p_se"] > 0 and r["Q2_ratio_se"] > 0
        # t >= 2 of 0..20 in blocks of 2: 9 blocks [2, 20), the steady span recorded
        assert r["n_blocks"] == 9
        assert r["steady_from"] == pytest.approx(2.0) and r["steady_to"] == pytest.approx(19.98)
        assert r["verdict"] == "PASS"
        assert r["acceptance"]["eta_p"]["passed"] is True
        tw = np.arange(100, 1000) * 0.02   # the samples of the window: expected start-up transient bias
        assert r["startup_bias"]["eta_p"] == pytest.approx(-np.mean(np.exp(-tw)))
        assert r["startup_bias"]["psi_1"] == pytest.approx(-np.mean((1 + tw) * np.exp(-tw)))
        assert r["acceptance"]["psi_1"]["applies"] is (g >= 1)
    assert tab["runs"][-1]["psi_1"] == pytest.approx(2 * C3, rel=0.01)
    text = (tmp_path / "table.txt").read_text()
    assert "overall: PASS" in text and "gdot" in text
    for name in FIGS:
        p = tmp_path / name
        assert p.is_file() and p.stat().st_size > 5000, name


def test_eta_off_by_ten_percent_fails(tmp_path, asw):
    write_run(tmp_path / "gdot_1", 1.0, eta_factor=0.9)
    write_run(tmp_path / "gdot_2.5", 2.5, seed=3)
    res = asw.analyse(tmp_path, figures=False)
    bad, good = res["runs"]
    assert bad["gdot"] == 1.0 and bad["verdict"] == "FAIL"
    assert bad["eta_p"] == pytest.approx(0.9 * C3, rel=0.01)
    assert bad["acceptance"]["eta_p"]["passed"] is False
    assert bad["acceptance"]["Q2_ratio"]["passed"] is True   # <Q^2> does not see A_xy
    assert good["verdict"] == "PASS"
    assert res["verdict"] == "FAIL" and res["n_failed"] == 1
    assert asw.main([str(tmp_path), "--no-figures"]) == 1
    assert "FAIL" in (tmp_path / "table.txt").read_text()


def test_missing_partial_and_single_run(tmp_path, asw):
    write_run(tmp_path / "gdot_1", 1.0)
    write_run(tmp_path / "gdot_5", 5.0, t_stop=8.0, finished=False)   # still running
    write_run(tmp_path / "gdot_10", 10.0, t_stop=1.0, finished=False)  # no steady data yet
    (tmp_path / "gdot_0.1").mkdir()
    (tmp_path / "gdot_0.1" / "run.log").write_text("parsph: error: something went wrong\n")
    res = asw.analyse(tmp_path)
    by = {r["name"]: r for r in res["runs"]}
    assert by["gdot_0.1"]["status"] == "missing" and "something went wrong" in by["gdot_0.1"]["note"]
    assert by["gdot_5"]["status"] == "partial" and by["gdot_5"]["n_blocks"] == 3
    assert "verdict" not in by["gdot_10"] and "no data after" in by["gdot_10"]["note"]
    assert by["gdot_1"]["verdict"] == "PASS"
    text = (tmp_path / "table.txt").read_text()
    assert "missing" in text and "partial" in text
    assert any("fig7" in n for n in res["figure_notes"])   # no snapshots: skipped with a message
    assert not (tmp_path / "fig7_Q_scatter.png").exists()
    # a single run folder, with the steady window given on the command line
    assert asw.main([str(tmp_path / "gdot_1"), "--steady-after", "10", "--block-time", "5", "--no-figures"]) == 0
    one = json.loads((tmp_path / "gdot_1" / "table.json").read_text())
    assert one["single_run"] and one["runs"][0]["n_blocks"] == 2
    assert one["runs"][0]["steady_from"] == pytest.approx(10.0)


def run_tool(args, tmp_path):
    return subprocess.run([sys.executable, "-m", "parsph", "sweep", *args], capture_output=True, text=True,
                          cwd=tmp_path, timeout=60)


@pytest.mark.parametrize("rates, words", [("1,-2", ("-2", "positive")), ("1,abc", ("abc", "not a number")),
                                          ("0", ("0", "positive")), ("1,,2", ("comma",)), ("2,2.0", ("more than once",))])
def test_sweep_rejects_bad_rates(tmp_path, rates, words):
    out = tmp_path / "sw"
    p = run_tool(["--rates", rates, "--out", str(out)], tmp_path)
    assert p.returncode != 0
    for w in words:
        assert w in p.stderr, p.stderr
    assert not out.exists()


def test_sweep_rejects_bad_config_before_running(tmp_path):
    out = tmp_path / "sw"
    p = run_tool(["--rates", "1", "--out", str(out), "--set", "run.tend=2"], tmp_path)
    assert p.returncode == 2 and "run.t_end" in p.stderr, p.stderr
    p = run_tool(["--rates", "1", "--out", str(out), "--set", "lees_edwards.shear_rate=3"], tmp_path)
    assert p.returncode == 2 and "--rates" in p.stderr
    p = run_tool([str(tmp_path / "nope.toml"), "--out", str(out)], tmp_path)
    assert p.returncode == 2 and "not found" in p.stderr
    assert not out.exists()


def test_sweep_plan_order_and_snapshots(tmp_path):
    out = tmp_path / "sw"
    p = run_tool(["--rates", "0.5,10,2", "--out", str(out), "--jobs", "2", "--dry-run", "--set", "run.t_end=3"],
                 tmp_path)
    assert p.returncode == 0, p.stderr
    cmds = [s for s in p.stdout.splitlines() if " -m parsph run " in s]
    assert [c.split("--out ")[1].split()[0].rsplit("gdot_", 1)[1] for c in cmds] == ["10", "2", "0.5"]
    assert "output.snapshot_times=" in cmds[0] and all("snapshot_times" not in c for c in cmds[1:])
    assert all("run.t_end=3" in c for c in cmds)
    assert not out.exists()
    # the user's snapshot_times win
    p = run_tool(["--rates", "1,10", "--out", str(out), "--dry-run", "--set", "output.snapshot_times=[1.0]"],
                 tmp_path)
    assert p.returncode == 0 and p.stdout.count("snapshot_times") == 2, p.stdout


def test_sweep_smooth_discretisation_sets_only_keys_left_at_default(tmp_path):
    """--discretisation smooth adds its keys; a key the user sets is left alone; samples get the same
    solvent with the control-variate stress; paper adds none."""
    out = tmp_path / "sw"
    p = run_tool(["--rates", "1", "--out", str(out), "--dry-run"], tmp_path)
    assert p.returncode == 0, p.stderr
    cmd = next(s for s in p.stdout.splitlines() if " -m parsph run " in s)
    for item in ("polymer.representation=conformation", "sph.density=summation", "sph.subtract_mean_stress=true",
                 "fluid.pressure_offset=1385.99"):
        assert item in cmd, item
    p = run_tool(["--rates", "1", "--out", str(out), "--dry-run", "--set", "sph.subtract_mean_stress=false"],
                 tmp_path)
    cmd = next(s for s in p.stdout.splitlines() if " -m parsph run " in s)
    assert "sph.subtract_mean_stress=true" not in cmd and "sph.subtract_mean_stress=false" in cmd
    # sample dumbbells: the same solvent, with the control-variate stress (noise-free enough for it)
    p = run_tool(["--rates", "1", "--out", str(out), "--dry-run", "--set", "polymer.representation=samples"],
                 tmp_path)
    cmd = next(s for s in p.stdout.splitlines() if " -m parsph run " in s)
    for item in ("sph.subtract_mean_stress=true", "sph.density=summation", "sph.kernel=wendland_c2",
                 "polymer.stress_estimator=control_variate"):
        assert item in cmd, item
    p = run_tool(["--rates", "1", "--out", str(out), "--dry-run", "--discretisation", "paper"], tmp_path)
    cmd = next(s for s in p.stdout.splitlines() if " -m parsph run " in s)
    assert "subtract_mean_stress" not in cmd and "representation" not in cmd
    # the background pressure of noisy samples follows each run's rate (0.03 c_s^2 rho0 gdot, at most 0.1)
    p = run_tool(["--rates", "0.5,2", "--out", str(out), "--dry-run", "--set", "polymer.representation=samples",
                  "--set", "polymer.spring=fene"], tmp_path)
    cmds = [s for s in p.stdout.splitlines() if " -m parsph run " in s]
    pb = [float(c.split("sph.background_pressure=")[1].split()[0]) for c in cmds]
    assert pb == pytest.approx([0.06 * 1386.0, 0.015 * 1386.0], rel=1e-12), cmds


def _startup_replicas(folder, R, factor=1.0, noise=0.03):
    from parsph.analysis import startup_theory

    def A_of_t(t):
        Axy, Axx, _ = startup_theory(t, 2, 1.0, C2)
        return factor * Axy / C2 ** 2, Axx / C2 ** 2

    for k in range(R):
        write_run(folder / f"rep_{k:02d}", 1.0, t_end=5.0, noise=noise, seed=100 + k, run_seed=1 + k,
                  A_of_t=A_of_t)


def test_startup_analysis(tmp_path):
    st = load_tool("startup")
    _startup_replicas(tmp_path / "good", 8)
    res = st.analyse_startup(tmp_path / "good", spacing=1.0)
    assert res["R"] == 8 and res["stats"]["Axy"]["dof"] == 5
    assert res["stats"]["Axy"]["verdict_times"] == pytest.approx([1, 2, 3, 4, 5])
    assert res["verdict"] == "PASS", res["text"][:1500]
    assert (tmp_path / "good" / "startup.txt").is_file() and (tmp_path / "good" / "startup.png").is_file()
    _startup_replicas(tmp_path / "bad", 8, factor=1.1)
    res = st.analyse_startup(tmp_path / "bad", spacing=1.0, figure=False)
    assert res["verdict"] == "FAIL" and res["stats"]["Axy"]["passed"] is False
    assert res["stats"]["Axx"]["passed"] is True
    assert "VERDICT: FAIL" in (tmp_path / "bad" / "startup.txt").read_text()


def test_run_jobs_reports_failures_and_stops_after_startup_failure(tmp_path):
    sw = load_tool("sweep")
    ok = "import time; print('  step 1/2  t = 0.5/1.0', flush=True); time.sleep(0.3); print('done')"
    bad = ("import pathlib, sys; pathlib.Path(sys.argv[1], 'timeseries.h5').write_text('x'); "
           "print('parsph: error: non-finite v at step 7', file=sys.stderr); sys.exit(3)")
    setup_bad = "import sys; print('parsph: error: bad set-up', file=sys.stderr); sys.exit(2)"
    lines = []
    jobs = [sw.Job(2, [sys.executable, "-c", bad, str(tmp_path / "a")], tmp_path / "a", "gdot 2"),
            sw.Job(1, [sys.executable, "-c", ok], tmp_path / "b", "gdot 1")]
    aborted, interrupted = sw.run_jobs(jobs, 2, status_seconds=0.1, log=lines.append, poll_seconds=0.05)
    assert not aborted and not interrupted
    assert [j.rc for j in jobs] == [3, 0]
    text = "\n".join(lines)
    assert "[FAILED] gdot 2: exit status 3" in text and "non-finite v at step 7" in text
    assert "[done" in text and "gdot 1" in text
    # a failure at start-up (no time series written) stops the runs that have not started
    lines.clear()
    jobs = [sw.Job(3, [sys.executable, "-c", setup_bad], tmp_path / "c", "gdot 3"),
            sw.Job(2, [sys.executable, "-c", ok], tmp_path / "d", "gdot 2")]
    aborted, _ = sw.run_jobs(jobs, 1, status_seconds=10, log=lines.append, poll_seconds=0.05)
    assert aborted == [jobs[1]] and jobs[1].proc is None
    assert "bad set-up" in "\n".join(lines) and "not starting the 1 remaining" in "\n".join(lines)


def test_run_jobs_stops_on_sigint_even_when_started_with_it_ignored(tmp_path):
    """A sweep started with & from a script inherits SIGINT ignored; kill -INT must still stop it
    (the runs are stopped, the waiting ones are not started)."""
    import os
    import signal
    import threading
    sw = load_tool("sweep")
    slow = "import time; time.sleep(30)"
    jobs = [sw.Job(2, [sys.executable, "-c", slow], tmp_path / "a", "gdot 2"),
            sw.Job(1, [sys.executable, "-c", slow], tmp_path / "b", "gdot 1")]
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    try:
        timer.start()
        aborted, interrupted = sw.run_jobs(jobs, 1, status_seconds=10, log=lambda *a: None, poll_seconds=0.05)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert interrupted and aborted == [jobs[1]] and jobs[1].proc is None
    assert jobs[0].stopped and jobs[0].proc.poll() is not None
    assert signal.getsignal(signal.SIGINT) is previous


def test_a_run_that_ran_away_fails_as_unresolved(tmp_path, asw):
    """A stress that grows without bound has so much block scatter that 3 SE + 2 % would admit it:
    a check whose 3 SE exceed 10 % of theory fails as unresolved."""
    runaway = lambda t: (1.0 * np.exp(0.3 * t), 3.0 * np.exp(0.6 * t))  # noqa: E731
    write_run(tmp_path / "gdot_1", 1.0, A_of_t=runaway)
    res = asw.analyse(tmp_path, figures=False)
    (r,) = res["runs"]
    assert r["verdict"] == "FAIL"
    assert r["acceptance"]["eta_p"]["passed"] is False
    assert r["acceptance"]["eta_p"]["why"].startswith("unresolved")
    # without the resolution rule the bound would have admitted it
    c = r["acceptance"]["eta_p"]
    assert abs(c["deviation"]) <= 3 * c["se_rel"] + c["tol"]


def _paper_case(sets):
    return pconfig.load_discretised(None, sets, "smooth")


def test_lattice_stability_reproduces_the_measured_growth_and_the_cure():
    """python -m parsph stability at gdot = 10, the paper's parameters: with the Lucy kernel and no
    conformation diffusion its largest mode grows at 1.42/lambda_H (full run, peculiar kinetic energy
    e^2.82: amplitude 1.41); with the smooth preset (Wendland C2, D_c = 1e-3) the modes that grow
    without it decay. T = 12 for the rate (T = 6 still holds the transient: 1.80), 6 for the signs;
    the coarser RK4 step of courant 1.2 (within 1 % of a converged step for this mode) for speed."""
    ls = load_tool("stability")
    q = 2 * np.pi * np.array([[0.25, 0.375], [0.125, 0.75]])
    lucy = ls.LatticeModel(_paper_case(["sph.kernel=lucy", "polymer.conformation_diffusivity=0"]), 10.0)
    rates = ls.growth_rates(lucy, q[:1], 12.0, ls.stable_dt(lucy, 1.2))
    assert rates[0] == pytest.approx(1.41, rel=0.05)
    smooth = ls.LatticeModel(_paper_case([]), 10.0)
    assert smooth.kernel_id == 1 and smooth.D_c > 0
    rates = ls.growth_rates(smooth, q, 6.0, ls.stable_dt(smooth, 1.2))
    assert np.all(rates < 0.1), rates
    # without the diffusion the Wendland lattice's polymer mode grows (full run: e^3.5 in energy)
    no_dc = ls.LatticeModel(_paper_case(["polymer.conformation_diffusivity=0"]), 10.0)
    assert ls.growth_rates(no_dc, q[1:], 6.0, ls.stable_dt(no_dc, 1.2))[0] > 1.0


def test_lattice_stability_command_line(capsys):
    """The command runs end to end (a tiny grid and time) and refuses a model it does not linearise."""
    ls = load_tool("stability")
    assert ls.main(["--rate", "10", "--grid", "2", "--t-end", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "wendland_c2" in out and "largest growth rate:" in out and "note: T = 0.2 is short" in out
    assert ls.main(["--rate", "1", "--line", "4", "--t-end", "0.2", "--set", "sph.background_pressure=41.58"]) == 0
    out = capsys.readouterr().out
    assert "p_b = 41.58" in out and "2 q," in out and "  0.0000   0.5000" in out
    assert ls.main(["--discretisation", "paper", "--grid", "2"]) == 2
    assert "sph.subtract_mean_stress = true" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["paper", "smooth"])
def test_sweep_runs_get_exactly_the_sweeps_discretisation(name, tmp_path):
    """The sweep applies its preset as --set items and its runs take none of their own: a run's
    configuration is the sweep's printed preset, also for --discretisation paper (python -m parsph run
    alone defaults to smooth)."""
    sw = load_tool("sweep")
    args = sw.build_parser().parse_args(["--rates", "1", "--discretisation", name, "--out", str(tmp_path)])
    jobs, _, _ = sw.plan(args)
    cmd = jobs[0].cmd
    assert cmd[cmd.index("--discretisation") + 1] == "paper"
    sets = [cmd[k + 1] for k, c in enumerate(cmd) if c == "--set"]
    cfg = pconfig.load_discretised(None, sets, "paper")  # what the run loads
    expected = "summation" if name == "smooth" else "continuity"
    assert cfg["sph"]["density"] == expected
    assert cfg["polymer"]["representation"] == ("conformation" if name == "smooth" else "samples")


def test_startup_smooth_discretisation_passes_the_preset_under_the_user_keys(tmp_path):
    """startup --discretisation smooth: every replica gets the smooth preset's keys (here with samples: the
    control-variate stress), the user's --set items after them; paper (the default) adds none."""
    def commands(*extra):
        p = subprocess.run([sys.executable, "-m", "parsph", "startup", "--replicas", "4", "--rate", "5",
                            "--out", str(tmp_path / "su"), "--dry-run", *extra], capture_output=True, text=True,
                           cwd=tmp_path, timeout=60)
        assert p.returncode == 0, p.stderr
        return [s for s in p.stdout.splitlines() if " -m parsph run " in s]
    cmds = commands("--discretisation", "smooth", "--set", "polymer.representation=samples")
    assert len(cmds) == 4
    for item in ("sph.kernel=wendland_c2", "sph.subtract_mean_stress=true", "polymer.stress_estimator=control_variate",
                 "run.t_end=5.0"):
        assert all(item in c for c in cmds), item
    assert all("kernel" not in c for c in commands())


def test_startup_verdict_of_a_deterministic_estimator():
    # replicas that agree to round-off have no chi^2: the verdict is the largest relative deviation
    import numpy as np
    from parsph.experiments import startup
    t = np.linspace(0.0, 5.0, 251)
    theory = 1.0 - np.exp(-t)
    close = startup.deterministic_stats(t, theory * (1 + 0.005), theory)
    assert close["passed"] and abs(close["deviation"] - 0.005) < 1e-12
    far = startup.deterministic_stats(t, theory + 0.02, theory)
    assert not far["passed"] and abs(far["deviation"] - 0.02 / np.max(theory)) < 1e-12
