"""The controller protocol: every control law is a pytree with two pure methods,

    state = law.init(gains, measurement)
    tau, state = law.step(gains, state, measurement, reference)

like optax's ``GradientTransformation(init, update)``.  ``gains`` is a pytree owned by the
caller (differentiate through it with ``jax.grad``); controller state (integrators, filters,
adaptive estimates) is explicit and returned; a model-based law stores its *own* plant model
as a pytree field, so the model may differ from the true plant, be batched with ``vmap`` and
be differentiated.  Laws compose: :class:`Sum` adds torques (feedback + feedforward),
:class:`Saturate` clips them.
"""
from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from robjax.control.gains import PDGains


class Measurement(NamedTuple):
    """What the controller sees at a control instant (possibly noisy)."""

    t: Any
    q: Any
    qd: Any
    qdd: Any = None  # measured acceleration, for laws that use it (adaptive, seed option)
    force: Any = None  # measured end-effector wrench, for force control


class Reference(NamedTuple):
    """Desired joint position, velocity and acceleration at a control instant."""

    q: Any
    qd: Any
    qdd: Any


def apply_gain(K, x):
    """K x for a scalar, per-joint vector (diagonal) or full matrix gain K."""
    K = jnp.asarray(K)
    return K @ x if K.ndim == 2 else K * x


class ControlLaw:
    """Mixin: a control law with no state by default, and an empty log."""

    def init(self, gains, measurement: Measurement):
        return ()

    def step(self, gains, state, measurement: Measurement, reference: Reference):  # pragma: no cover
        raise NotImplementedError

    def log(self, gains, state, measurement: Measurement, reference: Reference):
        """What the simulator records besides q, qd and tau (default: nothing)."""
        return ()


def _law(cls=None, *, data=(), meta=()):
    """Register a frozen dataclass control law as a pytree (fields listed as data or meta)."""

    def wrap(c):
        c = dataclasses.dataclass(frozen=True)(c)
        return jax.tree_util.register_dataclass(c, data_fields=list(data), meta_fields=list(meta))

    return wrap if cls is None else wrap(cls)


control_law = _law


@partial(_law, data=(), meta=())
class PD(ControlLaw):
    """Independent-joint PD (Taghirad 6.4, Lee lecture 10): tau = K_P e + K_D e',
    e = q_d - q, e' = qd_d - qd."""

    def step(self, gains: PDGains, state, measurement, reference):
        e = reference.q - measurement.q
        ed = reference.qd - measurement.qd
        return apply_gain(gains.kp, e) + apply_gain(gains.kd, ed), state


@partial(_law, data=("laws",), meta=())
class Sum(ControlLaw):
    """tau = sum_k tau_k of several laws; gains and state are tuples, one entry per law."""

    laws: tuple

    def init(self, gains, measurement):
        return tuple(law.init(g, measurement) for law, g in zip(self.laws, gains))

    def step(self, gains, state, measurement, reference):
        taus, states = [], []
        for law, g, s in zip(self.laws, gains, state):
            tau, s = law.step(g, s, measurement, reference)
            taus.append(tau)
            states.append(s)
        return sum(taus[1:], taus[0]), tuple(states)

    def log(self, gains, state, measurement, reference):
        return tuple(law.log(g, s, measurement, reference) for law, g, s in zip(self.laws, gains, state))


def with_feedforward(feedback, feedforward):
    """feedback + feedforward (e.g. PD + model-based feedforward); gains = (g_fb, g_ff)."""
    return Sum((feedback, feedforward))


@partial(_law, data=("law", "limit"), meta=("smooth",))
class Saturate(ControlLaw):
    """tau = clip(tau_law, -limit, limit); with ``smooth=True`` limit * tanh(tau / limit),
    a differentiable surrogate for tuning.  Gains and state are the inner law's."""

    law: Any
    limit: Any
    smooth: bool = False

    def init(self, gains, measurement):
        return self.law.init(gains, measurement)

    def step(self, gains, state, measurement, reference):
        tau, state = self.law.step(gains, state, measurement, reference)
        if self.smooth:
            return self.limit * jnp.tanh(tau / self.limit), state
        return jnp.clip(tau, -self.limit, self.limit), state

    def log(self, gains, state, measurement, reference):
        return self.law.log(gains, state, measurement, reference)


def saturate(law, limit, smooth: bool = False):
    """Wrap ``law`` with a torque limit (scalar or per joint, positive)."""
    from robjax._checks import require_positive

    limit = jnp.asarray(limit, dtype=jnp.result_type(float))
    require_positive("limit", limit)
    return Saturate(law, limit, smooth)
