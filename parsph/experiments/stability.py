#!/usr/bin/env python
"""Linear stability of the sheared SPH lattice: Bloch-mode growth rates of parsph's 2D model.

usage: python -m parsph stability [CONFIG] [--discretisation paper|smooth] [--set KEY=VALUE ...]
                                         [--rate GDOT] [--grid N | --line N] [--t-end T] [--dt DT] [--passive]

Under steady shear the square lattice moves affinely, x_n(t) = A(t) n a with A = [[1, gdot t], [0, 1]],
and every particle feels zero force (each neighbour has a mirror image). This tool linearises the
model around that state. A perturbation of Bloch form in the particle labels n,
    dx_n = xi e^{i q.n},  dv_n = eta e^{i q.n},  dc_n = gamma e^{i q.n},
obeys a small linear system with time-periodic coefficients. The labels stay fixed while the lab
neighbours change, so the aliasing of lattice-scale modes (a sheared wave's k_y is only defined
modulo the reciprocal lattice) is treated exactly. The largest Lyapunov exponent per q (RK4 with
renormalisation, averaged over the second half of [0, T]) is the mode amplitude's growth rate
[1/lambda_H]. The peculiar kinetic energy of a run grows at twice the largest rate.

Model (what parsph evolves with sph.density = summation and sph.subtract_mean_stress = true, 2D):
  pressure   m (dP_i + dP_j)/rho0^2 F x_ij, dP = c_s^2 drho, drho_i = -m sum_j F_ij x_ij . dx_ij;
  background m p_b (1/rho_i^2 + 1/rho_j^2) F x_ij (sph.background_pressure = p_b, kept when the mean
             stress is taken out): zero on the lattice; linearised, a density term
             -(2 m p_b/rho0^3)(drho_i + drho_j) F x_ij and a geometric one (2 m p_b/rho0^2) d(F x_ij);
  friction   -m F/(rho_i rho_j) [a v_ij + ab (e.v_ij) e], linearised in x_ij, v_ij, rho_i, rho_j;
  polymer    conformation tensor (representation = 'conformation'): force -(C4/rho0^2) dc . sum;
             dc/dt = dG^T c + c dG + G^T dc + dc G - dc - D_c kappa(q) dc, dG the SPH gradient's
             perturbation (positions, velocities and density); --passive drops the polymer force.
The base stress is uniform and taken out, so its geometric terms vanish. Mode amplitudes of
round-off size grow at these rates in parsph runs that start on the lattice. Measured at
gdot = 10, paper parameters (runs: half the peculiar kinetic energy's rate): Lucy + polymer,
1.41 (tool, 8x8 grid, courant 1.2: 1.42); Wendland C2 + polymer, 1.76 (tool defaults: 2.05);
Wendland C2 + polymer + D_c = 1e-3, stable to t = 40 (tool defaults: 0.117, the neutral modes'
algebraic growth).

Prints the growth rate for every q of an N x N grid over half the Brillouin zone (q_x in [0, 1/2],
q_y in [0, 1), in units of 2 pi), or of the line q_x = 0, q_y = 1/N ... 1/2 (--line N: the modes across
the rows that a background pressure destabilises in slow shear), the largest ones, and a verdict. Exit
status 0, or 2 on bad input.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from .. import config
from ..errors import ConfigError
from parsph.kernels.sph import KERNEL_IDS, f_prefactor, kernel_f, kernel_norm, kernel_w  # noqa: E402

# below this the exponent is the algebraic growth of the neutral modes (displacements that change
# no density grow linearly under shear: ln(2)/(T/2) ~ 0.1 for T = 12), not an instability
NEUTRAL_BIAS = 0.3


class LatticeModel:
    """Parameters of the linearised 2D model from a resolved parsph configuration."""

    def __init__(self, cfg: dict, shear_rate: float, passive: bool = False):
        d = config.resolve(cfg)
        if d.dim != 2:
            raise ConfigError("python -m parsph stability handles box.dim = 2")
        if abs(d.spacing[0] - d.spacing[1]) > 1e-12 * d.spacing[0]:
            raise ConfigError("python -m parsph stability needs a square lattice (equal spacings in x and y)")
        if cfg["sph"]["density"] != "summation" or not cfg["sph"]["subtract_mean_stress"]:
            raise ConfigError("the analysis linearises summation density with the mean stress taken out: "
                              "set sph.density = 'summation' and sph.subtract_mean_stress = true "
                              "(or --discretisation smooth)")
        self.a = d.spacing[0]
        self.rc = d.cutoff
        self.gdot = shear_rate
        self.kernel_id = KERNEL_IDS[cfg["sph"]["kernel"]]
        self.cw = kernel_norm(cfg["sph"]["kernel"], 2, self.rc)
        self.power = 3 if self.kernel_id == 1 else 2   # F ~ (1 - r/rc)^power
        self.cs2 = d.C5
        self.p_b = d.background_pressure
        self.visc_a, self.visc_ab = d.visc_a, d.visc_ab
        self.mass = d.mass
        self.polymer = d.conformation and cfg["polymer"]["stress_feedback"] and not passive
        self.C2sq, self.C4 = d.C2 ** 2, d.C4
        self.D_c = d.conformation_diffusivity if d.conformation else 0.0
        labels = self.neighbour_labels(0.0)
        r = np.hypot(*(labels.T * self.a))
        self.rho0 = self.mass * (kernel_w(0.0, self.rc, self.cw, self.kernel_id)
                                 + sum(kernel_w(x, self.rc, self.cw, self.kernel_id) for x in r))
        self.size = 7 if self.polymer else 4
        self.f0 = f_prefactor(self.kernel_id) * self.cw / self.rc ** 2
        probe = np.array([0.1, 0.5, 0.9]) * self.rc  # the vectorised F below is parsph's kernel_f
        assert np.allclose(self.F(probe), [kernel_f(x, self.rc, self.cw, self.kernel_id) for x in probe], rtol=1e-13)

    def F(self, r):
        """F = -W'(r)/r of r < rc, vectorised: f0 (1 - r/rc)^power."""
        return self.f0 * (1.0 - r / self.rc) ** self.power

    def neighbour_labels(self, strain):
        """Label offsets m = (m_x, m_y) with 0 < |A m a| < rc at this strain, ordered by (m_y, m_x)."""
        R = int(math.floor(self.rc / self.a))
        my = np.arange(-R, R + 1, dtype=float)
        lo = np.floor(-self.rc / self.a - strain * my) - 1   # |m_x + strain m_y| < rc/a from here on
        mx = lo[:, None] + np.arange(2 * R + 4)[None, :]
        MY = np.broadcast_to(my[:, None], mx.shape)
        r = self.a * np.hypot(mx + strain * MY, MY)
        keep = (r > 0.0) & (r < self.rc)
        return np.stack([mx[keep], MY[keep]], axis=1)

    def operator(self, t, q):
        """d(state)/dt = A(q, t) state for every q (nq, size, size); state = [xi, eta(, gamma_xx, xy, yy)]."""
        a, rc, gdot, m, rho0 = self.a, self.rc, self.gdot, self.mass, self.rho0
        strain = gdot * t
        ms = self.neighbour_labels(strain)
        X = -np.stack([ms[:, 0] + strain * ms[:, 1], ms[:, 1]], axis=1) * a      # x_0m = x_0 - x_m
        r = np.hypot(X[:, 0], X[:, 1])
        F = self.F(r)
        dF = -self.power * F / (rc - r)                                          # dF/dr
        V = np.zeros_like(X)
        V[:, 0] = gdot * X[:, 1]                                                # base v_0m
        E = np.exp(1j * (q @ ms.T))                                             # (nq, nm)
        one_m, one_p = 1.0 - E, 1.0 + E
        c = m / rho0 ** 2
        al, ab = self.visc_a, self.visc_ab
        I2 = np.eye(2)
        drho = -m * np.einsum("m,ma,qm->qa", F, X, one_m)                      # drho_0 = drho . xi
        xv = np.einsum("ma,ma->m", X, V)
        XX = np.einsum("ma,mb->mab", X, X)
        fric = -c * F[:, None] * (al * V + ab * (xv / r ** 2)[:, None] * X)     # base friction per pair
        Jv = -c * F[:, None, None] * (al * I2 + ab * XX / (r ** 2)[:, None, None])
        Jx = -c * (np.einsum("m,mb,ma->mab", dF / r, X, al * V + ab * (xv / r ** 2)[:, None] * X)
                   + ab * F[:, None, None] * (np.einsum("ma,mb->mab", X, V) / (r ** 2)[:, None, None]
                                              + (xv / r ** 2)[:, None, None] * I2
                                              - 2 * (xv / r ** 4)[:, None, None] * XX))
        # pressure and the densities in the friction: each pair sees drho_0 + drho_m = (1 + E) drho_0
        Jw = np.einsum("m,ma,mk->mak", dF / r, X, X) + F[:, None, None] * I2    # d(F x)_a/dx_k
        pb = self.p_b / rho0
        push = np.einsum("qm,ma->qa", one_p, c * (self.cs2 - 2 * pb) * F[:, None] * X - fric / rho0)
        Mx = np.einsum("qa,qb->qab", push, drho) + np.einsum("qm,mab->qab", one_m, Jx + 2 * c * self.p_b * Jw)
        Mv = np.einsum("qm,mab->qab", one_m, Jv)
        A = np.zeros((len(q), self.size, self.size), complex)
        A[:, 0:2, 2:4] = I2
        A[:, 2:4, 0:2] = Mx
        A[:, 2:4, 2:4] = Mv
        if self.size == 4:
            return A
        # conformation tensor: symmetric components (xx, xy, yy) at columns 4, 5, 6
        col = {(0, 0): 4, (0, 1): 5, (1, 0): 5, (1, 1): 6}
        Gb = (m / rho0) * np.einsum("m,ma,mb->ab", F, X, V)                    # base SPH gradient d_a v_b
        g = Gb[1, 0]
        cb = self.C2sq * np.array([[1 + 2 * g * g, g], [g, 1.0]])              # steady Oldroyd-B conformation
        gsum = m * np.einsum("m,ma,qm->qa", F, X, E)                            # sum_m (1 + E) m F X
        for p in range(2):
            for s in range(2):
                A[:, 2 + p, col[(p, s)]] += -(self.C4 / rho0 ** 2) * gsum[:, s]
        dGx = (m / rho0) * np.einsum("qm,mak,mb->qabk", one_m, Jw, V) - np.einsum("ab,qk->qabk", Gb, drho) / rho0
        dGv = (m / rho0) * np.einsum("qm,m,ma,bk->qabk", one_m, F, X, I2)
        kappa = 2 * (m / rho0) * np.einsum("m,qm->q", F, one_m).real         # -symbol of the Laplacian
        for row, (i, j) in enumerate(((0, 0), (0, 1), (1, 1))):
            for k in range(2):
                A[:, 4 + row, 0:2] += dGx[:, k, i, :] * cb[k, j] + cb[i, k] * dGx[:, k, j, :]
                A[:, 4 + row, 2:4] += dGv[:, k, i, :] * cb[k, j] + cb[i, k] * dGv[:, k, j, :]
                A[:, 4 + row, col[(k, j)]] += Gb[k, i]
                A[:, 4 + row, col[(i, k)]] += Gb[k, j]
            A[:, 4 + row, col[(i, j)]] += -1.0 - self.D_c * kappa
        return A


def growth_rates(model, qs, t_end, dt, seed=1):
    """Largest Lyapunov exponent [1/lambda_H] of each q (rows of qs, radians per label)."""
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(len(qs), model.size)) + 1j * rng.normal(size=(len(qs), model.size))
    y /= np.linalg.norm(y, axis=1)[:, None]
    log_sum = np.zeros(len(qs))
    t = 0.0
    n_steps = int(round(t_end / dt))
    t_skip = 0.5 * n_steps * dt

    def apply(A, y):
        return np.einsum("qab,qb->qa", A, y)
    # the operator at t + dt/2 serves k2 and k3, and the one at t + dt is the next step's k1
    A_start = model.operator(t, qs)
    for _ in range(n_steps):
        A_half = model.operator(t + dt / 2, qs)
        A_end = model.operator(t + dt, qs)
        k1 = apply(A_start, y)
        k2 = apply(A_half, y + dt / 2 * k1)
        k3 = apply(A_half, y + dt / 2 * k2)
        k4 = apply(A_end, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
        A_start = A_end
        norm = np.linalg.norm(y, axis=1)
        if t > t_skip:
            log_sum += np.log(norm)
        y /= norm[:, None]
    return log_sum / (n_steps * dt - t_skip)


def q_grid(n):
    """q/(2 pi) on an n x n grid over half the Brillouin zone (q and -q are conjugate), without 0."""
    return np.array([(x, y) for x in np.arange(n // 2 + 1) / n for y in np.arange(n) / n if (x, y) != (0, 0)])


def q_line(n):
    """q/(2 pi) on the line q_x = 0, q_y = 1/n ... 1/2."""
    return np.array([(0.0, k / n) for k in range(1, n // 2 + 1)])


def stable_dt(model, courant=0.6):
    """RK4 step with |lambda| dt = courant for the fastest (acoustic) mode over q and one strain period.

    RK4 is stable to |lambda| dt = 2.8 on the imaginary axis, but the growing modes couple to the
    acoustic ones, which must be resolved. Measured (Lucy, gdot = 10, T = 6), courant 2.4 / 1.2 /
    0.6 / 0.3: q/2pi = (0.25, 0.375) 1.517 / 1.517 / 1.530 / 1.530; (0.125, 0.75) 2.01 / 2.00 /
    1.76 / 1.71. The default 0.6 gives the rates to ~3 %.
    """
    qs = 2 * np.pi * q_grid(8)
    period = 1.0 / model.gdot if model.gdot > 0 else 0.0
    fastest = max(np.abs(np.linalg.eigvals(model.operator(f * period, qs))).max() for f in (0, 0.25, 0.5, 0.75))
    return courant / fastest


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("config", nargs="?")
    p.add_argument("--discretisation", choices=config.DISCRETISATIONS, default="smooth")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--rate", type=float, default=None, help="shear rate (default: lees_edwards.shear_rate)")
    p.add_argument("--grid", type=int, default=8, help="N x N grid of q over the Brillouin zone (default 8)")
    p.add_argument("--line", type=int, default=0, metavar="N",
                   help="instead of the grid, q_x = 0 and q_y/2pi = 1/N, 2/N, ..., 1/2")
    p.add_argument("--t-end", type=float, default=12.0, help="integration time [lambda_H] (default 12)")
    p.add_argument("--dt", type=float, default=0.0,
                   help="RK4 step [lambda_H] (default: |lambda| dt = 0.6 for the fastest acoustic mode)")
    p.add_argument("--passive", action="store_true", help="drop the polymer force (passive dumbbells)")
    args = p.parse_args(argv)
    try:
        cfg = config.load_discretised(args.config, args.sets, args.discretisation)
        rate = cfg["lees_edwards"]["shear_rate"] if args.rate is None else args.rate
        model = LatticeModel(cfg, rate, args.passive)
        if args.grid < 2 or args.t_end <= 0 or (args.line and args.line < 2):  # --line 0: the grid
            raise ConfigError("use --grid >= 2, --line >= 2 and --t-end > 0")
    except ConfigError as e:
        print(f"parsph stability: error: {e}", file=sys.stderr)
        return 2
    dt = args.dt or stable_dt(model)
    qs = q_line(args.line) if args.line else q_grid(args.grid)
    print(f"parsph stability: gdot = {rate:g}, {cfg['sph']['kernel']}, rc/a = {model.rc / model.a:g}, "
          f"c_s^2 = {model.cs2:.5g}, p_b = {model.p_b:.4g}, friction a = {model.visc_a:.4g}, ab = {model.visc_ab:.4g}, "
          f"polymer {'on (C4 = %.4g, D_c = %.3g)' % (model.C4, model.D_c) if model.polymer else 'off'}; "
          f"{len(qs)} q, T = {args.t_end:g}, dt = {dt:.3g}", flush=True)
    rates = growth_rates(model, 2 * np.pi * qs, args.t_end, dt)
    order = np.argsort(rates)[::-1]
    print("  q_x/2pi  q_y/2pi  growth [1/lambda_H]   (largest first)")
    for k in order[:10]:
        print(f"  {qs[k, 0]:7.4f}  {qs[k, 1]:7.4f}  {rates[k]:8.3f}")
    top = rates[order[0]]
    verdict = ("UNSTABLE" if top > NEUTRAL_BIAS else
               f"stable (the largest rate is within the neutral modes' algebraic growth, < {NEUTRAL_BIAS})")
    print(f"largest growth rate: {top:.3f} per lambda_H (peculiar kinetic energy {2 * top:.2f}): {verdict}")
    if args.t_end < 10:
        print(f"note: T = {args.t_end:g} is short: finite-time rates still hold the initial transient "
              "(at gdot = 10, T = 6 gave 1.80 where T = 12 gives 1.42); use --t-end 12 or more")
    return 0


if __name__ == "__main__":
    sys.exit(main())
