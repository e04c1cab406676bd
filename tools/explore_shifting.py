"""Exploration, not part of the solver: particle shifting with zero background pressure.

Usage: .venv/bin/python tools/explore_shifting.py GDOT T_END COEF [--set-style overrides ...]
e.g.   .venv/bin/python tools/explore_shifting.py 1 6 0.003 fluid.pressure_offset=1386

After every step each owned particle is moved by dr = -COEF rc^2 grad C_i
(C_i = sum_j V_j W_ij, a Lind et al. 2012 style shift, Lucy kernel only) and its
velocity is corrected by dr . grad v; density by summation. With
fluid.pressure_offset = c_s^2 rho0 the background pressure (the rigidity of
the particle arrangement, see README 'Status') is gone and the shift keeps the
particles ordered. Prints the start-up moments against theory once per lambda_H.
Measured (issue 2 note): solvent noise KE_pec 3e-5 instead of 2e-2; passive
dumbbells within 2 % of theory; coupled dumbbells 4-7 % below theory at gdot = 1.
"""
import sys, time, math
sys.path.insert(0, str(__import__('pathlib').Path(__file__).resolve().parents[1]))
import numpy as np
from numba import njit
from parsph import config, analysis
from parsph.simulation import Simulation
from parsph.kernels import integrate

@njit(cache=False)
def shift_vector(x, rho, n_owned, nbr_start, nbr_rows, rc, cw, mass, out):
    # grad C_i = sum_j V_j grad W_ij = -sum_j V_j F_ij x_ij (both sides for owned pairs)
    rc2 = rc * rc; f0 = 12.0 * cw / rc2; inv_rc = 1.0 / rc
    out[:n_owned, :] = 0.0
    for i in range(n_owned):
        for k in range(nbr_start[i], nbr_start[i + 1]):
            j = nbr_rows[k]
            d0 = x[i, 0] - x[j, 0]; d1 = x[i, 1] - x[j, 1]; r2 = d0 * d0 + d1 * d1
            if r2 >= rc2 or r2 == 0.0:
                continue
            omq = 1.0 - math.sqrt(r2) * inv_rc; F = f0 * omq * omq
            out[i, 0] -= mass / rho[j] * F * d0; out[i, 1] -= mass / rho[j] * F * d1
            if j < n_owned:
                out[j, 0] += mass / rho[i] * F * d0; out[j, 1] += mass / rho[i] * F * d1

gd = float(sys.argv[1]); T = float(sys.argv[2]); coef = float(sys.argv[3]); extra = sys.argv[4:]
cfg = config.load(assignments=["run.progress_seconds=0", f"run.t_end={T}", f"lees_edwards.shear_rate={gd}", "sph.density=summation"] + extra)
sim = Simulation(cfg); sim.start(); C2 = sim.d.C2
grad = np.zeros((sim.state.capacity, 2))
rc = sim.d.cutoff
D = coef * rc * rc  # shift = -D grad C per step
t0 = time.time()
for k in range(int(T)):
    target = int(round((k + 1) / sim.dt))
    while sim.step < target:
        sim.advance(1)
        st = sim.state; n = st.n_owned
        if grad.shape[0] < n: grad = np.zeros((st.capacity, 2))
        shift_vector(st.x, st.rho_pred, n, sim.domain.nbr_start, sim.domain.nbr_rows, rc, sim.cw, sim.d.mass, grad)
        dr = -D * grad[:n]
        st.x[:n] += dr
        # keep the velocity field: v(x + dr) = v + dr . grad v
        st.v[:n, 0] += dr[:, 0] * st.gradv[:n, 0, 0] + dr[:, 1] * st.gradv[:n, 1, 0]
        st.v[:n, 1] += dr[:, 0] * st.gradv[:n, 0, 1] + dr[:, 1] * st.gradv[:n, 1, 1]
    o = sim.observables()
    Axy, Axx, q2 = analysis.startup_theory(sim.time, 2, gd, C2)
    print(extra, coef, gd, round(sim.time, 2), f"KEp={o['kinetic_energy_peculiar']:.2e} Axx={o['QQ_mean'][0,0]/C2**2:.3f} (th {Axx/C2**2:.3f}) Axy={o['QQ_mean'][0,1]/C2**2:.3f} (th {Axy/C2**2:.3f}) Ayy={o['QQ_mean'][1,1]/C2**2:.3f} Pcons_yx={o['pressure_conservative'][1,0]:.3f} gsph={o['shear_rate_sph']:.4f} rho {o['density_min']:.4f}-{o['density_max']:.4f} {time.time()-t0:.0f}s", flush=True)
