"""Order-independent sums: column sums as exact fixed-point integer limbs.

A float sum depends on the order of its terms, so a mean over particles would
differ in its last bits between decompositions. Here each value v (|v| < 2^23)
is cut, exactly, into a sign, an integer part and FRACTION_LIMBS limbs of LIMB_BITS
bits below the point; the limbs are summed as integers, which is exact in any
order. Bits below 2^-72 are dropped (truncation toward zero; the same for every
value wherever it is stored). The caller adds the limb sums over ranks (integers
again) and rounds the exact total once (parallel/comm.py: reproducible_sums).
"""
import math

import numpy as np
from numba import njit

LIMB_BITS = 24
FRACTION_LIMBS = 3
VALUE_BOUND = 2.0 ** 23  # |v| below this: the integer part and each limb fit far inside int64


@njit(cache=True)
def limb_sums(values, n, out):
    """out[k] = [count of bad values, integer-part sum, limb 1 sum, ..., limb FRACTION_LIMBS sum] of values[:n, k].

    values: (rows, K) float64; out: (K, FRACTION_LIMBS + 2) int64, overwritten.
    A value that is not finite or has |v| >= VALUE_BOUND is counted as bad and left out.
    """
    scale = float(2 ** LIMB_BITS)
    for k in range(values.shape[1]):
        for c in range(FRACTION_LIMBS + 2):
            out[k, c] = 0
        for i in range(n):
            v = values[i, k]
            if not (abs(v) < VALUE_BOUND):  # also catches NaN
                out[k, 0] += 1
                continue
            # cut |v| and carry the sign: |v| - floor(|v|) is exact, v - floor(v) is not for small v < 0
            sign = -1 if v < 0.0 else 1
            r = abs(v)
            whole = math.floor(r)
            r -= whole  # exact: in [0, 1)
            out[k, 1] += sign * np.int64(whole)
            for c in range(FRACTION_LIMBS):
                r *= scale  # exact: a power of two
                limb = math.floor(r)
                r -= limb  # exact
                out[k, 2 + c] += sign * np.int64(limb)
