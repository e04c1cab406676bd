"""Configuration: a TOML file with one section per concern.

Every key has a type, a default, units and a one-line description in SCHEMA;
that single table drives validation, `python -m parsph defaults` and the
README reference. Unknown keys are errors naming the closest valid key.

Units. parsph works in the paper's reduced units: time lambda_H, length L0,
density rho0 (so the box mass is rho0 L0^D), velocity v0 = L0/lambda_H,
pressure and stress rho0 v0^2, viscosity rho0 L0 v0. With
fluid.input_units = "si" (default) the physical inputs of Sec. VII B are
converted; with "reduced" the reduced constants are given directly.
"""
from __future__ import annotations

import codecs
import copy
import dataclasses
import difflib
import itertools
import math
import tomllib
from decimal import ROUND_CEILING, ROUND_FLOOR, ROUND_HALF_EVEN, Decimal
from pathlib import Path

from .errors import ConfigError

K_BOLTZMANN = 1.380649e-23  # [J/K]

# Sizes far beyond any real run but below what breaks parsph's arithmetic; input above them is refused
# as a mistake before any work (issue 12), not as a physics limit.
MAX_PARTICLES = 2 ** 53  # particles, and sample dumbbells in all: counts exact in float64; >= 64 bytes
#                          each, i.e. > 500 PB, more memory than any machine has
MAX_STEPS = 10 ** 12 - 1  # checkpoint files are named, and sorted, by a 12-digit step number
MAX_OUTPUTS = 10 ** 9  # time-series rows, snapshots or checkpoints of a run: the run lists their steps,
#                        and keeps every time-series row in memory (~0.5 kB each) for its summary
# integers that become fixed-width machine integers: key -> (lowest, highest, the range as messages say it)
INT_RANGES = {"run.seed": (0, 2 ** 64 - 1, "[0, 2^64 - 1] (the noise is keyed by an unsigned 64-bit seed)")}
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"  # at byte 0, or at 512, 1024, 2048, ... after a user block


@dataclasses.dataclass(frozen=True)
class Param:
    default: object
    kind: type
    units: str
    doc: str
    choices: tuple | None = None


def P(default, kind, units, doc, choices=None):
    return Param(default, kind, units, doc, choices)


SCHEMA: dict[str, dict[str, Param]] = {
    "run": {
        "t_end": P(40.0, float, "lambda_H", "simulated time to reach (paper units); at most 10^12 - 1 steps"),
        "dt": P(0.0, float, "lambda_H", "time step; 0 = automatic (0.25 rc/(c_s + max|v|), see sph.cfl)"),
        "seed": P(20031015, int, "1", "seed of the counter-based noise (keyed by seed, step, particle id); "
                  "an integer in [0, 2^64 - 1]"),
        "progress_seconds": P(15.0, float, "s", "wall-clock interval between progress lines; 0 = quiet"),
        "deterministic": P(False, bool, "-",
                           "sum every particle's pair terms in particle-id order (full lists, gather kernels): "
                           "results bitwise independent of the number of ranks and of restarts onto other rank "
                           "counts, at ~2x the pair cost; false = half lists (same physics, round-off differs)"),
        "max_wall_hours": P(0.0, float, "h", "write a checkpoint and stop with exit code 3 after this wall time "
                            "(for job scripts that resubmit); 0 = no limit"),
    },
    "box": {
        "dim": P(2, int, "1", "space dimension", (2, 3)),
        "lengths": P([], list, "L0", "box edge lengths (x: flow, y: gradient, z: vorticity); [] = the unit box L0^dim"),
    },
    "sph": {
        "n_particles": P(2500, int, "1", "number of fluid particles M (placed on a square/cubic lattice); "
                         "at most 2^53 (~9e15, more than any machine's memory holds)"),
        "kernel": P("lucy", str, "-", "smoothing kernel: 'lucy' (Eq. 58, the paper) or 'wendland_c2' (free of the pairing instability)",
                    ("lucy", "wendland_c2")),
        "cutoff": P(0.08, float, "L0", "kernel cutoff rc (support radius of the kernel)"),
        "skin": P(0.01, float, "L0", "Verlet-list skin (rebuild criterion relative to the imposed shear, see domain.py)"),
        "density": P("continuity", str, "-", "density by the continuity equation (Eq. 56) or by summation (Eq. 1)",
                     ("continuity", "summation")),
        "shifting": P(0.0, float, "1",
                      "particle shifting dr = -shifting rc^2 grad C per step (not in the paper; use with "
                      "fluid.pressure_offset = c_s^2 rho0); 0 = off"),
        "subtract_mean_stress": P(False, bool, "-",
                                  "momentum equation with Pi_i - <Pi>, the box mean of the particle stress taken out at "
                                  "every step (not in the paper): a uniform stress exerts no force on a periodic or "
                                  "Lees-Edwards flow, but on SPH particles it drives the pairing/tensile instability of "
                                  "the lattice; makes fluid.pressure_offset irrelevant; isothermal model only"),
        "cfl": P(0.25, float, "1", "acoustic Courant number for the automatic dt; dt above 2x this limit is refused"),
        "min_neighbours": P(20, int, "1", "refuse configurations with fewer mean neighbours than this"),
    },
    "fluid": {
        "input_units": P("si", str, "-", "'si': physical inputs below; 'reduced': give eta and c_s directly",
                         ("si", "reduced")),
        "T0": P(300.0, float, "K", "temperature (si)"),
        "rho0": P(1.0e3, float, "kg m^-3", "solvent mass density (si)"),
        "eta_s": P(1.0e-3, float, "Pa s", "solvent shear viscosity (si)"),
        "c_p": P(462.0, float, "J kg^-1 K^-1", "specific heat in the ideal-gas EOS P = c_p rho T0 (si)"),
        "L0": P(1.0e-5, float, "m", "unit of length, the box size of the paper (si)"),
        "eta": P(0.01, float, "rho0 L0 v0", "reduced solvent shear viscosity (reduced)"),
        "c_s": P(37.2290, float, "v0", "reduced sound speed, P = c_s^2 rho (reduced)"),
        "pressure_offset": P(0.0, float, "rho0 v0^2",
                             "subtracted from the EOS: P = c_s^2 rho - offset; 0 = the paper's ideal gas (reduced units in both modes)"),
        "bulk_viscosity": P(0.0, float, "same as eta", "solvent bulk viscosity zeta_b, in units of the viscosity input"),
        "viscous_coefficients": P("dimension", str, "-",
                                  "'dimension': a, b correct in D (PHYSICS.md 4); 'paper': 5 eta/3 [v + e(e.v)] of Eq. 56 in any D",
                                  ("dimension", "paper")),
    },
    "polymer": {
        "lambda_H": P(1.0e-6, float, "s", "Hookean relaxation time zeta/(4H), the unit of time (si)"),
        "bead_radius": P(4.0e-10, float, "m", "bead radius a; zeta = 6 pi eta_s a (si)"),
        "N_d": P(1.0e8, float, "1", "number of dumbbells in the volume L0^3 (si)"),
        "C2": P(4.6876e-3, float, "L0", "sqrt(kB T0 / (H L0^2)), noise amplitude (reduced)"),
        "C4": P(188.50, float, "rho0 v0^2 / L0^2", "n0 H L0^2 / (rho0 v0^2), polymer stress coefficient (reduced)"),
        "stress_feedback": P(True, bool, "-",
                             "polymer stress acts on the fluid (the model); false = passive dumbbells advected by the flow (a diagnostic)"),
        "spring": P("hookean", str, "-", "spring law: 'hookean' (Eq. 59) or 'fene' (F = -H Q/(1 - Q^2/Q0^2))",
                    ("hookean", "fene")),
        "fene_b": P(50.0, float, "1", "FENE extensibility b = H Q0^2/(kB T0), so Q0^2 = b C2^2 (spring = 'fene')"),
        "dumbbells_per_particle": P(1, int, "1",
                                    "K sample dumbbells per fluid particle (Secs. II-V, CONNFESSIT-like), each "
                                    "with its own noise; stress of Eq. 32 weighted by N^d/K; 1 = the model of Sec. VI"),
        "representation": P("samples", str, "-",
                            "how a particle carries its N^d dumbbells: 'samples' = K stochastic sample dumbbells "
                            "(dumbbells_per_particle; K = 1 is the paper's model, whose single-Q stress noise is "
                            "~100 % per particle); 'conformation' = the K -> infinity limit: the conformation "
                            "tensor c_i = <Q Q> of the particle's dumbbells, evolved by the second moment of the "
                            "same Hookean update (noise of relative size 1/sqrt(N^d) ~ 1e-4 neglected); the K "
                            "samples then ride along as passive tracers (snapshots, Fig. 7); Hookean, isothermal, "
                            "no diffusion", ("samples", "conformation")),
        "conformation_diffusivity": P(0.0, float, "L0^2/lambda_H",
                                      "diffusion D_c lap(c) added to the conformation equation (not in the paper; "
                                      "representation = 'conformation' only): a numerical stress diffusion that damps "
                                      "the lattice-scale polymer mode of the sheared SPH lattice (README, Status); "
                                      "leaves any uniform c, hence homogeneous shear, exactly unchanged; 0 = off"),
        "diffusion": P(False, bool, "-", "polymer diffusion: N_i^d evolves by Eq. 53 (as corrected in PHYSICS.md 3)"),
        "diffusivity": P(0.0, float, "L0^2/lambda_H",
                         "dumbbell diffusivity D_p (reduced units in both modes); 0 = Eq. 54: kB T0/zeta = C2^2/4"),
        "diffusion_spring_term": P(False, bool, "-",
                                   "include V^d(Q)/T in mu^d/T (Eq. 46 in full); it drives N_i towards exp(-V/kB T) of "
                                   "each particle's own Q and makes N_i stiff with one Q per particle (VALIDATION P5: "
                                   "N < 0 within ~100 steps at K = 1, measured): use it with dumbbells_per_particle >= 8; "
                                   "false = ideal-solution chemical potential kB ln n"),
        "initial_Q": P("equilibrium", str, "-", "initial dumbbells: drawn from equilibrium, or zero",
                       ("equilibrium", "zero")),
    },
    "energy": {
        "model": P("isothermal", str, "-",
                   "'isothermal': Eqs. 56-60 (T = T0); 'non_isothermal': internal energy E_i per particle "
                   "(Eqs. 42-43, 50) with viscous heating, heat conduction and noise at the local temperature",
                   ("isothermal", "non_isothermal")),
        "pressure": P("ideal", str, "-",
                      "solvent pressure in the non-isothermal model: 'ideal' = rho R T from the ideal-solvent "
                      "entropy S^s = m c_v ln T - m R ln rho (R T0 = c_s^2); 'isothermal' = c_s^2 rho (independent "
                      "of T: not from one entropy, for heat-conduction tests, VALIDATION.md V11)",
                      ("ideal", "isothermal")),
        "c_v": P(4180.0, float, "J kg^-1 K^-1", "solvent specific heat at constant volume (si)"),
        "conductivity": P(0.6, float, "W m^-1 K^-1", "solvent thermal conductivity kappa (si)"),
        "c_v_reduced": P(12540.0, float, "v0^2/T0", "c_v T0/v0^2 (reduced)"),
        "conductivity_reduced": P(18.0, float, "rho0 L0^2 v0^2/(T0 lambda_H)", "kappa T0 lambda_H/(rho0 L0^2 v0^2) (reduced)"),
        "initial_temperature": P(1.0, float, "T0", "initial temperature of every particle"),
    },
    "lees_edwards": {
        "shear_rate": P(1.0, float, "1/lambda_H", "imposed shear rate gdot (v_x = gdot y) of protocols 'steady' and "
                        "'cessation' (unused by 'oscillatory' and 'step'); 0 = plain periodic box"),
        "initial_profile": P(True, bool, "-", "start from the linear profile v_x = gdot(0) (y - Ly/2)"),
        "protocol": P("steady", str, "-",
                      "imposed shear history: 'steady' (also start-up from equilibrium), 'cessation' (shear_rate "
                      "until stop_time, then 0), 'oscillatory' (strain = strain_amplitude sin(angular_frequency t)), "
                      "'step' (strain jumps by strain_amplitude at step_time)",
                      ("steady", "cessation", "oscillatory", "step")),
        "stop_time": P(0.0, float, "lambda_H", "time at which the shear stops (protocol = 'cessation')"),
        "strain_amplitude": P(0.0, float, "1", "strain amplitude (protocols 'oscillatory' and 'step')"),
        "angular_frequency": P(0.0, float, "1/lambda_H", "angular frequency omega (protocol = 'oscillatory')"),
        "step_time": P(0.0, float, "lambda_H", "time of the strain step (protocol = 'step')"),
    },
    "body_force": {
        "kind": P("none", str, "-",
                  "body acceleration along x for flows in a periodic box: 'uniform' g, 'sinusoidal' g sin(2 pi y/Ly), "
                  "'reverse_poiseuille' +g (y < Ly/2) / -g (y >= Ly/2)",
                  ("none", "uniform", "sinusoidal", "reverse_poiseuille")),
        "magnitude": P(0.0, float, "L0/lambda_H^2", "g"),
    },
    "output": {
        "timeseries_every": P(0.02, float, "lambda_H", "time-series interval (rounded to a whole number of steps)"),
        "snapshot_every": P(0.0, float, "lambda_H", "particle snapshot interval; 0 = none (see snapshot_times)"),
        "snapshot_times": P([], list, "lambda_H", "extra snapshot times, e.g. [0.1, 0.3, 0.6, 1, 2, 4] (Fig. 7)"),
        "flush_seconds": P(10.0, float, "s", "wall-clock interval for writing buffered rows to timeseries.h5"),
        "steady_after": P(5.0, float, "lambda_H", "summary statistics use t >= steady_after"),
        "block_time": P(5.0, float, "lambda_H", "block length of the block-average standard errors"),
        "checkpoint_every_steps": P(0, int, "1", "checkpoint interval in steps; 0 = none (wall-clock, signals, STOP and the end still checkpoint)"),
        "checkpoint_wall_hours": P(1.0, float, "h", "checkpoint after this much wall time since the last one; 0 = never"),
        "checkpoint_keep": P(2, int, "1", "how many checkpoints to keep (older ones are deleted)"),
        "io_backend": P("auto", str, "-", "particle files on > 1 rank: 'mpio' (parallel HDF5), 'gather' (through rank 0), "
                        "'auto' (mpio when h5py has MPI-IO)", ("auto", "mpio", "gather")),
    },
}

SI_FLUID = ("T0", "rho0", "eta_s", "c_p", "L0")
REDUCED_FLUID = ("eta", "c_s")
SI_POLYMER = ("lambda_H", "bead_radius", "N_d")
REDUCED_POLYMER = ("C2", "C4")
SI_ENERGY = ("c_v", "conductivity")
REDUCED_ENERGY = ("c_v_reduced", "conductivity_reduced")
SPRING_IDS = {"hookean": 0, "fene": 1}  # kernels/dumbbells.py dispatches on these


def defaults() -> dict:
    return {s: {k: copy.deepcopy(p.default) for k, p in keys.items()} for s, keys in SCHEMA.items()}


def _closest(name, candidates):
    m = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.4)
    return m[0] if m else None


def _coerce(section, key, value):
    p = SCHEMA[section][key]
    where = f"{section}.{key}"
    if p.kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number [{p.units}] ({p.doc})")
        if not _is_finite_number(value):  # TOML has nan and inf; an integer may be too large for a float
            raise ConfigError(f"{where} = {value!r}: must be finite")
        value = float(value)
    elif p.kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer ({p.doc})")
        if where in INT_RANGES:
            lo, hi, text = INT_RANGES[where]
            if not lo <= value <= hi:
                raise ConfigError(f"{where} = {value}: must be an integer in {text}")
    elif p.kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false ({p.doc})")
    elif p.kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string ({p.doc})")
    elif p.kind is list:
        if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise ConfigError(f"{where} = {value!r}: expected a list of numbers [{p.units}]")
        bad = [v for v in value if not _is_finite_number(v)]
        if bad:
            raise ConfigError(f"{where} = {value!r}: {bad[0]!r} is not a finite number; give finite numbers "
                              f"[{p.units}]")
        value = [float(v) for v in value]
    if p.choices is not None and value not in p.choices:
        raise ConfigError(f"{where} = {value!r}: must be one of {', '.join(map(repr, p.choices))}")
    return value


def _is_finite_number(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer beyond the float range
        return False


def merge(base: dict, updates: dict, origin: str = "configuration") -> dict:
    """Return base updated with `updates` (section -> key -> value); unknown keys are errors."""
    out = copy.deepcopy(base)
    for section, keys in updates.items():
        if section not in SCHEMA:
            hint = _closest(section, SCHEMA)
            raise ConfigError(f"unknown section [{section}] in {origin}"
                              + (f"; did you mean [{hint}]?" if hint else "")
                              + f" Valid sections: {', '.join(SCHEMA)}")
        if not isinstance(keys, dict):
            raise ConfigError(f"[{section}] in {origin} must be a table of keys")
        for key, value in keys.items():
            if key not in SCHEMA[section]:
                # a key placed in the wrong section is the commonest slip: search everywhere
                flat = {f"{s}.{k}" for s in SCHEMA for k in SCHEMA[s]}
                hint = _closest(f"{section}.{key}", flat)
                raise ConfigError(f"unknown key '{section}.{key}' in {origin}"
                                  + (f"; did you mean '{hint}'?" if hint else ""))
            out[section][key] = _coerce(section, key, value)
    return out


def parse_set(assignments) -> dict:
    """Parse ['section.key=VALUE', ...] (VALUE in TOML syntax; bare words are strings)."""
    upd: dict = {}
    for item in assignments or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set lees_edwards.shear_rate=2.0")
        key, raw = item.split("=", 1)
        key = key.strip()
        if key.count(".") != 1:
            raise ConfigError(f"--set {item!r}: KEY must be section.key, e.g. run.t_end")
        section, name = key.split(".")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        upd.setdefault(section, {})[name] = value
    return upd


def load(path=None, assignments=None, text=None, validate=True) -> dict:
    """Defaults <- TOML file (or text) <- --set assignments; validated and resolved.

    validate=False: keys and types are checked, values are not (for discretisation_assignments, whose
    preset may be what makes the user's values consistent; load the result again with validation).
    """
    cfg = defaults()
    if path is not None:
        path = Path(path)
        cfg = merge(cfg, _parse_toml(_read_config(path), str(path)), str(path))
    if text is not None:
        cfg = merge(cfg, _parse_toml(text, "configuration text"), "configuration text")
    if assignments:
        upd = parse_set(assignments)
        cfg = merge(cfg, upd, "--set")
    if validate:
        cfg["box"]["lengths"] = list(resolve(cfg).lengths)  # validates; the stored config names the box
    return cfg


def _parse_toml(text, origin):
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{origin}: not valid TOML: {e}") from None


def _read_config(path: Path) -> str:
    """The text of a CONFIG file; ConfigError saying what the path is when it is not a TOML text file."""
    if path.is_dir():
        raise ConfigError(f"configuration file {path} is a directory, not a TOML file (did you mean --out {path}?)")
    if not path.exists():
        raise ConfigError(f"configuration file {path} not found")
    if not path.is_file():
        raise ConfigError(f"configuration file {path} is not a regular file: CONFIG must be a TOML text file")
    try:
        with path.open("rb") as f:
            head = f.read(1 << 16)  # judged before reading the rest: a checkpoint may be gigabytes
            what = _binary_kind(head)
            if what:
                raise ConfigError(f"{path} {what}")
            raw = head + f.read()
    except OSError as e:
        raise ConfigError(f"configuration file {path} cannot be read: {e.strerror or e}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path} {_not_text(raw, e.start)}") from None


def _not_text(data, where):
    return f"is not a UTF-8 text file (byte {where} is {data[where:where + 1]!r}); CONFIG must be a TOML text file"


def _binary_kind(head: bytes):
    """What the first bytes of a file say it is instead of UTF-8 text (the rest of a message), or None."""
    if any(head[k:k + 8] == HDF5_SIGNATURE for k in (0, *(512 << i for i in range(8)))):
        return ("looks like an HDF5 file (a checkpoint or time series?); CONFIG must be a TOML text file; "
                "to continue from a checkpoint use --restart FILE")
    nul = head.find(b"\0")
    if nul >= 0:  # TOML allows no control characters: NUL marks binary data (or UTF-16)
        return _not_text(head, nul)
    try:
        codecs.getincrementaldecoder("utf-8")().decode(head, final=False)  # a character split at the end is fine
    except UnicodeDecodeError as e:
        return _not_text(head, e.start)
    return None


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
    C4: float
    C5: float
    eta_p: float
    psi_1: float
    Q2_eq: float
    shear_rate: float
    dumbbells_per_particle: int
    conformation: bool
    conformation_diffusivity: float
    spring_id: int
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
    dt: float
    dt_limit: float
    n_steps: int
    timeseries_every: int
    si: dict

    def as_dict(self):
        return dataclasses.asdict(self)


def lattice_shape(n, lengths):
    """Integer lattice n_x * n_y (* n_z) = n with cells as close to cubic as possible, or None."""
    dim = len(lengths)
    vol = math.prod(lengths)
    a = (vol / n) ** (1.0 / dim)
    shape = tuple(max(1, round(L / a)) for L in lengths)
    if math.prod(shape) == n:
        return shape
    return None


def _neighbours(n, volume, rc, dim):
    """Mean number of other particles within rc of a particle at the number density n / volume."""
    ball = math.pi * rc ** 2 if dim == 2 else 4.0 / 3.0 * math.pi * rc ** 3
    return n / volume * ball - 1.0


def _particle_problems(n, lengths, rc, skin, min_neighbours):
    """Names of the rules that the particle count, cutoff (> 0) and skin (>= 0) break, in the order they
    are reported: the one home of these rules, for the checks and for testing suggestions."""
    half = 0.5 * min(lengths)
    found = [name for name, bad in (("cutoff", rc >= half), ("skin", rc + skin >= half)) if bad]
    if not 2 <= n <= MAX_PARTICLES:
        return found + ["count"]
    if lattice_shape(n, lengths) is None:
        found.append("lattice")
    if _neighbours(n, math.prod(lengths), rc, len(lengths)) < min_neighbours:
        found.append("neighbours")
    return found


def _short(x, up, ok, digits=2):
    """A short decimal next to x > 0 (rounded to nearest, else up or down) with `digits` or more significant
    digits that ok() accepts, or None: a value to suggest."""
    if not (math.isfinite(x) and x > 0):
        return None
    d = Decimal(x)
    for k in [k for k in (2, 3, 4, 6, 9, 17) if k >= digits]:
        quantum = Decimal(1).scaleb(d.adjusted() - k + 1)
        for rounding in (ROUND_HALF_EVEN, ROUND_CEILING if up else ROUND_FLOOR):
            v = float(d.quantize(quantum, rounding=rounding))
            if v > 0 and ok(v):
                return v
    return None


def _fmt(v):
    """A suggested number as the user would type it: short, and exact."""
    return f"{v:g}" if float(f"{v:g}") == v else repr(v)


def _nearest_lattice(n, lengths, accept, target):
    """(count, shape) of the lattice (lattice_shape) nearest to n that accept(count) passes, searched from
    the shapes about `target` particles; None if none is found."""
    a = (math.prod(lengths) / target) ** (1.0 / len(lengths))  # the lattice spacing of `target` particles
    for width in (2, 4, 8, 16):
        axes = [range(max(1, math.floor(L / a) - width), math.ceil(L / a) + width + 1) for L in lengths]
        found = {}
        for m in {math.prod(s) for s in itertools.product(*axes)}:
            shape = lattice_shape(m, lengths) if 2 <= m <= MAX_PARTICLES else None
            if shape is not None and accept(m):
                found[m] = shape
        if found:
            m = min(found, key=lambda m: (abs(m - n), -m))
            return m, found[m]
    return None


def _check_particles(n, lengths, rc, skin, min_neighbours):
    """ConfigError for the first of _particle_problems, with suggestions that pass all of them."""
    problems = _particle_problems(n, lengths, rc, skin, min_neighbours)
    if not problems:
        return
    dim, volume, half = len(lengths), math.prod(lengths), 0.5 * min(lengths)

    def passes(m=n, c=rc, s=skin, ignore=()):
        return not set(_particle_problems(m, lengths, c, s, min_neighbours)) - set(ignore)

    def lattice(c=rc, any_count=False):
        """(M, 'M (a AxB lattice)'): the count nearest to n that passes every rule with cutoff c (any_count:
        the nearest lattice), or None."""
        if any_count:
            found = _nearest_lattice(n, lengths, lambda m: True, max(n, 2))
        else:
            # neighbours + 1 grow as n ball/volume: start the search at the count that gives min_neighbours
            need = (min_neighbours + 1) / (_neighbours(1, volume, c, dim) + 1.0)
            if need > MAX_PARTICLES:
                return None
            found = _nearest_lattice(n, lengths, lambda m: passes(m, c), max(n, need, 2))
        return found and (found[0], f"{found[0]} (a {'x'.join(map(str, found[1]))} lattice)")

    def cutoff_for(m):
        """The smallest short cutoff that gives m particles min_neighbours neighbours (and passes), or None."""
        ball = (min_neighbours + 1) * volume / m
        exact = math.sqrt(ball / math.pi) if dim == 2 else (3.0 * ball / (4.0 * math.pi)) ** (1.0 / 3.0)
        return _short(exact, True, lambda c: passes(m, c), digits=3)

    def largest_cutoff(s=skin):  # the largest short cutoff below half - skin, with the particles to go with it
        c = _short(0.99 * (half - s), False, lambda c: passes(c=c, s=s, ignore=("count", "lattice", "neighbours")))
        if c is None or passes(c=c, s=s, ignore=("count", "lattice")):
            return c and f"sph.cutoff = {_fmt(c)}"
        more = lattice(c)
        return more and f"sph.cutoff = {_fmt(c)} and sph.n_particles = {more[1]}"

    first = problems[0]
    alternatives = []
    if first == "cutoff":
        text = f"sph.cutoff = {rc} is not smaller than half the smallest box length ({half})"
        alternatives = [largest_cutoff(), "a larger box"]
    elif first == "skin":
        text = f"sph.cutoff + sph.skin = {rc + skin} must be below half the smallest box length ({half})"
        s = _short(0.99 * (half - rc), False, lambda s: passes(s=s, ignore=("count", "lattice", "neighbours")))
        alternatives = [s and f"sph.skin <= {_fmt(s)}", largest_cutoff()]
    elif first == "count" and n > MAX_PARTICLES:
        text = (f"sph.n_particles = {n}: more particles than any machine can hold (each needs >= 64 bytes); "
                f"at most 2^53 = {MAX_PARTICLES}")
    elif first in ("count", "lattice"):
        text = (f"sph.n_particles = {n}: need at least 2 particles" if first == "count" else
                f"sph.n_particles = {n} does not fill a lattice in a box {list(lengths)}")
        nearest = lattice(any_count=True)  # the lattice nearest to n: often fine as it is
        if nearest and passes(nearest[0]):
            alternatives = [f"n_particles = {nearest[1]}"]
        else:
            c = nearest and cutoff_for(nearest[0])
            more = lattice()
            alternatives = [c and f"n_particles = {nearest[1]} and sph.cutoff >= {_fmt(c)}",
                            more and f"n_particles = {more[1]}"]
    else:  # neighbours
        nb = _neighbours(n, volume, rc, dim)
        text = (f"about {max(nb, 0.0):.1f} neighbours per particle (sph.cutoff = {rc}, {n} particles): need at "
                f"least {min_neighbours}")
        c = cutoff_for(n)
        more = lattice()
        alternatives = [c and f"sph.cutoff >= {_fmt(c)}", more and f"sph.n_particles = {more[1]}"]
        if c is None:
            text += f" (no cutoff below half the box minus the skin, {half - skin:.4g}, gives them)"
    alternatives = [a for a in alternatives if a]
    if not alternatives and first != "count":
        alternatives = ["a lower sph.min_neighbours"]
    raise ConfigError(text + ("; use " + ", or ".join(alternatives) if alternatives else ""))


def resolve(cfg: dict) -> Derived:
    """Validate cfg and derive the reduced constants; raises ConfigError saying what to change."""
    try:
        return _resolve(cfg)
    except (OverflowError, ZeroDivisionError) as e:
        # the checks in _resolve name the inputs of every such case found; this catches any they miss
        raise ConfigError(f"the configuration leads to a number out of the floating-point range ({e}): check "
                          "its values for one off by many orders of magnitude") from None


def _in_range(name, formula, inputs, positive=True, strict=True):
    """formula(): a derived constant; ConfigError naming its inputs when it leaves the floating-point range
    (overflow, or underflow to 0 where it must be positive); strict=False: return it anyway."""
    try:
        value = formula()
    except (OverflowError, ZeroDivisionError):
        value = math.inf
    if strict and not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ConfigError(f"{name} = {value:.4g}, from {inputs}, is out of the floating-point range: check them "
                          "for a value off by many orders of magnitude")
    return value


# the inputs that each reduced constant comes from, by fluid.input_units
SOURCES = {
    "si": {"eta": "fluid.eta_s, fluid.rho0, fluid.L0, polymer.lambda_H",
           "c_s": "fluid.c_p, fluid.T0, fluid.L0, polymer.lambda_H",
           "C2": "fluid.T0, fluid.eta_s, polymer.bead_radius, polymer.lambda_H, fluid.L0",
           "C4": "polymer.N_d, fluid.eta_s, polymer.bead_radius, polymer.lambda_H, fluid.rho0, fluid.L0"},
    "reduced": {"eta": "fluid.eta", "c_s": "fluid.c_s", "C2": "polymer.C2", "C4": "polymer.C4"},
}


def _resolve(cfg: dict) -> Derived:
    run, box, sph, fl, po, le, out = (cfg[s] for s in ("run", "box", "sph", "fluid", "polymer", "lees_edwards", "output"))
    dim = box["dim"]
    lengths = tuple(box["lengths"]) or (1.0,) * dim
    if len(lengths) != dim:
        raise ConfigError(f"box.lengths has {len(lengths)} entries but box.dim = {dim}: give {dim} lengths")
    if any(L <= 0 for L in lengths):
        raise ConfigError(f"box.lengths = {list(lengths)}: lengths must be positive")
    volume = math.prod(lengths)
    if not 0.0 < volume < math.inf:
        raise ConfigError(f"box.lengths = {list(lengths)}: the volume {volume:g} is out of the floating-point range")
    rc = sph["cutoff"]
    skin = sph["skin"]
    if rc <= 0:
        raise ConfigError(f"sph.cutoff = {rc}: must be positive")
    if skin < 0:
        raise ConfigError(f"sph.skin = {skin}: must be >= 0")
    if not 0.0 <= sph["shifting"] <= 0.05:
        raise ConfigError(f"sph.shifting = {sph['shifting']}: use 0 (off) or a small coefficient up to 0.05 "
                          "(0.003 was tested)")
    if sph["cfl"] <= 0:
        raise ConfigError(f"sph.cfl = {sph['cfl']}: the Courant number must be positive (e.g. 0.25)")
    n = sph["n_particles"]
    # cutoff and skin against the box, the particle count, its lattice and the neighbours, suggesting
    # values that pass all of these
    _check_particles(n, lengths, rc, skin, sph["min_neighbours"])
    shape = lattice_shape(n, lengths)
    spacing = tuple(L / k for L, k in zip(lengths, shape))
    neighbours = _neighbours(n, volume, rc, dim)

    base = defaults()
    other = (REDUCED_FLUID, REDUCED_POLYMER) if fl["input_units"] == "si" else (SI_FLUID, SI_POLYMER)
    en = cfg["energy"]
    other_energy = REDUCED_ENERGY if fl["input_units"] == "si" else SI_ENERGY
    changed = [f"fluid.{k}" for k in other[0] if fl[k] != base["fluid"][k]] + \
              [f"polymer.{k}" for k in other[1] if po[k] != base["polymer"][k]] + \
              [f"energy.{k}" for k in other_energy if en[k] != base["energy"][k]]
    if changed:
        want = "reduced" if fl["input_units"] == "si" else "si"
        raise ConfigError(f"{', '.join(changed)} given but fluid.input_units = '{fl['input_units']}': "
                          f"set fluid.input_units = '{want}' to use them, or remove them")
    si = {}
    if fl["input_units"] == "si":
        for key in SI_FLUID:
            if fl[key] <= 0:
                raise ConfigError(f"fluid.{key} = {fl[key]}: must be positive [{SCHEMA['fluid'][key].units}]")
        for key in SI_POLYMER:
            if po[key] < 0 or (key != "N_d" and po[key] == 0):
                raise ConfigError(f"polymer.{key} = {po[key]}: must be positive [{SCHEMA['polymer'][key].units}]")
        T0, rho0_si, eta_s, c_p, L0 = (fl[k] for k in SI_FLUID)
        lam, a_bead, N_d = (po[k] for k in SI_POLYMER)
        v0 = L0 / lam
        zeta = 6.0 * math.pi * eta_s * a_bead
        H = zeta / (4.0 * lam)
        src = SOURCES["si"]
        n0 = _in_range("n0 = N_d/L0^3", lambda: N_d / L0 ** 3, "polymer.N_d, fluid.L0", positive=False)
        eta = _in_range("the reduced eta", lambda: eta_s / (rho0_si * L0 * v0), src["eta"])
        c_s = _in_range("the reduced c_s", lambda: math.sqrt(c_p * T0) / v0, src["c_s"])
        C2 = _in_range("C2", lambda: math.sqrt(K_BOLTZMANN * T0 / (H * L0 ** 2)), src["C2"])
        C4 = _in_range("C4", lambda: n0 * H * L0 ** 2 / (rho0_si * v0 ** 2), src["C4"], positive=False)
        si = dict(v0=v0, zeta=zeta, H=H, n0=n0, eta_p_si=n0 * K_BOLTZMANN * T0 * lam,
                  psi_1_si=2 * n0 * K_BOLTZMANN * T0 * lam ** 2, c_s_si=math.sqrt(c_p * T0))
    else:
        eta, c_s, C2, C4 = fl["eta"], fl["c_s"], po["C2"], po["C4"]
        if eta < 0:
            raise ConfigError(f"fluid.eta = {eta}: viscosity must be >= 0")
        if c_s <= 0:
            raise ConfigError(f"fluid.c_s = {c_s}: sound speed must be positive")
        if C2 <= 0:
            raise ConfigError(f"polymer.C2 = {C2}: must be positive")
        if C4 < 0:
            raise ConfigError(f"polymer.C4 = {C4}: must be >= 0")
        src = SOURCES["reduced"]
    if fl["input_units"] == "si":
        zeta_b = fl["bulk_viscosity"] / (fl["rho0"] * fl["L0"] * si["v0"])
    else:
        zeta_b = fl["bulk_viscosity"]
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
    _in_range("the friction a + a b", lambda: visc_a + visc_ab, f"{src['eta']}, fluid.bulk_viscosity", positive=False)
    C3 = _in_range("C3 = C4 C2^2", lambda: C4 * C2 ** 2, ", ".join(dict.fromkeys(
        f"{src['C2']}, {src['C4']}".split(", "))), positive=False)
    C5 = _in_range("C5 = c_s^2", lambda: c_s ** 2, src["c_s"])
    protocol = shear_protocol(cfg)
    gdot = protocol.shear_rate
    max_rate = protocol.max_shear_rate()
    # --- polymer options
    K = po["dumbbells_per_particle"]
    if K < 1:
        raise ConfigError(f"polymer.dumbbells_per_particle = {K}: use at least 1 (1 = the model of Sec. VI)")
    if n * K > MAX_PARTICLES:
        raise ConfigError(f"polymer.dumbbells_per_particle = {K} with {n} particles is {n * K:.3g} sample "
                          f"dumbbells, more than any machine can hold: at most 2^53 = {MAX_PARTICLES} in all")
    if po["spring"] == "fene" and po["fene_b"] <= 0:
        raise ConfigError(f"polymer.fene_b = {po['fene_b']}: the FENE extensibility b must be positive (e.g. 50)")
    Q0sq = po["fene_b"] * C2 ** 2 if po["spring"] == "fene" else math.inf
    conformation = po["representation"] == "conformation"
    if conformation:
        other = [f"{k} = {v!r}" for k, v, ok in (
            ("polymer.spring", po["spring"], po["spring"] == "hookean"),
            ("energy.model", en["model"], en["model"] == "isothermal"),
            ("polymer.diffusion", po["diffusion"], not po["diffusion"])) if not ok]
        if other:
            raise ConfigError(f"polymer.representation = 'conformation' is the Hookean isothermal model without "
                              f"diffusion (its closed moment equation); {', '.join(other)} needs "
                              f"representation = 'samples'")
    conf_diffusivity = po["conformation_diffusivity"]
    if conf_diffusivity < 0:
        raise ConfigError(f"polymer.conformation_diffusivity = {conf_diffusivity}: must be >= 0 (0 = off)")
    if conf_diffusivity > 0 and not conformation:
        raise ConfigError(f"polymer.conformation_diffusivity = {conf_diffusivity} acts on the conformation tensor: "
                          "set polymer.representation = 'conformation', or the diffusivity to 0")
    if sph["subtract_mean_stress"] and (en["model"] != "isothermal" or po["diffusion"]):
        raise ConfigError("sph.subtract_mean_stress = true is implemented for the isothermal model without "
                          "diffusion (the energy equation needs the work of the whole stress): set it to false, "
                          "or energy.model = 'isothermal' and polymer.diffusion = false")
    if po["diffusivity"] < 0:
        raise ConfigError(f"polymer.diffusivity = {po['diffusivity']}: must be >= 0 (0 = Eq. 54, C2^2/4)")
    diffusivity = (po["diffusivity"] if po["diffusivity"] > 0 else 0.25 * C2 ** 2) if po["diffusion"] else 0.0
    # --- energy equation
    non_iso = en["model"] == "non_isothermal"
    if fl["input_units"] == "si":
        c_v = _in_range("the reduced c_v", lambda: en["c_v"] * fl["T0"] / si["v0"] ** 2,
                        "energy.c_v, fluid.T0, fluid.L0, polymer.lambda_H", strict=non_iso)
        kappa = _in_range("the reduced conductivity", lambda: en["conductivity"] * fl["T0"] * po["lambda_H"] / (
            fl["rho0"] * fl["L0"] ** 2 * si["v0"] ** 2),
            "energy.conductivity, fluid.T0, fluid.rho0, fluid.L0, polymer.lambda_H", positive=False, strict=non_iso)
        si.update(c_v_reduced=c_v, conductivity_reduced=kappa)
    else:
        c_v, kappa = en["c_v_reduced"], en["conductivity_reduced"]
    if non_iso:
        if c_v <= 0:
            raise ConfigError(f"energy.c_v = {c_v}: the specific heat must be positive")
        if kappa < 0:
            raise ConfigError(f"energy.conductivity = {kappa}: must be >= 0")
        if en["initial_temperature"] <= 0:
            raise ConfigError(f"energy.initial_temperature = {en['initial_temperature']}: must be positive [T0]")
    ideal = non_iso and en["pressure"] == "ideal"
    if ideal and fl["pressure_offset"] != 0:
        # T = E/(m c_v) and the entropy assume P = rho R T: an offset would put P0 dV into E
        raise ConfigError(f"fluid.pressure_offset = {fl['pressure_offset']} with energy.pressure = 'ideal': the ideal "
                          "solvent has P = rho R T; set the offset to 0, or use energy.pressure = 'isothermal'")
    # adiabatic sound speed of the ideal solvent: c^2 = (1 + R/c_v) R T, R T0 = c_s^2
    c_sound = c_s * math.sqrt((1.0 + C5 / c_v) * max(1.0, en["initial_temperature"])) if ideal else c_s
    v_max = max_rate * lengths[1] / 2.0
    dt_acoustic = sph["cfl"] * rc / (c_sound + v_max)
    if ideal and sph["density"] == "summation":
        # measured: summation density with P = rho R T is unstable at Courant 0.25 (energy grows from t ~ 2,
        # 900 particles, gamma = 2) and stable at 0.15; the pressure reads an extrapolated E_pred
        dt_acoustic *= 0.6
    # diffusive limits of the kick-predict scheme (stable for lambda_max dt < 1), measured on a 30^2 Lucy
    # lattice with 50 neighbours: friction blows up at 0.106 rc^2/(a + ab), stable at 0.1; dumbbell
    # diffusion (flux ~ (n_i + n_j) = 2n) stable at 0.05 rc^2/D_p. Automatic: half of each limit.
    dt_viscous = 0.05 * rc ** 2 / max(visc_a + visc_ab, 1e-300)
    dt_relax = 0.1  # Q relaxation: dt <= 0.1 lambda_H
    dt_heat = 0.05 * rc ** 2 * c_v / kappa if non_iso and kappa > 0 else math.inf
    dt_diffusion = 0.025 * rc ** 2 / diffusivity if diffusivity > 0 else math.inf
    # explicit conformation diffusion keeps c positive definite (a convex combination of the c_j)
    # while its weights sum below 1: 2 dt D_c sum_j (m/rho_j) F_ij ~ 2 dt D_c (10 or 14)/rc^2 <= 1
    # (Lucy or Wendland C2 in 2D; about 12 or 17 in 3D): the limit 0.028 rc^2/D_c, automatic half of it
    dt_conformation = 0.028 * rc ** 2 / conf_diffusivity if conf_diffusivity > 0 else math.inf
    dt_auto = min(dt_acoustic, dt_viscous, dt_relax, dt_heat, dt_diffusion, 0.5 * dt_conformation)
    dt_limit = min(2.0 * dt_acoustic, 2.0 * dt_viscous, dt_relax, 2.0 * dt_heat, 2.0 * dt_diffusion,
                   dt_conformation)
    dt = run["dt"] if run["dt"] > 0 else dt_auto
    if run["dt"] < 0:
        raise ConfigError(f"run.dt = {run['dt']}: must be positive (or 0 for automatic)")
    if dt > dt_limit:
        raise ConfigError(f"run.dt = {dt:.4g} exceeds the stability limit {dt_limit:.4g} "
                          f"(acoustic 0.5 rc/(c_s+|v|max) = {2 * dt_acoustic:.3g}, viscous {2 * dt_viscous:.3g}, "
                          f"relaxation 0.1, heat {2 * dt_heat:.3g}, diffusion {2 * dt_diffusion:.3g}, "
                          f"conformation diffusion {dt_conformation:.3g}): "
                          f"use run.dt <= {dt_limit:.4g} or run.dt = 0 for automatic")
    if po["spring"] == "fene" and dt * max(max_rate, 1.0) > 0.1:
        # the semi-implicit FENE step stays bounded but loses the stretched state when dt gdot ~ 0.2
        # (measured at Wi = 20, b = 50: unstable at dt = 0.02, converged at dt = 0.01)
        raise ConfigError(f"run.dt = {dt:.4g} is too large for FENE springs at shear rate {max_rate:g}: "
                          f"use run.dt <= {0.1 / max(max_rate, 1.0):.4g}")
    if run["t_end"] <= 0:
        raise ConfigError(f"run.t_end = {run['t_end']}: must be positive")
    t_end = run["t_end"]
    steps = t_end / dt if dt > 0 else math.inf
    if not steps <= MAX_STEPS:
        limits = {"acoustic": dt_acoustic, "viscous": dt_viscous, "relaxation": dt_relax, "heat": dt_heat,
                  "diffusion": dt_diffusion, "conformation diffusion": 0.5 * dt_conformation}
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
    snap_every = int(round(out["snapshot_every"] / dt))  # as Simulation.run counts them (0 = none)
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
    mass = 1.0 * volume / n
    C1 = 5.0 * eta / 3.0
    return Derived(dim=dim, lengths=lengths, volume=volume, n_particles=n, lattice=shape, spacing=spacing,
                   mass=mass, rho0=1.0, cutoff=rc, skin=skin, neighbours=neighbours, eta=eta,
                   bulk_viscosity=zeta_b, visc_a=visc_a, visc_ab=visc_ab, c_s=c_s, C1=C1, C2=C2, C3=C3, pressure_offset=fl['pressure_offset'], C4=C4,
                   C5=C5, eta_p=C3, psi_1=2.0 * C3, Q2_eq=dim * C2 ** 2, shear_rate=gdot,
                   dumbbells_per_particle=K, conformation=conformation, conformation_diffusivity=conf_diffusivity, spring_id=SPRING_IDS[po["spring"]], fene_b=po["fene_b"], Q0sq=Q0sq,
                   non_isothermal=non_iso, ideal_pressure=ideal, c_v=c_v, conductivity=kappa if non_iso else 0.0,
                   initial_temperature=en["initial_temperature"] if non_iso else 1.0,
                   diffusion=po["diffusion"], diffusivity=diffusivity,
                   particle_number_density=non_iso or po["diffusion"], max_shear_rate=max_rate, dt=dt,
                   dt_limit=dt_limit, n_steps=n_steps, timeseries_every=ts_every, si=si)


def shear_protocol(cfg: dict):
    """The imposed shear history of cfg['lees_edwards'] (protocols.ShearProtocol); ConfigError if invalid."""
    from .protocols import ShearProtocol
    le = cfg["lees_edwards"]
    try:
        # oscillatory and step strain are set by strain_amplitude (and frequency/time); shear_rate is unused
        rate = 0.0 if le["protocol"] in ("oscillatory", "step") else le["shear_rate"]
        return ShearProtocol(le["protocol"], rate, stop_time=le["stop_time"],
                             strain_amplitude=le["strain_amplitude"], angular_frequency=le["angular_frequency"],
                             step_time=le["step_time"])
    except ValueError as e:
        raise ConfigError(f"lees_edwards: {e}") from None


def to_toml(cfg: dict, comments: bool = False) -> str:
    """Render cfg as TOML (with the schema's units and docs as comments when asked)."""
    lines = []
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for key, p in keys.items():
            val = cfg[section][key]
            lines.append(f"{key} = {_toml_value(val)}" + (f"    # [{p.units}] {p.doc}" if comments else ""))
        lines.append("")
    return "\n".join(lines)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def max_ranks(lengths, cutoff, skin) -> int:
    """Largest rank count whose y slabs are at least one halo width (rc + skin) thick."""
    return max(1, int(math.floor(lengths[1] / (cutoff + skin) * (1 + 1e-12))))


DISCRETISATIONS = ("paper", "smooth")
# the keys that --discretisation smooth sets with the conformation tensor only (measured with it;
# README, Status); all its keys and values are in discretisation_assignments
SMOOTH_CONFORMATION_ONLY = ("sph.subtract_mean_stress", "sph.kernel", "polymer.conformation_diffusivity")
# D_c of the smooth preset [L0^2/lambda_H]: the sheared Wendland lattice is linearly stable at gdot = 10
# from D_c ~ 1e-3 (python -m parsph stability; 1e-4 is not), Schmidt number eta_s/(rho0 D_c) = 10
SMOOTH_CONFORMATION_DIFFUSIVITY = 1e-3


def discretisation_assignments(name: str, cfg: dict, assignments=(), extra=()) -> list:
    """KEY=VALUE items of a discretisation preset, for the keys that cfg leaves at their defaults and
    that `assignments` (the user's --set items, which stay the user's even at the default) do not name.

    'paper': none (Eqs. 56-60 as printed). 'smooth': the paper's parameters with the conformation tensor
    per particle, no background pressure, summation density and, with the conformation tensor only,
    the box-mean stress taken out (sample dumbbells disorder the particles, and a disordered
    arrangement needs the lattice's small positive pressure), the Wendland C2 kernel and a small
    conformation diffusion (the sheared lattice is linearly unstable at gdot = 10 with the Lucy
    kernel, and with Wendland through the polymer without the diffusion: README, Status).
    extra: (key, value) pairs a caller adds to 'smooth' under the same rule (the sweep's run.t_end).
    cfg may be unvalidated (load(validate=False)): the preset may be what makes it consistent.
    """
    if name not in DISCRETISATIONS:
        raise ConfigError(f"discretisation {name!r}: use one of {', '.join(DISCRETISATIONS)}")
    if name == "paper":
        return []
    named = {a.split("=", 1)[0].strip() for a in assignments}
    values = {"polymer.representation": "conformation", "fluid.pressure_offset": None, "sph.density": "summation",
              "sph.subtract_mean_stress": True, "sph.kernel": "wendland_c2",
              "polymer.conformation_diffusivity": SMOOTH_CONFORMATION_DIFFUSIVITY, **dict(extra)}

    def at_default(key):
        sec, k = key.split(".")
        return cfg[sec][k] == SCHEMA[sec][k].default
    keys = [k for k in values if k not in named and at_default(k)]
    if not (cfg["polymer"]["representation"] == "conformation" or "polymer.representation" in keys):
        keys = [k for k in keys if k not in SMOOTH_CONFORMATION_ONLY]

    def item(k):  # --set syntax: strings bare (as a user types them), bools and floats as in TOML
        return f"{k}={values[k] if isinstance(values[k], str) else _toml_value(values[k])}"
    if "fluid.pressure_offset" in keys:
        # no background pressure: the offset is C5 = c_s^2 of the configuration as the preset makes it
        others = [item(k) for k in keys if k != "fluid.pressure_offset"]
        values["fluid.pressure_offset"] = resolve(merge(cfg, parse_set(others), "the preset")).C5
    return [item(k) for k in keys]


def load_discretised(path=None, assignments=(), discretisation="paper") -> dict:
    """load() of CONFIG and --set with the preset of `discretisation` under them (validated)."""
    cfg = load(path, assignments, validate=discretisation == "paper")
    preset = discretisation_assignments(discretisation, cfg, assignments)
    return load(path, preset + list(assignments)) if preset else cfg


def describe_solvent(cfg: dict, d: Derived) -> str:
    """One line on the SPH discretisation of the solvent (the keys that `./run shear --discretisation` sets)."""
    sph = cfg["sph"]
    background = d.C5 - d.pressure_offset  # the pressure at rho0 (C3 cancels the equilibrium polymer stress)
    if abs(background) <= 1e-12 * d.C5:  # an offset of c_s^2 typed with fewer digits
        background = 0.0
    parts = [f"{sph['kernel']} kernel", f"{sph['density']} density",
             f"background pressure c_s^2 rho0 - offset = {background:.5g} rho0 v0^2"]
    if sph["subtract_mean_stress"]:
        parts.append("box-mean stress subtracted (sph.subtract_mean_stress)")
    if sph["shifting"] > 0:
        parts.append(f"particle shifting {sph['shifting']:g}")
    return "  solvent: " + ", ".join(parts)


def describe(d: Derived) -> str:
    """Human-readable summary of the derived constants, printed at start."""
    s = [
        f"  box {d.dim}D {'x'.join(f'{L:g}' for L in d.lengths)} L0, {d.n_particles} particles on a "
        f"{'x'.join(map(str, d.lattice))} lattice (spacing {d.spacing[0]:.4g}), mass {d.mass:.4g}",
        f"  rc = {d.cutoff:g}, skin = {d.skin:g}, ~{d.neighbours:.1f} neighbours",
        f"  C1 = 5 eta/3 = {d.C1:.5g} (paper's prefactor), eta_s* = {d.eta:.5g}, friction a = {d.visc_a:.5g}, a*b = {d.visc_ab:.5g}",
        f"  C2 = {d.C2:.6g} (C2^2 = {d.C2 ** 2:.5g}), C3 = {d.C3:.5g}, C4 = {d.C4:.5g}, C5 = {d.C5:.5g}, c_s = {d.c_s:.5g}",
        f"  theory (Hookean): eta_p = {d.eta_p:.5g}, Psi_1 = {d.psi_1:.5g}, <Q^2>_eq = {d.Q2_eq:.5g}",
        f"  shear rate {d.shear_rate:g}, dt = {d.dt:.5g} (limit {d.dt_limit:.4g}), {d.n_steps} steps, "
        f"time series every {d.timeseries_every} steps",
        f"  MPI: slabs along y, at most {max_ranks(d.lengths, d.cutoff, d.skin)} ranks (slab >= rc + skin)",
        (f"  dumbbells: conformation tensor per particle (the K -> infinity limit), Hookean; "
         f"{d.dumbbells_per_particle} passive tracer sample(s) per particle"
         + (f"; conformation diffusivity D_c = {d.conformation_diffusivity:.4g} L0^2/lambda_H"
            if d.conformation_diffusivity > 0 else "") if d.conformation else
         f"  dumbbells: {d.dumbbells_per_particle} per particle, "
         + (f"FENE b = {d.fene_b:g} (Q0 = {math.sqrt(d.Q0sq):.4g} L0)" if d.spring_id == 1 else "Hookean")),
    ]
    if d.non_isothermal:
        s.append(f"  energy: non-isothermal, c_v = {d.c_v:.5g} v0^2/T0, kappa = {d.conductivity:.5g}, "
                 f"{'ideal solvent P = rho R T' if d.ideal_pressure else 'P = c_s^2 rho (independent of T)'}, "
                 f"thermal diffusivity {d.conductivity / d.c_v:.4g} L0^2/lambda_H")
    if d.diffusion:
        s.append(f"  polymer diffusion (Eq. 53): D_p = {d.diffusivity:.5g} L0^2/lambda_H "
                 f"(Eq. 54 value kB T0/zeta = C2^2/4 = {0.25 * d.C2 ** 2:.4g})")
    if d.particle_number_density:
        s.append("  dumbbell number density n_i = N_i^d d_i (Eq. 50)")
    if d.si:
        s.append(f"  SI: v0 = {d.si['v0']:.4g} m/s, zeta = {d.si['zeta']:.4g} kg/s, H = {d.si['H']:.4g} kg/s^2, "
                 f"n0 = {d.si['n0']:.4g} m^-3, eta_p = {d.si['eta_p_si']:.4g} Pa s, c_s = {d.si['c_s_si']:.4g} m/s")
    return "\n".join(s)
