"""Gain schedules: a base law whose gains are smooth functions of a scheduling variable z,

    K(z) = K₀ ⊙ exp(f(z))                  (scalar or per-joint K₀)
    K(z) = D(z) K₀ D(z),  D = diag(exp(f(z)/2))   (matrix K₀; diagonal K₀ gives the same)
    τ = base.step(K(z), ...),

with f: z ↦ log-multipliers of the scheduled fields (by default K_P and K_D, one per joint
each) and z the measured configuration q (optionally a subset of joints), the reference
configuration q_d, the trajectory phase t / T, or any function of (measurement, reference,
law state) — e.g. an online payload estimate held in an adaptive base law's state.  The
multiplicative form keeps K(z) positive (definite) for every f, and f ≡ 0 gives K₀
*exactly* (exp 0 = 1), so a schedule with constant output c is the constant-gain law with
gains K₀ ⊙ eᶜ.  With ``max_log_ratio`` m the multipliers are bounded, f ← m tanh(f / m).

Two schedules f, both pytrees of arrays that live in the law's gains (the learnable
parameters, owned by the caller like any gains, differentiated with ``jax.grad`` and tuned
by ``tuning.tune``); pure JAX, so no extra dependency and nothing to adapt:

* :class:`RBFSchedule` — f(z) = b + W φ(z), normalised Gaussian radial basis functions
  φ_j(z) = softmax_j(−½ ‖(z − c_j) ⊘ σ‖²) (Moody & Darken); W = 0 gives f ≡ b.
* :class:`MLPSchedule` — f(z) = MLP(z) (:mod:`robjax.nn`); a zero last layer gives f ≡ b_last.

Frozen-time analysis: :meth:`Scheduled.gains_at` gives the constant gains K(z) at a fixed z,
whose closed loop (the base law on the plant, linearised at rest) is what
:func:`tuning.schedule_goals.frozen_stability` constrains at sampled configurations.  For a
configuration schedule the two agree: at rest on the reference, e = 0 so the ∂K/∂q terms of
the linearisation vanish.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robjax.control.protocol import ControlLaw
from robjax.nn import MLP, mlp
from robjax._pytree import pytree_dataclass, static_field

VARIABLES = ("q", "q_ref", "phase")


@pytree_dataclass
class RBFSchedule:
    """f(z) = bias + weights @ φ(z), φ = softmax(−½ ‖(z − c_j) ⊘ σ‖²) over the m centres.

    centers (m, d), widths σ (scalar or (d,)), weights (p, m), bias (p,)."""

    centers: Any
    widths: Any
    weights: Any
    bias: Any

    @property
    def in_dim(self) -> int:
        return int(np.shape(self.centers)[-1])

    @property
    def out_dim(self) -> int:
        return int(np.shape(self.bias)[-1])

    def features(self, z):
        """φ(z) (m,): normalised Gaussian bumps (a softmax, so no 0/0 far from every centre)."""
        d = (jnp.atleast_1d(z)[None, :] - jnp.asarray(self.centers)) / jnp.asarray(self.widths)
        return jax.nn.softmax(-0.5 * jnp.sum(d * d, axis=-1))

    def __call__(self, z):
        return jnp.asarray(self.bias) + jnp.asarray(self.weights) @ self.features(z)


@pytree_dataclass
class MLPSchedule:
    """f(z) = net(z) (:class:`robjax.nn.MLP`)."""

    net: MLP

    @property
    def in_dim(self) -> int:
        return self.net.in_dim

    @property
    def out_dim(self) -> int:
        return self.net.out_dim

    def __call__(self, z):
        return self.net(jnp.atleast_1d(z))


def grid_centers(lo, hi, per_dim):
    """Centres on a regular grid over the box [lo, hi] (d,), ``per_dim`` points per axis:
    (per_dim^d, d)."""
    lo, hi = np.atleast_1d(np.asarray(lo, float)), np.atleast_1d(np.asarray(hi, float))
    if lo.shape != hi.shape or np.any(hi <= lo):
        raise ValueError(f"lo and hi must have the same shape with hi > lo, got {lo}, {hi}")
    axes = [np.linspace(a, b, int(per_dim)) for a, b in zip(lo, hi)]
    return jnp.asarray(np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=-1))


def rbf_schedule(centers, widths, out_dim: int, bias=0.0, dtype=None) -> RBFSchedule:
    """An RBF schedule with zero weights (constant output ``bias``)."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    centers = jnp.atleast_2d(jnp.asarray(centers, dtype))
    if centers.ndim != 2:
        raise ValueError(f"centers must be (m, d), got shape {centers.shape}")
    widths = jnp.asarray(widths, dtype)
    if np.any(np.asarray(widths) <= 0):
        raise ValueError(f"widths must be positive, got {widths}")
    return RBFSchedule(centers, widths, jnp.zeros((out_dim, centers.shape[0]), dtype),
                       jnp.broadcast_to(jnp.asarray(bias, dtype), (out_dim,)))


def mlp_schedule(key, in_dim: int, out_dim: int, hidden=(16,), *, activation="tanh",
                 zero_last: bool = True, dtype=None) -> MLPSchedule:
    """An MLP schedule; with ``zero_last`` its output is exactly 0 until trained."""
    return MLPSchedule(mlp(key, (in_dim, *hidden, out_dim), activation=activation,
                           zero_last=zero_last, dtype=dtype))


class ScheduleGains(NamedTuple):
    """Gains of :class:`Scheduled`: the base law's gains at the design point (K₀, and every
    unscheduled field as is) and the schedule f (log-multipliers)."""

    base: Any
    schedule: Any


def _check_numeric(where, tree):
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        name = where + jax.tree_util.keystr(path)
        if isinstance(leaf, jax.core.Tracer):
            continue
        arr = np.asarray(leaf)
        if not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr}")


@pytree_dataclass
class Scheduled(ControlLaw):
    """τ = base.step(K(z), ...), K(z) = K₀ ⊙ exp(f(z)) (module docstring).

    base: the law whose gains are scheduled (PD, PDGravity, ComputedTorque, robust IDC, ...).
    variable: "q" (measured q), "q_ref" (reference q_d), "phase" (t / ``horizon``) or a
      callable ``(measurement, reference, base_state) -> z`` (static; e.g. a payload estimate).
    fields: the gains fields scheduled, each getting n log-multipliers, stacked in order.
    joints: for "q" / "q_ref", the joints z is made of (None: all).
    horizon: T of the phase variable (s).
    max_log_ratio: bound m on |log K(z)/K₀| (None: unbounded).
    Gains: :class:`ScheduleGains` ``(base, schedule)``.
    """

    gains_type = ScheduleGains

    base: Any
    variable: Any = static_field(default="q")
    fields: tuple = static_field(default=("kp", "kd"))
    joints: Any = static_field(default=None)
    horizon: float = static_field(default=1.0)
    max_log_ratio: Any = static_field(default=None)

    def __post_init__(self):
        if self.joints is not None and not isinstance(self.joints, tuple):
            object.__setattr__(self, "joints", tuple(int(j) for j in self.joints))
        object.__setattr__(self, "fields", tuple(self.fields))
        if not callable(self.variable) and self.variable not in VARIABLES:
            raise ValueError(f"variable must be one of {VARIABLES} or a callable, got {self.variable!r}")
        if not self.fields:
            raise ValueError("fields must name at least one gains field")
        if self.variable == "phase" and not self.horizon > 0:
            raise ValueError(f"horizon must be positive for the phase variable, got {self.horizon!r}")

    # ------------------------------------------------------------------ the schedule
    def scheduling_variable(self, measurement, reference, state):
        """z at this control instant."""
        if callable(self.variable):
            return jnp.atleast_1d(self.variable(measurement, reference, state))
        if self.variable == "phase":
            return jnp.atleast_1d(jnp.asarray(measurement.t) / self.horizon)
        q = jnp.asarray(measurement.q if self.variable == "q" else reference.q)
        return q if self.joints is None else q[jnp.asarray(self.joints)]

    def log_multipliers(self, gains, z):
        """f(z) reshaped (len(fields), n), bounded by ``max_log_ratio`` when set."""
        f = gains.schedule(z)
        if self.max_log_ratio is not None:
            m = self.max_log_ratio
            f = m * jnp.tanh(f / m)
        return f.reshape(len(self.fields), -1)

    def gains_at(self, gains, z):
        """The base law's constant gains frozen at scheduling value z: K(z) for each field."""
        f = self.log_multipliers(gains, z)
        new = {}
        for k, name in enumerate(self.fields):
            K0 = jnp.asarray(getattr(gains.base, name))
            if K0.ndim == 2:
                d = jnp.exp(0.5 * f[k])
                new[name] = d[:, None] * K0 * d[None, :]
            else:
                new[name] = K0 * jnp.exp(f[k])
        return gains.base._replace(**new)

    # ------------------------------------------------------------------ the protocol
    def check_gains(self, gains, n):
        if not isinstance(gains, ScheduleGains):
            raise ValueError(f"gains for Scheduled must be ScheduleGains(base, schedule), "
                             f"got {type(gains).__name__}")
        try:
            self.base.check_gains(gains.base, n)
        except ValueError as err:
            raise ValueError(f"Scheduled.base: {err}") from None
        for name in self.fields:
            if name not in getattr(gains.base, "_fields", ()):
                raise ValueError(f"gains.base has no field {name!r} to schedule "
                                 f"(fields: {getattr(gains.base, '_fields', ())})")
        sched = gains.schedule
        if not callable(sched) or not hasattr(sched, "out_dim"):
            raise ValueError(f"gains.schedule must be an RBFSchedule or MLPSchedule, got {type(sched).__name__}")
        want = len(self.fields) * n
        if sched.out_dim != want:
            raise ValueError(f"gains.schedule must output {want} log-multipliers "
                             f"({len(self.fields)} fields x {n} joints), got {sched.out_dim}")
        if not callable(self.variable):
            d = 1 if self.variable == "phase" else (n if self.joints is None else len(self.joints))
            if sched.in_dim != d:
                raise ValueError(f"gains.schedule takes {sched.in_dim} inputs but the variable "
                                 f"{self.variable!r} has {d}")
        _check_numeric("gains.schedule", sched)

    def init(self, gains, measurement):
        return self.base.init(gains.base, measurement)

    def step(self, gains, state, measurement, reference):
        z = self.scheduling_variable(measurement, reference, state)
        return self.base.step(self.gains_at(gains, z), state, measurement, reference)

    def log(self, gains, state, measurement, reference):
        z = self.scheduling_variable(measurement, reference, state)
        return self.base.log(self.gains_at(gains, z), state, measurement, reference)


__all__ = ["RBFSchedule", "MLPSchedule", "ScheduleGains", "Scheduled", "grid_centers",
           "rbf_schedule", "mlp_schedule", "VARIABLES"]
