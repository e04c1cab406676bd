"""External body forces along x (the flow direction) as accelerations [L0/lambda_H^2].

Kinds (g = magnitude, y the gradient coordinate, Ly the box height):
  0 "none"                no force;
  1 "uniform"             g;
  2 "sinusoidal"          g sin(2 pi y/Ly)  (Kolmogorov flow; periodic in y, no wrap needed);
  3 "reverse_poiseuille"  +g for y_w < Ly/2, -g for y_w >= Ly/2, with y wrapped into
                          [0, Ly): y_w = y - floor(y/Ly) Ly (owned rows may sit slightly
                          outside the box between list rebuilds).
The steady Newtonian responses are in parsph/theory.py (newtonian_body_force_profile).
"""
import math

from numba import njit

BODY_FORCE_IDS = {"none": 0, "uniform": 1, "sinusoidal": 2, "reverse_poiseuille": 3}


def body_force_id(kind):
    """Integer id of a body-force kind name, for add_body_force (ValueError naming the valid kinds)."""
    try:
        return BODY_FORCE_IDS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"unknown body force {kind!r}: use one of {', '.join(BODY_FORCE_IDS)}") from None


@njit(cache=True, error_model="numpy")
def add_body_force(x, acc, n, kind_id, magnitude, Ly):
    """acc[i, 0] += f(x[i, 1]) for the owned rows i in [0, n) (kinds in the module docstring).

    x: positions (n_rows, dim) [L0]; acc: accelerations (n_rows, dim), added to;
    kind_id: BODY_FORCE_IDS value; magnitude g [L0/lambda_H^2]; Ly: box height [L0].
    """
    if kind_id == 0:
        return
    if kind_id < 0 or kind_id > 3:
        raise ValueError("add_body_force: unknown kind_id (use BODY_FORCE_IDS: 0 none, 1 uniform, "
                         "2 sinusoidal, 3 reverse_poiseuille)")
    if kind_id == 1:
        for i in range(n):
            acc[i, 0] += magnitude
    elif kind_id == 2:
        k = 2.0 * math.pi / Ly
        for i in range(n):
            acc[i, 0] += magnitude * math.sin(k * x[i, 1])
    else:
        half = 0.5 * Ly
        for i in range(n):
            y = x[i, 1]
            yw = y - math.floor(y / Ly) * Ly
            if yw < half:
                acc[i, 0] += magnitude
            else:
                acc[i, 0] -= magnitude
