"""An independent reference of the Hookean sample update, written out in Python for the tests.

One step of dQ = Q.A dt - r Q dt + s dU for a row vector Q (A = gradv, (a, b) = d_a v_b held
fixed): advection by dt/2, Q <- Q + h Q.A + h^2/2 (Q.A).A with h = dt/2; the exact Ornstein-
Uhlenbeck step Q <- e^{-r dt} Q + s sqrt((1 - e^{-2 r dt})/(2 r)) xi; advection by dt/2 again.
The deviates xi are the solver's counter-based normals keyed by (seed, step, gid) (the noise
source, not the scheme), and the two OU coefficients come from the same function as the solver's,
so the result can be compared bit for bit; sums run in index order, as in the kernel.
"""
import numpy as np

from parsph.kernels.integrate import ou_coefficients
from parsph.kernels.rng import normals, stream_key


def hookean_step(Q, gradv, gid, n, dt, relax_rate, noise_amp, seed, step):
    """Q (rows, D) in place, rows [0, n)."""
    dim = Q.shape[1]
    h, hh = 0.5 * dt, 0.5 * (0.5 * dt) * (0.5 * dt)
    decay, sig = ou_coefficients(dt, relax_rate, noise_amp)
    xi = np.empty(dim)
    for i in range(n):
        q = [float(v) for v in Q[i]]
        A = gradv[i]
        for half in range(2):
            t1 = [0.0] * dim
            for b in range(dim):
                for a in range(dim):
                    t1[b] += q[a] * A[a, b]
            for b in range(dim):
                s = 0.0
                for a in range(dim):
                    s += t1[a] * A[a, b]
                q[b] += h * t1[b] + hh * s
            if half == 0:
                normals(np.uint64(stream_key(seed, step, gid[i])), xi)  # a uint64 key, as in the kernel
                q = [decay * q[a] + sig * xi[a] for a in range(dim)]
        Q[i] = q
