"""Configuration: defaults, derived constants, and errors that say what to change (docs/configuration.md#configuration-reference)."""
import tomllib

import pytest

from parsph import config
from parsph.errors import ConfigError


def test_paper_constants_from_si_inputs():
    d = config.resolve(config.load())
    # docs/physics.md#constants: C2^2 = 2.1974e-5, C3 = 4.142e-3, C4 = 188.50, C5 = 1386, c_s = 37.23, eta* = 0.01
    assert d.C2 ** 2 == pytest.approx(2.1974e-5, rel=2e-4)
    assert d.C3 == pytest.approx(4.142e-3, rel=2e-4)
    assert d.C4 == pytest.approx(188.50, rel=2e-4)
    assert d.C5 == pytest.approx(1386.0, rel=1e-6)
    assert d.c_s == pytest.approx(37.23, rel=1e-3)
    assert d.eta == pytest.approx(0.01, rel=1e-12)
    assert d.Q2_eq == pytest.approx(4.395e-5, rel=1e-3)
    assert 45 < d.neighbours < 55
    # 2D dimension-correct friction: a = 2 eta, b = 0 (docs/physics.md#friction-in-d-dimensions)
    assert d.visc_a == pytest.approx(0.02) and d.visc_ab == 0.0


def test_reduced_inputs_match_si():
    si = config.resolve(config.load())
    red = config.resolve(config.load(assignments=[
        "fluid.input_units=reduced", f"fluid.eta={si.eta}", f"fluid.c_s={si.c_s}",
        f"polymer.C2={si.C2}", f"polymer.C4={si.C4}"]))
    assert red.C3 == pytest.approx(si.C3, rel=1e-10)
    assert red.dt == pytest.approx(si.dt, rel=1e-12)


def test_viscous_coefficients_3d_and_paper():
    d3 = config.resolve(config.load(assignments=["box.dim=3", "box.lengths=[1,1,1]", "sph.n_particles=27000",
                                                 "sph.cutoff=0.08"]))
    assert d3.visc_a == pytest.approx(5 * d3.eta / 3) and d3.visc_ab == pytest.approx(5 * d3.eta / 3)
    dp = config.resolve(config.load(assignments=["fluid.viscous_coefficients=paper"]))
    assert dp.visc_a == pytest.approx(5 * dp.eta / 3) and dp.visc_ab == pytest.approx(5 * dp.eta / 3)


@pytest.mark.parametrize("assign,needle", [
    (["sph.cutof=0.1"], "did you mean 'sph.cutoff'"),
    (["lees_edwards.shear=1"], "did you mean 'lees_edwards.shear_rate'"),
    (["run.shear_rate=1"], "did you mean 'lees_edwards.shear_rate'"),
    (["sph.cutoff=0.6"], "half the smallest box length"),
    (["fluid.eta_s=-1e-3"], "fluid.eta_s"),
    (["fluid.input_units=reduced", "fluid.eta=-0.1"], "viscosity must be >= 0"),
    (["run.dt=0.01"], "exceeds the stability limit"),
    (["sph.cutoff=0.04"], "neighbours per particle"),
    (["sph.n_particles=2501"], "does not fill"),
    (["box.dim=3", "box.lengths=[1, 2]"], "entries but box.dim"),
    (["box.dim=3"], "use n_particles = 2744"),
    (["box.dim=4"], "must be one of"),
    (["fluid.eta=0.5"], "input_units = 'reduced'"),
    (["sph.density=sum"], "must be one of"),
    (["run.t_end=abc"], "expected a number"),
    (["nosuch.key=1"], "unknown section"),
])
def test_bad_input_is_refused_with_a_hint(assign, needle):
    with pytest.raises(ConfigError) as e:
        config.load(assignments=assign)
    assert needle in str(e.value)


def test_defaults_text_is_valid_toml_and_round_trips():
    text = config.to_toml(config.defaults(), comments=True)
    data = tomllib.loads(text)
    assert config.merge(config.defaults(), data) == config.defaults()


def test_file_and_set_precedence(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[run]\nt_end = 3.0\n[lees_edwards]\nshear_rate = 2.0\n")
    cfg = config.load(p, ["lees_edwards.shear_rate=0.5"])
    assert cfg["run"]["t_end"] == 3.0 and cfg["lees_edwards"]["shear_rate"] == 0.5
    p.write_text("[run]\nt_ned = 3.0\n")
    with pytest.raises(ConfigError, match="run.t_end"):
        config.load(p)


@pytest.mark.parametrize("sets, expect", [
    (["polymer.dumbbells_per_particle=0"], "dumbbells_per_particle = 0: use at least 1"),
    (["polymer.spring=fene", "polymer.fene_b=-1"], "fene_b = -1.0: the FENE extensibility b must be positive"),
    (["polymer.spring=fenne"], "must be one of 'hookean', 'fene'"),
    (["polymer.diffusion=true", "polymer.diffusivity=-0.1"], "diffusivity = -0.1: must be >= 0"),
    (["energy.model=non_isothermal", "energy.initial_temperature=0"], "initial_temperature = 0.0: must be positive"),
    (["energy.model=non_isothermal", "fluid.pressure_offset=10"], "set the offset to 0, or use energy.pressure"),
    (["energy.c_v_reduced=5"], "set fluid.input_units = 'reduced'"),
    (["lees_edwards.protocol=oscillatory", "lees_edwards.strain_amplitude=0.1"], "angular_frequency"),
    (["lees_edwards.protocol=cessation", "lees_edwards.stop_time=-1"], "stop_time"),
    (["polymer.spring=fene", "lees_edwards.shear_rate=10", "run.dt=0.02", "sph.cfl=10"], "too large for FENE springs"),
    (["body_force.kind=gravity"], "must be one of 'none', 'uniform'"),
])
def test_full_model_inputs_refused_with_what_to_change(sets, expect):
    """Impossible full-model settings (issue 4) are refused before any step, naming the fix."""
    with pytest.raises(ConfigError, match=None) as err:
        config.resolve(config.load(assignments=sets))
    assert expect in str(err.value), str(err.value)


def test_full_model_derived_constants():
    """SI energy inputs convert as documented; the diffusivity defaults to Eq. 54 (C2^2/4); FENE Q0^2 = b C2^2."""
    d = config.resolve(config.load(assignments=["energy.model=non_isothermal", "polymer.diffusion=true",
                                                "polymer.spring=fene", "polymer.fene_b=20"]))
    v0 = 1e-5 / 1e-6
    assert d.c_v == pytest.approx(4180.0 * 300.0 / v0 ** 2, rel=1e-12)
    assert d.conductivity == pytest.approx(0.6 * 300.0 * 1e-6 / (1e3 * 1e-10 * v0 ** 2), rel=1e-12)
    assert d.diffusivity == pytest.approx(0.25 * d.C2 ** 2, rel=1e-12)
    assert d.Q0sq == pytest.approx(20.0 * d.C2 ** 2, rel=1e-12)
    assert d.particle_number_density and d.non_isothermal and d.ideal_pressure


def test_a_viscous_step_unstable_with_wendland_is_refused():
    """run.dt = 0.075 rc^2/(a + a b) diverges with the Wendland C2 kernel (stable at 0.072; measured on a 30^2
    lattice): refused; 0.07 is accepted."""
    sets = ["fluid.input_units=reduced", "fluid.eta=1.0", "fluid.c_s=1.0", "sph.kernel=wendland_c2",
            "box.lengths=[1.0, 1.0]", "sph.n_particles=900", "sph.cutoff=0.134", "run.t_end=1"]
    d = config.resolve(config.load(assignments=sets))
    unit = d.cutoff ** 2 / (d.visc_a + d.visc_ab)
    assert config.resolve(config.load(assignments=sets + [f"run.dt={0.07 * unit}"])).dt == pytest.approx(0.07 * unit)
    with pytest.raises(ConfigError, match="exceeds the stability limit"):
        config.resolve(config.load(assignments=sets + [f"run.dt={0.075 * unit}"]))
