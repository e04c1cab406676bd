"""Smoothing kernels: Lucy (paper Eq. 58) and Wendland C2, with derived functions.

Wendland C2 (Wendland 1995; Dehnen & Aly, MNRAS 425, 1068, 2012), q = r/rc:
W = c_w (1 + 4q)(1 - q)^4, F = 20 c_w (1 - q)^3 / rc^2, c_w = 7/(pi rc^2) in 2D,
21/(2 pi rc^3) in 3D. The Lucy function is the 1D member of the same family;
in 2D and 3D its Fourier transform changes sign, so with many neighbours a
particle arrangement under stress can pair up (the pairing instability).
Wendland C2 is positive definite in 2D and 3D and free of it.

W(r)  = c_w (1 + 3q)(1 - q)^3,  q = r/rc,  r < rc
W'(r) = -12 c_w q (1 - q)^2 / rc
F(r)  = -W'(r)/r = 12 c_w (1 - q)^2 / rc^2   (paper Eq. 41, F >= 0)

c_w = 5/(pi rc^2) in 2D, 105/(16 pi rc^3) in 3D, so that int W = 1 and
int F(s) s s ds = unit tensor.
"""
import math

import numpy as np
from numba import njit


KERNEL_IDS = {"lucy": 0, "wendland_c2": 1}


@njit(cache=True, inline="always")
def f_prefactor(kernel_id):
    """F(r) = f_prefactor c_w (1 - q)^(2 or 3) / rc^2."""
    return 20.0 if kernel_id == 1 else 12.0


def kernel_norm(kernel, dim, rc):
    """Normalisation c_w [L^-dim] of the named kernel."""
    if kernel == "lucy":
        return lucy_norm(dim, rc)
    if kernel == "wendland_c2":
        if dim == 2:
            return 7.0 / (math.pi * rc * rc)
        if dim == 3:
            return 21.0 / (2.0 * math.pi * rc ** 3)
        raise ValueError("wendland_c2: dim must be 2 or 3")
    raise ValueError(f"unknown kernel {kernel!r}")


@njit(cache=True, inline="always")
def w_of_q(q, cw, kernel_id):
    """W at q = r/rc < 1 [L^-dim]: the one W formula that every kernel routine uses."""
    omq = 1.0 - q
    if kernel_id == 1:
        return cw * (1.0 + 4.0 * q) * omq * omq * omq * omq
    return cw * (1.0 + 3.0 * q) * omq * omq * omq


@njit(cache=True, inline="always")
def pair_f(r2, inv_rc, f0, kernel_id):
    """F = -W'(r)/r at r^2 = r2 < rc^2, with f0 = f_prefactor(kernel_id) c_w / rc^2 [L^-dim-2].

    The one F formula of every pair kernel (scalars only, so inlining costs nothing).
    """
    omq = 1.0 - math.sqrt(r2) * inv_rc
    F = f0 * omq * omq
    if kernel_id == 1:
        F *= omq
    return F


@njit(cache=True)
def kernel_w(r, rc, cw, kernel_id):
    """W(r) of kernel kernel_id [L^-dim]."""
    if r >= rc:
        return 0.0
    return w_of_q(r / rc, cw, kernel_id)


@njit(cache=True)
def kernel_f(r, rc, cw, kernel_id):
    """F(r) = -W'(r)/r of kernel kernel_id [L^-dim-2]."""
    if r >= rc:
        return 0.0
    return pair_f(r * r, 1.0 / rc, f_prefactor(kernel_id) * cw / (rc * rc), kernel_id)


def lucy_norm(dim, rc):
    """Normalisation c_w [L^-dim] of the Lucy kernel in `dim` dimensions."""
    if dim == 2:
        return 5.0 / (math.pi * rc * rc)
    if dim == 3:
        return 105.0 / (16.0 * math.pi * rc ** 3)
    if dim == 1:
        return 5.0 / (4.0 * rc)
    raise ValueError(f"Lucy kernel: dim must be 1, 2 or 3, got {dim}")


@njit(cache=True)
def lucy_w(r, rc, cw):
    """W(r) of the Lucy kernel [L^-dim]."""
    return kernel_w(r, rc, cw, 0)


@njit(cache=True)
def lucy_dw(r, rc, cw):
    """dW/dr of the Lucy kernel [L^-dim-1]: -12 c_w q (1 - q)^2 / rc."""
    if r >= rc:
        return 0.0
    q = r / rc
    return -12.0 * cw * q * (1.0 - q) ** 2 / rc


@njit(cache=True)
def lucy_f(r, rc, cw):
    """F(r) = -W'(r)/r of the Lucy kernel [L^-dim-2]; finite at r = 0."""
    return kernel_f(r, rc, cw, 0)


def kernel_factors(dim, rc, k, n_quad=4000, kernel="lucy"):
    """Continuum-kernel factors for a Fourier mode along one axis (docs/validation.md#conventions).

    R(k) = 2 int F(x) (1 - cos k x_y) dx / k^2   (Laplacian-type operators)
    G(k) = int F(x) x_y sin(k x_y) dx / k        (the SPH gradient)
    Computed by quadrature in polar/spherical coordinates.
    """
    cw = kernel_norm(kernel, dim, rc)
    r = (np.arange(n_quad) + 0.5) * rc / n_quad
    dr = rc / n_quad
    q = r / rc
    if kernel == "wendland_c2":
        F = 20.0 * cw * (1.0 - q) ** 3 / rc ** 2
    else:
        F = 12.0 * cw * (1.0 - q) ** 2 / rc ** 2
    if dim == 2:
        th = (np.arange(n_quad) + 0.5) * 2 * math.pi / n_quad
        dth = 2 * math.pi / n_quad
        y = np.outer(r, np.sin(th))
        w = (F * r * dr)[:, None] * dth
    elif dim == 3:
        mu = (np.arange(n_quad) + 0.5) * 2.0 / n_quad - 1.0
        dmu = 2.0 / n_quad
        y = np.outer(r, mu)
        w = (F * r * r * dr)[:, None] * dmu * 2 * math.pi
    else:
        raise ValueError("dim must be 2 or 3")
    R = 2.0 * np.sum(w * (1.0 - np.cos(k * y))) / k ** 2
    G = np.sum(w * y * np.sin(k * y)) / k
    return float(R), float(G)
