"""Initial conditions: lattice positions, linear velocity profile, equilibrium Q.

Particles get global ids in lattice order; initial Q deviates are keyed by
(seed, INITIAL_STEP_KEY, gid, sample) so they do not depend on storage or rank count.
"""
import numpy as np

from .config.lattice import inside_cylinders, lattice_positions  # noqa: F401 (lattice_positions: re-exported)
from .kernels import dumbbells
from .kernels.dumbbells import equilibrium_dumbbells

INITIAL_STEP_KEY = int(dumbbells.INITIAL_STEP_KEY)  # step key reserved for the initial dumbbell draw


def make_initial(derived, cfg):
    """Initial particles as a dict: gid, x, v, Q (N, K, D), rho (temperature and dumbbell number
    take their configured uniform values in Simulation)."""
    d = derived
    x = lattice_positions(d.lattice, d.lengths)
    if d.cylinders:  # the sites inside a cylinder are solid (models/walls.py), the fluid's ids stay 0 ... n-1
        x = x[~inside_cylinders(x, d.cylinders, d.lengths)]
    n = len(x)
    gid = np.arange(n, dtype=np.int64)
    v = np.zeros((n, d.dim))
    if cfg["lees_edwards"]["initial_profile"]:
        from .config import shear_protocol
        v[:, 0] = shear_protocol(cfg).shear_rate_at(0.0) * (x[:, 1] - 0.5 * d.lengths[1])
    K = d.dumbbells_per_particle
    Q = np.zeros((n, K, d.dim))
    if cfg["polymer"]["initial_Q"] == "equilibrium":
        # Hookean: components N(0, C2^2), sample 0 keyed by (seed, INITIAL_STEP_KEY, gid); FENE: exact draws
        # shared sample noise: every particle's sample k starts from the same draw (keyed by id 0)
        keys = np.zeros_like(gid) if d.shared_noise else gid
        equilibrium_dumbbells(keys, K, d.dim, d.C2, d.spring_id, d.Q0sq, np.uint64(cfg["run"]["seed"]), Q)
    rho = np.full(n, d.rho0)
    return {"gid": gid, "x": x, "v": v, "Q": Q, "rho": rho}
