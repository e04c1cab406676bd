"""Imposed homogeneous shear as a function of time: v_x = gdot(t) y (docs/physics.md#lees-edwards-boundaries-and-protocols,
docs/physics.md#hookean-reference-results).

Pure Python (no numba, no MPI). Units are the paper's: time in lambda_H,
lengths in L0, shear rate in 1/lambda_H (i.e. Wi), strain dimensionless.

Kinds (the shear starts at t = 0 from equilibrium; there is no t < 0):
  "steady"       gdot(t) = shear_rate (also start-up from equilibrium),
                 gamma(t) = shear_rate t;
  "cessation"    gdot = shear_rate for t < stop_time, 0 for t >= stop_time,
                 gamma(t) = shear_rate min(t, stop_time);
  "oscillatory"  gamma(t) = strain_amplitude sin(angular_frequency t),
                 gdot(t) = strain_amplitude angular_frequency cos(angular_frequency t);
  "step"         gamma(t) = 0 for t < step_time, strain_amplitude for t >= step_time,
                 gdot = 0 except the impulse at step_time (see ShearProtocol.strain_jump).

Every quantity at an integer step is a closed-form function of (step, dt),
never an accumulated sum, so a restart at any step reproduces it bitwise.

Lees-Edwards box (domain.LeesEdwardsBox): the image above the box (y + Ly) is
displaced along x by slide = Ly gamma(t) [L0] (lees_edwards_slide; the offset
is slide mod Lx, lees_edwards_offset) and moves with the velocity jump
Ly gdot(t) [L0/lambda_H] (shear_velocity). For "steady" (and "cessation"
before stop_time) both are computed with the very expressions of
LeesEdwardsBox, (gdot Ly) (step dt) and gdot Ly, so they agree with it bitwise.
"""
import difflib
import math

import numpy as np

from .errors import ConfigError

KINDS = ("steady", "cessation", "oscillatory", "step")


class ProtocolError(ConfigError, ValueError):
    """Invalid shear protocol or argument; the message says what to change (a ValueError and a ConfigError)."""


def _finite_float(name, value):
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ProtocolError(f"{name} = {value!r} is not a number: give a finite float") from None
    if not math.isfinite(out):
        raise ProtocolError(f"{name} = {value!r} is not finite: give a finite float")
    return out


def _check_time(t):
    if np.ndim(t) == 0:
        tf = _finite_float("time t", t)
        if tf < 0.0:
            raise ProtocolError(f"time t = {tf!r} < 0: shear protocols start at t = 0 (equilibrium); "
                                "pass times t >= 0 [lambda_H]")
        return tf
    ta = np.asarray(t, dtype=np.float64)
    if not np.all(np.isfinite(ta)):
        raise ProtocolError("times must be finite [lambda_H]")
    if ta.size and ta.min() < 0.0:
        raise ProtocolError(f"time t = {ta.min()!r} < 0: shear protocols start at t = 0 (equilibrium); "
                            "pass times t >= 0 [lambda_H]")
    return ta


def _check_step(step, dt):
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)):
        raise ProtocolError(f"step = {step!r} must be an integer step count")
    if step < 0:
        raise ProtocolError(f"step = {step} < 0: steps count from 0 (t = step dt)")
    dtf = _finite_float("dt", dt)
    if dtf <= 0.0:
        raise ProtocolError(f"dt = {dtf!r} must be > 0 [lambda_H]")
    return int(step), dtf


class ShearProtocol:
    """Imposed homogeneous shear gdot(t) (module docstring: kinds and formulas).

    kind: "steady", "cessation", "oscillatory" or "step".
    shear_rate [1/lambda_H]: "steady", "cessation".
    stop_time [lambda_H]: "cessation" (> 0; best a multiple of dt).
    strain_amplitude [-] and angular_frequency [1/lambda_H]: "oscillatory" (amplitude != 0,
      frequency > 0; a negative amplitude gives the opposite phase).
    strain_amplitude [-] and step_time [lambda_H]: "step" (amplitude != 0, step_time > 0).
    A parameter that the kind does not use must be 0 (refused otherwise: it
    usually means the wrong kind was chosen).
    """

    _USES = {
        "steady": ("shear_rate",),
        "cessation": ("shear_rate", "stop_time"),
        "oscillatory": ("strain_amplitude", "angular_frequency"),
        "step": ("strain_amplitude", "step_time"),
    }

    def __init__(self, kind, shear_rate=0.0, stop_time=0.0, strain_amplitude=0.0, angular_frequency=0.0,
                 step_time=0.0):
        if kind not in KINDS:
            close = difflib.get_close_matches(str(kind), KINDS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ProtocolError(f"unknown shear protocol kind {kind!r}{hint}: use one of {', '.join(KINDS)}")
        self.kind = kind
        self.shear_rate = _finite_float("shear_rate", shear_rate)
        self.stop_time = _finite_float("stop_time", stop_time)
        self.strain_amplitude = _finite_float("strain_amplitude", strain_amplitude)
        self.angular_frequency = _finite_float("angular_frequency", angular_frequency)
        self.step_time = _finite_float("step_time", step_time)
        self._validate()

    def _validate(self):
        kind = self.kind
        for name in ("stop_time", "step_time"):
            if getattr(self, name) < 0.0:
                raise ProtocolError(f"{name} = {getattr(self, name)!r} < 0: times count from the start of the "
                                    f"shear at t = 0; give {name} > 0 [lambda_H]")
        for name in ("shear_rate", "stop_time", "strain_amplitude", "angular_frequency", "step_time"):
            if name not in self._USES[kind] and getattr(self, name) != 0.0:
                users = [k for k, v in self._USES.items() if name in v]
                raise ProtocolError(f"{name} = {getattr(self, name)!r} is not used by kind {kind!r} (it sets only "
                                    f"{', '.join(self._USES[kind])}): set {name} = 0, or choose kind "
                                    f"{' or '.join(repr(u) for u in users)}")
        if kind == "cessation":
            if self.stop_time <= 0.0:
                raise ProtocolError("cessation needs stop_time > 0 [lambda_H] (the time at which the shear "
                                    "stops); with stop_time = 0 nothing is sheared")
            if self.shear_rate == 0.0:
                raise ProtocolError("cessation with shear_rate = 0 imposes no shear: give the shear rate "
                                    "before stop_time, or use kind 'steady' with shear_rate 0 for rest")
        elif kind == "oscillatory":
            if self.angular_frequency == 0.0:
                raise ProtocolError("oscillatory shear with angular_frequency = 0 is no shear: give "
                                    "angular_frequency > 0 [1/lambda_H] (or use kind 'steady')")
            if self.angular_frequency < 0.0:
                raise ProtocolError(f"angular_frequency = {self.angular_frequency!r} < 0: give a positive "
                                    "frequency (a negative strain_amplitude gives the opposite phase)")
            if self.strain_amplitude == 0.0:
                raise ProtocolError("oscillatory shear with strain_amplitude = 0 imposes no shear: give "
                                    "strain_amplitude != 0 (dimensionless strain)")
        elif kind == "step":
            if self.step_time <= 0.0:
                raise ProtocolError("step strain needs step_time > 0 [lambda_H] so that the jump falls between "
                                    "two steps of the run (the state at t = 0 is the unstrained equilibrium)")
            if self.strain_amplitude == 0.0:
                raise ProtocolError("step strain with strain_amplitude = 0 imposes no strain: give "
                                    "strain_amplitude != 0 (dimensionless strain)")

    # --- description --------------------------------------------------------
    def as_dict(self):
        """Constructor arguments (ShearProtocol(**p.as_dict()) rebuilds it exactly)."""
        return {"kind": self.kind, "shear_rate": self.shear_rate, "stop_time": self.stop_time,
                "strain_amplitude": self.strain_amplitude, "angular_frequency": self.angular_frequency,
                "step_time": self.step_time}

    def __repr__(self):
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self._USES[self.kind])
        return f"ShearProtocol({self.kind!r}, {args})"

    def __eq__(self, other):
        return isinstance(other, ShearProtocol) and self.as_dict() == other.as_dict()

    def __hash__(self):
        return hash(tuple(self.as_dict().items()))

    def event_times(self):
        """Times [lambda_H] where gdot(t) or gamma(t) is discontinuous (stop or step)."""
        if self.kind == "cessation":
            return (self.stop_time,)
        if self.kind == "step":
            return (self.step_time,)
        return ()

    # --- closed forms at a time -----------------------------------------------
    def _strain(self, t):
        kind = self.kind
        if kind == "steady":
            return self.shear_rate * t
        if kind == "cessation":
            return self.shear_rate * min(t, self.stop_time)
        if kind == "oscillatory":
            return self.strain_amplitude * math.sin(self.angular_frequency * t)
        return self.strain_amplitude if t >= self.step_time else 0.0

    def _rate(self, t):
        kind = self.kind
        if kind == "steady":
            return self.shear_rate
        if kind == "cessation":
            return self.shear_rate if t < self.stop_time else 0.0
        if kind == "oscillatory":
            return self.strain_amplitude * self.angular_frequency * math.cos(self.angular_frequency * t)
        return 0.0

    def strain(self, t):
        """Accumulated strain gamma(t) [-] in exact closed form (t >= 0 [lambda_H]; scalar or array).

        Arrays are evaluated element by element with the scalar formula, so
        strain(array)[i] == strain(array[i]) bitwise.
        """
        t = _check_time(t)
        if np.ndim(t) == 0:
            return float(self._strain(t))
        return np.array([self._strain(float(s)) for s in t.ravel()], dtype=np.float64).reshape(t.shape)

    def shear_rate_at(self, t):
        """Shear rate gdot(t) = d gamma/dt [1/lambda_H] (t >= 0; scalar or array).

        Right-continuous at the stop of "cessation" (0 at t = stop_time); 0 for
        "step" (its strain jump is impulsive: strain_jump).
        """
        t = _check_time(t)
        if np.ndim(t) == 0:
            return float(self._rate(t))
        return np.array([self._rate(float(s)) for s in t.ravel()], dtype=np.float64).reshape(t.shape)

    # --- integer steps ----------------------------------------------------------
    def strain_at_step(self, step, dt):
        """gamma(step dt) [-], one expression of (step, dt): bitwise the same after a restart."""
        step, dt = _check_step(step, dt)
        return float(self._strain(step * dt))

    def shear_rate_at_step(self, step, dt):
        """gdot(step dt) [1/lambda_H]."""
        step, dt = _check_step(step, dt)
        return float(self._rate(step * dt))

    def strain_jump(self, step_before, step_after, dt):
        """Impulsive strain [-] between the times step_before dt and step_after dt.

        Nonzero only for "step", when step_before dt < step_time <= step_after dt:
        then the particles are deformed affinely, x -> x + jump (y - y_ref) (any
        fixed y_ref, e.g. Ly/2 keeps the centre of mass; x wrapped into [0, Lx)) and
        Q -> (1 + jump e_x e_y^T) Q, consistent with the Lees-Edwards slide
        Ly gamma(t) that jumps by Ly jump at the same step. The strain of
        the other kinds is continuous in time and carried by the velocity.
        """
        step_before, dt = _check_step(step_before, dt)
        step_after, _ = _check_step(step_after, dt)
        if step_after < step_before:
            raise ProtocolError(f"strain_jump: step_after = {step_after} < step_before = {step_before}: "
                                "pass the earlier step first")
        if self.kind != "step":
            return 0.0
        return self._strain(step_after * dt) - self._strain(step_before * dt)

    # --- summaries ----------------------------------------------------------------
    def is_sheared(self):
        """True when the shear is nonzero at some time (Lees-Edwards images are active)."""
        if self.kind in ("steady", "cessation"):
            return self.shear_rate != 0.0
        return self.strain_amplitude != 0.0

    def max_shear_rate(self):
        """max_t |gdot(t)| [1/lambda_H], for time-step limits (0 for "step": its jump is affine, not a flow)."""
        if self.kind in ("steady", "cessation"):
            return abs(self.shear_rate)
        if self.kind == "oscillatory":
            return abs(self.strain_amplitude * self.angular_frequency)
        return 0.0

    def max_shear_velocity(self, Ly):
        """max_t |gdot(t)| Ly [L0/lambda_H]: the largest Lees-Edwards velocity jump."""
        return self.max_shear_rate() * float(Ly)


def _linear_piece_rate(protocol, t):
    """For "steady"/"cessation": the shear rate and the time of the linear strain piece at t."""
    if protocol.kind == "steady":
        return protocol.shear_rate, t
    return protocol.shear_rate, min(t, protocol.stop_time)


def lees_edwards_slide(protocol, Ly, step, dt):
    """Unwrapped x displacement of the upper Lees-Edwards image at an integer step [L0].

    slide = Ly gamma(step dt) = Ly * strain_at_step(step, dt) (up to rounding).
    For "steady" and "cessation" it is computed as (gdot Ly) t_s with
    t_s = step dt (cessation: min(step dt, stop_time)), the expression of
    domain.LeesEdwardsBox.slide at constant shear, so a steady protocol gives
    that box's slide bitwise; for the other kinds Ly * strain_at_step. Never
    accumulated.
    """
    step, dt = _check_step(step, dt)
    Ly = _finite_float("Ly", Ly)
    if protocol.kind in ("steady", "cessation"):
        rate, t = _linear_piece_rate(protocol, step * dt)
        return (rate * Ly) * t
    return Ly * protocol.strain_at_step(step, dt)


def lees_edwards_offset(protocol, Lx, Ly, step, dt):
    """Lees-Edwards x offset of the upper image, slide mod Lx, in [0, Lx) [L0] (as LeesEdwardsBox.offset)."""
    Lx = _finite_float("Lx", Lx)
    s = lees_edwards_slide(protocol, Ly, step, dt)
    return s - math.floor(s / Lx) * Lx


def shear_velocity(protocol, Ly, step, dt):
    """Velocity jump Ly gdot(step dt) of the upper image relative to the box [L0/lambda_H].

    Also the v_x change of a particle crossing y = Ly (-) or y = 0 (+). For a
    steady protocol this is gdot Ly bitwise, as LeesEdwardsBox.shear_velocity.
    """
    step, dt = _check_step(step, dt)
    Ly = _finite_float("Ly", Ly)
    return protocol._rate(step * dt) * Ly
