"""Adaptive inverse dynamics (taghirad-motion-control-chapter6, "Adaptive Inverse Dynamics")
and the passivity-based law of Slotine & Li (1987) that the seed points to for avoiding the
acceleration measurement ("Or use passivity based methods to rectify this requirement").

Both keep the parameter estimate θ̂ (the seed's Φ̂) in the controller state, integrated in
discrete time with the control period ``dt``: θ̂_{k+1} = θ̂_k + dt θ̂'_k; the torque of period k
uses θ̂_k.  θ is the model's inertial-parameter vector (:func:`robjax.dynamics.inertial_parameters`),
in which the inverse dynamics are linear, and the initial estimate is the model's own θ.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from robjax import dynamics as dyn
from robjax.control.protocol import ControlLaw, apply_gain
from robjax.control.robust import lyapunov_matrix
from robjax._pytree import pytree_dataclass, static_field


def apply_inverse_gain(G, x):
    """G⁻¹ x for a scalar, per-parameter vector (diagonal) or full matrix gain G (a solve)."""
    G = jnp.asarray(G)
    return jnp.linalg.solve(G, x) if G.ndim == 2 else x / G


def _reference_torque(plant, theta, q, qd, qd_r, qdd_r):
    p = dyn.with_inertial_parameters(plant, theta)
    return (dyn.mass_matrix(p, q) @ qdd_r + dyn.coriolis(p, q, qd) @ qd_r
            + dyn.gravity(p, q) + dyn.friction(p, qd))


def slotine_li_regressor(plant, q, qd, qd_r, qdd_r):
    """Y(q, q', q'_r, q''_r) with M(q) q''_r + C(q, q') q'_r + g(q) + f(q') = Y θ
    (jacfwd over θ; the plants' C is the Christoffel matrix, so M' − 2C is skew)."""
    theta = dyn.inertial_parameters(plant)
    return jax.jacfwd(lambda th: _reference_torque(plant, th, q, qd, qd_r, qdd_r))(theta)


# ----------------------------------------------------------------------------- Taghirad


class AdaptiveGains(NamedTuple):
    """K_P, K_D (scalar, per joint or matrix), Γ (the seed's Lyapunov weight on Φ̃; the
    adaptation gain is Γ⁻¹; scalar, per parameter or matrix) and Q (scalar, 2n or 2n x 2n)."""

    kp: Any
    kd: Any
    gamma: Any
    Q: Any = 1.0


class AdaptiveState(NamedTuple):
    theta: Any  # Φ̂
    q_prev: Any  # previous measurement (finite-difference acceleration)
    qd_prev: Any
    v_prev: Any  # BᵀPε of the previous period
    valid: Any  # 1.0 once a previous sample exists


@pytree_dataclass
class AdaptiveInverseDynamics(ControlLaw):
    """Taghirad ch. 6 adaptive IDC, with q̃ = q − q_d and ε = [q̃; q̃']:

        τ = M̂(q) (q''_d − K_d q̃' − K_p q̃) + n̂(q, q')  = Y(q, q', a_q) Φ̂,
        Φ̂' = −Γ⁻¹ Υᵀ BᵀPε,   Υ = M̂(q)⁻¹ Y(q, q', q''),   AᵀP + PA = −Q,

    from the closed loop ε' = Aε + BΥΦ̃ and V = εᵀPε + Φ̃ᵀΓΦ̃ (V' = −εᵀQε).

    Acceleration in Υ: with ``use_desired_acceleration=True`` the seed's practical option
    q''_d; else ``Measurement.qdd`` when given; else (the simulator measures none) a finite
    difference of the measured q' over one control period, q'' ≈ (q'_k − q'_{k−1}) / dt, and
    then the update of period k−1 (Y and ε at k−1, that period's mean acceleration) is applied
    at period k: a one-period delay that keeps q, q', q'' and ε consistent.  Finite
    differences amplify velocity noise: prefer q''_d (or :class:`SlotineLi`) with noisy q'.
    """

    gains_type = AdaptiveGains

    model: Any
    dt: float = static_field()
    use_desired_acceleration: bool = static_field(default=False)

    def init(self, gains, measurement):
        q = jnp.asarray(measurement.q)
        th = dyn.inertial_parameters(self.model).astype(q.dtype)
        z = jnp.zeros_like(q)
        return AdaptiveState(th, q, jnp.asarray(measurement.qd, q.dtype), z, jnp.zeros((), q.dtype))

    def _theta_rate(self, gains, theta, q, qd, qdd, v):
        # Υᵀv = Yᵀ M̂⁻¹ v (M̂ symmetric); Yᵀw by one vjp of the map θ -> Y θ (linear), so the
        # full regressor is never formed
        M_hat = dyn.mass_matrix(dyn.with_inertial_parameters(self.model, theta), q)
        w = jnp.linalg.solve(M_hat, v)
        _, pullback = jax.vjp(
            lambda th: dyn.inverse_dynamics(dyn.with_inertial_parameters(self.model, th), q, qd, qdd),
            theta)
        return -apply_inverse_gain(gains.gamma, pullback(w)[0])

    def step(self, gains, state, measurement, reference):
        q, qd = measurement.q, measurement.qd
        n = q.shape[-1]
        theta = state.theta
        qt, qdt = q - reference.q, qd - reference.qd
        eps = jnp.concatenate([qt, qdt])
        P = lyapunov_matrix(gains.kp, gains.kd, gains.Q, n, q.dtype)
        v = apply_gain(P[n:, :], eps)
        a_q = reference.qdd - apply_gain(gains.kd, qdt) - apply_gain(gains.kp, qt)
        tau = dyn.inverse_dynamics(dyn.with_inertial_parameters(self.model, theta), q, qd, a_q)
        if self.use_desired_acceleration or measurement.qdd is not None:
            qdd = reference.qdd if self.use_desired_acceleration else measurement.qdd
            rate = self._theta_rate(gains, theta, q, qd, qdd, v)
        else:
            qdd_fd = (qd - state.qd_prev) / self.dt
            rate = state.valid * self._theta_rate(gains, theta, state.q_prev, state.qd_prev,
                                                  qdd_fd, state.v_prev)
        new = AdaptiveState(theta + self.dt * rate, q, qd, v, jnp.ones_like(state.valid))
        return tau, new

    def log(self, gains, state, measurement, reference):
        return state.theta


def adaptive_inverse_dynamics(model, dt, use_desired_acceleration=False):
    """Taghirad's adaptive IDC on ``model`` (initial estimate its θ), control period ``dt``."""
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    return AdaptiveInverseDynamics(model, float(dt), bool(use_desired_acceleration))


# ----------------------------------------------------------------------------- Slotine-Li


class SlotineLiGains(NamedTuple):
    """Λ (sliding-surface slope), K_D (scalar, per joint or matrix) and Γ (adaptation gain
    Γ⁻¹; scalar, per parameter or matrix)."""

    lam: Any
    kd: Any
    gamma: Any


class SlotineLiLog(NamedTuple):
    theta: Any
    s: Any


@pytree_dataclass
class SlotineLi(ControlLaw):
    """Slotine & Li (1987) passivity-based adaptive control, e = q_d − q:

        s = e' + Λe,   q'_r = q'_d + Λe,   q''_r = q''_d + Λe',
        τ = Y(q, q', q'_r, q''_r) θ̂ + K_D s,   θ̂' = Γ⁻¹ Yᵀ s.

    Closed loop M s' + C s + K_D s = −Y θ̃ (θ̃ = θ̂ − θ); V = ½sᵀMs + ½θ̃ᵀΓθ̃ gives
    V' = −sᵀK_D s (M' − 2C skew), so s → 0 and e → 0 without measuring q''.
    Y is :func:`slotine_li_regressor` of ``model``; since θ -> Y θ is linear the law evaluates
    Y θ̂ as the model torque at θ̂ and Yᵀs by one vjp, without forming Y."""

    gains_type = SlotineLiGains

    model: Any
    dt: float = static_field()

    def init(self, gains, measurement):
        return dyn.inertial_parameters(self.model).astype(jnp.asarray(measurement.q).dtype)

    @staticmethod
    def _sliding(gains, measurement, reference):
        e, ed = reference.q - measurement.q, reference.qd - measurement.qd
        s = ed + apply_gain(gains.lam, e)
        return s, reference.qd + apply_gain(gains.lam, e), reference.qdd + apply_gain(gains.lam, ed)

    def step(self, gains, state, measurement, reference):
        q, qd = measurement.q, measurement.qd
        s, qd_r, qdd_r = self._sliding(gains, measurement, reference)
        y_theta, pullback = jax.vjp(
            lambda th: _reference_torque(self.model, th, q, qd, qd_r, qdd_r), state)
        tau = y_theta + apply_gain(gains.kd, s)
        return tau, state + self.dt * apply_inverse_gain(gains.gamma, pullback(s)[0])

    def log(self, gains, state, measurement, reference):
        return SlotineLiLog(state, self._sliding(gains, measurement, reference)[0])


def slotine_li(model, dt) -> SlotineLi:
    """The Slotine-Li law on ``model`` (initial estimate its θ), control period ``dt``."""
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    return SlotineLi(model, float(dt))
