"""Frozen-time stability of a gain schedule at sampled configurations (a *model* goal).

A schedule K(z) is frozen at each sampled configuration q_i (and scheduling value z_i, by
default the law's own variable at rest on q_i, at time t_i for a phase schedule); the base
law with the constant gains K(z_i) is linearised on the plant sample at rest at q_i
(:func:`tuning.goals.closed_loop_poles`, i.e. :func:`robjax.design.closed_loop_matrix`;
for PD + gravity on M(q) this is M(q_i) s² + K_D(z_i) s + K_P(z_i) plus the gravity and
friction slopes), and the goal is the worst decay-rate violation over the samples,

    v = max_i max_j (σ_min + Re p_ij),      p_ij the poles at q_i,

≤ 0 iff every frozen loop decays at least at rate σ_min; with ``temperature`` T the max is
the smooth T log Σ exp(· / T).  Use it as a hard constraint,
``Constraint(frozen_stability(qs, σ_min), 0.0, risk.worst)``: the augmented Lagrangian then
keeps every training plant's frozen loops stable while the rollout goals are minimised.
Frozen-time stability is necessary, not sufficient, for the time-varying loop (slowly
varying gains; Shamma & Athans 1990): the rollouts check the rest.

Laws without a schedule are frozen as they are; a :class:`~robjax.control.Sum` (e.g. a
scheduled law plus a learned residual) freezes each scheduled part.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from tuning.goals import Goal, closed_loop_poles, max_or_smooth_max


def _freeze(law, gains, measurement, reference):
    """(law, gains) with every schedule frozen at this measurement/reference."""
    from robjax.control.protocol import Saturate, Sum
    from robjax.control.schedule import Scheduled

    if isinstance(law, Scheduled):
        state = law.init(gains, measurement)
        z = law.scheduling_variable(measurement, reference, state)
        return law.base, law.gains_at(gains, z)
    if isinstance(law, Sum):
        parts = [_freeze(lw, g, measurement, reference) for lw, g in zip(law.laws, gains)]
        return Sum(tuple(p[0] for p in parts)), tuple(p[1] for p in parts)
    if isinstance(law, Saturate):
        inner, g = _freeze(law.law, gains, measurement, reference)
        return Saturate(inner, law.limit, law.smooth), g
    return law, gains


def frozen_poles(plant, law, gains, configurations, times=None, dt=0.01):
    """Poles (k, 2n) of the frozen loops at the k sampled ``configurations`` (k, n)."""
    from robjax.control.protocol import Measurement, Reference

    qs = jnp.atleast_2d(jnp.asarray(configurations))
    ts = jnp.zeros(qs.shape[0], qs.dtype) if times is None else jnp.asarray(times, qs.dtype)

    def one(q, t):
        z0 = jnp.zeros_like(q)
        base, g = _freeze(law, gains, Measurement(t=t, q=q, qd=z0), Reference(q, z0, z0))
        return closed_loop_poles(plant, base, g, q, dt)

    return jax.vmap(one)(qs, ts)


def frozen_stability(configurations, min_decay: float = 0.0, *, times=None, temperature=None,
                     weight=1.0, risk=None, name="frozen_stability") -> Goal:
    """Model goal max_i max_j (σ_min + Re p_ij) over the frozen loops at ``configurations``
    (k, n) (and ``times`` (k,) for phase schedules); see the module docstring."""
    qs = jnp.atleast_2d(jnp.asarray(configurations))
    if qs.ndim != 2:
        raise ValueError(f"configurations must be (k, n), got shape {qs.shape}")
    if times is not None and jnp.shape(times) != (qs.shape[0],):
        raise ValueError(f"times must be ({qs.shape[0]},), got shape {jnp.shape(times)}")

    def f(plant, law, gains, q_eq, dt):
        return max_or_smooth_max(min_decay + jnp.real(frozen_poles(plant, law, gains, qs, times, dt)).ravel(),
                                 temperature)

    return Goal(name, f, kind="model", weight=weight, risk=risk,
                params={"min_decay": min_decay, "n_configurations": int(qs.shape[0])})


def sample_configurations(key, n: int, lo, hi):
    """n configurations uniform in the box [lo, hi] (n, dof)."""
    lo, hi = jnp.asarray(lo, float), jnp.asarray(hi, float)
    return lo + (hi - lo) * jax.random.uniform(key, (n,) + lo.shape, dtype=lo.dtype)


__all__ = ["frozen_stability", "frozen_poles", "sample_configurations"]
