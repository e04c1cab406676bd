"""Counter-based normal deviates keyed by (seed, step, particle id, component).

A splitmix64 hash chain turns the key into independent 64-bit words; no
generator state exists, so results do not depend on how particles are stored
or distributed over ranks, and checkpoints need no RNG state. The Box-Muller
transform uses this module's own log and sine/cosine (plain IEEE arithmetic),
so the deviates are the same with any maths library and their loops vectorise.
"""
import math

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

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


# Box-Muller from two uniforms, with our own log and sine/cosine: polynomials in plain IEEE arithmetic,
# no library call and no branch, so the loops that draw deviates vectorise, and the deviates are the same
# on every machine (libm's log, sin and cos differ between libraries; they were 70 % of a dumbbell update).
_LN2_HI = 0.693147180369123816490  # ln 2 split so that e * _LN2_HI is exact for |e| < 2^11
_LN2_LO = 1.90821492927058770002e-10
_SQRT2 = math.sqrt(2.0)
# 2 atanh(s) = log((1 + s)/(1 - s)) = 2 s sum_k s^(2k)/(2k + 1): Taylor coefficients 1/(2k + 1)
_ATANH = tuple(1.0 / (2 * k + 1) for k in range(11))
# sin x = sum_k (-1)^k x^(2k+1)/(2k+1)!, cos x = sum_k (-1)^k x^(2k)/(2k)!, |x| <= pi/4
_SIN = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(9))
_COS = tuple((-1) ** k / math.factorial(2 * k) for k in range(10))
_HALF_PI = 0.5 * math.pi
_EXPONENT = np.int64(0x7FF0000000000000)
_MANTISSA = np.int64(0x000FFFFFFFFFFFFF)
_ONE_BITS = np.int64(0x3FF0000000000000)


def _bit_cast(source, target):
    """An intrinsic that reinterprets the bits of a `source` scalar as a `target` one (free in vector code)."""
    @intrinsic
    def cast(typingctx, x):
        if x != source:
            return None

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(target))
        return target(source), codegen
    return cast


_float_bits = _bit_cast(types.float64, types.int64)  # the IEEE bits of a float64 as an int64
_bits_float = _bit_cast(types.int64, types.float64)  # the float64 of those bits


@njit(cache=True, inline="always")
def log_unit(u):
    """ln u for a normal double u in (0, 1] (the uniforms of uniform_open), within ~2 ulp of the exact value.

    u = 2^e m with m in [sqrt(1/2), sqrt(2)), ln u = e ln 2 + 2 atanh(s), s = (m - 1)/(m + 1),
    |s| <= 0.172, the series summed to s^21 (truncation < 1e-18 relative)."""
    bits = _float_bits(u)
    e = ((bits & _EXPONENT) >> 52) - 1023
    m = _bits_float((bits & _MANTISSA) | _ONE_BITS)  # in [1, 2)
    big = m > _SQRT2
    m = 0.5 * m if big else m
    e = e + 1 if big else e
    f = m - 1.0  # exact
    s = f / (2.0 + f)
    z = s * s
    c = _ATANH  # Horner written out: a loop over the tuple kept the caller's loop from vectorising
    p = ((((((((((c[10] * z + c[9]) * z + c[8]) * z + c[7]) * z + c[6]) * z + c[5]) * z + c[4]) * z + c[3])
            * z + c[2]) * z + c[1]) * z + c[0])
    return e * _LN2_HI + (e * _LN2_LO + 2.0 * s * p)


@njit(cache=True, inline="always")
def sincos_turn(u):
    """(sin 2 pi u, cos 2 pi u) for u in [0, 1), within ~2 ulp of the exact values (of the absolute value 1).

    The quadrant and the distance to the nearer quadrant end are exact in u (4u is exact); the remaining
    angle x <= pi/4 goes through the Taylor series (to x^17 and x^18: truncation < 1e-17)."""
    t = 4.0 * u
    q = int(t)  # quadrant 0..3
    phi = t - q  # exact, in [0, 1)
    upper = phi > 0.5
    x = (1.0 - phi if upper else phi) * _HALF_PI
    z = x * x
    sp = _SIN[8]
    for k in range(7, -1, -1):
        sp = sp * z + _SIN[k]
    cp = _COS[9]
    for k in range(8, -1, -1):
        cp = cp * z + _COS[k]
    sx = x * sp
    sa = cp if upper else sx  # sin and cos of the angle within the quadrant, phi pi/2
    ca = sx if upper else cp
    odd = (q & 1) == 1
    s1 = ca if odd else sa
    c1 = sa if odd else ca
    return (-s1 if q >= 2 else s1), (-c1 if (q == 1 or q == 2) else c1)


@njit(cache=True, inline="always")
def normal_pair(key, c):
    """Two independent N(0, 1) deviates (Box-Muller) from words c, c + 1 of stream `key`: r cos(2 pi u2),
    r sin(2 pi u2), r = sqrt(-2 ln u1)."""
    u1 = uniform_open(key, c)
    u2 = uniform_open(key, c + 1)
    r = math.sqrt(abs(-2.0 * log_unit(u1)))  # abs: the value is >= 0 anyway; it lets LLVM use the vector sqrt
    sn, cs = sincos_turn(u2)
    return r * cs, r * sn


@njit(cache=True)
def normals(key, out):
    """Fill out[:] with independent N(0, 1) deviates (normal_pair) from stream `key`."""
    n = out.shape[0]
    k = 0
    c = 0
    while k < n:
        z0, z1 = normal_pair(key, c)
        c += 2
        out[k] = z0
        if k + 1 < n:
            out[k + 1] = z1
        k += 2


@njit(cache=True)
def normals_for(seed, step, gid, n_per_particle, out):
    """out[i, :] = deviates of particle gid[i] at `step` (used by tests and initial conditions)."""
    buf = np.empty(n_per_particle)
    for i in range(gid.shape[0]):
        normals(stream_key(seed, step, gid[i]), buf)
        for c in range(n_per_particle):
            out[i, c] = buf[c]
