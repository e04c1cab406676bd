"""One time-series row: this rank's partial sums of the state and the models, reduced over all ranks.

observables(...) is a collective (every rank calls it, also one with no particles). The stress
columns: polymer_stress = <-C4 nhat tau + C3 theta nhat 1> per particle (Eq. 50 with Eq. 16's
osmotic part), with the tau the momentum equation reads, polymer_stress_raw the same with the samples'
mean (1/K) sum f(Q) Q Q (they differ for the control variate and the conformation tensor's tracers); the pressure tensors are the kinetic sum m u u, the conservative and friction pair
virials of the last rate evaluation (divided by the volume), plus the box-mean stress that the
momentum equation left out (sph.subtract_mean_stress). Units: docs/output.md.
"""
from __future__ import annotations

import math

import numpy as np

from .kernels import integrate

MODEL_SUMS = ("internal_energy", "temperature", "entropy", "dumbbell_number", "fene_acts")  # the order of the sums


def model_sums(state, models, d):
    """This rank's sums of MODEL_SUMS, then sum_i of the particle's polymer pressure tensor (D*D):
    C3 theta nhat 1 - C4 nhat tau (nhat = 1, theta = 1 in the paper's isothermal model, where this
    is C3 1 - C4 <Q Q>)."""
    st = state
    n = st.n_owned
    D = d.dim
    solvent, number, polymer = models.solvent, models.number, models.polymer
    theta = solvent.temperature(st, n)
    phi = st.scratch("phi_obs", (n,))
    tau = polymer.tensor(st, n, theta, st.scratch("tau_obs", (n, D, D)), phi)[:n]
    Nd = number.dumbbell_number(st, n)
    nhat = Nd * st.rho[:n] if models.particle_number_density else st.ones(n)

    def pressure_sum(t):  # sum_i C3 theta nhat 1 - C4 nhat t_i
        return -d.C4 * np.einsum("i,iab->ab", nhat, t) + d.C3 * np.sum(theta * nhat) * np.eye(D)
    stress = pressure_sum(tau)
    vals = {"internal_energy": solvent.internal_energy(st, n), "temperature": float(np.sum(theta)),
            "entropy": solvent.entropy(st, n, theta, Nd, nhat, phi),
            "dumbbell_number": float(np.sum(Nd)), "fene_acts": float(polymer.counts[0])}
    # the raw sample-mean stress beside the one the momentum equation reads, and the particle scatter of
    # both (tau_xy): their ratio is the variance-reduction factor of the control variate
    raw = polymer.raw_tensor(st, n, theta, st.scratch("tau_raw_obs", (n, D, D)), phi)
    raw, raw_stress = (tau, stress) if raw is None else (raw[:n], pressure_sum(raw[:n]))
    txy, rxy = tau[:, 0, 1], raw[:, 0, 1]
    scatter = [np.sum(txy), np.sum(txy * txy), np.sum(rxy), np.sum(rxy * rxy)]
    return np.concatenate([[vals[k] for k in MODEL_SUMS], scatter, raw_stress.reshape(D * D),
                           stress.reshape(D * D)])


def observables(state, box, rates, models, comm, d, step, wall_seconds):
    """The time-series row of `step` (a dict of the datasets of io/schema.py) from the current state and
    the last rate evaluation (a collective)."""
    st = state
    n = st.n_owned
    D = d.dim
    D2 = D * D
    gdot_now = box.shear_rate_at(step)
    s = integrate.local_sums(st.x, st.v, st.Q, d.mass, n, gdot_now, 0.5 * d.lengths[1], st.gradv)
    moments = models.polymer.moment_sums(st, n)
    if moments is not None:  # QQ_mean and Q2_mean of the conformation tensors, not of the tracers
        s[:D2] = moments.ravel()
        s[D2] = np.trace(moments)
    s = np.concatenate([s, model_sums(st, models, d)])
    # pair virials of the last rate evaluation: summed by it when the step is observed (virials_at),
    # else now, by the same pass on the same inputs
    vir = rates.virials if rates.virials_step == step else rates.pair_virials()
    total = comm.allreduce_sum(np.concatenate([s, vir[0].ravel(), vir[1].ravel(), [n]]))
    s = total[:len(s)]
    n_model = len(MODEL_SUMS) + 4 + 2 * D2
    model = dict(zip(MODEL_SUMS, s[len(s) - n_model:]))
    t_sum, t_sq, r_sum, r_sq = s[len(s) - n_model + len(MODEL_SUMS):len(s) - 2 * D2]
    raw_sum = s[len(s) - 2 * D2:len(s) - D2].reshape(D, D)
    stress_sum = s[len(s) - D2:].reshape(D, D)
    vir_c = total[len(s):len(s) + D2].reshape(D, D)
    vir_v = total[len(s) + D2:len(s) + 2 * D2].reshape(D, D)
    n_global = int(round(total[-1]))
    rho = st.rho[:n]
    rho_min = comm.allreduce_min(float(rho.min()) if n else math.inf)
    rho_max = comm.allreduce_max(float(rho.max()) if n else -math.inf)
    N = d.n_particles
    walls = {}
    if rates.walls is not None:  # the force on each body from the pair terms of the last rate evaluation
        forces, torques = rates.wall_forces()
        walls = {"wall_force": forces, "wall_shear_stress": forces[:, 0] / np.asarray(rates.walls.wetted),
                 "wall_torque": torques}
    QQ = s[:D2].reshape(D, D) / N
    var_model = t_sq / N - (t_sum / N) ** 2
    var_raw = r_sq / N - (r_sum / N) ** 2
    variance_ratio = var_raw / var_model if var_model > 0.0 else math.inf if var_raw > 0.0 else 1.0
    momentum = s[D2 + 2:D2 + 2 + D].copy()
    grad_mean = s[D2 + 2 + D:2 * D2 + 2 + D].reshape(D, D) / N
    kin = s[2 * D2 + 2 + D:3 * D2 + 2 + D].reshape(D, D)  # sum m u u
    V = d.volume
    internal = model["internal_energy"]
    return {
        "step": step, "time": step * d.dt, "strain": box.strain(step),
        "shear_rate": gdot_now, "le_offset": box.offset(step),
        "polymer_stress": stress_sum / N, "polymer_stress_raw": raw_sum / N,
        "stress_variance_ratio": variance_ratio, "QQ_mean": QQ, "Q2_mean": s[D2] / N,
        "temperature_mean": model["temperature"] / N, "internal_energy": internal,
        "total_energy": s[D2 + 1] + internal, "entropy": model["entropy"] if d.non_isothermal else math.nan,
        "dumbbell_number": model["dumbbell_number"], "fene_scheme_acts": model["fene_acts"],
        "shear_rate_sph": grad_mean[1, 0],
        "kinetic_energy": s[D2 + 1], "kinetic_energy_peculiar": 0.5 * np.trace(kin),
        "momentum": momentum,
        # the conservative virial of the forces, plus the box-mean stress that the momentum
        # equation left out (sph.subtract_mean_stress; 0 otherwise): the stress of the whole fluid
        "pressure_kinetic": kin / V, "pressure_conservative": vir_c / V + rates.left_out_stress(),
        "pressure_friction": vir_v / V,
        "density_min": rho_min, "density_max": rho_max,
        "n_particles": n_global, "wall_seconds": wall_seconds, **walls,
    }
