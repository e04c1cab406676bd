"""Lees-Edwards crossing algebra (docs/validation.md#kernels-neighbours-and-boundaries)."""
import numpy as np
import pytest

from parsph.domain import LeesEdwardsBox
from parsph.kernels.integrate import wrap_lees_edwards


def test_offset_from_step_count():
    box = LeesEdwardsBox([2.0, 1.5], 0.8, 1e-3)
    for step in (0, 1, 1000, 123457, 10**7):
        t = step * 1e-3
        expect = (0.8 * 1.5 * t) % 2.0
        assert box.offset(step) == pytest.approx(expect, abs=1e-9)
        assert 0.0 <= box.offset(step) < 2.0
    # computed, not accumulated: no drift after many steps
    assert box.offset(10**9) == pytest.approx((0.8 * 1.5 * 1e6) % 2.0, abs=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_crossing_through_top_and_bottom(dim):
    L = np.array([1.0, 2.0, 3.0][:dim])
    gdot = 0.7
    offset = 0.3
    u = gdot * L[1]
    x = np.zeros((2, dim))
    x[0, :2] = [0.9, 2.05]   # above the top
    x[1, :2] = [0.1, -0.05]  # below the bottom
    if dim == 3:
        x[:, 2] = [3.2, -0.1]
    v = np.array([[1.0, 0.5, 0.2][:dim], [-1.0, -0.5, 0.1][:dim]])
    vp = v.copy()
    x0, v0 = x.copy(), v.copy()
    up, down = wrap_lees_edwards(x, v, vp, 2, L, offset, u)
    assert (up, down) == (1, 1)
    assert x[0, 1] == pytest.approx(0.05) and x[1, 1] == pytest.approx(1.95)
    assert x[0, 0] == pytest.approx((0.9 - offset) % 1.0) and x[1, 0] == pytest.approx((0.1 + offset) % 1.0)
    assert v[0, 0] == pytest.approx(v0[0, 0] - u) and v[1, 0] == pytest.approx(v0[1, 0] + u)
    assert np.array_equal(v[:, 1:], v0[:, 1:]) and np.array_equal(vp, v)
    if dim == 3:
        assert x[0, 2] == pytest.approx(0.2) and x[1, 2] == pytest.approx(2.9)
    # inverse: undoing the crossing restores the relative position of the image
    assert x[0, 1] + L[1] == pytest.approx(x0[0, 1])
    assert np.all((x >= 0) & (x < L))


def test_velocity_difference_antisymmetric_across_boundary():
    """A pair straddling y = Ly sees the same v_ij from both sides (the image carries the jump)."""
    gdot, L = 2.0, np.array([1.0, 1.0])
    u = gdot * L[1]
    vi = np.array([gdot * (0.99 - 0.5), 0.0])     # near the top, on the profile
    vj = np.array([gdot * (0.01 - 0.5), 0.0])     # near the bottom
    vj_image_above = vj + np.array([u, 0.0])
    vi_image_below = vi - np.array([u, 0.0])
    vij_from_i = vi - vj_image_above
    vji_from_j = vj - vi_image_below
    assert np.allclose(vij_from_i, -vji_from_j)
    assert vij_from_i[0] == pytest.approx(-gdot * 0.02)  # the linear profile continues across
