"""From a loaded configuration to the numbers the solver uses: resolve(cfg) -> Derived.

One small resolver per concern, called in the order in which their checks are reported: the box,
the particles (config/lattice.py), the solvent and polymer constants (config/units.py), the
viscosity, the polymer model, the energy equation, the time step (config/timestep.py) and the
run length and output cadence. Each raises ConfigError saying what to change.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import ConfigError
from ..models.constitutive import LAWS, law_of
from ..models.number import check_number
from ..models.polymer import check_polymer
from ..models.solvent import check_solvent
from ..models.springs import spring_of
from . import units
from .lattice import _check_particles, _fmt, _neighbours, _short, inside_cylinders, lattice_positions, lattice_shape
from .schema import MAX_OUTPUTS, MAX_PARTICLES, MAX_STEPS, SCHEMA
from .timestep import automatic_limits, describe_limits, refused_limits


@dataclasses.dataclass(frozen=True)
class Derived:
    """Resolved numbers the solver uses (reduced units)."""
    dim: int
    lengths: tuple
    volume: float
    n_particles: int
    lattice: tuple
    spacing: tuple
    mass: float
    rho0: float
    cutoff: float
    skin: float
    neighbours: float
    eta: float
    bulk_viscosity: float
    visc_a: float
    visc_ab: float
    c_s: float
    C1: float
    C2: float
    C3: float
    pressure_offset: float
    background_pressure: float  # sph.background_pressure: kept after the mean stress is taken out
    C4: float
    C5: float
    eta_p: float
    psi_1: float
    Q2_eq: float
    shear_rate: float
    dumbbells_per_particle: int
    conformation: bool
    control_variate: bool  # samples with the control-variate stress (polymer.stress_estimator)
    closed_moment: bool    # the particles carry a conformation tensor conf (conformation or control_variate)
    shared_noise: bool     # polymer.sample_noise = 'shared': deviates keyed without the particle id
    conformation_diffusivity: float
    spring_id: int
    constitutive_id: int
    constitutive_parameter: float
    conformation_equilibrium: float
    fene_b: float
    Q0sq: float
    non_isothermal: bool
    ideal_pressure: bool
    c_v: float
    conductivity: float
    initial_temperature: float
    diffusion: bool
    diffusivity: float
    particle_number_density: bool
    max_shear_rate: float
    walls: str        # walls.kind ('none' or 'channel')
    wall_layers: int  # solid lattice rows per wall (0 without walls)
    cylinders: tuple  # ((x, y, radius), ...) of walls.cylinders
    lattice_sites: int  # sph.n_particles: the lattice's sites, of which n_particles are fluid (the rest solid)
    dt: float
    dt_limit: float
    dt_limits: str  # the names of the limits of config/timestep.py that apply (finite), comma-separated
    n_steps: int
    timeseries_every: int
    si: dict

    def as_dict(self):
        return dataclasses.asdict(self)


def resolve(cfg: dict) -> Derived:
    """Validate cfg and derive the reduced constants; raises ConfigError saying what to change."""
    try:
        return _resolve(cfg)
    except (OverflowError, ZeroDivisionError) as e:
        # the checks below name the inputs of every such case found; this catches any they miss
        raise ConfigError(f"the configuration leads to a number out of the floating-point range ({e}): check "
                          "its values for one off by many orders of magnitude") from None


def _resolve(cfg: dict) -> Derived:
    box = _box(cfg)
    particles = _particles(cfg, box["lengths"], box["volume"], box["dim"])
    units.check_input_units(cfg)
    eta, c_s, C2, C4, si, src = units.solvent_and_polymer_constants(cfg)
    viscosity = _viscosity(cfg, box["dim"], eta, units.bulk_viscosity(cfg, si), src)
    C3 = units.in_range("C3 = C4 C2^2", lambda: C4 * C2 ** 2, ", ".join(dict.fromkeys(
        f"{src['C2']}, {src['C4']}".split(", "))), positive=False)
    C5 = units.in_range("C5 = c_s^2", lambda: c_s ** 2, src["c_s"])
    protocol = shear_protocol(cfg)
    polymer = _polymer(cfg, particles["n_particles"], C2, box["dim"])
    energy = _energy(cfg, si)
    walls = _walls(cfg, particles, protocol, box)
    particles["n_particles"] = walls.pop("fluid_particles")
    step = _time_step(cfg, box, particles["cutoff"], c_s, C5, viscosity, polymer, energy, protocol.max_shear_rate())
    run = _run_length(cfg, step)
    d = box["dim"]
    return Derived(**box, **particles, mass=1.0 * box["volume"] / walls["lattice_sites"], rho0=1.0, eta=eta,
                   **viscosity, c_s=c_s, C1=5.0 * eta / 3.0, C2=C2, C3=C3,
                   pressure_offset=cfg["fluid"]["pressure_offset"],
                   background_pressure=cfg["sph"]["background_pressure"], C4=C4, C5=C5, eta_p=C3, psi_1=2.0 * C3,
                   Q2_eq=d * C2 ** 2, shear_rate=protocol.shear_rate, **polymer, **energy,
                   max_shear_rate=protocol.max_shear_rate(), **walls, dt=step["dt"], dt_limit=step["dt_limit"],
                   dt_limits=",".join(k for k, v in step["automatic"].items() if math.isfinite(v)), **run, si=si)


def _box(cfg):
    dim = cfg["box"]["dim"]
    lengths = tuple(cfg["box"]["lengths"]) or (1.0,) * dim
    if len(lengths) != dim:
        raise ConfigError(f"box.lengths has {len(lengths)} entries but box.dim = {dim}: give {dim} lengths")
    if any(L <= 0 for L in lengths):
        raise ConfigError(f"box.lengths = {list(lengths)}: lengths must be positive")
    volume = math.prod(lengths)
    if not 0.0 < volume < math.inf:
        raise ConfigError(f"box.lengths = {list(lengths)}: the volume {volume:g} is out of the floating-point range")
    return {"dim": dim, "lengths": lengths, "volume": volume}


def _particles(cfg, lengths, volume, dim):
    sph = cfg["sph"]
    rc, skin = sph["cutoff"], sph["skin"]
    if rc <= 0:
        raise ConfigError(f"sph.cutoff = {rc}: must be positive")
    if skin < 0:
        raise ConfigError(f"sph.skin = {skin}: must be >= 0")
    if not 0.0 <= sph["shifting"] <= 0.05:
        raise ConfigError(f"sph.shifting = {sph['shifting']}: use 0 (off) or a small coefficient up to 0.05 "
                          "(0.003 was tested)")
    if sph["background_pressure"] < 0:
        raise ConfigError(f"sph.background_pressure = {sph['background_pressure']}: must be >= 0 (a negative one "
                          "pulls particles together: the tensile instability)")
    if sph["background_pressure"] > 0 and not sph["subtract_mean_stress"]:
        raise ConfigError(f"sph.background_pressure = {sph['background_pressure']} is the pressure kept when the "
                          "mean stress is taken out: set sph.subtract_mean_stress = true, or leave it at 0 and "
                          "set the pressure by fluid.pressure_offset (P = c_s^2 rho - pressure_offset)")
    if sph["background_pressure"] > 0 and cfg["body_force"]["kind"] != "none":
        raise ConfigError(f"sph.background_pressure = {sph['background_pressure']} with body_force.kind = "
                          f"{cfg['body_force']['kind']!r}: a background pressure pins a slowly driven particle "
                          "arrangement (measured: the sinusoidal body-force start-up at g = 0.05 stays at rest with "
                          "0.1 c_s^2 rho0); it is for Lees-Edwards shear: set it to 0")
    if sph["cfl"] <= 0:
        raise ConfigError(f"sph.cfl = {sph['cfl']}: the Courant number must be positive (e.g. 0.25)")
    n = sph["n_particles"]
    # cutoff and skin against the box, the particle count, its lattice and the neighbours, suggesting
    # values that pass all of these
    _check_particles(n, lengths, rc, skin, sph["min_neighbours"])
    shape = lattice_shape(n, lengths)
    return {"n_particles": n, "lattice": shape, "spacing": tuple(L / k for L, k in zip(lengths, shape)),
            "cutoff": rc, "skin": skin, "neighbours": _neighbours(n, volume, rc, dim)}


def _viscosity(cfg, dim, eta, zeta_b, src):
    """Friction coefficients a and a b of Eq. 56 (exact in D dimensions, or the paper's 5 eta/3)."""
    fl = cfg["fluid"]
    if zeta_b < 0:
        raise ConfigError(f"fluid.bulk_viscosity = {fl['bulk_viscosity']}: must be >= 0")
    if fl["viscous_coefficients"] == "dimension":
        visc_a = (dim + 2) * eta / dim - zeta_b
        visc_ab = (dim + 2) * (zeta_b + (dim - 2) * eta / dim)
        if visc_a < 0:
            raise ConfigError(f"fluid.bulk_viscosity too large: the friction coefficient a = (D+2) eta/D - zeta_b "
                              f"= {visc_a:.3g} < 0")
    else:
        visc_a = 5.0 * eta / 3.0
        visc_ab = 5.0 * eta / 3.0
    # a huge viscosity would give dt_viscous = 0
    units.in_range("the friction a + a b", lambda: visc_a + visc_ab, f"{src['eta']}, fluid.bulk_viscosity",
                   positive=False)
    return {"bulk_viscosity": zeta_b, "visc_a": visc_a, "visc_ab": visc_ab}


def _walls(cfg, particles, protocol, box):
    """walls.*: the channel's solid rows per wall, the cylinders and the fluid's particle count, and the
    models that do not (yet) work next to a solid refused."""
    w = cfg["walls"]
    sites = particles["n_particles"]
    cylinders = _cylinders(w["cylinders"], particles, box, w["kind"])
    fluid = sites - int(np.count_nonzero(inside_cylinders(lattice_positions(particles["lattice"], box["lengths"]),
                                                          cylinders, box["lengths"]))) if cylinders else sites
    plain = {"fluid_particles": fluid, "lattice_sites": sites, "cylinders": cylinders}
    if w["kind"] == "none":
        moving = [k for k in ("velocity_bottom", "velocity_top") if w[k] != 0.0]
        if moving:
            raise ConfigError(f"walls.{moving[0]} = {w[moving[0]]}: a wall velocity needs walls.kind = 'channel'")
        if not cylinders:
            return {"walls": "none", "wall_layers": 0, **plain}
    if w["layers"] < 0:
        raise ConfigError(f"walls.layers = {w['layers']}: give a positive number of solid rows, or 0 (automatic)")
    what = "walls.kind = 'channel'" if w["kind"] == "channel" else "walls.cylinders"
    if protocol.kind != "steady" or protocol.max_shear_rate() != 0.0:
        raise ConfigError(f"{what} and Lees-Edwards shear are exclusive (walls and the sheared images both set the "
                          "y boundary; solid bodies are not sheared): set lees_edwards.shear_rate = 0 and "
                          "lees_edwards.protocol = 'steady', and drive the flow by the walls (walls.velocity_bottom, "
                          "walls.velocity_top) or a body force")
    po, en, sph = cfg["polymer"], cfg["energy"], cfg["sph"]
    refused = {"sph.subtract_mean_stress = true": (sph["subtract_mean_stress"],
                                                   "a uniform stress is not force-free next to a wall"),
               "energy.pressure = 'ideal'": (en["model"] != "isothermal" and en["pressure"] == "ideal",
                                             "the solid particles' density is extrapolated for P = c_s^2 rho; use "
                                             "energy.pressure = 'isothermal'"),
               "polymer.diffusion = true": (po["diffusion"], "no wall flux condition for the dumbbell number yet"),
               "sph.kernel = 'lucy'": (sph["kernel"] == "lucy",
                                       "its pairing instability grows at the wall and fluid particles cross it within "
                                       "a few hundred steps, measured; use sph.kernel = 'wendland_c2', or "
                                       "--discretisation smooth, the one validated next to walls"),
               "polymer.stress_estimator = 'control_variate'": (
                   po["representation"] == "samples" and po["stress_estimator"] == "control_variate",
                   "its regression over the box assumes a homogeneous flow")}
    for what, (bad, why) in refused.items():
        if bad:
            raise ConfigError(f"{what} does not work with walls ({why})")
    _wall_temperature(w, en, len(cylinders))
    dy = particles["spacing"][1]
    if w["kind"] != "channel":
        return {"walls": w["kind"], "wall_layers": 0, **plain}
    layers = w["layers"] or int(math.ceil(particles["cutoff"] / dy - 1e-9))
    if layers * dy < particles["cutoff"] * (1.0 - 1e-9):
        raise ConfigError(f"walls.layers = {layers}: {layers} rows of spacing {dy:.4g} do not fill the kernel "
                          f"support rc = {particles['cutoff']:.4g} next to the wall: use 0 (automatic) or at least "
                          f"{int(math.ceil(particles['cutoff'] / dy - 1e-9))}")
    return {"walls": w["kind"], "wall_layers": layers, **plain}


def _wall_temperature(w, en, n_cylinders):
    """walls.temperature: [] (adiabatic bodies), or one positive temperature per body with the energy equation."""
    values = w["temperature"]
    if not values:
        return
    if en["model"] == "isothermal":
        raise ConfigError(f"walls.temperature = {values}: wall temperatures need energy.model = 'non_isothermal'")
    bodies = (["bottom", "top"] if w["kind"] == "channel" else []) + [f"cylinder {k}" for k in range(n_cylinders)]
    if len(values) != len(bodies):
        raise ConfigError(f"walls.temperature = {values}: give one temperature per body ({', '.join(bodies)}: "
                          f"{len(bodies)} values), or [] for adiabatic bodies")
    bad = [v for v in values if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0)]
    if bad:
        raise ConfigError(f"walls.temperature = {values}: temperatures are positive numbers [T0] ({bad[0]!r} is not)")


def _cylinders(values, particles, box, kind):
    """walls.cylinders as ((x, y, R), ...), checked: triples, radius >= 4 spacings, inside the box (clear of
    the channel's walls by rc), apart from each other by rc."""
    if len(values) % 3:
        raise ConfigError(f"walls.cylinders = {values}: give (x, y, radius) triples, {len(values)} numbers is not "
                          "a multiple of 3")
    out = tuple(tuple(float(v) for v in values[k:k + 3]) for k in range(0, len(values), 3))
    rc, Lx, Ly = particles["cutoff"], box["lengths"][0], box["lengths"][1]
    spacing = max(particles["spacing"])
    for k, (x, y, R) in enumerate(out):
        where = f"walls.cylinders: cylinder {k} (x = {x:g}, y = {y:g}, R = {R:g})"
        if R < 4 * spacing:
            raise ConfigError(f"{where}: the radius is below 4 lattice spacings ({4 * spacing:.4g} L0): too coarse to "
                              "be a circle; raise R or sph.n_particles")
        if not (0.0 <= x < Lx and 0.0 <= y < Ly):
            raise ConfigError(f"{where}: the centre lies outside the box [0, {Lx:g}) x [0, {Ly:g})")
        clear = rc if kind == "channel" else 0.0
        if y - R < clear or y + R > Ly - clear or 2 * R > Lx - rc:
            raise ConfigError(f"{where}: it must lie inside the box" + (" and clear of the walls by rc" if clear else "")
                              + f" (y - R >= {clear:.4g}, y + R <= {Ly - clear:.4g}, 2R <= Lx - rc)")
        for j in range(k):
            xj, yj, Rj = out[j]
            dx = (x - xj) - round((x - xj) / Lx) * Lx
            if math.hypot(dx, y - yj) < R + Rj + rc:
                raise ConfigError(f"{where} and cylinder {j}: they overlap or are closer than rc; move them apart")
    return out


def _polymer(cfg, n, C2, dim):
    """Dumbbells: samples or conformation tensor, spring law, conformation and number diffusion."""
    po, en, sph = cfg["polymer"], cfg["energy"], cfg["sph"]
    check_polymer(cfg, n, MAX_PARTICLES)
    spring, law = spring_of(cfg), law_of(cfg)
    K = po["dumbbells_per_particle"]
    conformation = po["representation"] == "conformation"
    conf_diffusivity = po["conformation_diffusivity"]
    if sph["subtract_mean_stress"] and (en["model"] != "isothermal" or po["diffusion"]):
        raise ConfigError("sph.subtract_mean_stress = true is implemented for the isothermal model without "
                          "diffusion (the energy equation needs the work of the whole stress): set it to false, "
                          "or energy.model = 'isothermal' and polymer.diffusion = false")
    check_number(cfg)
    diffusivity = (po["diffusivity"] if po["diffusivity"] > 0 else 0.25 * C2 ** 2) if po["diffusion"] else 0.0
    control_variate = not conformation and po["stress_estimator"] == "control_variate"
    # the control variate's conformation tensor follows the spring's closed law and starts at the samples'
    # own equilibrium second moment (E[S S] of shadows that start as copies of the samples)
    moment_law = LAWS[spring.control_law] if control_variate else law
    equilibrium = (spring.equilibrium_second_moment(cfg, C2, dim) if control_variate
                   else law.equilibrium(cfg, C2, dim))
    return {"dumbbells_per_particle": K, "conformation": conformation, "control_variate": control_variate,
            "closed_moment": conformation or control_variate, "shared_noise": po["sample_noise"] == "shared",
            "conformation_diffusivity": conf_diffusivity,
            "spring_id": spring.spring_id, "constitutive_id": moment_law.law_id,
            "constitutive_parameter": moment_law.parameter(cfg, C2), "conformation_equilibrium": equilibrium,
            "fene_b": po["fene_b"],
            "Q0sq": spring.max_extension2(cfg, C2),
            "diffusion": po["diffusion"], "diffusivity": diffusivity}


def _energy(cfg, si):
    """The energy equation (non-isothermal model) and its solvent pressure law."""
    en = cfg["energy"]
    non_iso = en["model"] == "non_isothermal"
    c_v, kappa = units.energy_constants(cfg, si, strict=non_iso)
    check_solvent(cfg, c_v, kappa)
    ideal = non_iso and en["pressure"] == "ideal"
    return {"non_isothermal": non_iso, "ideal_pressure": ideal, "c_v": c_v, "conductivity": kappa if non_iso else 0.0,
            "initial_temperature": en["initial_temperature"] if non_iso else 1.0,
            "particle_number_density": non_iso or cfg["polymer"]["diffusion"]}


def _time_step(cfg, box, rc, c_s, C5, viscosity, polymer, energy, max_rate):
    """dt (given or automatic) checked against the table of config/timestep.py."""
    run, sph, en = cfg["run"], cfg["sph"], cfg["energy"]
    ideal = energy["ideal_pressure"]
    # adiabatic sound speed of the ideal solvent: c^2 = (1 + R/c_v) R T, R T0 = c_s^2
    c_sound = c_s * math.sqrt((1.0 + C5 / energy["c_v"]) * max(1.0, en["initial_temperature"])) if ideal else c_s
    automatic = automatic_limits(rc, c_sound, max_rate * box["lengths"][1] / 2.0, sph["cfl"],
                                 viscosity["visc_a"] + viscosity["visc_ab"], energy["c_v"], energy["conductivity"],
                                 polymer["diffusivity"], polymer["conformation_diffusivity"],
                                 acoustic_factor=0.6 if ideal and sph["density"] == "summation" else 1.0)
    refused = refused_limits(automatic)
    dt_limit = min(refused.values())
    dt = run["dt"] if run["dt"] > 0 else min(automatic.values())
    if run["dt"] < 0:
        raise ConfigError(f"run.dt = {run['dt']}: must be positive (or 0 for automatic)")
    if dt > dt_limit:
        raise ConfigError(f"run.dt = {dt:.4g} exceeds the stability limit {dt_limit:.4g} "
                          f"({describe_limits(refused)}; docs/configuration.md, time step): "
                          f"use run.dt <= {dt_limit:.4g} or run.dt = 0 for automatic")
    spring_of(cfg).check_time_step(dt, max_rate)
    return {"dt": dt, "dt_limit": dt_limit, "automatic": automatic}


def _run_length(cfg, step):
    """n_steps and the output cadence, bounded so that the run's lists of output steps stay small."""
    run = cfg["run"]
    dt = step["dt"]
    if run["t_end"] <= 0:
        raise ConfigError(f"run.t_end = {run['t_end']}: must be positive")
    t_end = run["t_end"]
    steps = t_end / dt if dt > 0 else math.inf
    if not steps <= MAX_STEPS:
        limits = step["automatic"]
        longest = _short(MAX_STEPS * dt, False, lambda t: t / dt <= MAX_STEPS)
        fixes = [f"run.t_end <= {_fmt(longest)}"] if longest else []
        if run["dt"] > 0:
            which = "run.dt"
        else:
            which = f"the automatic dt (its {min(limits, key=limits.get)} limit)"
            fixes.append("check the inputs that make dt this small")
        raise ConfigError(f"run.t_end = {t_end:g} is {steps:.3g} steps of {which} = {dt:.4g}: at most {MAX_STEPS} "
                          f"steps (checkpoint files carry a 12-digit step); use {', or '.join(fixes)}")
    n_steps = int(round(steps))
    ts_every = _output_cadence(cfg, dt, t_end, n_steps)
    return {"n_steps": n_steps, "timeseries_every": ts_every}


def _output_cadence(cfg, dt, t_end, n_steps):
    """The time-series interval in steps, after checking every output key."""
    run, out = cfg["run"], cfg["output"]
    for key in ("timeseries_every", "snapshot_every", "steady_after", "flush_seconds"):
        if out[key] < 0:
            raise ConfigError(f"output.{key} = {out[key]}: must be >= 0 [{SCHEMA['output'][key].units}]")
    if run["progress_seconds"] < 0:
        raise ConfigError(f"run.progress_seconds = {run['progress_seconds']}: must be >= 0 (0 = quiet)")
    times = [("output.timeseries_every", out["timeseries_every"]), ("output.snapshot_every", out["snapshot_every"])]
    for key, t in times + [("output.snapshot_times", t) for t in out["snapshot_times"]]:
        if t < 0:
            raise ConfigError(f"{key} = {out['snapshot_times']}: snapshot times must be >= 0 [lambda_H]")
        if not t / dt <= MAX_STEPS:  # its step number would not fit a run (or, beyond, not even a float)
            raise ConfigError(f"{key}: {t:g} is {t / dt:.3g} steps of dt = {dt:.4g}, beyond the longest run "
                              f"({MAX_STEPS} steps): use at most run.t_end = {t_end:g}")
    ts_every = max(1, int(round(out["timeseries_every"] / dt)))
    # the run lists every output step, and keeps every time-series row, in memory: bound their number
    snap_every = int(round(out["snapshot_every"] / dt))  # as the runner counts them (0 = none)
    ckpt_every = out["checkpoint_every_steps"]
    for key, every, what in (("output.timeseries_every", ts_every, "time-series rows"),
                             ("output.snapshot_every", snap_every, "snapshots"),
                             ("output.checkpoint_every_steps", ckpt_every, "checkpoints")):
        if every > 0 and n_steps // every > MAX_OUTPUTS:
            least = -(-n_steps // MAX_OUTPUTS)  # in steps
            if key != "output.checkpoint_every_steps":  # a time that rounds to at least `least` steps
                least = _short(least * dt, True, lambda v: round(v / dt) >= least)
            raise ConfigError(f"{key} = {out[key.split('.')[1]]:g} gives {n_steps // every:.3g} {what} in "
                              f"run.t_end = {t_end:g}: at most {MAX_OUTPUTS:.0e} (the run lists them in memory); "
                              f"use {key} >= {_fmt(least)}")
    if out["block_time"] <= 0:
        raise ConfigError(f"output.block_time = {out['block_time']}: must be positive")
    # the summary makes an array of the block edges over the rows' span (their range plus one interval):
    # a tiny block_time would exhaust memory at the end of the run
    span = t_end + min(ts_every * dt, t_end)
    if span / out["block_time"] > MAX_OUTPUTS:
        least = _short(span / MAX_OUTPUTS, True, lambda v: span / v <= MAX_OUTPUTS)
        raise ConfigError(f"output.block_time = {out['block_time']:g} gives up to {span / out['block_time']:.3g} "
                          f"blocks in run.t_end = {t_end:g}: at most {MAX_OUTPUTS:.0e}; use output.block_time >= "
                          f"{_fmt(least)}")
    if out["checkpoint_every_steps"] < 0 or out["checkpoint_wall_hours"] < 0 or run["max_wall_hours"] < 0:
        raise ConfigError("output.checkpoint_every_steps, output.checkpoint_wall_hours and run.max_wall_hours "
                          "must be >= 0 (0 = off)")
    if out["checkpoint_keep"] < 1:
        raise ConfigError(f"output.checkpoint_keep = {out['checkpoint_keep']}: keep at least 1 checkpoint")
    return ts_every


def shear_protocol(cfg: dict):
    """The imposed shear history of cfg['lees_edwards'] (protocols.ShearProtocol); ConfigError if invalid."""
    from ..protocols import ShearProtocol
    le = cfg["lees_edwards"]
    try:
        # oscillatory and step strain are set by strain_amplitude (and frequency/time); shear_rate is unused
        rate = 0.0 if le["protocol"] in ("oscillatory", "step") else le["shear_rate"]
        return ShearProtocol(le["protocol"], rate, stop_time=le["stop_time"],
                             strain_amplitude=le["strain_amplitude"], angular_frequency=le["angular_frequency"],
                             step_time=le["step_time"])
    except ValueError as e:
        raise ConfigError(f"lees_edwards: {e}") from None
