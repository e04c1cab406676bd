"""Reference solutions for the time-dependent protocols and the body-force flows (numpy only).

Units are the paper's (docs/physics.md#units-and-notation): time lambda_H, length L0, C2 [L0]
(equilibrium std of one component of Q), C3 = C4 C2^2 (polymer viscosity eta_p
in units rho0 v0 L0), shear rate in 1/lambda_H (= Wi).

Hookean dumbbells in homogeneous shear v_x = gdot(t) y. The second moment
A = <Q Q> obeys (lambda_H = 1; docs/physics.md#the-conformation-tensor,
docs/physics.md#hookean-reference-results)

    dA/dt = kappa A + A kappa^T - (A - C2^2 1),   kappa = gdot(t) e_x e_y^T,

i.e. kappa_ab = d v_a / d x_b, the transpose of the kernels' gradv[a, b] = d_a v_b
(tests/test_dumbbell_integrator.py: v_x = g y is gradv[1, 0] = g). Steady state
A_xy = Wi C2^2, A_xx = C2^2 (1 + 2 Wi^2), A_yy = A_zz = C2^2. Stresses: the
pressure-tensor polymer stress is tau = -C4 A (+ isotropic), the rheological
shear stress sigma_xy = -tau_xy = C4 A_xy, N1 = C4 (A_xx - A_yy).
Since kappa has only an xy entry, A_yy = A_zz = C2^2 at all times and
dA_xy/dt = gdot C2^2 - A_xy exactly: the Hookean shear stress is that of a
Maxwell model (eta_p = C3, lambda = 1) at any amplitude.
"""
import math

import numpy as np

from .protocols import ProtocolError, ShearProtocol

_PIECEWISE_CONSTANT = ("steady", "cessation", "step")


# --- Hookean moments -------------------------------------------------------------
def _check_dim_c2(dim, C2):
    if dim not in (2, 3):
        raise ValueError(f"dim = {dim!r}: use 2 or 3")
    if not (np.isfinite(C2) and C2 > 0):
        raise ValueError(f"C2 = {C2!r} must be > 0 [L0]")


def hookean_steady_moments(dim, shear_rate, C2):
    """Steady A = <QQ> (D, D) [L0^2] in steady shear: C2^2 [1 + Wi (e_x e_y + e_y e_x) + 2 Wi^2 e_x e_x]."""
    _check_dim_c2(dim, C2)
    g = float(shear_rate)
    A = np.eye(dim) * C2 ** 2
    A[0, 1] = A[1, 0] = g * C2 ** 2
    A[0, 0] = C2 ** 2 * (1.0 + 2.0 * g * g)
    return A


def _shear_matrix(dim, gamma):
    """E = 1 + gamma e_x e_y^T: the affine map of a simple-shear strain gamma (x -> x + gamma y)."""
    E = np.eye(dim)
    E[0, 1] = gamma
    return E


def _propagate_exact(A, rate, tau, C2):
    """A after a time tau at constant shear rate: A_ss + e^-tau E (A - A_ss) E^T with E = 1 + rate tau e_x e_y^T.

    Exact: B = A - A_ss solves dB/dt = kappa B + B kappa^T - B, and exp(kappa t) = 1 + kappa t.
    """
    dim = A.shape[0]
    A_ss = hookean_steady_moments(dim, rate, C2)
    E = _shear_matrix(dim, rate * tau)
    return A_ss + math.exp(-tau) * (E @ (A - A_ss) @ E.T)


def _rhs(A, rate, C2sq):
    M = np.zeros_like(A)
    M[0, :] = rate * A[1, :]  # kappa A with kappa = rate e_x e_y^T
    out = M + M.T - A
    out[np.diag_indices_from(out)] += C2sq
    return out


def _propagate_rk4(A, rate_of_t, t0, t1, max_step, C2sq):
    """Classical RK4 with equal steps <= max_step from t0 to t1 (rate_of_t smooth on [t0, t1])."""
    span = t1 - t0
    if span <= 0.0:
        return A
    n = max(1, int(math.ceil(span / max_step - 1e-12)))
    h = span / n
    for i in range(n):
        t = t0 + i * h
        g0 = rate_of_t(t)
        gm = rate_of_t(t + 0.5 * h)
        g1 = rate_of_t(t + h)
        k1 = _rhs(A, g0, C2sq)
        k2 = _rhs(A + 0.5 * h * k1, gm, C2sq)
        k3 = _rhs(A + 0.5 * h * k2, gm, C2sq)
        k4 = _rhs(A + h * k3, g1, C2sq)
        A = A + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return A


def hookean_moments(times, protocol, dim, C2, A0=None, method="auto", max_step=None):
    """A(t) = <QQ> [L0^2] of Hookean dumbbells under a ShearProtocol; returns (n_t, D, D).

    dA/dt = kappa A + A kappa^T - (A - C2^2 1) with kappa = gdot(t) e_x e_y^T
    (module docstring), from A(0) = A0 (default: equilibrium C2^2 1) at t = 0.
    At the step time of a "step" protocol, A -> E A E^T with E = 1 + gamma0 e_x e_y^T
    (included in A(step_time)).

    method: "exact" (piecewise-constant gdot: steady, cessation, step; the closed
    form A_ss + e^-tau E (A - A_ss) E^T on each piece), "rk4" (fixed-step classical
    Runge-Kutta with steps <= max_step, pieces split at the stop/step times; any
    kind), or "auto" (exact where possible, rk4 for oscillatory).
    max_step [lambda_H]: default min(0.01, 0.05/max(gdot_max, omega)); the RK4
    error scales as (max_step * rate)^4 (about 1e-9 relative at the default).
    times: t >= 0 [lambda_H], any order; the output follows their order.
    """
    if not isinstance(protocol, ShearProtocol):
        raise TypeError("protocol must be a parsph.protocols.ShearProtocol")
    _check_dim_c2(dim, C2)
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    if times.ndim != 1 or not np.all(np.isfinite(times)) or (times.size and times.min() < 0):
        raise ProtocolError("times must be a 1-D array of finite t >= 0 [lambda_H]")
    if method not in ("auto", "exact", "rk4"):
        raise ValueError(f"method = {method!r}: use 'auto', 'exact' or 'rk4'")
    if method == "auto":
        method = "exact" if protocol.kind in _PIECEWISE_CONSTANT else "rk4"
    if method == "exact" and protocol.kind not in _PIECEWISE_CONSTANT:
        raise ValueError(f"method 'exact' needs a piecewise-constant shear rate ({', '.join(_PIECEWISE_CONSTANT)}); "
                         f"kind {protocol.kind!r}: use method 'rk4'")
    if max_step is None:
        rate_scale = max(protocol.max_shear_rate(), protocol.angular_frequency, 1.0)
        max_step = min(0.01, 0.05 / rate_scale)
    if not max_step > 0:
        raise ValueError(f"max_step = {max_step!r} must be > 0 [lambda_H]")
    C2sq = float(C2) ** 2
    if A0 is None:
        A = np.eye(dim) * C2sq
    else:
        A = np.array(A0, dtype=np.float64)
        if A.shape != (dim, dim):
            raise ValueError(f"A0 has shape {A.shape}: give a ({dim}, {dim}) second moment [L0^2]")

    events = list(protocol.event_times())  # ascending (at most one)
    order = np.argsort(times, kind="stable")
    out = np.empty((len(times), dim, dim))
    t_cur = 0.0

    def advance(A, t0, t1):
        # gdot is constant on [t0, t1) for the piecewise kinds (t1 <= the next event)
        if method == "exact":
            return _propagate_exact(A, protocol._rate(t0), t1 - t0, float(C2))
        if protocol.kind in _PIECEWISE_CONSTANT:
            g = protocol._rate(t0)
            return _propagate_rk4(A, lambda s: g, t0, t1, max_step, C2sq)
        return _propagate_rk4(A, protocol._rate, t0, t1, max_step, C2sq)

    for idx in order:
        t = float(times[idx])
        while events and events[0] <= t:
            e = events.pop(0)
            A = advance(A, t_cur, e)
            t_cur = e
            if protocol.kind == "step":
                E = _shear_matrix(dim, protocol.strain_amplitude)
                A = E @ A @ E.T
        A = advance(A, t_cur, t)
        t_cur = t
        out[idx] = A
    return out


# --- closed forms for the tests ------------------------------------------------------
def cessation_theory(t, shear_rate, C2, stop_time, from_steady_state=True):
    """A_xy(t) and A_xx - A_yy (t) [L0^2] for cessation of steady shear at t = stop_time.

    from_steady_state=True (A0 = the steady moments):
      t < t_s: A_xy = Wi C2^2, A_xx - A_yy = 2 Wi^2 C2^2;
      t >= t_s: A_xy = Wi C2^2 e^-(t - t_s), A_xx - A_yy = 2 Wi^2 C2^2 e^-(t - t_s).
    from_steady_state=False (start-up from equilibrium at t = 0, V3, then stop):
      t < t_s: A_xy = Wi C2^2 (1 - e^-t), A_xx - A_yy = 2 Wi^2 C2^2 (1 - (1 + t) e^-t);
      t >= t_s: the values at t_s times e^-(t - t_s).
    """
    t = np.asarray(t, dtype=float)
    g = float(shear_rate)
    c = C2 ** 2
    if from_steady_state:
        xy0 = lambda s: g * c * np.ones_like(s)  # noqa: E731
        n0 = lambda s: 2 * g * g * c * np.ones_like(s)  # noqa: E731
    else:
        xy0 = lambda s: g * c * (1.0 - np.exp(-s))  # noqa: E731
        n0 = lambda s: 2 * g * g * c * (1.0 - (1.0 + s) * np.exp(-s))  # noqa: E731
    ts = float(stop_time)
    before = t < ts
    decay = np.exp(-(t - ts))
    Axy = np.where(before, xy0(t), xy0(np.asarray(ts)) * decay)
    N = np.where(before, n0(t), n0(np.asarray(ts)) * decay)
    return Axy, N


def step_strain_theory(t, strain_amplitude, C2, step_time):
    """A_xy(t) and A_xx - A_yy (t) [L0^2] after a step strain gamma0 at t_s from equilibrium.

    A(t_s) = C2^2 E E^T (E = 1 + gamma0 e_x e_y^T), then relaxation at rest:
    A_xy = gamma0 C2^2 e^-(t - t_s), A_xx - A_yy = gamma0^2 C2^2 e^-(t - t_s) for t >= t_s, 0 before.
    Relaxation modulus G(t) = sigma_xy/gamma0 = C3 e^-(t - t_s).
    """
    t = np.asarray(t, dtype=float)
    g0 = float(strain_amplitude)
    after = t >= step_time
    decay = np.where(after, np.exp(-(t - step_time)), 0.0)
    return g0 * C2 ** 2 * decay, g0 * g0 * C2 ** 2 * decay


def oscillatory_theory(t, strain_amplitude, angular_frequency, C2):
    """A_xy(t) [L0^2] for gamma = gamma0 sin(w t) started from equilibrium at t = 0 (exact, any gamma0).

    dA_xy/dt = C2^2 gamma0 w cos(w t) - A_xy gives
    A_xy = C2^2 gamma0 w [cos(w t) + w sin(w t) - e^-t]/(1 + w^2);
    the periodic part is gamma0 [G' sin(w t) + G'' cos(w t)]/C4 (maxwell_moduli).
    """
    t = np.asarray(t, dtype=float)
    w = float(angular_frequency)
    return C2 ** 2 * strain_amplitude * w * (np.cos(w * t) + w * np.sin(w * t) - np.exp(-t)) / (1.0 + w * w)


def maxwell_moduli(w, C3):
    """Storage and loss moduli (G', G'') [rho0 v0^2] of a Maxwell model with eta_p = C3, lambda = 1.

    G' = C3 w^2/(1 + w^2), G'' = C3 w/(1 + w^2); w = angular frequency [1/lambda_H].
    """
    w = np.asarray(w, dtype=float)
    return C3 * w * w / (1.0 + w * w), C3 * w / (1.0 + w * w)


def fit_moduli(t, shear_stress, strain_amplitude, angular_frequency):
    """Least-squares G', G'' from sigma_xy(t) = gamma0 [G' sin(w t) + G'' cos(w t)] + c.

    shear_stress: the rheological stress sigma_xy = -tau_xy = C4 A_xy [rho0 v0^2],
    sampled over whole periods of the steady oscillation (discard ~10 lambda_H of
    transient first). Returns (G', G'', c).
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(shear_stress, dtype=float)
    w = float(angular_frequency)
    M = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(M, s, rcond=None)
    return coef[0] / strain_amplitude, coef[1] / strain_amplitude, coef[2]


# --- Newtonian body-force flows -------------------------------------------------------
_BODY_KINDS = ("none", "uniform", "sinusoidal", "reverse_poiseuille")


def _check_body(kind, nu, Ly):
    if kind not in _BODY_KINDS:
        raise ValueError(f"unknown body force {kind!r}: use one of {', '.join(_BODY_KINDS)}")
    if not nu > 0:
        raise ValueError(f"nu = {nu!r} must be > 0 (kinematic viscosity eta/rho [L0^2/lambda_H])")
    if not Ly > 0:
        raise ValueError(f"Ly = {Ly!r} must be > 0 [L0]")


def _factor(R, k):
    return float(R(k)) if callable(R) else float(R)


def newtonian_body_force_profile(kind, magnitude, nu, Ly, y, R=1.0, t=None, n_modes=4000):
    """Newtonian velocity u_x(y) [L0/lambda_H] driven by the body force of kernels/forces.py.

    du/dt = nu R u'' + f(y) (nu = eta/rho [L0^2/lambda_H]; R the SPH factor of the
    Laplacian, docs/validation.md#conventions: a float scales every mode alike, a callable R(k) is
    applied mode by mode). t=None: the steady state; t >= 0: start-up from rest.
    - "sinusoidal", f = g sin(k y), k = 2 pi/Ly:
        u = g sin(k y)/(nu k^2 R) [1 - e^{-nu k^2 R t}].
    - "reverse_poiseuille", f = +g (y_w < Ly/2), -g (y_w >= Ly/2), y_w = y mod Ly:
        steady, periodic, mean zero, odd about y = 0 and y = Ly/2 (R constant):
          u = g y_w (Ly/2 - y_w)/(2 nu R)              for 0 <= y_w < Ly/2,
          u = -g (y_w - Ly/2)(Ly - y_w)/(2 nu R)       for Ly/2 <= y_w < Ly,
        maximum g Ly^2/(32 nu R) at y = Ly/4, slope +-g Ly/(4 nu R) at the kinks.
        With t or a callable R: the Fourier series of the square wave,
          f = sum_{n odd} 4 g/(n pi) sin(k_n y), k_n = n k, each mode
          u_n = 4 g/(n pi nu k_n^2 R(k_n)) [1 - e^{-nu k_n^2 R(k_n) t}]
        summed over the first n_modes odd n (steady truncation error < 0.07/n_modes^2 of the maximum).
    - "none": u = 0. "uniform": no steady state in a periodic box (u = g t from rest).
    y: positions [L0] (array); g = magnitude [L0/lambda_H^2].
    """
    _check_body(kind, nu, Ly)
    y = np.asarray(y, dtype=float)
    g = float(magnitude)
    k = 2.0 * math.pi / Ly
    if t is not None and not (np.isfinite(t) and t >= 0):
        raise ValueError(f"t = {t!r}: give t >= 0 [lambda_H] (start-up from rest) or None (steady state)")
    if kind == "none":
        return np.zeros_like(y)
    if kind == "uniform":
        if t is None:
            raise ValueError("a uniform body force has no steady Newtonian state in a periodic box "
                             "(the mean momentum grows as g t): pass t, or use 'sinusoidal' or 'reverse_poiseuille'")
        return np.full_like(y, g * t)
    if kind == "sinusoidal":
        rate = nu * k * k * _factor(R, k)
        growth = 1.0 if t is None else -math.expm1(-rate * t)
        return g * np.sin(k * y) / rate * growth
    yw = y - np.floor(y / Ly) * Ly
    if t is None and not callable(R):
        half = 0.5 * Ly
        lower = g * yw * (half - yw) / (2.0 * nu)
        upper = -g * (yw - half) * (Ly - yw) / (2.0 * nu)
        return np.where(yw < half, lower, upper) / float(R)
    n = 2 * np.arange(n_modes) + 1.0
    kn = n * k
    Rn = np.array([_factor(R, kk) for kk in kn])
    rate = nu * kn * kn * Rn
    amp = 4.0 * g / (n * math.pi) / rate
    if t is not None:
        amp = amp * -np.expm1(-rate * t)
    return np.sin(np.multiply.outer(yw, kn)) @ amp


def body_force_decay_time(kind, nu, Ly, R=1.0):
    """Time [lambda_H] of the slowest mode's approach to the steady profile: 1/(nu k^2 R(k)), k = 2 pi/Ly.

    Exact for "sinusoidal" (u = u_ss (1 - e^{-t/T})); the n = 1 mode of
    "reverse_poiseuille" (higher modes decay n^2 times faster). Run ~10 T to reach
    the steady state to 5e-5. "none": 0; "uniform" has no steady state (ValueError).
    """
    _check_body(kind, nu, Ly)
    if kind == "none":
        return 0.0
    if kind == "uniform":
        raise ValueError("a uniform body force never reaches a steady state in a periodic box")
    k = 2.0 * math.pi / Ly
    return 1.0 / (nu * k * k * _factor(R, k))


# --- Newtonian flows between plane walls (walls.kind = 'channel') -----------------------------

def channel_startup_profile(y, t, H, nu, g=0.0, u_bottom=0.0, u_top=0.0, n_modes=2000):
    """Velocity u_x(y, t) [L0/lambda_H] between no-slip walls at y = 0 (speed u_bottom) and y = H (u_top),
    fluid at rest for t < 0, the body force g [L0/lambda_H^2] along x and the walls' motion switched on at
    t = 0 (start-up of plane Poiseuille flow, of plane Couette flow, or both); t = None: the steady state.

    du/dt = nu u'' + g, u(0) = u_bottom, u(H) = u_top. The steady state is
    u_s = u_bottom + (u_top - u_bottom) y/H + g y (H - y)/(2 nu); the transient u - u_s solves the heat
    equation with u - u_s = -u_s at t = 0, by separation of variables in sin(n pi y/H):
      u_s's sine coefficients: b_n = 2/(n pi) [u_bottom - (-1)^n u_top] + [n odd] 4 g H^2/(nu (n pi)^3),
      u = u_s - sum_n b_n sin(n pi y/H) exp(-nu (n pi/H)^2 t).
    The wall terms' series converges as 1/n (use it for t > 0; at t = 0 it gives 0 up to Gibbs ripple at
    the walls), the body force's as 1/n^3. y: positions in [0, H] [L0]; nu = eta/rho [L0^2/lambda_H].
    """
    y = np.asarray(y, dtype=float)
    if not (H > 0 and nu > 0):
        raise ValueError(f"H = {H!r} and nu = {nu!r} must be > 0")
    steady = u_bottom + (u_top - u_bottom) * y / H + g * y * (H - y) / (2.0 * nu)
    if t is None:
        return steady
    if not (np.isfinite(t) and t >= 0):
        raise ValueError(f"t = {t!r}: give t >= 0 [lambda_H] or None (steady state)")
    n = np.arange(1, n_modes + 1, dtype=float)
    kn = n * math.pi / H
    sign = np.where(n % 2 == 1, -1.0, 1.0)  # (-1)^n
    b = 2.0 / (n * math.pi) * (u_bottom - sign * u_top) + np.where(n % 2 == 1, 4.0 * g / (nu * kn ** 3 * H), 0.0)
    return steady - np.sin(np.multiply.outer(y, kn)) @ (b * np.exp(-nu * kn * kn * t))


def channel_wall_shear_stress(eta, H, g=0.0, u_bottom=0.0, u_top=0.0, rho=1.0):
    """Steady x force per unit area [rho0 v0^2] that the fluid exerts on the (bottom, top) wall:
    eta du/dy at y = 0 and -eta du/dy at y = H of channel_startup_profile's steady state
    (Poiseuille: each wall carries half the body force rho g H; Couette: +-eta (u_top - u_bottom)/H)."""
    nu = eta / rho
    slope_bottom = (u_top - u_bottom) / H + g * H / (2.0 * nu)
    slope_top = (u_top - u_bottom) / H - g * H / (2.0 * nu)
    return eta * slope_bottom, -eta * slope_top


def oldroyd_b_channel_startup(y, t, H, rho, eta_s, eta_p, lam, g, n_modes=400):
    """Start-up from rest of plane Poiseuille flow of an Oldroyd-B fluid (Waters & King, Rheol. Acta 9, 345,
    1970): u_x(y, t) [L0/lambda_H] and the polymer shear stress tau_xy(y, t) [rho0 v0^2] between no-slip
    walls at y = 0 and H at rest, under the body force g [L0/lambda_H^2] switched on at t = 0.

    Unidirectional flow: rho du/dt = rho g + eta_s u'' + dtau/dy, lam dtau/dt + tau = eta_p u' (the shear
    component of the upper-convected model; the normal stresses do not act back on u). In the modes
    u = sum_n u_n sin(k_n y), tau = sum_n s_n cos(k_n y), k_n = n pi/H (n odd: g's sine series
    4 g/(n pi)), each mode is a linear 2 x 2 system
      du_n/dt = g_n - nu_s k^2 u_n - (k/rho) s_n,   ds_n/dt = (eta_p k u_n - s_n)/lam,
    solved here exactly from rest: the steady amplitudes g_n/(nu k^2), eta_p k u_n^steady (nu = (eta_s +
    eta_p)/rho) minus the decay of the initial deviation by the 2 x 2 matrix exponential (eigenvalues
    real or complex: the damped oscillation of the centre-line velocity). t: a number >= 0.
    """
    y = np.asarray(y, dtype=float)
    if not (H > 0 and rho > 0 and eta_s >= 0 and eta_p >= 0 and lam > 0 and eta_s + eta_p > 0):
        raise ValueError("H, rho, lam > 0, eta_s, eta_p >= 0 with eta_s + eta_p > 0")
    if not (np.isfinite(t) and t >= 0):
        raise ValueError(f"t = {t!r}: give t >= 0 [lambda_H]")
    n = 2 * np.arange(n_modes) + 1.0
    k = n * math.pi / H
    g_n = 4.0 * g / (n * math.pi)
    u_steady = g_n * rho / ((eta_s + eta_p) * k * k)
    s_steady = eta_p * k * u_steady
    u_n = np.empty(n_modes)
    s_n = np.empty(n_modes)
    for m in range(n_modes):
        M = np.array([[-eta_s / rho * k[m] ** 2, -k[m] / rho], [eta_p * k[m] / lam, -1.0 / lam]])
        w, V = np.linalg.eig(M.astype(complex))
        deviation = np.linalg.solve(V, np.array([-u_steady[m], -s_steady[m]], complex))
        now = (V @ (np.exp(w * t) * deviation)).real
        u_n[m] = u_steady[m] + now[0]
        s_n[m] = s_steady[m] + now[1]
    return np.sin(np.multiply.outer(y, k)) @ u_n, np.cos(np.multiply.outer(y, k)) @ s_n
