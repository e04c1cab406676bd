"""Lucy kernel: normalisation and derivative identities in 2D and 3D (docs/validation.md#kernels-neighbours-and-boundaries)."""
import math

import numpy as np
import pytest

from parsph.kernels.sph import kernel_factors, lucy_dw, lucy_f, lucy_norm, lucy_w

RC = 0.08


def radial_integral(dim, f, n=20000):
    r = (np.arange(n) + 0.5) * RC / n
    shell = 2 * math.pi * r if dim == 2 else 4 * math.pi * r * r
    return np.sum(f(r) * shell) * RC / n


@pytest.mark.parametrize("dim", [2, 3])
def test_normalisation(dim):
    cw = lucy_norm(dim, RC)
    assert radial_integral(dim, lambda r: np.array([lucy_w(x, RC, cw) for x in r])) == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize("dim,n", [(2, 500), (3, 90)])
def test_F_moments_cartesian(dim, n):
    """int F(s) s_a s_b ds = delta_ab and int F s_x^2 s_y^2 / s^2 ds = 1/(D+2), on a Cartesian grid."""
    cw = lucy_norm(dim, RC)
    h = 2 * RC / n
    ax = -RC + (np.arange(n) + 0.5) * h
    grids = np.meshgrid(*([ax] * dim), indexing="ij")
    s = np.stack([g.ravel() for g in grids], axis=1)
    r = np.sqrt((s * s).sum(axis=1))
    inside = r < RC
    s, r = s[inside], r[inside]
    F = np.array([lucy_f(x, RC, cw) for x in r])
    dV = h ** dim
    M = (F[:, None, None] * s[:, :, None] * s[:, None, :]).sum(axis=0) * dV
    assert np.allclose(M, np.eye(dim), atol=2e-3)
    four = np.sum(F * s[:, 0] ** 2 * s[:, 1] ** 2 / r ** 2) * dV
    assert four == pytest.approx(1.0 / (dim + 2), rel=3e-3)


@pytest.mark.parametrize("dim", [2, 3])
def test_derivatives_and_continuity(dim):
    cw = lucy_norm(dim, RC)
    for r in np.linspace(0.001, RC * 0.999, 37):
        h = 1e-7
        num = (lucy_w(r + h, RC, cw) - lucy_w(r - h, RC, cw)) / (2 * h)
        assert lucy_dw(r, RC, cw) == pytest.approx(num, rel=1e-6, abs=1e-6 * cw / RC)
        assert lucy_f(r, RC, cw) == pytest.approx(-lucy_dw(r, RC, cw) / r, rel=1e-12)
    # W, W' and F vanish continuously at rc
    eps = 1e-9
    assert abs(lucy_w(RC - eps, RC, cw)) < 1e-20 * cw + 1e-12
    assert abs(lucy_dw(RC - eps, RC, cw)) < 1e-10 * cw
    assert lucy_w(RC, RC, cw) == 0.0 and lucy_dw(RC + eps, RC, cw) == 0.0


@pytest.mark.parametrize("dim,R_ref,G_ref", [(2, 0.99438, 0.98878), (3, 0.99475, 0.98952)])
def test_kernel_factors_against_validation_values(dim, R_ref, G_ref):
    R, G = kernel_factors(dim, RC, 2 * math.pi)
    assert R == pytest.approx(R_ref, abs=1e-5)
    assert G == pytest.approx(G_ref, abs=1e-5)


@pytest.mark.parametrize("dim", [2, 3])
def test_wendland_c2_normalisation_and_F(dim):
    from parsph.kernels.sph import KERNEL_IDS, kernel_f, kernel_norm, kernel_w
    kid = KERNEL_IDS["wendland_c2"]
    cw = kernel_norm("wendland_c2", dim, RC)
    assert radial_integral(dim, lambda r: np.array([kernel_w(x, RC, cw, kid) for x in r])) == pytest.approx(1.0, abs=1e-7)
    # second moment of F is the unit tensor: int F s^2 = D
    assert radial_integral(dim, lambda r: np.array([kernel_f(x, RC, cw, kid) * x * x for x in r])) == \
        pytest.approx(dim, abs=1e-6)
    for r in np.linspace(0.002, RC * 0.99, 11):
        h = 1e-7
        dw = (kernel_w(r + h, RC, cw, kid) - kernel_w(r - h, RC, cw, kid)) / (2 * h)
        assert kernel_f(r, RC, cw, kid) == pytest.approx(-dw / r, rel=1e-5)
    # Lucy through the generic interface is the same function as lucy_w / lucy_f
    cl = kernel_norm("lucy", dim, RC)
    assert kernel_w(0.03, RC, cl, 0) == lucy_w(0.03, RC, cl) and kernel_f(0.03, RC, cl, 0) == lucy_f(0.03, RC, cl)
