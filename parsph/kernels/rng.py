"""Counter-based normal deviates keyed by (seed, step, particle id, component).

A splitmix64 hash chain turns the key into independent 64-bit words; no
generator state exists, so results do not depend on how particles are stored
or distributed over ranks, and checkpoints need no RNG state.
"""
import math

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO_M53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def splitmix64(x):
    """One splitmix64 finalisation of the uint64 x (wraps mod 2^64)."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def stream_key(seed, step, gid):
    """Key of the deviates of particle `gid` at integer `step`."""
    h = splitmix64(np.uint64(seed))
    h = splitmix64(h ^ np.uint64(step))
    return splitmix64(h ^ np.uint64(gid))


@njit(cache=True, inline="always")
def uniform_open(key, counter):
    """Uniform deviate in (0, 1) from word `counter` of stream `key`."""
    u = splitmix64(key + np.uint64(counter) * _GOLDEN)
    return ((u >> _S11) + 0.5) * _TWO_M53


@njit(cache=True, inline="always")
def box_muller(key, c):
    """(radius, angle) of the Box-Muller pair from words c, c + 1 of stream `key`: the deviates are
    radius cos(angle) and radius sin(angle)."""
    u1 = uniform_open(key, c)
    u2 = uniform_open(key, c + 1)
    return math.sqrt(-2.0 * math.log(u1)), 2.0 * math.pi * u2


@njit(cache=True)
def normals(key, out):
    """Fill out[:] with independent N(0, 1) deviates (Box-Muller) from stream `key`."""
    n = out.shape[0]
    k = 0
    c = 0
    while k < n:
        rad, ang = box_muller(key, c)
        c += 2
        out[k] = rad * math.cos(ang)
        if k + 1 < n:
            out[k + 1] = rad * math.sin(ang)
        k += 2


@njit(cache=True)
def normals_for(seed, step, gid, n_per_particle, out):
    """out[i, :] = deviates of particle gid[i] at `step` (used by tests and initial conditions)."""
    buf = np.empty(n_per_particle)
    for i in range(gid.shape[0]):
        normals(stream_key(seed, step, gid[i]), buf)
        for c in range(n_per_particle):
            out[i, c] = buf[c]
