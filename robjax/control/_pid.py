"""Independent-joint P, PI and PID laws with integral anti-windup.

Seeds: lee-meen408 lecture 10 ("Control of a single joint", PD and PID control); taghirad
ch. 6 "Independent Linear Control" and "The effect of actuator limitation" ("if integral
control is used, actuator windup will result, which make the response much slower").

All laws share one discrete-time PID core.  With e = q_d - q and the derivative signal

    e_D = qd_d - qd   (``derivative="error"``)   or   e_D = -qd   (``derivative="measurement"``,
    no derivative kick on reference steps; the measured velocity is used, nothing is differenced)

the unsaturated command and the applied (saturated) command are

    v_k = K_P e_k + I_k + K_D e_D,k,        u_k = sat(v_k) = clip(v_k, -limit, limit),

where I is the integral action in torque units, integrated by forward Euler over the measured
control period h_k = t_k - t_{k-1} (exact for a zero-order-held rate):

    I_k = I_{k-1} + h_k r_{k-1},     r_k = K_I e_k                        (``"none"``)
                                     r_k = 0 if v_k is saturated and e_k v_k > 0,
                                           K_I e_k otherwise              (``"clamping"``:
                                           conditional integration)
                                     r_k = K_I e_k + K_b (u_k - v_k)      (``"back_calculation"``)

Storing I (not the integral of e) keeps the output bumpless when K_I changes.  The limit
is a field of the law (the law must know it to stop winding up); ``limit=None`` means no
saturation and no anti-windup.  Gains are :mod:`robjax.control.gains` pytrees of scalars,
per-joint vectors or matrices (:func:`robjax.control.protocol.apply_gain`), the type that
:func:`robjax.design.pid_gains` returns.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from robjax.control.gains import PGains, PIDGains, PIGains
from robjax.control.protocol import ControlLaw, apply_gain
from robjax._pytree import pytree_dataclass, static_field

_DERIVATIVE = ("error", "measurement")
_ANTI_WINDUP = ("none", "clamping", "back_calculation")


class PIDState(NamedTuple):
    """Integral action I (torque units), time of the last step and the integrator rate r."""

    integral: Any
    t: Any
    rate: Any


def _check(derivative, anti_windup, limit):
    if derivative not in _DERIVATIVE:
        raise ValueError(f"derivative must be one of {_DERIVATIVE}, got {derivative!r}")
    if anti_windup not in _ANTI_WINDUP:
        raise ValueError(f"anti_windup must be one of {_ANTI_WINDUP}, got {anti_windup!r}")
    if anti_windup != "none" and limit is None:
        raise ValueError(f"anti_windup={anti_windup!r} needs a limit")


def _saturate(v, limit):
    return v if limit is None else jnp.clip(v, -limit, limit)


def _pid_step(kp, ki, kd, kb, state: PIDState, e, ed, t, limit, anti_windup):
    """One step of the shared core (module docstring); returns (u, new state, v)."""
    t = jnp.asarray(t, e.dtype)
    integral = state.integral + (t - state.t) * state.rate
    v = apply_gain(kp, e) + integral
    if kd is not None:
        v = v + apply_gain(kd, ed)
    u = _saturate(v, limit)
    rate = apply_gain(ki, e)
    if anti_windup == "clamping":
        winding = (jnp.abs(v) > limit) & (e * v > 0)
        rate = jnp.where(winding, jnp.zeros_like(rate), rate)
    elif anti_windup == "back_calculation":
        rate = rate + apply_gain(kb, u - v)
    return u, PIDState(integral, t, rate), v


def _pid_init(measurement):
    q = jnp.asarray(measurement.q)
    z = jnp.zeros_like(q, dtype=jnp.result_type(q.dtype, float))
    return PIDState(z, jnp.asarray(measurement.t, z.dtype), z)


def _errors(measurement, reference, derivative):
    e = reference.q - measurement.q
    if derivative == "error":
        ed = reference.qd - measurement.qd
    else:
        ed = -jnp.asarray(measurement.qd)
    return e, ed


@pytree_dataclass
class P(ControlLaw):
    """Proportional law tau = sat(K_P e), e = q_d - q (lee-meen408 lecture 10, the spring
    term of PD); ``limit`` (optional) is the torque limit."""

    gains_type = PGains

    limit: Any = None

    def step(self, gains: PGains, state, measurement, reference):
        e = reference.q - measurement.q
        return _saturate(apply_gain(gains.kp, e), self.limit), state


@pytree_dataclass
class PI(ControlLaw):
    """PI law u = sat(K_P e + K_I integral(e)) with optional anti-windup (module docstring;
    taghirad ch. 6 "The effect of actuator limitation").  State: :class:`PIDState`."""

    gains_type = PIGains

    limit: Any = None
    anti_windup: str = static_field(default="none")

    def __post_init__(self):
        _check("error", self.anti_windup, self.limit)

    def init(self, gains, measurement):
        return _pid_init(measurement)

    def step(self, gains: PIGains, state, measurement, reference):
        e = reference.q - measurement.q
        u, state, _ = _pid_step(gains.kp, gains.ki, None, gains.kb, state, e, None,
                                measurement.t, self.limit, self.anti_windup)
        return u, state

    def log(self, gains, state, measurement, reference):
        return state.integral


@pytree_dataclass
class PID(ControlLaw):
    """PID law (lee-meen408 lecture 10 "PID control"; taghirad ch. 6):

        tau = sat(K_P e + K_I integral(e) dt + K_D e_D),   e = q_d - q,

    e_D = qd_d - qd (``derivative="error"``) or -qd (``derivative="measurement"``);
    anti-windup ``"none"``, ``"clamping"`` (conditional integration) or
    ``"back_calculation"`` (gain K_b, ``PIDGains.kb``) against the torque ``limit``.
    The set-point error dynamics without saturation, M θ̈_e + (b + K_D) θ̇_e + K_P θ_e +
    K_I ∫θ_e = τ_dist, are stable iff K_I < (b + K_D) K_P / M (``robjax.design.pid_ki_max``).
    State: :class:`PIDState`; ``log`` records the integral action I.
    """

    gains_type = PIDGains

    limit: Any = None
    derivative: str = static_field(default="error")
    anti_windup: str = static_field(default="none")

    def __post_init__(self):
        _check(self.derivative, self.anti_windup, self.limit)

    def init(self, gains, measurement):
        return _pid_init(measurement)

    def step(self, gains: PIDGains, state, measurement, reference):
        e, ed = _errors(measurement, reference, self.derivative)
        u, state, _ = _pid_step(gains.kp, gains.ki, gains.kd, gains.kb, state, e, ed,
                                measurement.t, self.limit, self.anti_windup)
        return u, state

    def log(self, gains, state, measurement, reference):
        return state.integral


def pid(limit=None, derivative: str = "error", anti_windup: str = "none") -> PID:
    """A :class:`PID`; ``limit`` (scalar or per joint, positive) enables saturation."""
    if limit is not None:
        from robjax._checks import require_positive

        limit = jnp.asarray(limit, dtype=jnp.result_type(float))
        require_positive("limit", limit)
    return PID(limit, derivative, anti_windup)
