"""The model objects: what each declares matches what the run does with it."""
import pytest

from parsph import config
from parsph.models import Models
from parsph.models.springs import SPRINGS
from parsph.state import OPTIONAL_FIELDS

SMALL = ["sph.n_particles=900", "sph.cutoff=0.14", "run.t_end=0.1"]
CASES = {
    "paper": [],
    "conformation": ["polymer.representation=conformation"],
    "conformation_diffusion": ["polymer.representation=conformation", "polymer.conformation_diffusivity=1e-3"],
    "fene_k3": ["polymer.spring=fene", "polymer.dumbbells_per_particle=3"],
    "energy": ["energy.model=non_isothermal"],
    "energy_conduction": ["energy.model=non_isothermal", "fluid.input_units=reduced", "energy.conductivity_reduced=0.5"],
    "diffusion": ["polymer.diffusion=true"],
    "full": ["energy.model=non_isothermal", "polymer.diffusion=true", "polymer.diffusion_spring_term=true",
             "polymer.dumbbells_per_particle=8"],
    "body_force": ["body_force.kind=sinusoidal", "body_force.magnitude=0.05"],
}


def _models(extra):
    cfg = config.load(None, SMALL + extra)
    d = config.resolve(cfg)
    return cfg, d, Models(d, cfg)


@pytest.mark.parametrize("case", sorted(CASES))
def test_declared_time_step_limits_are_the_ones_that_apply(case):
    """The models' dt_limits are exactly the rows of the time-step table that come out finite."""
    cfg, d, models = _models(CASES[case])
    assert set(models.dt_limits) == set(d.dt_limits.split(","))


@pytest.mark.parametrize("case", sorted(CASES))
def test_declared_fields_are_the_optional_fields_of_the_model(case):
    cfg, d, models = _models(CASES[case])
    expected = set()
    if d.non_isothermal:
        expected |= {"E", "E_pred", "dEdt"}
    if d.diffusion:
        expected |= {"Nd", "Nd_pred", "dNddt"}
    if d.conformation:
        expected |= {"conf"}
    assert set(models.fields) == expected and expected <= set(OPTIONAL_FIELDS)
    assert models.aux_width == d.dim ** 2 + (3 if d.non_isothermal or d.diffusion else 0)
    assert len(models.forcing) == (cfg["body_force"]["kind"] != "none")


def test_spring_choices_come_from_the_spring_models():
    assert config.SCHEMA["polymer"]["spring"].choices == tuple(SPRINGS)
    assert sorted(s.spring_id for s in SPRINGS.values()) == list(range(len(SPRINGS)))
