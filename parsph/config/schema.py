"""The configuration keys: one table (SCHEMA) with each key's type, default, units and meaning.

That single table drives validation, `python -m parsph defaults` and docs/configuration.md.
Units: parsph works in the paper's reduced units: time lambda_H, length L0, density rho0 (so
the box mass is rho0 L0^D), velocity v0 = L0/lambda_H, pressure and stress rho0 v0^2,
viscosity rho0 L0 v0. With fluid.input_units = "si" (default) the physical inputs of Sec. VII B
are converted (config/units.py); with "reduced" the reduced constants are given directly.
"""
from __future__ import annotations

import copy
import dataclasses

from ..models.constitutive import LAWS
from ..models.springs import SPRINGS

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
        "background_pressure": P(0.0, float, "rho0 v0^2",
                                 "with subtract_mean_stress: a uniform pressure kept in the momentum equation after "
                                 "the box mean is taken out. It exerts no net force and none on an even arrangement; "
                                 "where particles crowd or thin out it pushes them back to even spacing (the "
                                 "regularising effect of SPH's background pressure), which keeps a sheared box from "
                                 "disordering under the noise of sample dumbbells. It also pins a weakly driven "
                                 "arrangement (a body-force flow stays at rest): for steady Lees-Edwards shear, "
                                 "refused with a body force. Too much of it makes a slowly sheared lattice "
                                 "unstable (0.1 c_s^2 rho0 at gdot = 1: python -m parsph stability finds the "
                                 "unstable modes); the smooth preset keeps 0.03 c_s^2 rho0 gdot lambda_H, at most "
                                 "0.1 c_s^2 rho0, for noisy samples in steady shear "
                                 "(docs/physics.md#background-pressure); 0 = none"),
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
                                  "'dimension': a, b correct in D (docs/physics.md#friction-in-d-dimensions); 'paper': 5 eta/3 [v + e(e.v)] of Eq. 56 in any D",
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
        "spring": P("hookean", str, "-", "spring law: " + " or ".join(s.description for s in SPRINGS.values()),
                    tuple(SPRINGS)),
        "fene_b": P(50.0, float, "1", "FENE extensibility b = H Q0^2/(kB T0), so Q0^2 = b C2^2 (spring = 'fene', or constitutive = 'fene_p')"),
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
        "stress_estimator": P("sample_mean", str, "-",
                              "polymer stress of the K samples (representation = 'samples'): 'sample_mean' = "
                              "(1/K) sum f(Q) Q Q (the paper's estimator); 'control_variate' = the same mean "
                              "with its noise taken out by shadow samples of a closed moment equation (Hookean: "
                              "the conformation tensor; FENE: FENE-P), unbiased, isothermal model without "
                              "diffusion (docs/physics.md#variance-reduced-polymer-stress)",
                              ("sample_mean", "control_variate")),
        "sample_noise": P("independent", str, "-",
                          "deviates of the K samples: 'independent' = per particle (the paper's model: sample k "
                          "of particle i keyed by (seed, step, i, k)); 'shared' = sample k of every particle gets "
                          "the same deviates (Brownian configuration fields): each particle's samples are still "
                          "exact realisations, but their estimation error is smooth in space, so a homogeneous "
                          "flow feels no force from it (docs/physics.md#variance-reduced-polymer-stress)",
                          ("independent", "shared")),
        "constitutive": P("oldroyd_b", str, "-",
                          "constitutive law of the conformation tensor (representation = 'conformation'): "
                          "'oldroyd_b' (Hookean dumbbells, the paper's model), 'fene_p' (FENE-P, extensibility "
                          "polymer.fene_b), 'giesekus' (mobility polymer.giesekus_alpha); "
                          "docs/physics.md#constitutive-laws-of-the-conformation-tensor", tuple(LAWS)),
        **{key: P(*spec) for law in LAWS.values() for key, spec in law.keys.items()},
        "conformation_diffusivity": P(0.0, float, "L0^2/lambda_H",
                                      "diffusion D_c lap(c) added to the conformation equation (not in the paper; "
                                      "representation = 'conformation' only): a numerical stress diffusion that damps "
                                      "the lattice-scale polymer mode of the sheared SPH lattice (docs/physics.md#the-smooth-discretisation, item 6); "
                                      "leaves any uniform c, hence homogeneous shear, exactly unchanged; 0 = off"),
        "diffusion": P(False, bool, "-", "polymer diffusion: N_i^d evolves by Eq. 53 (as corrected in docs/physics.md#eqs-53-55-the-diffusion-of-dumbbells)"),
        "diffusivity": P(0.0, float, "L0^2/lambda_H",
                         "dumbbell diffusivity D_p (reduced units in both modes); 0 = Eq. 54: kB T0/zeta = C2^2/4"),
        "diffusion_spring_term": P(False, bool, "-",
                                   "include V^d(Q)/T in mu^d/T (Eq. 46 in full); it drives N_i towards exp(-V/kB T) of "
                                   "each particle's own Q and makes N_i stiff with one Q per particle (docs/physics.md#dumbbell-number-diffusion: "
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
                      "of T: not from one entropy, for heat-conduction tests, docs/validation.md#energy-equation)",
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
    "walls": {
        "kind": P("none", str, "-",
                  "solid boundaries: 'none' (periodic in y); 'channel' = plane walls normal to y at y = 0 and y = Ly, "
                  "the fluid filling the box between them, each wall `layers` lattice rows of fixed solid particles "
                  "that carry the velocity, density and polymer stress extrapolated from the fluid (no slip, no "
                  "penetration; docs/physics.md#walls); exclusive with Lees-Edwards shear (lees_edwards.shear_rate = 0)",
                  ("none", "channel")),
        "layers": P(0, int, "1", "solid lattice rows per wall; 0 = enough to fill the kernel support, ceil(rc/dy)"),
        "velocity_bottom": P(0.0, float, "v0", "x velocity of the wall at y = 0 (plane Couette: the plates' speeds)"),
        "velocity_top": P(0.0, float, "v0", "x velocity of the wall at y = Ly"),
        "cylinders": P([], list, "L0", "fixed solid circular cylinders along z (2D: disks), as (x, y, radius) triples "
                       "[x0, y0, R0, x1, y1, R1, ...], in the channel or in a periodic box (walls.kind = 'none'); "
                       "the fluid's lattice sites inside them are left out (so the fluid has fewer particles than "
                       "sph.n_particles, the lattice's sites) and the sites within rc of their surface become "
                       "solid particles; each at least 4 lattice spacings in radius and clear of the walls"),
        "temperature": P([], list, "T0", "energy.model = 'non_isothermal': the temperature of each body [bottom, top, "
                         "cylinder 0, ...] (fixed: the solid particles carry the temperature line through it, as "
                         "for the velocity); [] = every body adiabatic (no heat crosses its surface)"),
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


def defaults() -> dict:
    return {s: {k: copy.deepcopy(p.default) for k, p in keys.items()} for s, keys in SCHEMA.items()}
