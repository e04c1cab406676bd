"""The derived constants and the solvent discretisation in words (printed at the start of a run and by
python -m parsph check)."""
from __future__ import annotations

import math

from ..models.constitutive import LAWS
from .lattice import max_ranks
from .resolve import Derived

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
        (f"  dumbbells: conformation tensor per particle (the K -> infinity limit), {_law_name(d)}; "
         f"{d.dumbbells_per_particle} passive tracer sample(s) per particle"
         + (f"; conformation diffusivity D_c = {d.conformation_diffusivity:.4g} L0^2/lambda_H"
            if d.conformation_diffusivity > 0 else "") if d.conformation else
         f"  dumbbells: {d.dumbbells_per_particle} per particle, "
         + (f"FENE b = {d.fene_b:g} (Q0 = {math.sqrt(d.Q0sq):.4g} L0)" if d.spring_id == 1 else "Hookean")
         + ((", control-variate stress (shadow " + ("FENE-P" if d.spring_id == 1 else "Hookean") + " samples)"
             + (f"; conformation diffusivity D_c = {d.conformation_diffusivity:.4g} L0^2/lambda_H"
                if d.conformation_diffusivity > 0 else "")) if d.control_variate else ", stress from the sample mean")),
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


def _law_name(d: Derived) -> str:
    law = next(law for law in LAWS.values() if law.law_id == d.constitutive_id)
    if law.name == "fene_p":
        return f"FENE-P b = {d.fene_b:g}"
    if law.name == "giesekus":
        return f"Giesekus alpha = {d.constitutive_parameter:g}"
    return "Oldroyd-B (Hookean)"
