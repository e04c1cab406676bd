"""Steady-state statistics with block-average standard errors, Hookean theory, and the stored
Brownian-dynamics references of FENE springs."""
import json
import math
from pathlib import Path

import numpy as np

# tools/fene_bd.py's stored outputs (absent when parsph is installed without its tests folder)
FENE_BD_DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def fene_bd_cases(paths=None):
    """The steady-shear FENE cases with eta_p of tools/fene_bd.py outputs, in file order: the given files
    (a file that cannot be read raises), or else the readable tests/data/fene_bd_*.json of the repository.
    Each case: dim, b, wi (= gdot lambda_H) and eta_p/C3, Psi_1/C3, <Q^2>/C2^2 with their standard errors."""
    if paths is None:
        paths, strict = sorted(FENE_BD_DATA.glob("fene_bd_*.json")), False
    else:
        strict = True
    cases = []
    for path in paths:
        try:
            found = json.loads(Path(path).read_text()).get("cases", [])
        except (OSError, ValueError) as e:
            if strict:
                raise ValueError(f"{path}: {e}") from None
            continue
        cases += [c for c in found if c.get("spring", "fene") == "fene" and "eta_p" in c]
    return cases


def fene_reference(dim, b, rate, paths=None):
    """The case of fene_bd_cases(paths) with this dim, b and Wi = rate (lambda_H = 1; a later file wins), or
    None."""
    match = [c for c in fene_bd_cases(paths) if c.get("dim") == dim and c.get("b") == b
             and abs(c.get("wi", -1.0) - rate) < 1e-9 * max(rate, 1.0)]
    return match[-1] if match else None


def block_mean(t, y, t_min, block_time):
    """Mean of y over t >= t_min and its standard error from contiguous blocks.

    The blocks are block_time long (several correlation times, so block means
    are close to independent); SE = std(block means, ddof=1)/sqrt(n_blocks).
    Returns (mean, se, n_blocks); se is nan with fewer than 2 blocks.
    """
    t = np.asarray(t)
    y = np.asarray(y, dtype=float)
    sel = t >= t_min
    t, y = t[sel], y[sel]
    if len(y) == 0:
        return float("nan"), float("nan"), 0
    span = t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0)
    nb = int(span // block_time)
    if nb < 2:
        return float(np.mean(y)), float("nan"), nb
    edges = t[0] + block_time * np.arange(nb + 1)
    means = []
    for k in range(nb):
        m = (t >= edges[k]) & (t < edges[k + 1])
        if m.any():
            means.append(np.mean(y[m]))
    means = np.asarray(means)
    mean = float(np.mean(y[t < edges[-1]]))
    return mean, float(np.std(means, ddof=1) / math.sqrt(len(means))), len(means)


def hookean_theory(dim, shear_rate, C2, C4):
    """Steady-shear Hookean dumbbells (docs/physics.md#hookean-reference-results), pressure-tensor sign."""
    C3 = C4 * C2 ** 2
    g = shear_rate
    q2_ratio = 1.0 + g * g if dim == 2 else 1.0 + 2.0 * g * g / 3.0
    return {"tau_xy": -C3 * g, "N1": 2.0 * C3 * g * g, "eta_p": C3, "psi_1": 2.0 * C3,
            "Q2_ratio": q2_ratio, "Q2_eq": dim * C2 ** 2}


def startup_theory(t, dim, shear_rate, C2):
    """Start-up from equilibrium at t = 0 (docs/validation.md#start-up-of-shear): A_xy(t), A_xx(t), <Q^2>/<Q^2>_eq."""
    t = np.asarray(t, dtype=float)
    g = shear_rate
    Axy = g * C2 ** 2 * (1.0 - np.exp(-t))
    Axx = C2 ** 2 * (1.0 + 2.0 * g * g * (1.0 - (1.0 + t) * np.exp(-t)))
    q2 = (Axx + (dim - 1) * C2 ** 2) / (dim * C2 ** 2)
    return Axy, Axx, q2


def steady_summary(ts, dim, shear_rate, C2, C4, t_min, block_time, theory=None):
    """Summary dict: measured means/SE next to theory, from a time-series dict.

    theory: the reference values (keys of hookean_theory); default Hookean dumbbells (Oldroyd-B)."""
    t = ts["time"]
    tau = ts["polymer_stress"]
    th = hookean_theory(dim, shear_rate, C2, C4) if theory is None else theory
    out = {"shear_rate": shear_rate, "t_min": t_min, "block_time": block_time, "theory": th}
    g = shear_rate

    def put(name, series, scale=1.0):
        m, se, nb = block_mean(t, series, t_min, block_time)
        out[name] = m * scale
        out[name + "_se"] = se * abs(scale)
        out["n_blocks"] = nb

    put("tau_xy", tau[:, 0, 1])
    put("N1", tau[:, 1, 1] - tau[:, 0, 0])
    if g != 0:
        put("eta_p", -tau[:, 0, 1] / g)
        put("psi_1", (tau[:, 1, 1] - tau[:, 0, 0]) / g ** 2)
    put("Q2_ratio", ts["Q2_mean"] / th["Q2_eq"])
    if "shear_rate_sph" in ts:
        put("shear_rate_sph", ts["shear_rate_sph"])
    return out


def format_summary(s):
    th = s["theory"]
    lines = [f"steady state (t >= {s['t_min']:g}, {s['n_blocks']} blocks of {s['block_time']:g}):"]
    if s["n_blocks"] < 2:  # no mean or no standard error: say why instead of printing nan
        lines.append(f"  too short for the steady-state averages: they need t >= {s['t_min']:g} plus at least two "
                     f"blocks of {s['block_time']:g} (raise run.t_end, or lower output.steady_after / "
                     f"output.block_time)")
        return "\n".join(lines)

    def row(label, key, ref):
        m, se = s.get(key), s.get(key + "_se")
        if m is None:
            return
        dev = (m / ref - 1.0) if ref else float("nan")
        sig = abs(m - ref) / se if se and se > 0 else float("nan")
        lines.append(f"  {label:<22s} {m: .5e} +- {se:.2e}   theory {ref: .5e}   "
                     f"deviation {100 * dev:+.2f} % ({sig:.1f} SE)")

    row("eta_p", "eta_p", th["eta_p"])
    row("Psi_1", "psi_1", th["psi_1"])
    row("<Q^2>/<Q^2>_eq", "Q2_ratio", th["Q2_ratio"])
    row("tau_xy", "tau_xy", th["tau_xy"])
    row("N1 = tau_yy - tau_xx", "N1", th["N1"])
    if "shear_rate_sph" in s:
        row("SPH shear rate", "shear_rate_sph", s["shear_rate"])
    return "\n".join(lines)


def noise_summary(ts, d, t_min, block_time):
    """Particle-noise diagnostics of the SPH solvent over t >= t_min.

    u_rms: rms velocity relative to the imposed profile; lattice_stress_yx: the
    shear part of the conservative pair virial minus the polymer stress, i.e.
    the stress that the particle arrangement itself carries (zero for an ideal
    Newtonian solvent). When it exceeds the polymer stress, the polymer
    statistics are dominated by discretisation noise (see docs/validation.md#the-papers-shear-experiment,
    the paper's own discretisation).
    """
    t = np.asarray(ts["time"])
    out = {}
    if "kinetic_energy_peculiar" in ts:
        ke, _, _ = block_mean(t, np.asarray(ts["kinetic_energy_peculiar"]), t_min, block_time)
        out["u_rms"] = math.sqrt(max(ke, 0.0) * 2.0 / (d.mass * d.n_particles))
        out["u_rms_over_c_s"] = out["u_rms"] / d.c_s
    if "pressure_conservative" in ts:
        pc = np.asarray(ts["pressure_conservative"])[:, 1, 0]
        tau = np.asarray(ts["polymer_stress"])[:, 0, 1]
        m, se, _ = block_mean(t, pc - tau, t_min, block_time)
        out["lattice_stress_yx"] = m
        out["lattice_stress_yx_se"] = se
        out["viscous_stress_scale"] = d.eta * abs(d.shear_rate)
        out["polymer_stress_scale"] = d.C3 * abs(d.shear_rate)
    return out


def format_noise(s):
    if "lattice_stress_yx" not in s or not np.isfinite(s.get("lattice_stress_yx", np.nan)):
        return ""
    lines = [f"solvent particle noise: u_rms = {s['u_rms']:.3g} ({100 * s['u_rms_over_c_s']:.2f} % of c_s); "
             f"stress carried by the particle arrangement P_yx = {s['lattice_stress_yx']:.3g} "
             f"(eta_s gdot = {s['viscous_stress_scale']:.3g}, eta_p gdot = {s['polymer_stress_scale']:.3g})"]
    if s["polymer_stress_scale"] > 0 and abs(s["lattice_stress_yx"]) > s["polymer_stress_scale"]:
        lines.append("WARNING: the particle arrangement carries more shear stress than the polymers: the dumbbell "
                     "statistics are dominated by SPH discretisation noise (lower c_s, see docs/validation.md#the-papers-shear-experiment)")
    return "\n".join(lines)
