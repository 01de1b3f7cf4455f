"""Joint-space reference trajectories ``traj(t) -> (q, qd, qdd)``.

Seed: H. Taghirad, *Robotics: Mechanics & Control*, ch. 6, "Trajectory Planning —
Joint Space Trajectories" (cubic, slides 11-12; via points, slide 13; quintic,
slide 14; linear path with parabolic blend, slides 15-18). The trapezoidal
velocity profile is the reference used in Melchiorri's decentralised and
inverse-dynamics control examples.

Every trajectory is a frozen dataclass registered as a pytree whose leaves are
its parameters (q0, qf, tf, v, ...): it passes through ``jit`` and ``vmap`` and
``jax.grad`` of a loss of ``traj(t)`` with respect to the parameters works.
Build them with the constructors (``cubic``, ``quintic``, ``lspb``,
``trapezoidal``, ``via_points``, ``step``, ``setpoint``, ``sinusoid``), which
validate their arguments (value checks only when the values are concrete, not
inside a trace) and broadcast them to a common joint shape.

Shapes. The *joint shape* J is the broadcast shape of the parameters: ``(n,)``
for ``q0``/``qf`` of shape ``(n,)``, and ``()`` (scalar, no joint axis) when
all parameters are scalars. Calling with ``t`` of shape S returns ``q``,
``qd``, ``qdd`` of shape ``S + J``: a scalar ``t`` gives ``(n,)``, ``t`` of
shape ``(T,)`` gives ``(T, n)``.

Time. Point-to-point trajectories run over ``0 <= t <= tf`` (the spline over
``times[0] <= t <= times[-1]``) and hold the initial point before and the final
point after, with zero velocity and acceleration there; on the closed interval
the analytic derivatives are returned (e.g. the cubic's nonzero end
acceleration at ``t = tf``).

Dtype. The trajectory computes in the floating dtype of its parameters, float32
or float64 (Python scalars are weak and do not promote float32 arrays; integer
input takes the default float); ``t`` is cast to that dtype.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from robjax._checks import is_concrete, require_finite, require_positive
from robjax._max import max_at_argmax
from robjax._pytree import pytree_dataclass

__all__ = [
    "Cubic",
    "Quintic",
    "LSPB",
    "Trapezoidal",
    "ViaPoints",
    "Step",
    "Setpoint",
    "Sinusoid",
    "cubic",
    "quintic",
    "lspb",
    "trapezoidal",
    "via_points",
    "step",
    "setpoint",
    "sinusoid",
]


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _numeric(name: str, x):
    """``x`` as a JAX array, rejecting non-numeric and complex input."""
    if isinstance(x, (list, tuple)) or np.isscalar(x) or isinstance(x, np.ndarray):
        arr = np.asarray(x)
        if arr.dtype == object or not (
            np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
        ):
            raise ValueError(f"{name} must be real numeric, got {x!r}")
    x = jnp.asarray(x)
    if not (jnp.issubdtype(x.dtype, jnp.integer) or jnp.issubdtype(x.dtype, jnp.floating)):
        raise ValueError(f"{name} must be real numeric, got dtype {x.dtype}")
    return x


def _params(fn: str, **kwargs):
    """Validate parameters and cast them to one float dtype.

    The dtype is the JAX result type of the arguments (weak Python scalars do
    not promote float32 arrays), or the default float for integer input. Each
    argument must be finite when concrete; errors name ``fn: argument``.
    """
    raw = {k: _numeric(f"{fn}: {k}", v) for k, v in kwargs.items()}
    dtype = jnp.result_type(*raw.values())
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    out = {k: v.astype(dtype) for k, v in raw.items()}
    for k, v in out.items():
        require_finite(f"{fn}: {k}", v)
    return out


def _joint_shape(fn: str, arrays: dict) -> tuple:
    """Broadcast shape of ``arrays``; a ValueError names the argument that does not fit."""
    shape: tuple = ()
    seen = []
    for k, a in arrays.items():
        try:
            shape = tuple(np.broadcast_shapes(shape, a.shape))
        except ValueError:
            others = ", ".join(f"{s} {tuple(arrays[s].shape)}" for s in seen)
            raise ValueError(
                f"{fn}: {k} has shape {tuple(a.shape)}, which does not broadcast with {others}"
            ) from None
        seen.append(k)
    return shape


def _time(t, dtype, joint_ndim: int = 0):
    """``t`` of shape S, cast to ``dtype``, reshaped to ``S + (1,) * joint_ndim``."""
    t = jnp.asarray(t)
    if t.dtype != dtype:
        t = t.astype(dtype)
    return t.reshape(t.shape + (1,) * joint_ndim)


def _polyval(coeffs, t):
    """q, qd, qdd of ``sum_k a_k t^k`` (Horner), coefficients ``a_0 .. a_m``."""
    m = len(coeffs) - 1
    q = coeffs[m]
    for k in range(m - 1, -1, -1):
        q = q * t + coeffs[k]
    qd = m * coeffs[m]
    for k in range(m - 1, 0, -1):
        qd = qd * t + k * coeffs[k]
    qdd = m * (m - 1) * coeffs[m]
    for k in range(m - 1, 1, -1):
        qdd = qdd * t + k * (k - 1) * coeffs[k]
    return q, qd, qdd


def _hold(t, t_start, t_end, q_start, q_end, q, qd, qdd):
    """Hold ``q_start`` before ``t_start`` and ``q_end`` after ``t_end`` (qd = qdd = 0 there)."""
    before = t < t_start
    after = t > t_end
    inside = ~(before | after)
    shape = jnp.broadcast_shapes(jnp.shape(q), jnp.shape(qd), jnp.shape(qdd), jnp.shape(inside))
    q = jnp.where(before, q_start, jnp.where(after, q_end, q))
    zero = jnp.zeros((), q.dtype)
    qd = jnp.where(inside, qd, zero)
    qdd = jnp.where(inside, qdd, zero)
    return tuple(jnp.broadcast_to(x, shape) for x in (q, qd, qdd))


# --------------------------------------------------------------------------
# polynomials
# --------------------------------------------------------------------------
def _cubic_coefficients(q0, qf, T, v0, vf):
    """Taghirad ch. 6 slide 13: a0 = q0, a1 = w0, a2 = 3(qf-q0)/T^2 - (2 w0 + wf)/T,
    a3 = -2(qf-q0)/T^3 + (w0 + wf)/T^2."""
    h = qf - q0
    a2 = 3.0 * h / T**2 - (2.0 * v0 + vf) / T
    a3 = -2.0 * h / T**3 + (v0 + vf) / T**2
    return jnp.broadcast_arrays(q0, v0, a2, a3)


@pytree_dataclass
class Cubic:
    """Cubic point-to-point q(t) = a0 + a1 t + a2 t^2 + a3 t^3 on [0, tf].

    Fields are the parameters: ``q0``, ``qf``, ``v0``, ``vf`` (joint shape) and
    ``tf`` (scalar or broadcastable to it). Build with :func:`cubic`.
    """

    q0: jax.Array
    qf: jax.Array
    tf: jax.Array
    v0: jax.Array
    vf: jax.Array

    def coefficients(self):
        """``(a0, a1, a2, a3)`` stacked on a leading axis: shape ``(4,) + J``."""
        return jnp.stack(_cubic_coefficients(self.q0, self.qf, self.tf, self.v0, self.vf))

    def __call__(self, t):
        c = _cubic_coefficients(self.q0, self.qf, self.tf, self.v0, self.vf)
        t = _time(t, c[0].dtype, c[0].ndim)
        q, qd, qdd = _polyval(c, jnp.clip(t, 0.0, self.tf))
        return _hold(t, 0.0, self.tf, self.q0, self.qf, q, qd, qdd)


def cubic(q0, qf, tf, v0=0.0, vf=0.0) -> Cubic:
    """Cubic polynomial from (q0, v0) at t = 0 to (qf, vf) at t = tf (v0, vf: the seed's w0, wf).

    Taghirad ch. 6, slides 11-13: q(t) = a0 + a1 t + a2 t^2 + a3 t^3 with

        a0 = q0,  a1 = w0,
        a2 = 3 (qf - q0) / tf^2 - (2 w0 + wf) / tf,
        a3 = -2 (qf - q0) / tf^3 + (w0 + wf) / tf^2,

    which for w0 = wf = 0 is q(t) = q0 + 3 (qf - q0) t^2 / tf^2 - 2 (qf - q0) t^3 / tf^3.
    Velocity is zero at both ends for w0 = wf = 0, the acceleration is not.

    Example (slide 12): ``cubic(15, 75, 3)`` is 15 + 20 t^2 - 4.44 t^3 (degrees).
    """
    p = _params("cubic", q0=q0, qf=qf, tf=tf, v0=v0, vf=vf)
    J = _joint_shape("cubic", p)
    require_positive("cubic: tf", p["tf"])
    b = {k: jnp.broadcast_to(p[k], J) for k in ("q0", "qf", "v0", "vf")}
    return Cubic(tf=p["tf"], **b)


def _quintic_coefficients(q0, qf, T, v0, vf, a0, af):
    """Taghirad ch. 6 slide 14 (closed form of the 6x6 boundary-condition inverse)."""
    h = qf - q0
    c3 = (20.0 * h - (8.0 * vf + 12.0 * v0) * T - (3.0 * a0 - af) * T**2) / (2.0 * T**3)
    c4 = (-30.0 * h + (14.0 * vf + 16.0 * v0) * T + (3.0 * a0 - 2.0 * af) * T**2) / (2.0 * T**4)
    c5 = (12.0 * h - 6.0 * (vf + v0) * T - (a0 - af) * T**2) / (2.0 * T**5)
    return jnp.broadcast_arrays(q0, v0, 0.5 * a0, c3, c4, c5)


@pytree_dataclass
class Quintic:
    """Quintic point-to-point q(t) = sum_{k<=5} a_k t^k on [0, tf]. Build with :func:`quintic`."""

    q0: jax.Array
    qf: jax.Array
    tf: jax.Array
    v0: jax.Array
    vf: jax.Array
    a0: jax.Array
    af: jax.Array

    def coefficients(self):
        """``(a0, ..., a5)`` stacked on a leading axis: shape ``(6,) + J``."""
        return jnp.stack(self._coefficients())

    def _coefficients(self):
        return _quintic_coefficients(
            self.q0, self.qf, self.tf, self.v0, self.vf, self.a0, self.af
        )

    def __call__(self, t):
        c = self._coefficients()
        t = _time(t, c[0].dtype, c[0].ndim)
        q, qd, qdd = _polyval(c, jnp.clip(t, 0.0, self.tf))
        return _hold(t, 0.0, self.tf, self.q0, self.qf, q, qd, qdd)


def quintic(q0, qf, tf, v0=0.0, vf=0.0, a0=0.0, af=0.0) -> Quintic:
    """Quintic polynomial matching position, velocity and acceleration at t = 0 and tf.

    Taghirad ch. 6, slide 14: q(t) = a0 + a1 t + ... + a5 t^5 with (T = tf, h = qf - q0)

        a0 = q0,  a1 = w0,  a2 = alpha0 / 2,
        a3 = [20 h - (8 wf + 12 w0) T - (3 alpha0 - alphaf) T^2] / (2 T^3),
        a4 = [-30 h + (14 wf + 16 w0) T + (3 alpha0 - 2 alphaf) T^2] / (2 T^4),
        a5 = [12 h - 6 (wf + w0) T - (alpha0 - alphaf) T^2] / (2 T^5).

    (the seed's extraction lost some signs; these solve its 6x6 system, which the
    tests verify through the boundary conditions).
    """
    p = _params("quintic", q0=q0, qf=qf, tf=tf, v0=v0, vf=vf, a0=a0, af=af)
    J = _joint_shape("quintic", p)
    require_positive("quintic: tf", p["tf"])
    b = {k: jnp.broadcast_to(p[k], J) for k in ("q0", "qf", "v0", "vf", "a0", "af")}
    return Quintic(tf=p["tf"], **b)


# --------------------------------------------------------------------------
# linear segment with parabolic blends / trapezoidal velocity
# --------------------------------------------------------------------------
def _lspb_feasible_velocity(q0, qf, tf, v):
    """The cruise velocity actually used: ``v`` where it is feasible, else clamped into
    the feasible range |qf - q0|/tf <= |v| <= 2|qf - q0|/tf with the sign of qf - q0
    (0 for a joint with qf == q0).

    :func:`lspb` raises for an infeasible v when the values are concrete; under a trace
    (``jit``, ``vmap``, ``grad`` of the parameters) it cannot, so the trajectory clamps
    instead and still ends at qf at tf.  A feasible v is passed through untouched (value
    and gradient); where the magnitude is clipped the gradient with respect to v is zero
    (with respect to q0, qf, tf it is that of the bound).  The lower end
    |v| = |qf - q0|/tf is the degenerate tb = 0 (constant velocity, a velocity jump at both
    ends); the upper end is the triangular profile.
    """
    h = qf - q0
    lo = jnp.abs(h) / tf
    up = 2.0 * lo
    eps = 4.0 * jnp.finfo(jnp.result_type(v)).eps
    moving = h != 0
    feasible = jnp.where(
        moving,
        (jnp.sign(v) == jnp.sign(h)) & (jnp.abs(v) > lo) & (jnp.abs(v) <= up * (1.0 + eps)),
        v == 0,
    )
    clamped = jnp.sign(h) * jnp.clip(jnp.abs(v), lo, up)
    return jnp.where(feasible, v, clamped)


def _lspb_blend(q0, qf, tf, v):
    """Blend time tb = (q0 - qf + v tf) / v and blend acceleration alpha = v / tb, with v
    the feasible cruise velocity (:func:`_lspb_feasible_velocity`); returns (tb, alpha, v).

    A joint with v = 0 (allowed only when qf == q0) stays put: tb = tf / 2, alpha = 0.
    Divisions are made safe before they are taken, so no NaN reaches gradients.
    """
    v = _lspb_feasible_velocity(q0, qf, tf, v)
    moving = v != 0
    v_safe = jnp.where(moving, v, 1.0)
    tb = jnp.where(moving, (q0 - qf + v * tf) / v_safe, 0.5 * tf)
    positive = tb > 0
    alpha = jnp.where(positive, v / jnp.where(positive, tb, 1.0), 0.0)
    return tb, alpha, v


def _lspb_eval(t, q0, qf, tf, v):
    """Taghirad ch. 6, slides 16-18 (with w0 = wf = 0, Omega = v):

        0 <= t <= tb:        q = q0 + alpha t^2 / 2,          qd = alpha t,         qdd = alpha
        tb <= t <= tf - tb:  q = q0 + v (t - tb / 2),         qd = v,               qdd = 0
        tf - tb <= t <= tf:  q = qf - alpha (tf - t)^2 / 2,   qd = alpha (tf - t),  qdd = -alpha

    with alpha = v / tb (q(tb) = q0 + v tb / 2 equals the seed's (q0 + qf)/2 - v(tf/2 - tb)).
    """
    tb, alpha, v = _lspb_blend(q0, qf, tf, v)
    tc = jnp.clip(t, 0.0, tf)
    r = tf - tc
    accel = tc < tb
    decel = tc > tf - tb
    q = jnp.where(
        accel,
        q0 + 0.5 * alpha * tc**2,
        jnp.where(decel, qf - 0.5 * alpha * r**2, q0 + v * (tc - 0.5 * tb)),
    )
    qd = jnp.where(accel, alpha * tc, jnp.where(decel, alpha * r, v))
    qdd = jnp.where(accel, alpha, jnp.where(decel, -alpha, jnp.zeros_like(alpha)))
    return _hold(t, 0.0, tf, q0, qf, q, qd, qdd)


@pytree_dataclass
class LSPB:
    """Linear segment with parabolic blends of cruise velocity ``v``. Build with :func:`lspb`."""

    q0: jax.Array
    qf: jax.Array
    tf: jax.Array
    v: jax.Array

    @property
    def tb(self):
        """Blend time tb = (q0 - qf + v tf) / v (joint shape)."""
        return _lspb_blend(self.q0, self.qf, self.tf, self.v)[0]

    @property
    def acceleration(self):
        """Blend acceleration alpha = v / tb (joint shape)."""
        return _lspb_blend(self.q0, self.qf, self.tf, self.v)[1]

    @property
    def cruise_velocity(self):
        """The cruise velocity used: ``v``, or ``v`` clamped into the feasible range where a
        traced construction could not refuse it (see :func:`lspb`)."""
        return _lspb_blend(self.q0, self.qf, self.tf, self.v)[2]

    def __call__(self, t):
        t = _time(t, self.q0.dtype, self.q0.ndim)
        return _lspb_eval(t, self.q0, self.qf, self.tf, self.v)


def _lspb_check(q0, qf, tf, v) -> None:
    """Feasibility 0 < tb <= tf/2: |qf - q0|/tf < |v| <= 2|qf - q0|/tf, sign(v) = sign(qf - q0)."""
    if not all(is_concrete(x) for x in (q0, qf, tf, v)):
        return
    h, tf, v = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (qf - q0, tf, v)))
    eps = 4.0 * float(jnp.finfo(q0.dtype).eps)
    for i in np.ndindex(h.shape):
        hi_, tf_, v_ = float(h[i]), float(tf[i]), float(v[i])
        where = f" for joint {i[0] if len(i) == 1 else i}" if h.ndim else ""
        if hi_ == 0.0:
            if v_ != 0.0:
                raise ValueError(
                    f"lspb: v = {v_:g} is infeasible{where}: qf == q0, so no blend time "
                    f"0 < tb <= tf/2 exists; use v = 0 to hold the joint"
                )
            continue
        lo, up = abs(hi_) / tf_, 2.0 * abs(hi_) / tf_
        if not (np.sign(v_) == np.sign(hi_) and lo < abs(v_) <= up * (1.0 + eps)):
            rng = f"{lo:g} < v <= {up:g}" if hi_ > 0 else f"{-up:g} <= v < {-lo:g}"
            raise ValueError(
                f"lspb: v = {v_:g} is infeasible{where} (qf - q0 = {hi_:g}, tf = {tf_:g}): "
                f"the feasible range is {rng}, i.e. |qf - q0|/tf < |v| <= 2|qf - q0|/tf "
                f"with v of the sign of qf - q0 (blend time 0 < tb <= tf/2)"
            )


def lspb(q0, qf, tf, v) -> LSPB:
    """Linear path with parabolic blends (Taghirad ch. 6, slides 15-18).

    Rest-to-rest (w0 = wf = 0) motion that accelerates at alpha = v / tb for the
    blend time

        tb = (q0 - qf + v tf) / v,

    cruises at the velocity v (the seed's Omega) and decelerates symmetrically,
    reaching qf at tf. The blend must satisfy 0 < tb <= tf/2, i.e.

        |qf - q0| / tf < |v| <= 2 |qf - q0| / tf,  sign(v) = sign(qf - q0);

    |v| = 2|qf - q0|/tf is the triangular (bang-bang) profile. Infeasible v raises
    a ValueError giving the feasible range. A joint with qf == q0 takes v = 0.

    Under a trace (``jax.jit`` of a function that builds the LSPB from traced values, or
    ``vmap``/``grad`` over them) the check cannot run: an infeasible v is then clamped into
    the feasible range with the sign of qf - q0 (``LSPB.cruise_velocity``), so the motion
    still ends at qf at tf; a feasible v is used as given.
    """
    p = _params("lspb", q0=q0, qf=qf, tf=tf, v=v)
    J = _joint_shape("lspb", p)
    require_positive("lspb: tf", p["tf"])
    b = {k: jnp.broadcast_to(p[k], J) for k in ("q0", "qf", "v")}
    _lspb_check(b["q0"], b["qf"], p["tf"], b["v"])
    return LSPB(tf=p["tf"], **b)


def _safe_sqrt(x):
    """sqrt(x) for x > 0, 0 otherwise, with a finite gradient everywhere."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def _trapezoidal_plan(q0, qf, vmax, amax):
    """Synchronised duration T and signed cruise velocities v (joint shape).

    Per joint (d = |qf - q0|) the minimum time is
        d >= vmax^2 / amax:  T_i = d / vmax + vmax / amax  (trapezoid, cruise at vmax),
        otherwise:           T_i = 2 sqrt(d / amax)          (triangle, peak sqrt(d amax)).
    T = max_i T_i. The slowest joint keeps its minimum-time profile; every other
    joint keeps its amax and cruises at the smaller root of d = v (T - v / amax),
        v = (amax T - sqrt(amax^2 T^2 - 4 amax d)) / 2 = 2 amax d / (amax T + sqrt(...)),
    which is <= min(vmax, sqrt(d amax)) because T >= T_i.
    """
    h = qf - q0
    d = jnp.abs(h)
    triangular = d * amax < vmax**2
    t_tri = 2.0 * _safe_sqrt(d / amax)
    t_trap = d / vmax + vmax / amax
    t_min = jnp.where(triangular, t_tri, t_trap)
    T = max_at_argmax(t_min)  # its derivative a gather (robjax._max)
    v_peak = jnp.where(triangular, _safe_sqrt(d * amax), vmax)
    slowest = t_min >= T
    disc = jnp.where(slowest, 1.0, (amax * T) ** 2 - 4.0 * amax * d)
    denom = amax * T + _safe_sqrt(disc)
    v_sync = 2.0 * amax * d / jnp.where(denom > 0, denom, 1.0)
    v = jnp.where(slowest, v_peak, v_sync)
    return T, jnp.sign(h) * v


@pytree_dataclass
class Trapezoidal:
    """Minimum-time trapezoidal velocity profile under (vmax, amax), joints synchronised.

    Fields are the parameters ``q0``, ``qf``, ``vmax``, ``amax`` (joint shape).
    Build with :func:`trapezoidal`.
    """

    q0: jax.Array
    qf: jax.Array
    vmax: jax.Array
    amax: jax.Array

    @property
    def tf(self):
        """Duration: the largest per-joint minimum time (scalar)."""
        return _trapezoidal_plan(self.q0, self.qf, self.vmax, self.amax)[0]

    @property
    def v(self):
        """Signed cruise (peak) velocity of each joint."""
        return _trapezoidal_plan(self.q0, self.qf, self.vmax, self.amax)[1]

    @property
    def tb(self):
        """Blend (acceleration) time of each joint."""
        T, v = _trapezoidal_plan(self.q0, self.qf, self.vmax, self.amax)
        return _lspb_blend(self.q0, self.qf, T, v)[0]

    def as_lspb(self) -> LSPB:
        """The same motion as an :class:`LSPB` with tf = T and v = cruise velocities."""
        T, v = _trapezoidal_plan(self.q0, self.qf, self.vmax, self.amax)
        return LSPB(q0=self.q0, qf=self.qf, tf=T, v=v)

    def __call__(self, t):
        return self.as_lspb()(t)


def trapezoidal(q0, qf, vmax, amax) -> Trapezoidal:
    """Minimum-time rest-to-rest trapezoidal velocity profile.

    Per joint, accelerate at amax to vmax, cruise, decelerate at amax
    (bang-coast-bang, time-optimal for |qd| <= vmax, |qdd| <= amax); when
    |qf - q0| < vmax^2 / amax, vmax is not reached and the profile falls back to
    the triangular (bang-bang) one with peak velocity sqrt(|qf - q0| amax) and
    duration 2 sqrt(|qf - q0| / amax).

    Multi-joint: all joints are synchronised to the slowest, T = max_i T_i; the
    slowest joint runs its own minimum-time profile, each other joint keeps its
    acceleration amax_i and lowers its cruise velocity so that it arrives at T
    (so every joint respects its own vmax_i and amax_i). The result is an LSPB
    (Taghirad ch. 6, slides 15-18) with tf = T and tb_i = v_i / amax_i.
    """
    p = _params("trapezoidal", q0=q0, qf=qf, vmax=vmax, amax=amax)
    J = _joint_shape("trapezoidal", p)
    require_positive("trapezoidal: vmax", p["vmax"])
    require_positive("trapezoidal: amax", p["amax"])
    return Trapezoidal(**{k: jnp.broadcast_to(v, J) for k, v in p.items()})


# --------------------------------------------------------------------------
# via points: clamped cubic spline
# --------------------------------------------------------------------------
@pytree_dataclass
class ViaPoints:
    """Cubic segments through ``points`` at ``times`` with continuous velocity and
    acceleration (clamped cubic spline). Build with :func:`via_points`.

    Fields: ``times`` (K,), ``points`` (K,) + J, ``v0`` and ``vf`` (joint shape J).
    """

    times: jax.Array
    points: jax.Array
    v0: jax.Array
    vf: jax.Array

    def velocities(self):
        """Knot velocities w_0 .. w_{K-1}, shape (K,) + J (w_0 = v0, w_{K-1} = vf)."""
        times, q = self.times, self.points
        K = times.shape[0]
        J = q.shape[1:]
        if K == 2:
            return jnp.stack([self.v0, self.vf])
        h = jnp.diff(times)
        ex = (slice(None),) + (None,) * len(J)
        slope = jnp.diff(q, axis=0) / h[ex]
        hl, hr = h[:-1], h[1:]
        rhs = 3.0 * (hr[ex] * slope[:-1] + hl[ex] * slope[1:])
        rhs = rhs.at[0].add(-hr[0] * self.v0)
        rhs = rhs.at[-1].add(-hl[-1] * self.vf)
        zero = jnp.zeros(1, h.dtype)
        lower = jnp.concatenate([zero, hr[1:]])  # coefficient of w_{i-1}
        upper = jnp.concatenate([hl[:-1], zero])  # coefficient of w_{i+1}
        inner = jax.lax.linalg.tridiagonal_solve(
            lower, 2.0 * (hl + hr), upper, rhs.reshape(K - 2, -1)
        ).reshape(rhs.shape)
        return jnp.concatenate([self.v0[None], inner, self.vf[None]])

    def __call__(self, t):
        times, q = self.times, self.points
        J = q.shape[1:]
        w = self.velocities()
        t = _time(t, q.dtype)
        tc = jnp.clip(t, times[0], times[-1])
        k = jnp.sum(tc[..., None] >= times[1:-1], axis=-1)  # segment index, 0 .. K-2

        def seg(a):
            return jnp.take(a, k, axis=0, mode="clip")

        ex = (...,) + (None,) * len(J)  # time axes S -> S + (1,) * len(J)
        h = seg(jnp.diff(times))[ex]
        c = _cubic_coefficients(seg(q[:-1]), seg(q[1:]), h, seg(w[:-1]), seg(w[1:]))
        qq, qd, qdd = _polyval(c, tc[ex] - seg(times[:-1])[ex])
        return _hold(t[ex], times[0], times[-1], q[0], q[-1], qq, qd, qdd)


def via_points(times, points, v0=0.0, vf=0.0) -> ViaPoints:
    """Cubic spline through via points, velocity and acceleration continuous.

    Taghirad ch. 6, slide 13 joins the via points with cubics of given end
    velocities w_i (a2, a3 as in :func:`cubic` with tf = h_i). The seed leaves the
    via velocities free (a heuristic choice would give continuous velocity only);
    here they are chosen so that the acceleration is also continuous, with w_0 =
    v0 and w_{K-1} = vf given (clamped cubic spline). Matching the segment
    accelerations at each interior knot i (h_i = t_{i+1} - t_i) gives the
    tridiagonal, diagonally dominant system

        h_i w_{i-1} + 2 (h_{i-1} + h_i) w_i + h_{i-1} w_{i+1}
            = 3 [h_i (q_i - q_{i-1}) / h_{i-1} + h_{i-1} (q_{i+1} - q_i) / h_i],

    solved with ``lax.linalg.tridiagonal_solve``. ``times`` (K >= 2, strictly
    increasing), ``points`` of shape (K,) or (K, n); the trajectory holds points[0]
    before times[0] and points[-1] after times[-1].
    """
    p = _params("via_points", times=times, points=points, v0=v0, vf=vf)
    tms, pts = p["times"], p["points"]
    if tms.ndim != 1 or tms.shape[0] < 2:
        raise ValueError(
            f"via_points: times must be 1-D of length >= 2, got shape {tuple(tms.shape)}"
        )
    K = tms.shape[0]
    if pts.ndim < 1 or pts.shape[0] != K:
        raise ValueError(
            f"via_points: points must have leading axis of length {K} (one per time), "
            f"got shape {tuple(pts.shape)}"
        )
    J = pts.shape[1:]
    for k in ("v0", "vf"):
        try:
            ok = tuple(np.broadcast_shapes(p[k].shape, J)) == J
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(
                f"via_points: {k} has shape {tuple(p[k].shape)}, which does not broadcast "
                f"to the joint shape {J} of points"
            )
    if is_concrete(tms) and not bool(np.all(np.diff(np.asarray(tms)) > 0)):
        raise ValueError(f"via_points: times must be strictly increasing, got {np.asarray(tms)}")
    return ViaPoints(
        times=tms, points=pts, v0=jnp.broadcast_to(p["v0"], J), vf=jnp.broadcast_to(p["vf"], J)
    )


# --------------------------------------------------------------------------
# simple references
# --------------------------------------------------------------------------
@pytree_dataclass
class Step:
    """q = q_initial for t < t0 and q_final for t >= t0; qd = qdd = 0 (the impulse is dropped)."""

    q_final: jax.Array
    t0: jax.Array
    q_initial: jax.Array

    def __call__(self, t):
        t = _time(t, self.q_final.dtype, self.q_final.ndim)
        q = jnp.where(t >= self.t0, self.q_final, self.q_initial)
        z = jnp.zeros_like(q)
        return q, z, z


def step(q_final, t0=0.0, q_initial=0.0) -> Step:
    """Step reference from q_initial to q_final at t0 (the seeds' step input, Taghirad ch. 6
    independent-joint PD/PID analysis); its derivatives are returned as zero."""
    p = _params("step", q_final=q_final, t0=t0, q_initial=q_initial)
    J = _joint_shape("step", p)
    return Step(**{k: jnp.broadcast_to(v, J) for k, v in p.items()})


@pytree_dataclass
class Setpoint:
    """Constant reference q(t) = q, qd = qdd = 0."""

    q: jax.Array

    def __call__(self, t):
        t = _time(t, self.q.dtype, self.q.ndim)
        q = jnp.broadcast_to(self.q, jnp.broadcast_shapes(t.shape, self.q.shape))
        z = jnp.zeros_like(q)
        return q, z, z


def setpoint(q) -> Setpoint:
    """Constant set-point (regulation) reference: q(t) = q, qd = qdd = 0."""
    return Setpoint(q=_params("setpoint", q=q)["q"])


@pytree_dataclass
class Sinusoid:
    """q = offset + A sin(w t + phase), w = 2 pi f; defined for all t (no hold)."""

    amplitude: jax.Array
    frequency_hz: jax.Array
    phase: jax.Array
    offset: jax.Array

    def __call__(self, t):
        t = _time(t, self.amplitude.dtype, self.amplitude.ndim)
        w = 2.0 * math.pi * self.frequency_hz
        arg = w * t + self.phase
        s, c = jnp.sin(arg), jnp.cos(arg)
        A = self.amplitude
        return self.offset + A * s, A * w * c, -A * w**2 * s


def sinusoid(amplitude, frequency_hz, phase=0.0, offset=0.0) -> Sinusoid:
    """Sinusoidal reference (e.g. for tracking and frequency-response tests):

        q = offset + A sin(w t + phase),  qd = A w cos(w t + phase),
        qdd = -A w^2 sin(w t + phase),    w = 2 pi frequency_hz.
    """
    p = _params(
        "sinusoid", amplitude=amplitude, frequency_hz=frequency_hz, phase=phase, offset=offset
    )
    J = _joint_shape("sinusoid", p)
    require_positive("sinusoid: frequency_hz", p["frequency_hz"], strict=False)
    return Sinusoid(**{k: jnp.broadcast_to(v, J) for k, v in p.items()})
