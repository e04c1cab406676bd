#!/usr/bin/env python
"""Lattice-corrected reference for the start-up of the sinusoidal body-force flow, and the comparison
of parsph against it.

Case. The paper's 2D box (the defaults of the configuration: unit box, 2500 particles on a 50 x 50
square lattice, rc = 0.08), a plain periodic box (lees_edwards.shear_rate = 0), the body acceleration
f = g sin(k y) e_x with k = 2 pi/Ly (body_force.kind = "sinusoidal"), fluid at rest at t = 0. In the
continuum the flow stays unidirectional, v = u(y, t) e_x, and the only Fourier mode excited is
u = U(t) sin(k y). The question is how U(t) of the particle model compares with the solution of the
continuum equations once the discrete operators of the particle lattice are put in.

Units: the paper's reduced units, time lambda_H, length L0, density rho0 (= 1), velocity
v0 = L0/lambda_H, stress rho0 v0^2; g in L0/lambda_H^2, nu = eta/rho0 in L0^2/lambda_H.

What this program computes independently of parsph's physics: it has its own Lucy and Wendland C2
kernel formulas (docs/physics.md, "Particles and kernels"), its own pair sums over the neighbours of
one lattice site and its own time integration. It reads a parsph configuration through parsph.config
(load_discretised, resolve) for the parameters only: lattice shape and spacing, particle mass, rc,
kernel, density form, viscosity, C2, C4, conformation diffusivity and the time step of the run.

Why one site suffices. The solver starts from a cell-centred square lattice of spacing h, every
particle with the same mass m = V/N. With u_i = U sin(k y_i) the velocity depends on the row only, so
every particle of a row sees the same neighbourhood: the set of separations s = x_j - x_i (all lattice
vectors with 0 < |s| < rc; rc < L/2, so no particle is its own neighbour through the periodic images).
Because the lattice is symmetric under s -> -s (and s_x -> -s_x), the odd parts of every sum below
vanish and sin(k y), cos(k y) are exact eigenfunctions of the discrete operators (k = 2 pi/Ly fits
the periodic lattice exactly). Density: with `sph.density = "continuity"` the solver starts from
rho = rho0 and the continuity rate, -rho sum_j (m/rho_j) F (x_ij . v_ij), is odd in s_x for a flow
along x that varies along y, so rho stays rho0; with `"summation"` every particle has
rho_lat = m [W(0) + sum_s W(|s|)] (slightly above rho0, e.g. 1.0006 for Lucy at rc = 4 h).

Friction (the viscous operator). parsph's friction acceleration (docs/physics.md, "Friction in D
dimensions"; Eq. 56 with the dimension-correct a, a b, or the printed 5 eta/3 with
fluid.viscous_coefficients = "paper") is
    dv_i/dt = - sum_j m F_ij/(rho_i rho_j) [a v_ij + a b (e_ij . v_ij) e_ij],    F = -W'(r)/r.
Its x component for u = U sin(k y), with u_j = U [sin(k y_i) cos(k s_y) + cos(k y_i) sin(k s_y)]:
    du_i/dt = -(m/rho_lat^2) sum_s F(|s|) [a + a b s_x^2/|s|^2] (1 - cos k s_y) u_i  =: -nu k^2 R_lat u_i,
    R_lat = (m/rho_lat^2) sum_s F(|s|) [a + a b s_x^2/|s|^2] (1 - cos k s_y) / (nu k^2),   nu = eta/rho0.
(The y component, a b s_x s_y/|s|^2 (...), is odd in s_x and vanishes.) In the continuum limit
(m/rho) sum_s -> int ds, and R_lat -> R_cont = int F [a + a b s_x^2/s^2] (1 - cos k s_y) ds/(eta k^2),
which for a b = 0 is the continuum-kernel factor R(k) = 2 int F (1 - cos k s_y) ds/k^2
(docs/validation.md, Conventions), and -> 1 for k rc -> 0 because a/2 + a b/(2 (D + 2)) = eta.

Newtonian start-up (polymer.stress_feedback = false): dU/dt = g - lambda U, lambda = nu k^2 R_lat, so
    U(t) = g/(nu k^2 R_lat) (1 - exp(-nu k^2 R_lat t)).

Time integration. parsph's step (parsph/stepper.py, docs/physics.md "Time integration") is a
kick-drift-kick with the pair rates evaluated once per step from the predicted velocity
v_pred = v^n + dt a^n: a^{n+1} = a(v_pred^{n+1}), v^{n+1} = v^n + dt/2 (a^n + a^{n+1}), and a^0 is
evaluated from the initial state (v^0 = 0, so a^0 = g). For the linear mode this is a linear
recursion of (U^n, a^n) that the program iterates exactly, step by step, at the run's dt ("discrete"
reference); its difference from the exponential above is of relative order (lambda dt)^2 ~ 1e-7, so
the two agree far below the tolerances (both are printed).

Oldroyd-B with polymer feedback (polymer.stress_feedback = true, Hookean dumbbells, conformation tensor
or K sample dumbbells, whose mean obeys the same equation). The conformation c = C2^2 1 + C(t) cos(k y)
(e_x e_y + e_y e_x) + ...: with G = grad v (G[a, b] = d_a v_b), dc/dt = G^T c + c G - (c - C2^2 1)
gives for the shear component dC/dt = C2^2 gamma - C, where gamma cos(k y) is the SPH velocity
gradient G[1, 0]. The flow is unidirectional, so c_yy stays C2^2 and this is exact at any amplitude in
the continuum; c_xx - C2^2 = O(gamma^2) enters the x momentum only through d_x, which vanishes. Two more
lattice factors:
  * the SPH velocity gradient (Eq. 28), gradv_i = (m/rho_i) sum_j F_ij x_ij (x) v_ij, whose [1, 0]
    component for u = U sin(k y) is U k cos(k y_i) G_lat with
        G_lat = (m/rho_lat) sum_s F(|s|) s_y sin(k s_y) / k;
  * the divergence of the polymer stress in the momentum equation, sum_j m F_ij (S_i + S_j) . x_ij with
    S = Pi/rho^2 and Pi_xy = -C4 c_xy: for c_xy = C cos(k y) its x component is -C4 C k D_lat sin(k y_i),
        D_lat = (m rho0/rho_lat^2) sum_s F(|s|) s_y sin(k s_y) / k   (= G_lat rho0/rho_lat).
  Both tend to the continuum-kernel gradient factor G(k) = int F s_y sin(k s_y) ds/k. With the smooth
  preset's conformation diffusion D_c lap(c) (Brookshaw's form 2 sum_j (m/rho_j) F_ij (c_j - c_i)) the
  shear component also decays at D_c k^2 B_lat,
        B_lat = 2 (m/rho_lat) sum_s F(|s|) (1 - cos k s_y) / k^2.
  The linear system for (U, C):
        dU/dt = g - nu k^2 R_lat U - C4 k D_lat C
        dC/dt = C2^2 k G_lat U - (1 + D_c k^2 B_lat) C,        U(0) = C(0) = 0,
  is integrated exactly, x(t) = x_ss + expm(A t) (x(0) - x_ss) with a scaling-and-squaring Taylor
  matrix exponential. Continuum check: the steady state U = g/(k^2 (nu R + C3 G^2)) with C3 = C4 C2^2 =
  eta_p. The polymer shear stress mode is tau_xy = -C4 C cos(k y). The "discrete" reference iterates
  the solver's step for this system too: predictor velocity, the conformation's explicit diffusion step
  with lap(c^n), then its Strang update (advection by M = 1 + (dt/2) G over dt/2, exact relaxation e^-dt
  over dt, advection over dt/2) with the gradient of the last rate evaluation held fixed, then the rates
  (a, gradient) from the predicted velocity and the new c, and the final kick.

Checks (tests/test_body_force_lattice.py): the sums tend to the continuum-kernel factors as rc/h grows
(the `convergence` command prints the table), and on the solver's initial lattice they are its own first
rate evaluation (acceleration, velocity gradient, conformation Laplacian, density).

What the reference leaves out: the particles do not stay on the lattice. Each row moves with its own
velocity, so neighbouring rows slide past each other (relative strain k U t cos(k y), several units by
t = 15 at g = 0.05); on a slid lattice the sums above take other values, the summation density varies
with the offsets of the rows, and a background or lattice pressure exerts forces that vanish only on
the perfect lattice. The comparison measures how much this matters.

Measurement (the `compare` command). `python -m parsph run` with the case's --set items (and the
user's, which win) writes snapshots at `--outputs` times; U(t) is the least-squares coefficient of
sin(k y) in a fit of v_x over all particles to [sin(k y), cos(k y), 1], and C(t) that of cos(k y) in a
fit of the particles' c_xy (the conformation tensor, or (1/K) sum_alpha Q_x Q_y of the samples). The
deviations are U/U_ref - 1 and C/C_ref - 1 against the discrete reference, and the largest rms
displacement of the particles across the rows (y minus the y of their initial site) tells how far the
arrangement left the lattice. With sample dumbbells feeding back the run is stochastic: --replicas R
runs the seeds run.seed, run.seed + 1, ... and reports the mean and its standard error.

usage:
  python tools/body_force_lattice.py factors [--discretisation smooth|paper] [--set KEY=VALUE ...]
  python tools/body_force_lattice.py reference [--discretisation ...] [--set ...] [--magnitude G] [--t-end T]
  python tools/body_force_lattice.py compare [--discretisation ...] [--set ...] [--magnitude G] [--t-end T]
                                             [--outputs N] [--out DIR] [--keep] [--np N] [--replicas R]
  python tools/body_force_lattice.py all [--out DIR] [--json FILE]   # every case of docs/validation.md, one table
  python tools/body_force_lattice.py convergence          # R_lat, G_lat against the continuum, rc/h = 2..16
  python tools/body_force_lattice.py refinement           # Oldroyd-B at 50^2, 70^2, 100^2 against the continuum
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# --- kernels (docs/physics.md, "Particles and kernels"), written here, not imported -------------------


def kernel_norm(kernel, dim, rc):
    """c_w [L0^-D] such that int W = 1."""
    table = {("lucy", 2): 5.0 / (math.pi * rc ** 2), ("lucy", 3): 105.0 / (16.0 * math.pi * rc ** 3),
             ("wendland_c2", 2): 7.0 / (math.pi * rc ** 2), ("wendland_c2", 3): 21.0 / (2.0 * math.pi * rc ** 3)}
    try:
        return table[(kernel, dim)]
    except KeyError:
        raise ValueError(f"kernel {kernel!r} in {dim}D: use lucy or wendland_c2 in 2D or 3D") from None


def kernel_W(kernel, dim, rc, r):
    """W(r) [L0^-D], zero for r >= rc: Lucy c_w (1 + 3q)(1 - q)^3, Wendland C2 c_w (1 + 4q)(1 - q)^4."""
    r = np.asarray(r, dtype=float)
    q = np.minimum(r / rc, 1.0)
    cw = kernel_norm(kernel, dim, rc)
    if kernel == "lucy":
        return cw * (1.0 + 3.0 * q) * (1.0 - q) ** 3
    return cw * (1.0 + 4.0 * q) * (1.0 - q) ** 4


def kernel_F(kernel, dim, rc, r):
    """F(r) = -W'(r)/r [L0^-D-2] >= 0, zero for r >= rc: Lucy 12 c_w (1 - q)^2/rc^2, Wendland 20 c_w (1 - q)^3/rc^2."""
    r = np.asarray(r, dtype=float)
    q = np.minimum(r / rc, 1.0)
    cw = kernel_norm(kernel, dim, rc)
    if kernel == "lucy":
        return 12.0 * cw * (1.0 - q) ** 2 / rc ** 2
    return 20.0 * cw * (1.0 - q) ** 3 / rc ** 2


def friction_coefficients(dim, eta, bulk=0.0, form="dimension"):
    """(a, a b) of the friction force: 'dimension' a = (D + 2) eta/D - zeta_b, a b = (D + 2)(zeta_b + (D - 2) eta/D);
    'paper' a = a b = 5 eta/3 (Eq. 56 as printed)."""
    if form == "paper":
        return 5.0 * eta / 3.0, 5.0 * eta / 3.0
    return (dim + 2) * eta / dim - bulk, (dim + 2) * (bulk + (dim - 2) * eta / dim)


# --- lattice sums ------------------------------------------------------------------------------------


def lattice_neighbours(spacing, rc):
    """Separations s (n, D) [L0] of a simple (cubic) lattice with the given spacings, 0 < |s| < rc."""
    spacing = np.asarray(spacing, dtype=float)
    reach = [int(math.ceil(rc / h)) for h in spacing]
    axes = [np.arange(-n, n + 1) * h for n, h in zip(reach, spacing)]
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    r = np.linalg.norm(grid, axis=1)
    return grid[(r > 0.0) & (r < rc)]


def lattice_factors(kernel, dim, rc, spacing, mass, k, eta, visc_a, visc_ab, density, rho0=1.0):
    """The lattice factors of the shear mode u_x = sin(k y) on the perfect lattice (module docstring).

    density: 'continuity' (rho = rho0) or 'summation' (rho = m [W(0) + sum_s W]). Returns a dict with
    rho (the lattice density), R_lat (friction), G_lat (SPH gradient), D_lat (stress divergence),
    B_lat (Brookshaw Laplacian), the neighbour count and the sums' continuum limits R_cont, G_cont, B_cont.
    """
    s = lattice_neighbours(spacing, rc)
    r = np.linalg.norm(s, axis=1)
    F = kernel_F(kernel, dim, rc, r)
    if density == "summation":
        rho = mass * (kernel_W(kernel, dim, rc, 0.0) + np.sum(kernel_W(kernel, dim, rc, r)))
    elif density == "continuity":
        rho = rho0
    else:
        raise ValueError(f"density {density!r}: use continuity or summation")
    sy, sx = s[:, 1], s[:, 0]
    nu = eta / rho0
    one_minus_cos = 1.0 - np.cos(k * sy)
    fric = np.sum(F * (visc_a + visc_ab * sx * sx / (r * r)) * one_minus_cos)
    grad = np.sum(F * sy * np.sin(k * sy))
    lap = np.sum(F * one_minus_cos)
    out = {
        "rho": float(rho),
        "neighbours": int(len(s)),
        "R_lat": float(mass / rho ** 2 * fric / (nu * k * k)),
        "G_lat": float(mass / rho * grad / k),
        "D_lat": float(mass * rho0 / rho ** 2 * grad / k),
        "B_lat": float(2.0 * mass / rho * lap / (k * k)),
    }
    out.update(continuum_factors(kernel, dim, rc, k, eta, visc_a, visc_ab))
    return out


def continuum_factors(kernel, dim, rc, k, eta, visc_a, visc_ab, n_quad=2000):
    """The continuum limits of the lattice sums (m/rho) sum_s -> int ds, by midpoint quadrature in polar
    (2D) or spherical (3D) coordinates: R_cont (friction, over eta k^2), G_cont (gradient), B_cont (Laplacian)."""
    r = (np.arange(n_quad) + 0.5) * rc / n_quad
    dr = rc / n_quad
    F = kernel_F(kernel, dim, rc, r)
    if dim == 2:
        th = (np.arange(n_quad) + 0.5) * 2.0 * math.pi / n_quad
        y = np.outer(r, np.sin(th))
        x = np.outer(r, np.cos(th))
        w = (F * r * dr)[:, None] * (2.0 * math.pi / n_quad) * np.ones_like(th)[None, :]
        cos2 = (x / r[:, None]) ** 2
    else:
        mu = (np.arange(n_quad) + 0.5) * 2.0 / n_quad - 1.0  # cos of the polar angle about y
        y = np.outer(r, mu)
        w = (F * r * r * dr)[:, None] * (2.0 / n_quad) * 2.0 * math.pi * np.ones_like(mu)[None, :]
        cos2 = np.broadcast_to(0.5 * (1.0 - mu * mu), y.shape)  # s_x^2/s^2 averaged over the azimuth
    omc = 1.0 - np.cos(k * y)
    return {"R_cont": float(np.sum(w * (visc_a + visc_ab * cos2) * omc) / (eta * k * k)),
            "G_cont": float(np.sum(w * y * np.sin(k * y)) / k),
            "B_cont": float(2.0 * np.sum(w * omc) / (k * k))}


# --- the case's parameters from a parsph configuration -----------------------------------------------

CASE_SETS = ("body_force.kind=sinusoidal", "lees_edwards.shear_rate=0", "run.progress_seconds=0",
             "output.checkpoint_wall_hours=0")


def case_assignments(user_sets, magnitude, t_end, outputs):
    """--set items of the case, the user's items winning over the case's by key."""
    times = [round(t_end * (i + 1) / outputs, 10) for i in range(outputs)]
    base = list(CASE_SETS) + [f"body_force.magnitude={magnitude}", f"run.t_end={t_end}",
                              f"output.snapshot_times=[{', '.join(repr(t) for t in times)}]"]
    named = {a.split("=", 1)[0].strip() for a in user_sets}
    return [a for a in base if a.split("=", 1)[0] not in named] + list(user_sets)


def case_parameters(discretisation, assignments):
    """The parameters of the case from parsph.config (nothing else of parsph is used)."""
    from parsph.config.presets import load_discretised
    from parsph.config.resolve import resolve
    cfg = load_discretised(None, assignments, discretisation)
    d = resolve(cfg)
    bf = cfg["body_force"]
    if bf["kind"] != "sinusoidal":
        raise SystemExit(f"body_force.kind = {bf['kind']!r}: this reference is for 'sinusoidal'")
    if d.max_shear_rate != 0.0:
        raise SystemExit("lees_edwards.shear_rate must be 0 (a plain periodic box) for this case")
    po = cfg["polymer"]
    visc_form = cfg["fluid"]["viscous_coefficients"]
    a, ab = friction_coefficients(d.dim, d.eta, d.bulk_viscosity, visc_form)
    if not (math.isclose(a, d.visc_a, rel_tol=1e-12, abs_tol=1e-15)
            and math.isclose(ab, d.visc_ab, rel_tol=1e-12, abs_tol=1e-15)):
        print(f"warning: friction (a, a b) = ({a}, {ab}) from docs/physics.md, the solver resolves "
              f"({d.visc_a}, {d.visc_ab}); using the solver's", file=sys.stderr)
        a, ab = d.visc_a, d.visc_ab
    feedback = bool(po["stress_feedback"])
    if feedback and not (po["spring"] == "hookean" and po["constitutive"] == "oldroyd_b"
                         and cfg["energy"]["model"] == "isothermal" and not po["diffusion"]):
        raise SystemExit("with polymer.stress_feedback the reference is for Hookean/Oldroyd-B, isothermal, "
                         "without dumbbell diffusion")
    k = 2.0 * math.pi / d.lengths[1]
    return {
        "discretisation": discretisation, "kernel": cfg["sph"]["kernel"], "density": cfg["sph"]["density"],
        "dim": d.dim, "rc": d.cutoff, "spacing": tuple(d.spacing), "lattice": tuple(d.lattice),
        "lengths": tuple(d.lengths), "seed": int(cfg["run"]["seed"]), "mass": d.mass, "rho0": d.rho0,
        "eta": d.eta, "visc_a": a, "visc_ab": ab, "visc_form": visc_form, "k": k, "Ly": d.lengths[1],
        "g": float(bf["magnitude"]), "t_end": float(cfg["run"]["t_end"]), "dt": d.dt,
        "feedback": feedback, "representation": po["representation"], "K": d.dumbbells_per_particle,
        "C2": d.C2, "C4": d.C4, "C3": d.C3, "D_c": d.conformation_diffusivity,
        "pressure_offset": d.pressure_offset, "C5": d.C5,
        "subtract_mean_stress": bool(cfg["sph"]["subtract_mean_stress"]),
        "snapshot_times": list(cfg["output"]["snapshot_times"]),
    }


def factors_of(p):
    return lattice_factors(p["kernel"], p["dim"], p["rc"], p["spacing"], p["mass"], p["k"], p["eta"],
                           p["visc_a"], p["visc_ab"], p["density"], p["rho0"])


# --- references ------------------------------------------------------------------------------------------


def expm(A):
    """Matrix exponential by scaling and squaring of a degree-20 Taylor polynomial (small matrices)."""
    A = np.asarray(A, dtype=float)
    norm = np.max(np.sum(np.abs(A), axis=1))
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0 else 0
    B = A / 2.0 ** s
    E = np.eye(len(A))
    term = np.eye(len(A))
    for n in range(1, 21):
        term = term @ B / n
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def linear_system(p, f):
    """(A, b) of dx/dt = A x + b for x = (U, C): the module docstring's mode equations."""
    k, nu = p["k"], p["eta"] / p["rho0"]
    lam = nu * k * k * f["R_lat"]
    if not p["feedback"]:
        return np.array([[-lam, 0.0], [0.0, -1.0]]), np.array([p["g"], 0.0])
    beta = p["C4"] * k * f["D_lat"] / p["rho0"]
    relax = 1.0 + p["D_c"] * k * k * f["B_lat"]
    A = np.array([[-lam, -beta], [p["C2"] ** 2 * k * f["G_lat"], -relax]])
    return A, np.array([p["g"], 0.0])


def continuous_reference(p, f, times):
    """U(t), C(t) of the mode equations, exact (matrix exponential); (n_t, 2)."""
    A, b = linear_system(p, f)
    x_ss = -np.linalg.solve(A, b)
    return np.array([x_ss + expm(A * t) @ (-x_ss) for t in times])


def discrete_reference(p, f, steps):
    """U, C after the given step counts of the solver's step applied to the mode (module docstring); (n, 2)."""
    k, nu, dt = p["k"], p["eta"] / p["rho0"], p["dt"]
    lam = nu * k * k * f["R_lat"]
    beta = p["C4"] * k * f["D_lat"] / p["rho0"] if p["feedback"] else 0.0
    kG = k * f["G_lat"]
    c2 = p["C2"] ** 2
    diff = 1.0 - dt * p["D_c"] * k * k * f["B_lat"]
    decay = math.exp(-dt)
    g = p["g"]
    # affine map of z = (U, a, C, gamma) over one step
    M = np.zeros((4, 4))
    # v_pred = U + dt a; C' = decay (diff C + dt/2 c2 gamma) + dt/2 c2 gamma; gamma' = kG v_pred;
    # a' = g - lam v_pred - beta C'; U' = U + dt/2 (a + a')
    vp = np.array([1.0, dt, 0.0, 0.0])
    Cn = np.array([0.0, 0.0, decay * diff, (decay + 1.0) * 0.5 * dt * c2])
    an = -lam * vp - beta * Cn
    M[0] = np.array([1.0, 0.5 * dt, 0.0, 0.0]) + 0.5 * dt * an
    M[1] = an
    M[2] = Cn
    M[3] = kG * vp
    c = np.array([0.5 * dt * g, g, 0.0, 0.0])
    z = np.array([0.0, g, 0.0, 0.0])  # a^0 = g from the state at rest
    steps = np.asarray(steps, dtype=np.int64)
    out = np.zeros((len(steps), 2))
    order = np.argsort(steps)
    done = 0
    for idx in order:
        for _ in range(int(steps[idx]) - done):
            z = M @ z + c
        done = int(steps[idx])
        out[idx] = z[0], z[2]
    return out


# --- measurement -----------------------------------------------------------------------------------------


def project(y, values, k):
    """Least-squares coefficients of values on [sin(k y), cos(k y), 1] over all particles."""
    M = np.column_stack([np.sin(k * y), np.cos(k * y), np.ones_like(y)])
    coef, *_ = np.linalg.lstsq(M, values, rcond=None)
    return coef


def read_snapshots(run_dir, k, lattice, lengths):
    """Per snapshot of run_dir/snapshots: time, step, U (sin coefficient of v_x), the cos and constant
    coefficients of v_x, C (cos coefficient of c_xy) and the particles' rms displacement across the rows,
    dy_rms [L0] (y minus the y of the particle's initial lattice site: the solver's cell-centred lattice,
    particle id = C order of the site index)."""
    import h5py
    spacing = np.asarray(lengths, dtype=float) / np.asarray(lattice)
    rows = []
    for path in sorted((Path(run_dir) / "snapshots").glob("snap_*.h5")):
        with h5py.File(path, "r") as h:
            t = float(h.attrs["time"])
            step = int(h.attrs["step"])
            gid = h["id"][()]
            y = h["r"][:, 1]
            vx = h["v"][:, 0]
            if "conformation" in h:
                cxy = h["conformation"][:, 0, 1]
            else:
                Q = h["Q"][()]
                if Q.ndim == 2:
                    Q = Q[:, None, :]
                cxy = np.mean(Q[:, :, 0] * Q[:, :, 1], axis=1)
        site = np.stack(np.unravel_index(gid, lattice), axis=1)
        y0 = (site[:, 1] + 0.5) * spacing[1]
        Ly = lengths[1]
        dy = (y - y0 + 0.5 * Ly) % Ly - 0.5 * Ly
        cu = project(y, vx, k)
        cc = project(y, cxy, k)
        rows.append({"time": t, "step": step, "U": float(cu[0]), "U_cos": float(cu[1]), "U_const": float(cu[2]),
                     "C": float(cc[1]), "dy_rms": float(np.sqrt(np.mean(dy * dy)))})
    return rows


def run_solver(discretisation, assignments, out_dir, n_ranks=1):
    cmd = [sys.executable, "-m", "parsph", "run", "--out", str(out_dir), "--overwrite",
           "--discretisation", discretisation]
    for a in assignments:
        cmd += ["--set", a]
    if n_ranks > 1:
        launcher = str(Path(sys.executable).parent / "mpiexec")
        cmd = [launcher, "-n", str(n_ranks), sys.executable, "-m", "mpi4py"] + cmd[1:]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("NUMBA_NUM_THREADS", "1")
    t0 = time.time()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        sys.stderr.write(res.stdout[-4000:] + res.stderr[-4000:])
        raise SystemExit(f"the run failed (exit code {res.returncode}): {' '.join(cmd)}")
    return time.time() - t0


def compare(discretisation, user_sets, magnitude, t_end, outputs, out_dir=None, keep=False, n_ranks=1, label=None,
            replicas=1):
    """Run the case (replicas > 1: with run.seed, seed + 1, ...) and compare the (mean) U(t), and C(t) with
    feedback, with the references; returns a result dict."""
    assignments = case_assignments(user_sets, magnitude, t_end, outputs)
    p = case_parameters(discretisation, assignments)
    f = factors_of(p)
    tmp = None
    if out_dir is None:
        tmp = tempfile.mkdtemp(prefix="body_force_lattice_")
        out_dir = Path(tmp) / "run"
    out_dir = Path(out_dir)
    wall = 0.0
    runs = []
    for r in range(replicas):
        extra = [f"run.seed={p['seed'] + r}"] if replicas > 1 else []
        folder = out_dir if replicas == 1 else out_dir / f"seed_{p['seed'] + r}"
        wall += run_solver(discretisation, [a for a in assignments if not a.startswith("run.seed=")] + extra
                           if extra else assignments, folder, n_ranks)
        runs.append(read_snapshots(folder, p["k"], p["lattice"], p["lengths"]))
    if tmp is not None and not keep:
        shutil.rmtree(tmp, ignore_errors=True)
    rows = runs[0]
    times = np.array([r["time"] for r in rows])
    steps = np.array([r["step"] for r in rows])
    cont = continuous_reference(p, f, times)
    disc = discrete_reference(p, f, steps)
    Us = np.array([[r["U"] for r in run] for run in runs])
    Cs = np.array([[r["C"] for r in run] for run in runs])
    U, C = Us.mean(axis=0), Cs.mean(axis=0)
    se = (lambda a: a.std(axis=0, ddof=1) / math.sqrt(len(a))) if replicas > 1 else (lambda a: np.zeros(a.shape[1]))
    devU = U / disc[:, 0] - 1.0
    res = {"label": label or describe(discretisation, user_sets), "discretisation": discretisation,
           "sets": list(user_sets), "params": {k_: v for k_, v in p.items() if k_ != "snapshot_times"},
           "factors": f, "wall_seconds": wall, "replicas": replicas, "times": times.tolist(), "U": U.tolist(),
           "U_se": se(Us).tolist(), "U_ref": disc[:, 0].tolist(), "U_ref_continuous": cont[:, 0].tolist(),
           "dev_U": devU.tolist(), "max_dev_U": float(np.max(np.abs(devU))),
           "se_dev_U": (se(Us) / np.abs(disc[:, 0])).tolist(),
           "U_cos_max": float(max(abs(r["U_cos"]) for run in runs for r in run)),
           "U_const_max": float(max(abs(r["U_const"]) for run in runs for r in run)),
           "dy_rms_max": float(max(r["dy_rms"] for run in runs for r in run)) / p["spacing"][1],
           "discrete_vs_continuous": float(np.max(np.abs(disc[:, 0] / cont[:, 0] - 1.0))),
           "U_ref_no_lattice": (newtonian_continuum(p, times) if not p["feedback"] else None)}
    if p["feedback"]:
        devC = C / disc[:, 1] - 1.0
        res.update({"C": C.tolist(), "C_ref": disc[:, 1].tolist(), "dev_C": devC.tolist(),
                    "max_dev_C": float(np.max(np.abs(devC))), "se_dev_C": (se(Cs) / np.abs(disc[:, 1])).tolist()})
    return res


def newtonian_continuum(p, times):
    """U(t) with the continuum-kernel factor instead of the lattice's (for information)."""
    f = continuum_factors(p["kernel"], p["dim"], p["rc"], p["k"], p["eta"], p["visc_a"], p["visc_ab"])
    lam = p["eta"] / p["rho0"] * p["k"] ** 2 * f["R_cont"]
    return (p["g"] / lam * -np.expm1(-lam * np.asarray(times))).tolist()


def describe(discretisation, user_sets):
    return " ".join([discretisation] + [s for s in user_sets])


def print_result(res, file=sys.stdout):
    p, f = res["params"], res["factors"]
    print(f"case: --discretisation {res['discretisation']} " + " ".join(f"--set {s}" for s in res["sets"]), file=file)
    print(f"  kernel {p['kernel']}, density {p['density']} (rho_lat = {f['rho']:.6f}), friction a = {p['visc_a']:.4g}, "
          f"a b = {p['visc_ab']:.4g}, g = {p['g']}, dt = {p['dt']:.6g}, feedback {p['feedback']}, "
          f"{p['representation']}" + (f" K = {p['K']}" if p['representation'] == 'samples' else "")
          + (f", D_c = {p['D_c']}" if p['D_c'] else ""), file=file)
    print(f"  R_lat = {f['R_lat']:.6f} (continuum {f['R_cont']:.6f}), G_lat = {f['G_lat']:.6f}, D_lat = "
          f"{f['D_lat']:.6f} (continuum {f['G_cont']:.6f}), B_lat = {f['B_lat']:.6f}", file=file)
    hdr = "     t      U_meas      U_ref       dev"
    if "C" in res:
        hdr += "       -C4 C_meas   -C4 C_ref    dev"
    print(hdr, file=file)
    for i, t in enumerate(res["times"]):
        se = f" +- {100 * res['se_dev_U'][i]:.3f}" if res["replicas"] > 1 else ""
        line = f"  {t:6.3f}  {res['U'][i]:.6e} {res['U_ref'][i]:.6e} {100 * res['dev_U'][i]:+7.3f}{se} %"
        if "C" in res:
            C4 = p["C4"]
            se = f" +- {100 * res['se_dev_C'][i]:.3f}" if res["replicas"] > 1 else ""
            line += (f"   {-C4 * res['C'][i]:+.5e} {-C4 * res['C_ref'][i]:+.5e} {100 * res['dev_C'][i]:+7.3f}{se} %")
        print(line, file=file)
    extra = f", max |dev C| {100 * res['max_dev_C']:.3f} %" if "C" in res else ""
    reps = f" (mean of {res['replicas']} seeds, +- its SE)" if res["replicas"] > 1 else ""
    print(f"  max |dev U| {100 * res['max_dev_U']:.3f} %{extra}{reps}; |cos, const coefficients of v_x| <= "
          f"{max(res['U_cos_max'], res['U_const_max']):.2e}; largest rms displacement across the rows "
          f"{res['dy_rms_max']:.2g} spacings; discrete vs continuous reference {res['discrete_vs_continuous']:.1e}; "
          f"wall {res['wall_seconds']:.0f} s", file=file)


# --- the documented cases --------------------------------------------------------------------------------

# (label, discretisation, --set items, g, replicas): Newtonian at g = 0.05 (U -> 0.127, Wi = k U -> 0.8);
# Oldroyd-B at g = 0.01 (U -> 0.018, Wi -> 0.12: c_xx - C2^2 = 2 Wi^2 C2^2 stays below 3 %); the sample
# dumbbells with feedback are the one stochastic case (3 seeds)
SAMPLES = ["polymer.representation=samples", "polymer.dumbbells_per_particle=8"]
CASES = [
    ("Newtonian, paper", "paper", ["polymer.stress_feedback=false"], 0.05, 1),
    ("Newtonian, smooth (conformation)", "smooth", ["polymer.stress_feedback=false"], 0.05, 1),
    ("Newtonian, smooth, samples K = 8", "smooth", ["polymer.stress_feedback=false"] + SAMPLES, 0.05, 1),
    ("Oldroyd-B, smooth (conformation)", "smooth", ["polymer.stress_feedback=true"], 0.01, 1),
    ("Oldroyd-B, smooth, samples K = 8", "smooth", ["polymer.stress_feedback=true"] + SAMPLES, 0.01, 3),
]


def print_table(results, file=sys.stdout):
    """One markdown row per case; with replicas the standard error at the time of the largest deviation."""
    def worst(r, key):
        dev = np.abs(np.asarray(r[f"dev_{key}"]))
        i = int(np.argmax(dev))
        se = f" (SE {100 * r[f'se_dev_{key}'][i]:.2f} %)" if r["replicas"] > 1 else ""
        return f"{100 * dev[i]:.3f} %{se}"
    print("| case | g | R_lat | G_lat | D_lat | max dev U | max dev tau_xy | rows' rms dy / h | wall |", file=file)
    print("|---|---|---|---|---|---|---|---|---|", file=file)
    for r in results:
        f = r["factors"]
        dc = worst(r, "C") if "dev_C" in r else "-"
        print(f"| {r['label']} | {r['params']['g']} | {f['R_lat']:.5f} | {f['G_lat']:.5f} | {f['D_lat']:.5f} | "
              f"{worst(r, 'U')} | {dc} | {r['dy_rms_max']:.2g} | {r['wall_seconds']:.0f} s |", file=file)


def convergence_table(kernel="wendland_c2", rc=0.08, k=2.0 * math.pi, ratios=(2, 3, 4, 6, 8, 12, 16), dim=2):
    eta = 0.01
    a, ab = friction_coefficients(dim, eta)
    rows = []
    for n in ratios:
        h = rc / n
        f = lattice_factors(kernel, dim, rc, (h,) * dim, h ** dim, k, eta, a, ab, "summation")
        rows.append((n, f))
    return rows


# --- command line ----------------------------------------------------------------------------------------


def refinement(sides, user_sets, magnitude, t_end=15.0, outputs=12):
    """The smooth preset (conformation tensor, Oldroyd-B with feedback) at rc = 4 spacings on n x n lattices:
    U(t) against the lattice-corrected reference (which includes the conformation diffusion D_c) and against
    the continuum solution (kernel factors 1, D_c = 0). The smooth preset gives D_c in units of rc^2, so the
    second deviation should fall like rc^2 (the kernel factors and D_c k^2 both go as (k rc)^2)."""
    rows = []
    for n in sides:
        sets = [f"sph.n_particles={n * n}", f"sph.cutoff={4.0 / n!r}", f"sph.skin={0.5 / n!r}",
                "polymer.stress_feedback=true", *user_sets]
        res = compare("smooth", sets, magnitude, t_end, outputs)
        p = case_parameters("smooth", case_assignments(sets, magnitude, t_end, outputs))
        plain = dict(p, D_c=0.0)
        ones = {"R_lat": 1.0, "G_lat": 1.0, "D_lat": 1.0, "B_lat": 1.0}
        times = np.asarray(res["times"])
        U = np.asarray(res["U"])
        cont = continuous_reference(plain, ones, times)[:, 0]
        f = factors_of(p)
        # the stabilisation's own effect: the lattice-corrected solution with D_c against the one without
        bias = continuous_reference(p, f, times)[-1, 0] / continuous_reference(plain, f, times)[-1, 0] - 1.0
        dev_ref = np.max(np.abs(U / np.asarray(res["U_ref"]) - 1.0))
        dev_cont = U / cont - 1.0
        rows.append((n, p["rc"], p["D_c"], dev_ref, bias, dev_cont[-1], res["wall_seconds"]))
        print(f"n = {n}: rc = {p['rc']:.5g}, D_c = {p['D_c']:.4g}: max |U/U_lattice_ref - 1| = {100 * dev_ref:.4f} %, "
              f"D_c's effect on U(t_end) {100 * bias:+.4f} %, U/U_continuum - 1 at t = {times[-1]:g}: "
              f"{100 * dev_cont[-1]:+.4f} %", flush=True)
    print("\n  n      rc        D_c        max dev vs lattice ref   D_c's effect on U(t_end)   U/U_continuum - 1 (t_end)   wall")
    for n, rc, D_c, dr, bias, dc, wall in rows:
        print(f"  {n:<5d} {rc:<9.5g} {D_c:<10.4g} {100 * dr:>10.4f} %           {100 * bias:>+10.4f} %               "
              f"{100 * dc:>+10.4f} %            {wall:6.0f} s")
    if len(rows) > 1:
        (n0, rc0, *_r0), (n1, rc1, *_r1) = rows[0], rows[-1]
        order = math.log(abs(rows[0][4] / rows[-1][4])) / math.log(rc0 / rc1) if rows[-1][4] != 0 else math.nan
        print(f"order of D_c's effect between rc = {rc0:.4g} and {rc1:.4g}: {order:.2f} (the continuum deviation also "
              f"holds the lattice factors at a fixed rc/spacing, which do not vanish as rc -> 0)")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(sp, runs=True):
        sp.add_argument("--discretisation", choices=("smooth", "paper"), default="smooth")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a parsph configuration item (wins over the case's items)")
        sp.add_argument("--magnitude", type=float, default=0.05, help="g [L0/lambda_H^2] (default 0.05)")
        sp.add_argument("--t-end", type=float, default=15.0, help="run length [lambda_H] (default 15)")
        sp.add_argument("--outputs", type=int, default=12, help="number of snapshot times (default 12)")
        if runs:
            sp.add_argument("--out", default=None, help="run folder (default: a temporary one, deleted)")
            sp.add_argument("--keep", action="store_true", help="keep the temporary run folder")
            sp.add_argument("--np", type=int, default=1, help="MPI ranks of the run (default 1)")
            sp.add_argument("--json", default=None, help="also write the result as JSON to this file")
            sp.add_argument("--replicas", type=int, default=1,
                            help="runs with run.seed, seed + 1, ...: the mean and its standard error (for "
                                 "sample dumbbells with feedback, the only stochastic case)")

    common(sub.add_parser("factors", help="the lattice factors of a configuration"), runs=False)
    common(sub.add_parser("reference", help="the reference U(t) (and C(t)) at the output times"), runs=False)
    common(sub.add_parser("compare", help="run the solver and compare with the reference"))
    sp = sub.add_parser("all", help="every documented case, one table")
    sp.add_argument("--out", default=None, help="folder for the run folders (default: temporary, deleted)")
    sp.add_argument("--json", default=None)
    sub.add_parser("convergence", help="lattice sums against the continuum kernel factors as rc/h grows")
    sp = sub.add_parser("refinement", help="Oldroyd-B with feedback at three resolutions (rc = 4 spacings) "
                                           "against the continuum solution without stabilisation")
    sp.add_argument("--sides", default="50,70,100", help="lattice sides (default 50,70,100)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    sp.add_argument("--magnitude", type=float, default=0.01)
    args = ap.parse_args(argv)

    if args.cmd in ("factors", "reference"):
        p = case_parameters(args.discretisation, case_assignments(args.set, args.magnitude, args.t_end, args.outputs))
        f = factors_of(p)
        print(json.dumps({"params": {k: v for k, v in p.items() if k != "snapshot_times"}, "factors": f}, indent=1)
              if args.cmd == "factors" else "", end="")
        if args.cmd == "reference":
            times = np.array(p["snapshot_times"])
            steps = np.rint(times / p["dt"]).astype(np.int64)
            cont = continuous_reference(p, f, steps * p["dt"])
            disc = discrete_reference(p, f, steps)
            print("     t       U_discrete      U_continuous    C_discrete")
            for t, dd, cc in zip(steps * p["dt"], disc, cont):
                print(f"  {t:7.3f}  {dd[0]:.9e}  {cc[0]:.9e}  {dd[1]:.6e}")
        return 0
    if args.cmd == "convergence":
        for kernel in ("lucy", "wendland_c2"):
            print(f"{kernel}, 2D, rc = 0.08, k = 2 pi, summation density:")
            print("  rc/h  neighbours   R_lat      R_cont     G_lat      G_cont     rho_lat")
            for n, f in convergence_table(kernel):
                print(f"  {n:4d}  {f['neighbours']:6d}   {f['R_lat']:.6f}  {f['R_cont']:.6f}  {f['G_lat']:.6f}  "
                      f"{f['G_cont']:.6f}  {f['rho']:.6f}")
        return 0
    if args.cmd == "refinement":
        return refinement([int(v) for v in args.sides.split(",")], args.set, args.magnitude)
    if args.cmd == "compare":
        res = compare(args.discretisation, args.set, args.magnitude, args.t_end, args.outputs, args.out, args.keep,
                      args.np, replicas=args.replicas)
        print_result(res)
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=1))
        return 0
    results = []
    for label, disc, sets, g, replicas in CASES:
        out = None if args.out is None else Path(args.out) / "".join(c if c.isalnum() else "_" for c in label)
        res = compare(disc, sets, g, 15.0, 12, out, label=label, replicas=replicas)
        print_result(res)
        print()
        results.append(res)
    print_table(results)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
