"""Initial conditions: lattice positions, linear velocity profile, equilibrium Q.

Particles get global ids in lattice order; initial Q deviates are keyed by
(seed, step = -1, gid) so they do not depend on storage or rank count.
"""
import numpy as np

from .kernels.rng import normals_for

INITIAL_STEP_KEY = 2**62  # step key reserved for the initial dumbbell draw


def lattice_positions(shape, lengths):
    """Cell-centred simple square/cubic lattice, gid order = C order of the index grid."""
    axes = [(np.arange(k) + 0.5) * (L / k) for k, L in zip(shape, lengths)]
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def make_initial(derived, cfg):
    """Arrays (gid, x, v, Q, rho) of all particles."""
    d = derived
    x = lattice_positions(d.lattice, d.lengths)
    n = len(x)
    gid = np.arange(n, dtype=np.int64)
    v = np.zeros((n, d.dim))
    if cfg["lees_edwards"]["initial_profile"]:
        v[:, 0] = d.shear_rate * (x[:, 1] - 0.5 * d.lengths[1])
    Q = np.zeros((n, d.dim))
    if cfg["polymer"]["initial_Q"] == "equilibrium":
        normals_for(np.uint64(cfg["run"]["seed"]), np.uint64(INITIAL_STEP_KEY), gid, d.dim, Q)
        Q *= d.C2  # each component N(0, C2^2): the Hookean equilibrium
    rho = np.full(n, d.rho0)
    return gid, x, v, Q, rho
