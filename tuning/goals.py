"""The goal library: each goal maps one closed-loop sample to a scalar (smaller is better).

A :class:`Goal` is either a *rollout* goal, ``fn(trajectory, gains) -> scalar`` on a
:class:`robjax.simulate.Trajectory` (averaged over the problem's tasks), or a *model* goal,
``fn(plant, law, gains, q_eq, dt) -> scalar`` on the closed loop linearised at the
equilibrium q_eq of one plant sample.  Over samples a goal is aggregated by its ``risk``
(:mod:`tuning.risk`; default the problem's).  A diverged sample (non-finite, or error
beyond the problem's ``divergence_bound``) takes the finite value ``penalty`` and no
gradient.  e = q_ref − q throughout.

Tracking (robjax.metrics): ISE ∫‖e‖²dt, IAE ∫‖e‖₁dt, ITAE ∫t‖e‖₁dt, RMS sqrt(∫‖e‖²dt/T),
peak max|e|.  Effort ∫‖τ‖²dt, energy ∫Σ|τ_i q̇_i|dt, smooth saturation fraction,
soft overshoot and settling time (robjax.metrics smooth surrogates), the LQ cost
∫(xᵀQx + uᵀRu)dt (x = [−e; −ė], rectangle rule: u is held over each period), pole-region
violations of the linearised loop (rx60 seed eqs. 8-12 linearisation; decay rate σ = −Re p,
damping ζ = −Re p / |p|), and a smooth instability indicator.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax
import jax.numpy as jnp

from robjax import metrics
from robjax._max import max_at_argmax

_KINDS = ("rollout", "model")


@dataclasses.dataclass(frozen=True)
class Goal:
    """A named per-sample objective; ``weight`` scales it in the loss, ``risk`` aggregates
    it over samples (None: the problem's risk), ``penalty`` replaces a diverged sample."""

    name: str
    fn: Callable
    kind: str = "rollout"
    weight: float = 1.0
    risk: Any = None
    penalty: float = 1e3
    params: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"goals: kind must be one of {_KINDS}, got {self.kind!r}")
        if not callable(self.fn):
            raise ValueError(f"goals: fn of goal {self.name!r} must be callable")

    def with_(self, **kw) -> "Goal":
        """A copy with fields replaced (e.g. ``weight``, ``risk``)."""
        return dataclasses.replace(self, **kw)


@dataclasses.dataclass(frozen=True)
class Constraint:
    """A hard constraint risk(goal over samples) <= upper, met by the augmented Lagrangian.

    ``backoff`` >= 0: the multiplier iteration aims at risk <= upper − backoff (it approaches
    its bound from outside, so a small margin lands the iterates inside ``upper``); whether
    an iterate is feasible, and which one :func:`tuning.tune` returns, is judged against
    ``upper`` itself."""

    goal: Goal
    upper: float = 0.0
    risk: Any = None
    backoff: float = 0.0

    def __post_init__(self):
        if not isinstance(self.goal, Goal):
            raise ValueError(f"constraints: goal must be a tuning.goals.Goal, got {self.goal!r}")
        if not (isinstance(self.backoff, (int, float)) and math.isfinite(self.backoff) and self.backoff >= 0):
            raise ValueError(f"constraints: backoff of {self.goal.name!r} must be a finite number >= 0, "
                             f"got {self.backoff!r}")

    @property
    def name(self):
        return self.goal.name


def _err(tr):
    return tr.q_ref - tr.q


_TRACKING = {
    "ise": metrics.ise, "iae": metrics.iae, "itae": metrics.itae,
    "rms": metrics.rms_error, "peak": metrics.peak_error,
}


def tracking(metric: str = "rms", *, weight=1.0, risk=None, name=None) -> Goal:
    """Tracking error ``metric`` in ('ise', 'iae', 'itae', 'rms', 'peak') of e = q_ref − q."""
    if metric not in _TRACKING:
        raise ValueError(f"goals: metric must be one of {tuple(_TRACKING)}, got {metric!r}")
    f = _TRACKING[metric]
    return Goal(name or metric, lambda tr, g: f(tr.t, _err(tr)), weight=weight, risk=risk,
                params={"metric": metric})


def effort(*, weight=1.0, risk=None, name="effort") -> Goal:
    """Control effort ∫‖τ‖² dt of the applied torque."""
    return Goal(name, lambda tr, g: metrics.control_effort(tr.t, tr.tau), weight=weight, risk=risk)


def peak_torque(*, weight=1.0, risk=None, name="peak_torque") -> Goal:
    """max_t max_i |τ_i| of the commanded torque (a constraint against an effort limit)."""
    return Goal(name, lambda tr, g: max_at_argmax(jnp.abs(tr.tau_command)), weight=weight, risk=risk)


def energy(*, weight=1.0, risk=None, name="energy") -> Goal:
    """Actuator energy ∫ Σ |τ_i q̇_i| dt."""
    return Goal(name, lambda tr, g: metrics.energy(tr.t, tr.tau, tr.qd), weight=weight, risk=risk)


def saturation(limit, temperature=0.01, *, weight=1.0, risk=None, name="saturation") -> Goal:
    """Smooth fraction of time the commanded torque exceeds ``limit``."""
    return Goal(name, lambda tr, g: metrics.soft_saturation_fraction(tr.t, tr.tau_command, limit, temperature),
                weight=weight, risk=risk, params={"temperature": temperature})


def overshoot(joint: int = 0, temperature=0.01, *, weight=1.0, risk=None, name="overshoot") -> Goal:
    """Soft overshoot of joint ``joint`` (robjax.metrics.soft_overshoot, final value q_ref(T))."""
    def f(tr, g):
        return metrics.soft_overshoot(tr.t, tr.q[:, joint], tr.q_ref[-1, joint], temperature,
                                      y0=tr.q[0, joint])
    return Goal(name, f, weight=weight, risk=risk, params={"joint": joint})


def settling_time(joint: int = 0, threshold=0.02, temperature=0.002, *, weight=1.0, risk=None,
                  name="settling_time") -> Goal:
    """Soft settling time of joint ``joint`` into ± threshold of q_ref(T)."""
    def f(tr, g):
        return metrics.soft_settling_time(tr.t, tr.q[:, joint], tr.q_ref[-1, joint], threshold,
                                          temperature, y0=tr.q[0, joint])
    return Goal(name, f, weight=weight, risk=risk, params={"joint": joint, "threshold": threshold})


def lq(Q, R, *, weight=1.0, risk=None, name="lq") -> Goal:
    """LQ cost J = Σ_k (x_kᵀ Q x_k + u_kᵀ R u_k) h ≈ ∫ (xᵀQx + uᵀRu) dt, x = [q − q_ref; q̇ − q̇_ref],
    u = τ (held over each period h = t_1 − t_0)."""
    Q = jnp.asarray(Q)
    R = jnp.asarray(R)

    def f(tr, g):
        x = jnp.concatenate([tr.q - tr.q_ref, tr.qd - tr.qd_ref], axis=-1)
        h = tr.t[1] - tr.t[0]
        xq = jnp.einsum("ti,ij,tj->t", x, Q, x)
        uq = jnp.einsum("ti,ij,tj->t", tr.tau, R, tr.tau)
        return h * jnp.sum(xq + uq)

    return Goal(name, f, weight=weight, risk=risk)


def stability(bound, *, weight=1.0, risk=None, name="instability") -> Goal:
    """Smooth indicator that the peak error exceeds ``bound``: sigmoid((max|e| − b) / (0.1 b));
    a diverged sample counts 1."""
    def f(tr, g):
        return jax.nn.sigmoid((metrics.peak_error(tr.t, _err(tr)) - bound) / (0.1 * bound))
    return Goal(name, f, weight=weight, risk=risk, penalty=1.0, params={"bound": bound})


def custom(name: str, fn: Callable, *, kind="rollout", weight=1.0, risk=None, penalty=1e3) -> Goal:
    """Any user callable: ``fn(trajectory, gains)`` (rollout) or ``fn(plant, law, gains, q_eq, dt)``
    (model) returning a scalar."""
    return Goal(name, fn, kind=kind, weight=weight, risk=risk, penalty=penalty)


# ----------------------------------------------------------------------------- model goals


def closed_loop_poles(plant, law, gains, q_eq, dt):
    """Poles of the loop linearised at (q_eq, 0): eig of the continuous closed-loop Jacobian
    for a stateless law, else log(eig Φ)/T of the sampled-data map over one period."""
    from robjax.control.protocol import Measurement
    from robjax.design import closed_loop_matrix, sampled_closed_loop

    q_eq = jnp.asarray(q_eq)
    s0 = law.init(gains, Measurement(t=0.0, q=q_eq, qd=jnp.zeros_like(q_eq)))
    if len(jax.tree.leaves(s0)) == 0:
        return jnp.linalg.eigvals(closed_loop_matrix(plant, law, gains, q_eq))
    return sampled_closed_loop(plant, law, gains, q_eq, dt=dt)[1]


def max_or_smooth_max(v, temperature=None):
    """max_i v_i (a gather at argmax: robjax._max), or with ``temperature`` T the smooth max
    T log Σ exp(v_i / T) (≥ the max, within T log n of it)."""
    return max_at_argmax(v) if temperature is None else temperature * jax.scipy.special.logsumexp(v / temperature)


def decay_violation(min_decay: float, *, weight=1.0, risk=None, temperature=None,
                    name="decay_violation") -> Goal:
    """max_i (σ_min + Re p_i) (≤ 0 iff every pole decays at least at σ_min); with
    ``temperature`` T a smooth max T logΣexp(·/T)."""
    def f(plant, law, gains, q_eq, dt):
        return max_or_smooth_max(min_decay + jnp.real(closed_loop_poles(plant, law, gains, q_eq, dt)), temperature)
    return Goal(name, f, kind="model", weight=weight, risk=risk, params={"min_decay": min_decay})


def damping_violation(min_damping: float, *, weight=1.0, risk=None, name="damping_violation") -> Goal:
    """max_i (ζ_min − ζ_i), ζ_i = −Re p_i / |p_i| (≤ 0 iff every pole is damped at least ζ_min)."""
    def f(plant, law, gains, q_eq, dt):
        p = closed_loop_poles(plant, law, gains, q_eq, dt)
        wn = jnp.abs(p)
        zeta = -jnp.real(p) / jnp.where(wn > 0, wn, 1.0)
        return max_at_argmax(min_damping - zeta)
    return Goal(name, f, kind="model", weight=weight, risk=risk, params={"min_damping": min_damping})


def pole_region(min_decay: float = 0.0, min_damping: float = 0.0, *, weight=1.0, risk=None,
                name="pole_region") -> Goal:
    """Soft pole-region penalty Σ_i relu(σ_min + Re p_i)² + relu(ζ_min − ζ_i)² (0 inside)."""
    def f(plant, law, gains, q_eq, dt):
        p = closed_loop_poles(plant, law, gains, q_eq, dt)
        wn = jnp.abs(p)
        zeta = -jnp.real(p) / jnp.where(wn > 0, wn, 1.0)
        return jnp.sum(jax.nn.relu(min_decay + jnp.real(p)) ** 2 + jax.nn.relu(min_damping - zeta) ** 2)
    return Goal(name, f, kind="model", weight=weight, risk=risk,
                params={"min_decay": min_decay, "min_damping": min_damping})
