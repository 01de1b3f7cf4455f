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

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robjax.control.gains import PDGains
from robjax._pytree import pytree_dataclass, static_field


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
    if K.ndim == 2:  # sum_j K_ij x_j: elementwise, fused; K @ x is a dot call per sample under vmap
        return jnp.sum(K * jnp.asarray(x)[..., None, :], axis=-1)
    return K * x


def gain_matrix(K, n: int, dtype):
    """A scalar, per-joint vector (diagonal) or full matrix gain as an n x n matrix."""
    K = jnp.asarray(K, dtype)
    return K if K.ndim == 2 else jnp.diag(K * jnp.ones(n, dtype))


# fields of joint-space gains: each a scalar, a per-joint (n,) vector or an (n, n) matrix
JOINT_GAIN_FIELDS = frozenset({"kp", "ki", "kd", "kb", "ka", "k1", "k2", "lam"})


def _leaf_name(path) -> str:
    return "gains" + jax.tree_util.keystr(path)


def check_gains(law, gains, n: int) -> None:
    """Validate ``gains`` for ``law`` on an ``n``-joint plant, naming the offending leaf.

    * the type is the law's ``gains_type`` where the law declares one (a ``PIDGains`` given
      to a PD law would silently drop ``ki``);
    * every leaf is numeric, and finite when concrete (outside ``jit``);
    * joint gains (fields ``kp, ki, kd, kb, ka, k1, k2, lam``) are scalars, (n,) vectors or
      (n, n) matrices.

    Shape and type checks are static (they run under ``jit``/``vmap``, where the vmapped
    axis is already stripped); value checks run only eagerly.  Composite laws
    (:class:`Sum`, :class:`Saturate`) check their parts.
    """
    law.check_gains(gains, n)


class ControlLaw:
    """Mixin: a control law with no state by default, and an empty log.

    A law may set the class attribute ``gains_type`` (the NamedTuple of its gains) so that
    :func:`check_gains` refuses gains of another type."""

    gains_type = None

    def check_gains(self, gains, n: int) -> None:
        """Default gains validation (see :func:`check_gains`)."""
        name = type(self).__name__
        want = self.gains_type
        if want is not None and not isinstance(gains, want):
            raise ValueError(f"gains for {name} must be {want.__name__}{want._fields}, "
                             f"got {type(gains).__name__}: {gains!r}")
        leaves = jax.tree_util.tree_leaves_with_path(gains)
        for path, leaf in leaves:
            where = _leaf_name(path)
            try:
                arr = leaf if isinstance(leaf, jax.core.Tracer) else np.asarray(leaf)
            except TypeError:
                raise ValueError(f"{where} must be numeric, got {leaf!r}") from None
            if arr.dtype == object:
                raise ValueError(f"{where} must be numeric, got {leaf!r}")
            if not (jnp.issubdtype(arr.dtype, jnp.number) or jnp.issubdtype(arr.dtype, jnp.bool_)):
                raise ValueError(f"{where} must be numeric, got dtype {arr.dtype}")
            field = getattr(path[-1], "name", None) if path else None
            if field in JOINT_GAIN_FIELDS and arr.shape not in ((), (n,), (n, n)):
                raise ValueError(f"{where} must be a scalar, ({n},) or ({n}, {n}) for a {n}-joint "
                                 f"plant, got shape {tuple(arr.shape)}")
            if not isinstance(leaf, jax.core.Tracer) and not bool(np.all(np.isfinite(arr))):
                raise ValueError(f"{where} must be finite, got {arr}")

    def init(self, gains, measurement: Measurement):
        return ()

    def step(self, gains, state, measurement: Measurement, reference: Reference):  # pragma: no cover
        raise NotImplementedError

    def log(self, gains, state, measurement: Measurement, reference: Reference):
        """What the simulator records besides q, qd and tau (default: nothing)."""
        return ()


control_law = pytree_dataclass
"""Decorator for a user-defined law: a frozen dataclass pytree, options marked with
:func:`robjax._pytree.static_field` (re-exported as ``robjax.control.static_field``)."""


@pytree_dataclass
class PD(ControlLaw):
    """Independent-joint PD (Taghirad 6.4, Lee lecture 10): tau = K_P e + K_D e',
    e = q_d - q, e' = qd_d - qd.  Gains: :class:`PDGains`."""

    gains_type = PDGains

    def step(self, gains: PDGains, state, measurement, reference):
        e = reference.q - measurement.q
        ed = reference.qd - measurement.qd
        return apply_gain(gains.kp, e) + apply_gain(gains.kd, ed), state


@pytree_dataclass
class Sum(ControlLaw):
    """tau = sum_k tau_k of several laws; gains and state are tuples, one entry per law."""

    laws: tuple

    def check_gains(self, gains, n):
        if not isinstance(gains, (tuple, list)) or len(gains) != len(self.laws):
            raise ValueError(f"gains for Sum must be a tuple with one entry per law ({len(self.laws)}), "
                             f"got {type(gains).__name__}")
        for k, (law, g) in enumerate(zip(self.laws, gains)):
            try:
                law.check_gains(g, n)
            except ValueError as err:
                raise ValueError(f"Sum.laws[{k}]: {err}") from None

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


@pytree_dataclass
class Saturate(ControlLaw):
    """tau = clip(tau_law, -limit, limit); with ``smooth=True`` limit * tanh(tau / limit),
    a differentiable surrogate for tuning.  Gains and state are the inner law's."""

    law: Any
    limit: Any
    smooth: bool = static_field(default=False)

    def check_gains(self, gains, n):
        self.law.check_gains(gains, n)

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
